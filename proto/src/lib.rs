//! The wire protocol of the polycbf safety service: messages, their two encodings
//! (postcard and JSON), the protocol version and defaults, key expressions, limits, and
//! the connection arguments every node shares. It knows nothing of how a filter is
//! computed.
//!
//! ```
//! use polycbf_proto::{Format, FilterRequest, Keys, ShapeRef};
//! let keys = Keys::default();
//! assert_eq!(keys.filter("warehouse", "r1"), "polycbf/filter/warehouse/r1");
//! let req = FilterRequest {
//!     shape: ShapeRef::Named("amr".into()), model: "unicycle".into(),
//!     state: vec![0.0, 0.0, 0.0, 0.5], u_nom: vec![0.0, 0.0], params: None,
//!     reply: None,
//! };
//! let back: FilterRequest = Format::Json.decode(&Format::Json.encode(&req)).unwrap();
//! assert_eq!(back, req);
//! ```
#![warn(missing_docs)]

pub mod codec;
pub mod error;
pub mod keys;
pub mod limits;
pub mod messages;
pub mod net;
pub mod size;

pub use codec::{
    attachment_of, check_version, version_attachment, Format, OLDEST_PROTOCOL_VERSION,
    PROTOCOL_VERSION,
};
pub use error::{ErrorBody, ErrorCode, ErrorReply};
pub use keys::{check_maps, check_name, KeyError, Keys, Route, DEFAULT_PREFIX};
pub use messages::*;
pub use net::{check_supported, ConfigError, ConnectArgs, DEFAULT_ENDPOINT};
