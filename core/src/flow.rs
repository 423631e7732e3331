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
//! A robot held by a peer or an obstacle *ahead* (a binding barrier whose body lies on
//! the side the nominal motion heads to, `−∂sd/∂p · m_nom > 0`) turns its nominal input
//! to the right by a bounded amount and is filtered again, over the same barriers
//! ([`keep_right`]). A kinematic unicycle turns while it is slowed below
//! [`KEEP_RIGHT_PROGRESS`], above [`HELD_PROGRESS`]: one that its turn lets go keeps
//! turning while what is ahead still slows it, rather than steering back into it the
//! tick after. A robot within [`KEEP_RIGHT_AGENT_GAP`] of an agent is not turned. Every
//! robot follows the same rule, so two robots face to face both turn right and pass each
//! other on their left sides, as traffic does, and a ring of robots meeting at a pillar
//! goes round it one way. An agent ahead does not turn a robot: it is given way to by
//! stopping, not by swerving. Only the nominal input moves: the barriers, and with them
//! every safety guarantee of the filter, are those of the first solve.
//!
//! A single integrator's direction turns by [`KEEP_RIGHT_TURN`]. A kinematic unicycle,
//! whose go-to-goal steering would undo a fixed turn rate, steers for the tangent on the
//! right of what holds it, backing off while it faces across it. The tests swap eight
//! robots round a pillar (both models), and sixteen robots and two head on in an aisle
//! (single integrators). Kinematic unicycles still stall safely in those two: with a
//! request's state alone, a turn cannot outlast the tick that frees the robot.

use std::time::Instant;

use nalgebra::Vector2;

use crate::cbf::{Against, Barrier, BarrierError, CheckedParams, Scene};
use crate::controller::{filter_among_barriers, safety_filter_at, wrap_angle, ControlStep};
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
    held_below(model, x, u_nom, step, HELD_PROGRESS)
}

/// [`held`] with the progress below `threshold` in place of [`HELD_PROGRESS`].
fn held_below(
    model: Model,
    x: &[f64],
    u_nom: &[f64],
    step: &ControlStep,
    threshold: f64,
) -> Option<Held> {
    let wanted = motion(model, x, u_nom);
    let speed = wanted.norm();
    if speed < MIN_NOMINAL_SPEED {
        return None;
    }
    let progress = motion(model, x, &step.u).dot(&wanted) / (speed * speed);
    if progress >= threshold {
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
    let ahead = (by.iter()).any(|&k| ahead_of(&step.barriers[k], &wanted).is_some());
    Some(Held {
        by,
        progress,
        ahead,
    })
}

/// The share of its nominal motion below which a kinematic unicycle whose barriers ahead
/// bind is turned right ([`filter_keeping_right`]; other models: [`HELD_PROGRESS`]):
/// higher than [`HELD_PROGRESS`], so that a unicycle let go by its turn keeps turning
/// until it moves freely, rather than steering back into what held it on the next tick.
pub const KEEP_RIGHT_PROGRESS: f64 = 0.9;

/// A robot whose barrier against an agent has `h` below this, metres, is not turned
/// right ([`filter_keeping_right`]): a turn sweeps its corners faster than its barriers
/// see to first order over a tick, and near a person it gives way by stopping.
pub const KEEP_RIGHT_AGENT_GAP: f64 = 0.5;

/// `u_nom` turned right, within the bounds `u_min..=u_max`, for a robot at `x` slowed by
/// barriers ahead whose normals (`∂h/∂p`, from the body towards the robot) sum to
/// `away`, and `held` by them or not. A single integrator's direction turns by
/// [`KEEP_RIGHT_TURN`]; a unicycle's turn rate by [`KEEP_RIGHT_TURN`] a second,
/// clockwise, as does a kinematic unicycle's that is not held. A held kinematic unicycle
/// steers for the tangent on the right of what holds it, `t = (−away_y, away_x)`
/// (`−away` turned a quarter clockwise), with the turn rate [`KEEP_RIGHT_GAIN`] times its
/// heading's error and the speed [`KEEP_RIGHT_BACK`] gives: a turn by a fixed rate would
/// be undone by its go-to-goal steering the next tick, and a robot that faces what holds
/// it can get past only by facing along it.
pub fn keep_right(
    model: Model,
    x: &[f64],
    u_nom: &[f64],
    (away, held): (Vector2<f64>, bool),
    (u_min, u_max): (&[f64], &[f64]),
) -> Vec<f64> {
    let turned = match model {
        Model::SingleIntegrator => {
            let (s, c) = (-KEEP_RIGHT_TURN).sin_cos();
            vec![c * u_nom[0] - s * u_nom[1], s * u_nom[0] + c * u_nom[1]]
        }
        Model::KinematicUnicycle if held && away.norm() > 0.0 => {
            let error = wrap_angle(away.x.atan2(-away.y) - x[2]);
            let (s, c) = error.sin_cos();
            vec![
                u_nom[0].abs() * (c - KEEP_RIGHT_BACK * s * s),
                KEEP_RIGHT_GAIN * error,
            ]
        }
        Model::KinematicUnicycle => vec![u_nom[0], u_nom[1] - KEEP_RIGHT_TURN],
        Model::Unicycle => vec![u_nom[0] - KEEP_RIGHT_TURN, u_nom[1]],
    };
    (turned.iter().zip(u_min.iter().zip(u_max)))
        .map(|(&v, (&lo, &hi))| v.clamp(lo, hi))
        .collect()
}

/// How much of its nominal speed a held kinematic unicycle backs off at while it turns
/// across the tangent ([`keep_right`]): its speed is `|v_nom| (cos e − KEEP_RIGHT_BACK
/// sin² e)` for a heading error `e`. Face to face, a square's corners swing into its
/// peer whichever way it turns, so it may turn only as fast as it opens the gap.
pub const KEEP_RIGHT_BACK: f64 = 0.3;

/// The turn rate per radian of heading error with which a held kinematic unicycle
/// steers for the tangent ([`keep_right`]), 1/s: the go-to-goal's heading gain.
pub const KEEP_RIGHT_GAIN: f64 = 3.0;

/// The sum of the normals `∂h/∂p` of the barriers that hold a robot ahead (see
/// [`Held::ahead`]): what [`keep_right`] turns from.
pub fn ahead_normal(
    model: Model,
    x: &[f64],
    u_nom: &[f64],
    step: &ControlStep,
    by: &[usize],
) -> Vector2<f64> {
    let wanted = motion(model, x, u_nom);
    (by.iter())
        .filter_map(|&k| ahead_of(&step.barriers[k], &wanted))
        .sum()
}

/// `b`'s normal `∂h/∂p` where `b` is a peer's or an obstacle's on the side the motion
/// `wanted` heads to.
fn ahead_of(b: &Barrier, wanted: &Vector2<f64>) -> Option<Vector2<f64>> {
    let n = Vector2::new(b.grad[0], b.grad[1]);
    (!matches!(b.against, Against::Agent(_)) && -n.dot(wanted) > 0.0).then_some(n)
}

/// What [`filter_keeping_right`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RightOfWay {
    /// The step applied: the filter of the nominal input, or, for a robot held by a
    /// peer or an obstacle ahead, of the nominal turned right (same barriers).
    pub step: ControlStep,
    /// Whether the robot is held, against its own nominal input, after that step.
    pub held: Option<Held>,
    /// The nominal input the step was solved for: `u_nom`, or turned right.
    pub nominal: Vec<f64>,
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
    let threshold = match model {
        Model::KinematicUnicycle => KEEP_RIGHT_PROGRESS,
        Model::SingleIntegrator | Model::Unicycle => HELD_PROGRESS,
    };
    let slowed = held_below(model, x, u_nom, &step, threshold);
    // Near a person the robot gives way by stopping, not by swerving.
    let near_agent = (step.barriers.iter())
        .any(|b| matches!(b.against, Against::Agent(_)) && b.h < KEEP_RIGHT_AGENT_GAP);
    let turn = slowed.as_ref().filter(|h| h.ahead && !near_agent);
    let Some(by) = turn.map(|h| &h.by) else {
        return Ok(RightOfWay {
            held: slowed.filter(|h| h.progress < HELD_PROGRESS),
            step,
            nominal: u_nom.to_vec(),
            turned: false,
        });
    };
    let away = ahead_normal(model, x, u_nom, &step, by);
    let held_now = slowed.as_ref().is_some_and(|h| h.progress < HELD_PROGRESS);
    let nominal = keep_right(model, x, u_nom, (away, held_now), params.input_bounds());
    let turned = model.input("u_nom", &nominal)?;
    let step = filter_among_barriers(model, x, step.barriers, &turned, weights, params, start);
    Ok(RightOfWay {
        held: self::held(model, x, u_nom, &step),
        step,
        nominal,
        turned: true,
    })
}
