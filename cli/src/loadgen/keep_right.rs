//! The load generator's nominal controller: core's go-to-goal, with the rule of the road
//! that fleets add to it.
//!
//! A barrier between two robots keeps them apart and does nothing more. Two robots that
//! meet head on with go-to-goal controls aimed at each other can stall face to face: each
//! filter removes exactly the part of `u_nom` that would close the gap, and what is left
//! is a standstill. The service stays a pure safety layer, so the tie is broken here, in
//! `u_nom`: while another robot is close ahead, steer right, the more the closer it is
//! (and slow down a little). Two robots meeting head on that both do it pass each other
//! left side to left side.

use polycbf_core::model::Model;
use polycbf_core::nominal::{go_to_goal, GoToGoal};

/// The rule acts while the gap between the two bounding circles is below this, m.
pub const CLOSE: f64 = 0.5;
/// Another robot is ahead when its centre is within 60° of the direction of travel.
const AHEAD_COS: f64 = 0.5;
/// Turn rate added to the right at contact (scaled down linearly to 0 at [`CLOSE`]),
/// rad/s: a quarter of the kinematic unicycle's bound, a sixth of the rate go-to-goal
/// turns at for a heading error of 1 rad.
const TURN: f64 = 0.5;
/// Sideways speed to the right at contact, for the single integrator, as a fraction of
/// the cruise speed.
const SIDESTEP: f64 = 0.5;
/// Share of the forward speed given up at contact.
const SLOW: f64 = 0.25;

/// Whether a body at offset `d` (world) from a robot travelling along the unit vector
/// `travel` is ahead of it.
pub fn is_ahead(travel: [f64; 2], d: [f64; 2]) -> bool {
    travel[0] * d[0] + travel[1] * d[1] > AHEAD_COS * super::contacts::length(d)
}

/// The unit vector along which a robot at state `x` travels: its heading for the
/// unicycles, towards `goal` for the single integrator (which has none).
pub fn travel(model: Model, x: &[f64], goal: [f64; 2]) -> [f64; 2] {
    match model {
        Model::SingleIntegrator => {
            let (dx, dy) = (goal[0] - x[0], goal[1] - x[1]);
            let d = dx.hypot(dy);
            if d > 0.0 {
                [dx / d, dy / d]
            } else {
                [1.0, 0.0]
            }
        }
        Model::KinematicUnicycle | Model::Unicycle => {
            let (s, c) = x[2].sin_cos();
            [c, s]
        }
    }
}

/// `u_nom` for a robot at state `x` heading for `goal`: [`go_to_goal`], bent to the
/// right when another robot is ahead with a gap `ahead` (m) below [`CLOSE`]; within the
/// bounds `u_min`..`u_max` either way.
pub fn nominal(
    model: Model,
    x: &[f64],
    goal: [f64; 2],
    ahead: Option<f64>,
    u_min: &[f64],
    u_max: &[f64],
) -> Vec<f64> {
    let gains = GoToGoal::default();
    let mut u = go_to_goal(model, x, goal, &gains, u_min, u_max);
    let Some(gap) = ahead else {
        return u;
    };
    let w = (1.0 - gap.max(0.0) / CLOSE).clamp(0.0, 1.0);
    match model {
        Model::SingleIntegrator => {
            let t = travel(model, x, goal);
            let right = [t[1], -t[0]];
            for k in 0..2 {
                u[k] = u[k] * (1.0 - SLOW * w) + w * SIDESTEP * gains.cruise * right[k];
            }
        }
        Model::KinematicUnicycle => {
            u[0] *= 1.0 - SLOW * w;
            u[1] -= w * TURN;
        }
        // The acceleration follows the heading error already; only the turn is bent.
        Model::Unicycle => u[0] -= w * TURN,
    }
    for (v, (&lo, &hi)) in u.iter_mut().zip(u_min.iter().zip(u_max)) {
        *v = v.clamp(lo, hi);
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODELS: [Model; 3] = [
        Model::SingleIntegrator,
        Model::KinematicUnicycle,
        Model::Unicycle,
    ];

    fn state(model: Model) -> Vec<f64> {
        match model {
            Model::SingleIntegrator => vec![0.0, 0.0],
            Model::KinematicUnicycle => vec![0.0, 0.0, 0.0],
            Model::Unicycle => vec![0.0, 0.0, 0.0, 0.5],
        }
    }

    #[test]
    fn nothing_ahead_is_go_to_goal() {
        for model in MODELS {
            let (lo, hi) = model.bound_slices();
            let x = state(model);
            let plain = go_to_goal(model, &x, [5.0, 1.0], &GoToGoal::default(), lo, hi);
            assert_eq!(nominal(model, &x, [5.0, 1.0], None, lo, hi), plain);
            assert_eq!(
                nominal(model, &x, [5.0, 1.0], Some(CLOSE), lo, hi),
                plain,
                "{model:?}: no bend at the edge of the rule's reach"
            );
        }
    }

    /// Heading straight for a goal along +x with a robot close ahead: the bend is to the
    /// right (−y, clockwise), grows as the gap shrinks, and stays within the bounds.
    #[test]
    fn a_robot_close_ahead_bends_the_control_right() {
        for model in MODELS {
            let (lo, hi) = model.bound_slices();
            let x = state(model);
            let goal = [5.0, 0.0];
            let right = |gap: f64| {
                let u = nominal(model, &x, goal, Some(gap), lo, hi);
                for (k, v) in u.iter().enumerate() {
                    assert!((lo[k]..=hi[k]).contains(v), "{model:?}: {u:?}");
                }
                match model {
                    Model::SingleIntegrator => -u[1],
                    Model::KinematicUnicycle => -u[1],
                    Model::Unicycle => -u[0],
                }
            };
            assert!(right(CLOSE / 2.0) > 0.0, "{model:?}");
            assert!(right(0.0) > right(CLOSE / 2.0), "{model:?}");
        }
    }

    #[test]
    fn ahead_is_within_sixty_degrees_of_travel() {
        assert!(is_ahead([1.0, 0.0], [1.0, 0.0]));
        assert!(is_ahead([1.0, 0.0], [1.0, 1.6]));
        assert!(!is_ahead([1.0, 0.0], [1.0, 1.8]));
        assert!(!is_ahead([1.0, 0.0], [-1.0, 0.0]));
        let t = travel(
            Model::KinematicUnicycle,
            &[0.0, 0.0, std::f64::consts::FRAC_PI_2],
            [9.0, 0.0],
        );
        assert!(is_ahead(t, [0.0, 1.0]));
    }
}
