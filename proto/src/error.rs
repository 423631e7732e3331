//! Error replies: `{"error": {"code": "...", "message": "..."}}`.

use serde::{Deserialize, Serialize};

/// What went wrong, as a stable machine-readable code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The payload does not decode as the expected message.
    BadRequest,
    /// The key is not one of the service's, or a name in it is malformed.
    BadKey,
    /// The request's protocol version is not the server's.
    VersionMismatch,
    /// No map of that name.
    UnknownMap,
    /// No model of that name.
    UnknownModel,
    /// No shape of that name in the map.
    UnknownShape,
    /// A state or input of the wrong length.
    BadDimension,
    /// A NaN or infinite number.
    NonFinite,
    /// A polygon that is not convex, degenerate, or malformed.
    BadPolygon,
    /// A parameter out of its range.
    BadParams,
    /// Over one of the documented limits.
    LimitExceeded,
    /// The server's queue is full; try again later.
    Overloaded,
    /// The request waited past its deadline in the queue.
    DeadlineExceeded,
    /// Storing a map failed on the server.
    Storage,
    /// The server failed on a request it had accepted (a bug: the request is answered,
    /// the server stays up).
    Internal,
}

impl ErrorCode {
    /// The code as it appears on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::BadKey => "bad_key",
            ErrorCode::VersionMismatch => "version_mismatch",
            ErrorCode::UnknownMap => "unknown_map",
            ErrorCode::UnknownModel => "unknown_model",
            ErrorCode::UnknownShape => "unknown_shape",
            ErrorCode::BadDimension => "bad_dimension",
            ErrorCode::NonFinite => "non_finite",
            ErrorCode::BadPolygon => "bad_polygon",
            ErrorCode::BadParams => "bad_params",
            ErrorCode::LimitExceeded => "limit_exceeded",
            ErrorCode::Overloaded => "overloaded",
            ErrorCode::DeadlineExceeded => "deadline_exceeded",
            ErrorCode::Storage => "storage",
            ErrorCode::Internal => "internal",
        }
    }
}

/// An error's code and a message naming the offending field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("{}: {message}", code.as_str())]
pub struct ErrorBody {
    /// The code.
    pub code: ErrorCode,
    /// What, and which field.
    pub message: String,
}

impl ErrorBody {
    /// An error.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

/// The payload of an error reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorReply {
    /// The error.
    pub error: ErrorBody,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A code travels as its name in JSON and as its index in postcard: the table of
    /// docs/protocol.md, which clients in other languages decode by.
    #[test]
    fn codes_travel_as_the_protocol_tables_them() {
        let table = [
            ErrorCode::BadRequest,
            ErrorCode::BadKey,
            ErrorCode::VersionMismatch,
            ErrorCode::UnknownMap,
            ErrorCode::UnknownModel,
            ErrorCode::UnknownShape,
            ErrorCode::BadDimension,
            ErrorCode::NonFinite,
            ErrorCode::BadPolygon,
            ErrorCode::BadParams,
            ErrorCode::LimitExceeded,
            ErrorCode::Overloaded,
            ErrorCode::DeadlineExceeded,
            ErrorCode::Storage,
            ErrorCode::Internal,
        ];
        for (index, code) in table.into_iter().enumerate() {
            assert_eq!(
                postcard::to_allocvec(&code).unwrap(),
                [index as u8],
                "{code:?}"
            );
            let json = serde_json::to_string(&code).unwrap();
            assert_eq!(json, format!("\"{}\"", code.as_str()));
        }
    }
}
