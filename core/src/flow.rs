//! Right of way: when a robot is *held* (its filter leaves it much less motion towards
//! where its nominal input heads than that input asks for, because barriers bind), and
//! the rule of the road that gets held robots past each other.
//!
//! # Held
//!
//! A robot's *motion* under an input is the velocity of its position [`HORIZON`] seconds
//! on (see [`motion`]): for the kinematic models the position rate itself, for the
//! unicycle, whose input is a turn rate and an acceleration, the velocity it would reach.
//! With `m_nom` the motion of the nominal input and `m` that of the filtered one, the
//! robot is held when
//!
//! * the nominal asks to move: `|m_nom| >=` [`MIN_NOMINAL_SPEED`];
//! * it gets less than [`HELD_PROGRESS`] of that: `m · m_nom / |m_nom|² <` [`HELD_PROGRESS`]
//!   (this covers both `|u|` far below `|u_nom|` and an input turned away from the nominal);
//! * and some barrier binds: a row `lhs · u >= rhs` met with equality, within
//!   [`ACTIVE_TOLERANCE`]. Those barriers are what holds it. A robot slowed by its input
//!   bounds alone is not held by anything.
//!
//! # Keep right
//!
//! A robot held by a peer or an obstacle *ahead* (a binding barrier whose body lies on the
//! side the nominal motion heads to: `−∂sd/∂p · m_nom > 0`) turns its nominal input to the
//! right by a bounded amount and is filtered again, over the same barriers
//! ([`keep_right`]). Every robot follows the same rule, so two robots face to face both
//! turn right and pass each other on their left sides, as traffic does, and a ring of
//! robots meeting at a pillar goes round it one way. An agent ahead does not turn a robot:
//! it is given way to by stopping, not by swerving. Only the nominal input moves: the
//! barriers, and with them every safety guarantee of the filter, are those of the first
//! solve.
//!
//! The rule gets single integrators through (the tests swap eight robots round a pillar
//! and pass two head on in an aisle). A unicycle, whose go-to-goal nominal turns it back
//! towards the peer the next tick, still stalls safely face to face: a turn that lasts
//! while the robot is held needs the robot's history, which a request does not carry.

use std::time::Instant;

use nalgebra::Vector2;

use crate::cbf::{Against, Barrier, BarrierError, CheckedParams, Scene};
use crate::controller::{filter_among_barriers, safety_filter_at, ControlStep};
use crate::model::{Input, Model, State};
use crate::polygon::ConvexPolygon;

/// How far ahead a unicycle's motion is read, seconds: its input changes its velocity,
/// not its position.
pub const HORIZON: f64 = 0.5;

/// A nominal motion slower than this, m/s, asks for nothing that could be held.
pub const MIN_NOMINAL_SPEED: f64 = 0.05;

/// The share of its nominal motion below which a robot whose barriers bind is held.
pub const HELD_PROGRESS: f64 = 0.5;

/// A row `lhs · u >= rhs` binds when `lhs · u − rhs <= ACTIVE_TOLERANCE · (1 + |rhs|)`.
pub const ACTIVE_TOLERANCE: f64 = 1e-6;

/// How far [`keep_right`] turns a held robot's nominal input: its direction by this many
/// radians for a single integrator, its turn rate by this many radians a second for the
/// unicycles, clockwise.
pub const KEEP_RIGHT_TURN: f64 = 1.0;

/// The velocity of the robot's position [`HORIZON`] on under input `u` from state `x`
/// (for the kinematic models, now; for the unicycle, at constant `u`).
pub fn motion(model: Model, x: &[f64], u: &[f64]) -> Vector2<f64> {
    match model {
        Model::SingleIntegrator => Vector2::new(u[0], u[1]),
        Model::KinematicUnicycle => {
            let (s, c) = x[2].sin_cos();
            Vector2::new(u[0] * c, u[0] * s)
        }
        Model::Unicycle => {
            let (s, c) = (x[2] + u[0] * HORIZON).sin_cos();
            let v = x[3] + u[1] * HORIZON;
            Vector2::new(v * c, v * s)
        }
    }
}

/// Why a robot is held: the barriers that bind, and how much of its nominal motion it
/// gets.
#[derive(Debug, Clone, PartialEq)]
pub struct Held {
    /// Indices into the step's barriers of those that bind, in their order.
    pub by: Vec<usize>,
    /// `m · m_nom / |m_nom|²`: below [`HELD_PROGRESS`].
    pub progress: f64,
    /// Whether one that binds is a peer or an obstacle ahead (see the [module](self)).
    pub ahead: bool,
}

/// Whether the robot at `x`, asking for `u_nom` and given `step`, is held, and by what
/// (see the [module](self)).
pub fn held(model: Model, x: &[f64], u_nom: &[f64], step: &ControlStep) -> Option<Held> {
    let wanted = motion(model, x, u_nom);
    let speed = wanted.norm();
    if speed < MIN_NOMINAL_SPEED {
        return None;
    }
    let progress = motion(model, x, &step.u).dot(&wanted) / (speed * speed);
    if progress >= HELD_PROGRESS {
        return None;
    }
    let u = Vector2::new(step.u[0], step.u[1]);
    let binds = |b: &Barrier| {
        b.rows()
            .any(|(lhs, rhs)| lhs.dot(&u) - rhs <= ACTIVE_TOLERANCE * (1.0 + rhs.abs()))
    };
    let by: Vec<usize> = (step.barriers.iter().enumerate())
        .filter(|(_, b)| binds(b))
        .map(|(k, _)| k)
        .collect();
    if by.is_empty() {
        return None;
    }
    let ahead = by.iter().any(|&k| {
        let b = &step.barriers[k];
        let n = Vector2::new(b.grad[0], b.grad[1]);
        !matches!(b.against, Against::Agent(_)) && -n.dot(&wanted) > 0.0
    });
    Some(Held {
        by,
        progress,
        ahead,
    })
}

/// `u_nom` turned right by [`KEEP_RIGHT_TURN`], within the bounds `u_min..=u_max`.
pub fn keep_right(model: Model, u_nom: &[f64], u_min: &[f64], u_max: &[f64]) -> Vec<f64> {
    let turned = match model {
        Model::SingleIntegrator => {
            let (s, c) = (-KEEP_RIGHT_TURN).sin_cos();
            vec![c * u_nom[0] - s * u_nom[1], s * u_nom[0] + c * u_nom[1]]
        }
        Model::KinematicUnicycle => vec![u_nom[0], u_nom[1] - KEEP_RIGHT_TURN],
        Model::Unicycle => vec![u_nom[0] - KEEP_RIGHT_TURN, u_nom[1]],
    };
    (turned.iter().zip(u_min.iter().zip(u_max)))
        .map(|(&v, (&lo, &hi))| v.clamp(lo, hi))
        .collect()
}

/// What [`filter_keeping_right`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RightOfWay {
    /// The step applied: the filter of the nominal input, or, for a robot held by a
    /// peer or an obstacle ahead, of the nominal turned right (same barriers).
    pub step: ControlStep,
    /// Whether the robot is held, against its own nominal input, after that step.
    pub held: Option<Held>,
    /// Whether the nominal input was turned.
    pub turned: bool,
}

/// [`safety_filter_at`], and for a robot that it leaves held by a peer or an obstacle
/// ahead, the same barriers' filter of the nominal input turned right ([`keep_right`]).
pub fn filter_keeping_right(
    robot: &[ConvexPolygon],
    scene: &Scene<'_>,
    state: &State,
    u_nom: &Input,
    weights: Option<&Input>,
    params: &CheckedParams,
) -> Result<RightOfWay, BarrierError> {
    let start = Instant::now();
    let model = state.model();
    let x = state.as_slice();
    let step = safety_filter_at(robot, scene, state, u_nom, weights, params)?;
    let held = held(model, x, u_nom, &step);
    if !held.as_ref().is_some_and(|h| h.ahead) {
        return Ok(RightOfWay {
            step,
            held,
            turned: false,
        });
    }
    let (u_min, u_max) = params.input_bounds();
    let turned = model.input("u_nom", &keep_right(model, u_nom, u_min, u_max))?;
    let step = filter_among_barriers(model, x, step.barriers, &turned, weights, params, start);
    Ok(RightOfWay {
        held: self::held(model, x, u_nom, &step),
        step,
        turned: true,
    })
}
