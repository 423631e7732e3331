//! Convex polyhedra in space (d = 3): the paper's method as stated for both dimensions.
//!
//! A robot `R(q)` (a convex polyhedron in its body frame, placed at pose `q = (p, R)` in
//! SE(3)) and an obstacle `O` (a convex polyhedron in the world) collide iff the origin is
//! in `CO(q) = O ⊕ (−R(q))`. [`signed_distance`] projects the origin on it (QP 10) or
//! finds its depth (LP 12–13), and differentiates the KKT conditions for `∂sd/∂q`
//! (eq. 15–17), rotations taken in the tangent space so(3) as a world rotation vector `ω`.
//!
//! ```
//! use polycbf_core::space::{signed_distance, ConvexPolyhedron, Pose};
//! use polycbf_core::SdOptions;
//! let drone = ConvexPolyhedron::cuboid(0.3, 0.3, 0.1).unwrap();
//! let pillar = ConvexPolyhedron::cuboid(0.5, 0.5, 3.0).unwrap();
//! let pose = Pose::from_yaw([2.0, 0.0, 1.0], std::f64::consts::FRAC_PI_4);
//! let out = signed_distance(&drone, &pose, &pillar, &SdOptions::default()).unwrap();
//! // The drone's corner points at the pillar: 2 − 0.5 − 0.3·√2.
//! assert!((out.sd - (1.5 - 0.3 * 2f64.sqrt())).abs() < 1e-12);
//! ```

mod clarabel;
pub mod configuration_obstacle;
pub mod distance;
pub mod polyhedron;
pub mod pose;
mod projection;

pub use configuration_obstacle::{facets, Facet, Feature};
pub use distance::{
    signed_distance, signed_distance_placed, signed_distance_posed, ActiveSet, PosedSignedDistance,
    SignedDistance,
};
pub use polyhedron::{ConvexPolyhedron, Edge, Face, PolyhedronError, MAX_POLYHEDRON_VERTICES};
pub use pose::{PlacedRobot, Pose, PoseError, QUATERNION_NORM_TOLERANCE};

pub mod filter;
pub mod model;
pub mod scenarios;
pub mod sim;

pub use filter::{
    clf_cbf_qp, clf_cbf_qp_among, filter, filter_among, space_barriers, HighOrder, SpaceBarrier,
    SpaceClf, SpaceError, SpaceGeometry, SpaceParams, SpacePeer, SpaceRow, SpaceStep,
};
pub use model::SpaceModel;
pub use scenarios::{flat_drone, recovery, swap8, window};
pub use sim::{
    proportional, simulate, SpaceController, SpaceRobot, SpaceRun, SpaceSample, SpaceScenario,
    DEFAULT_DT,
};
