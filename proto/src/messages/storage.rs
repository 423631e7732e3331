//! How a reply holds its strings and lists. A reply is defined once, generic over its
//! storage, so that its owned form (what a client decodes) and its borrowed form (what
//! the server encodes from the filter's own barriers, without copying them) share one
//! list of fields, in one order, with one set of serde attributes: their bytes cannot
//! drift apart.
//!
//! | storage      | `Id`     | `Input`    | `Row`      | `Barriers`                    |
//! |--------------|----------|------------|------------|-------------------------------|
//! | [`Owned`]    | `String` | `Vec<f64>` | `Vec<f64>` | `Vec<BarrierReply>`           |
//! | [`Borrowed`] | `&str`   | `&[f64]`   | `&[f64]`   | `Vec<BarrierReply<Borrowed>>` |

use std::fmt::Debug;
use std::marker::PhantomData;

/// How a reply holds its strings and lists; see the [module](self) for the two
/// storages. A storage is a marker type, never a value.
pub trait Storage: Debug + Clone + PartialEq {
    /// A barrier's id.
    type Id: Debug + Clone + PartialEq;
    /// A reply's input `u`.
    type Input: Debug + Clone + PartialEq;
    /// A barrier's rows `grad` and `lg_h`.
    type Row: Debug + Clone + PartialEq;
    /// A reply's barriers.
    type Barriers: Debug + Clone + PartialEq;
}

/// Every string and list owned: the form a client decodes and keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Owned;

/// Every string and list borrowed from where it was computed: the form the server
/// encodes, the same bytes as the owned one in either encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Borrowed<'a>(PhantomData<&'a ()>);
