//! Exact signed distance and control barrier functions for convex polygons, computed in
//! Minkowski-difference space (Chen, Liu, Xiao, Belta, Otte, CDC 2025).
//!
//! A robot `R(q)` (a convex polygon in its body frame, placed at pose `q = (x, y, θ)`)
//! and an obstacle `O` (a convex polygon in the world) collide iff the origin lies in
//! their configuration obstacle `CO(q) = O ⊕ (−R(q))`. The signed distance
//! `sd(R(q), O) = sd(0, CO(q))` is the projection of the origin on the CO when outside
//! (QP 10) and minus its depth when inside (LP 12); its gradient comes from
//! differentiating the KKT conditions of that projection (eq. 15–17), with the facet
//! derivatives `∂A^c/∂q`, `∂b^c/∂q` in closed form, rotation included.
//!
//! ```
//! use polycbf_core::{signed_distance, ConvexPolygon, Pose, SdOptions};
//!
//! let robot = ConvexPolygon::new(&[[0.5, 0.0], [-0.3, 0.3], [-0.3, -0.3]]).unwrap();
//! let box_ = ConvexPolygon::rectangle(1.0, 1.0).unwrap();
//! let out = signed_distance(&robot, Pose::new(-1.5, 0.0, 0.0), &box_, &SdOptions::default()).unwrap();
//! assert!((out.sd - 0.5).abs() < 1e-12); // the nose at x = -1.0 is 0.5 from the box
//! assert!(out.grad.x < 0.0);             // moving right closes the gap
//! ```
//!
//! [`space`] is the same method in ℝ³: convex polyhedra at poses in SE(3), the CO's facets
//! from face–corner and edge–edge pairs, and the six-number pose gradient, with drone
//! models and their filters.
#![warn(missing_docs)]

pub mod configuration_obstacle;
pub mod distance;
pub mod polygon;
pub mod pose;

pub use configuration_obstacle::{ConfigurationObstacle, Facet, Feature, FeatureKind};
pub use distance::{
    signed_distance, signed_distance_placed, signed_distance_posed, ActiveSet, JacobianMethod,
    PosedSignedDistance, SdError, SdMethod, SdOptions, SignedDistance,
};
pub use polygon::{ConvexPolygon, PolygonError, MAX_COORDINATE, MAX_POLYGON_VERTICES};
pub use pose::{PlacedRobot, Pose};

pub mod cbf;
pub mod controller;
pub mod flow;
pub mod grid;
pub mod joint;
pub mod model;
pub mod nominal;
pub mod qp;
pub mod sim;
pub mod space;
