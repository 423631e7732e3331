//! Every message of the protocol. JSON field names are the serde names below; postcard
//! carries the same fields in the same order.

mod batch;
mod checks;
mod filter;
mod fleet;
mod map;
mod parts;
mod replica;
mod storage;
mod vertices;

pub use batch::*;
pub use checks::*;
pub use filter::*;
pub use fleet::*;
pub use map::*;
pub use parts::*;
pub use replica::*;
pub use storage::*;
pub use vertices::*;
