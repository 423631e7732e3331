//! Every error the core or the protocol's key parsing can raise on a request, as the
//! error reply the service sends: one code per kind of error, decided here and nowhere
//! else. A NaN or infinite number is `non_finite` whichever field holds it.
//!
//! | error | code |
//! |---|---|
//! | `KeyError` (a key, or a name in it) | `bad_key` |
//! | `PolygonError::NonFinite` | `non_finite` |
//! | `PolygonError::TooManyVertices` | `limit_exceeded` |
//! | any other `PolygonError` | `bad_polygon` |
//! | `PolyhedronError::NonFinite` | `non_finite` |
//! | `PolyhedronError::TooManyVertices` | `limit_exceeded` |
//! | any other `PolyhedronError` (too few vertices, coinciding, flat, not convex, out of
//!   the core's range) | `bad_polygon` |
//! | `ModelError::Dimension` | `bad_dimension` |
//! | `ModelError::NonFinite` | `non_finite` |
//! | `ParamError::OutOfRange` with a NaN or infinite value (the fleet's `robot_d_safe`,
//!   `fleet_ttl_s` and an agent's `ttl_s` included) | `non_finite` |
//! | any other `ParamError` | `bad_params` (its `Model` case: the model error's code) |
//! | `SdError::NonFinitePose`, `NonFiniteSpatialPose` | `non_finite` |
//! | `SdError::Solver` | `internal` |
//! | `BarrierError::Mover`, `BarrierError::UnknownObstacle` (built by the server) | `internal` |
//!
//! (The core's and the protocol's error types and `ErrorBody` all live outside this crate,
//! so the mapping is a trait here rather than `From` impls.)

use std::fmt::Display;

use polycbf_core::cbf::{BarrierError, ParamError};
use polycbf_core::model::ModelError;
use polycbf_core::space::PolyhedronError;
use polycbf_core::{PolygonError, SdError};
use polycbf_proto::{ErrorBody, ErrorCode, KeyError};

/// A core error the service answers with an error reply.
pub trait Refusal: Display {
    /// The code it is answered with.
    fn code(&self) -> ErrorCode;

    /// The error reply; `field` (may be empty) names what in the request it is about.
    fn refusal(&self, field: &str) -> ErrorBody {
        let message = if field.is_empty() {
            self.to_string()
        } else {
            format!("{field}: {self}")
        };
        ErrorBody::new(self.code(), message)
    }
}

impl Refusal for KeyError {
    fn code(&self) -> ErrorCode {
        ErrorCode::BadKey
    }
}

impl Refusal for PolygonError {
    fn code(&self) -> ErrorCode {
        match self {
            PolygonError::NonFinite { .. } => ErrorCode::NonFinite,
            PolygonError::TooManyVertices { .. } => ErrorCode::LimitExceeded,
            _ => ErrorCode::BadPolygon,
        }
    }
}

impl Refusal for PolyhedronError {
    fn code(&self) -> ErrorCode {
        match self {
            PolyhedronError::NonFinite { .. } => ErrorCode::NonFinite,
            PolyhedronError::TooManyVertices { .. } => ErrorCode::LimitExceeded,
            _ => ErrorCode::BadPolygon,
        }
    }
}

impl Refusal for ModelError {
    fn code(&self) -> ErrorCode {
        match self {
            ModelError::Dimension { .. } => ErrorCode::BadDimension,
            ModelError::NonFinite { .. } => ErrorCode::NonFinite,
        }
    }
}

impl Refusal for ParamError {
    fn code(&self) -> ErrorCode {
        match self {
            ParamError::OutOfRange { value, .. } if !value.is_finite() => ErrorCode::NonFinite,
            ParamError::Model(m) => m.code(),
            _ => ErrorCode::BadParams,
        }
    }

    /// The message names the parameter inside `field`: `params.gamma = -1 ...`.
    fn refusal(&self, field: &str) -> ErrorBody {
        if field.is_empty() {
            return ErrorBody::new(self.code(), self.to_string());
        }
        ErrorBody::new(self.code(), format!("{field}.{self}"))
    }
}

impl Refusal for SdError {
    fn code(&self) -> ErrorCode {
        match self {
            SdError::NonFinitePose { .. } | SdError::NonFiniteSpatialPose(_) => {
                ErrorCode::NonFinite
            }
            SdError::Solver { .. } => ErrorCode::Internal,
        }
    }
}

impl Refusal for BarrierError {
    fn code(&self) -> ErrorCode {
        match self {
            BarrierError::Model(e) => e.code(),
            BarrierError::Param(e) => e.code(),
            BarrierError::Sd(e) => e.code(),
            // The server builds the movers, candidates and known pairs itself: a bad one
            // is its bug.
            BarrierError::Mover { .. }
            | BarrierError::UnknownObstacle { .. }
            | BarrierError::KnownPairs { .. } => ErrorCode::Internal,
        }
    }

    /// Parameter errors are about `params`, whatever `field` says.
    fn refusal(&self, field: &str) -> ErrorBody {
        match self {
            BarrierError::Param(e) => e.refusal("params"),
            BarrierError::Model(e) => e.refusal(field),
            BarrierError::Sd(e) => e.refusal(field),
            other => ErrorBody::new(other.code(), other.to_string()),
        }
    }
}

// A polygon within the protocol's limit is never refused by the core for its size: the
// service's vertex limit is the protocol's alone.
const _: () = assert!(polycbf_proto::limits::MAX_VERTICES <= polycbf_core::MAX_POLYGON_VERTICES);
// Nor a polyhedron.
const _: () = assert!(
    polycbf_proto::limits::MAX_SOLID_VERTICES <= polycbf_core::space::MAX_POLYHEDRON_VERTICES
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parameter_errors_name_the_field_and_the_kind() {
        let bad = |gamma: f64| {
            polycbf_core::cbf::CbfParams {
                gamma,
                ..Default::default()
            }
            .validate_gains()
            .unwrap_err()
            .refusal("defaults")
        };
        let e = bad(-1.0);
        assert_eq!(e.code, ErrorCode::BadParams);
        assert!(
            e.message.starts_with("defaults.gamma = -1"),
            "{}",
            e.message
        );
        assert_eq!(bad(f64::NAN).code, ErrorCode::NonFinite);
        let many = PolygonError::TooManyVertices {
            got: 300,
            max: polycbf_core::MAX_POLYGON_VERTICES,
        };
        assert_eq!(many.refusal("shape").code, ErrorCode::LimitExceeded);
    }

    /// A polyhedron's errors take the polygon's codes, and name the field.
    #[test]
    fn polyhedron_errors_take_the_polygon_codes() {
        use polycbf_core::space::ConvexPolyhedron;
        let flat = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        let e = ConvexPolyhedron::new(&flat)
            .unwrap_err()
            .refusal("shapes.drone");
        assert_eq!(e.code, ErrorCode::BadPolygon);
        assert!(
            e.message
                .starts_with("shapes.drone: the polyhedron is flat"),
            "{}",
            e.message
        );
        let mut nan = flat;
        nan[3] = [0.0, 0.0, f64::NAN];
        let e = ConvexPolyhedron::new(&nan).unwrap_err().refusal("shape");
        assert_eq!(e.code, ErrorCode::NonFinite);
        let many = PolyhedronError::TooManyVertices { got: 65, max: 64 };
        assert_eq!(many.refusal("shape").code, ErrorCode::LimitExceeded);
    }
}
