//! Error replies: `{"error": {"code": "...", "message": "..."}}`.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// What went wrong, as a stable machine-readable code.
///
/// It travels as its name in JSON and as its postcard variant index, both read from
/// [`ErrorCode::TABLE`]: an index is a code's position in the declaration, so new codes
/// go at the end and none is ever reordered or removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    /// A NaN or infinite number, in any numeric field of a request.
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
    /// A robot's state that its own fleet entry rules out: farther from the entry than
    /// its model's bounds let it move since (another sender on its id, or a robot put
    /// inside another), or named twice in one batch. The entry is left as it was.
    ImplausibleState,
}

impl ErrorCode {
    /// Every code and its wire name. A code's position here is its postcard variant index
    /// (checked when the crate compiles): append, never insert.
    pub const TABLE: [(ErrorCode, &'static str); 16] = [
        (ErrorCode::BadRequest, "bad_request"),
        (ErrorCode::BadKey, "bad_key"),
        (ErrorCode::VersionMismatch, "version_mismatch"),
        (ErrorCode::UnknownMap, "unknown_map"),
        (ErrorCode::UnknownModel, "unknown_model"),
        (ErrorCode::UnknownShape, "unknown_shape"),
        (ErrorCode::BadDimension, "bad_dimension"),
        (ErrorCode::NonFinite, "non_finite"),
        (ErrorCode::BadPolygon, "bad_polygon"),
        (ErrorCode::BadParams, "bad_params"),
        (ErrorCode::LimitExceeded, "limit_exceeded"),
        (ErrorCode::Overloaded, "overloaded"),
        (ErrorCode::DeadlineExceeded, "deadline_exceeded"),
        (ErrorCode::Storage, "storage"),
        (ErrorCode::Internal, "internal"),
        (ErrorCode::ImplausibleState, "implausible_state"),
    ];

    /// Its postcard variant index: its position in [`TABLE`](Self::TABLE).
    pub fn index(self) -> u32 {
        self as u32
    }

    /// The code as it appears in JSON.
    pub fn as_str(self) -> &'static str {
        Self::TABLE[self as usize].1
    }

    /// The code whose JSON name is `name`.
    pub fn from_name(name: &str) -> Option<ErrorCode> {
        Self::TABLE
            .iter()
            .find(|(_, n)| *n == name)
            .map(|&(c, _)| c)
    }

    /// The code whose postcard variant index is `index`.
    pub fn from_index(index: u32) -> Option<ErrorCode> {
        Self::TABLE.get(index as usize).map(|&(c, _)| c)
    }
}

// Every code sits at its own index in the table, so `as_str` and `from_index` agree with
// the declaration order the index comes from.
const _: () = {
    let mut k = 0;
    while k < ErrorCode::TABLE.len() {
        assert!(ErrorCode::TABLE[k].0 as usize == k);
        k += 1;
    }
};

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl Serialize for ErrorCode {
    /// A unit variant: its name in JSON, its index in postcard.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_unit_variant("ErrorCode", self.index(), self.as_str())
    }
}

impl<'de> Deserialize<'de> for ErrorCode {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let names = || {
            let names: Vec<&str> = Self::TABLE.iter().map(|&(_, n)| n).collect();
            names.join(", ")
        };
        if d.is_human_readable() {
            let name = std::borrow::Cow::<'de, str>::deserialize(d)?;
            Self::from_name(&name).ok_or_else(|| {
                serde::de::Error::custom(format!("error code {name:?} is not one of {}", names()))
            })
        } else {
            // Postcard writes a variant index as a varint, as it writes a `u32`.
            let index = u32::deserialize(d)?;
            Self::from_index(index).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "error code index {index} is not one of the {} codes ({})",
                    Self::TABLE.len(),
                    names()
                ))
            })
        }
    }
}

/// An error's code and a message naming the offending field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[error("{code}: {message}")]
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

    /// Every code's postcard byte is its index in the table, and its JSON string the
    /// table's name: the bytes a client of any version reads.
    #[test]
    fn every_code_travels_as_its_table_entry() {
        for (k, &(code, name)) in ErrorCode::TABLE.iter().enumerate() {
            assert_eq!(code.index() as usize, k);
            // A varint below 128 is the one byte of its value.
            assert_eq!(postcard::to_stdvec(&code).unwrap(), vec![k as u8], "{name}");
            assert_eq!(serde_json::to_string(&code).unwrap(), format!("\"{name}\""));
            assert_eq!(code.to_string(), name);
            assert_eq!(ErrorCode::from_name(name), Some(code));
            assert_eq!(postcard::from_bytes::<ErrorCode>(&[k as u8]).unwrap(), code);
            let json: ErrorCode = serde_json::from_str(&format!("\"{name}\"")).unwrap();
            assert_eq!(json, code);
        }
        assert!(postcard::from_bytes::<ErrorCode>(&[ErrorCode::TABLE.len() as u8]).is_err());
        let e = serde_json::from_str::<ErrorCode>("\"no_such_code\"").unwrap_err();
        assert!(e.to_string().contains("no_such_code"), "{e}");
    }

    /// The indices clients already hold, pinned by value: reordering the enum and the
    /// table together still fails here.
    #[test]
    fn the_indices_are_pinned() {
        let pinned = [
            "bad_request",
            "bad_key",
            "version_mismatch",
            "unknown_map",
            "unknown_model",
            "unknown_shape",
            "bad_dimension",
            "non_finite",
            "bad_polygon",
            "bad_params",
            "limit_exceeded",
            "overloaded",
            "deadline_exceeded",
            "storage",
            "internal",
            "implausible_state",
        ];
        let names: Vec<&str> = ErrorCode::TABLE.iter().map(|&(_, n)| n).collect();
        assert_eq!(names, pinned);
    }

    #[test]
    fn an_error_body_reads_back_in_both_encodings() {
        let body = ErrorBody::new(ErrorCode::Storage, "disk full");
        let json = serde_json::to_string(&body).unwrap();
        assert_eq!(json, r#"{"code":"storage","message":"disk full"}"#);
        assert_eq!(serde_json::from_str::<ErrorBody>(&json).unwrap(), body);
        let bytes = postcard::to_stdvec(&body).unwrap();
        assert_eq!(bytes[0], 13);
        assert_eq!(postcard::from_bytes::<ErrorBody>(&bytes).unwrap(), body);
        assert_eq!(body.to_string(), "storage: disk full");
    }
}
