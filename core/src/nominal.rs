//! A nominal go-to-goal controller: the `u_nom` a safety filter corrects.

use crate::controller::wrap_angle;
use crate::model::Model;

/// Gains of [`go_to_goal`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoToGoal {
    /// Position gain, 1/s: the commanded speed is `k_p · distance`, capped at `cruise`.
    pub k_p: f64,
    /// Heading gain, 1/s.
    pub k_theta: f64,
    /// Speed gain of the unicycle's acceleration, 1/s.
    pub k_v: f64,
    /// Cruise speed, m/s.
    pub cruise: f64,
}

impl Default for GoToGoal {
    fn default() -> Self {
        Self {
            k_p: 1.0,
            k_theta: 3.0,
            k_v: 2.0,
            cruise: 1.0,
        }
    }
}

/// `u_nom` that drives the robot at state `x` towards `goal`, clamped to the bounds.
pub fn go_to_goal(
    model: Model,
    x: &[f64],
    goal: [f64; 2],
    gains: &GoToGoal,
    u_min: &[f64],
    u_max: &[f64],
) -> Vec<f64> {
    let (dx, dy) = (goal[0] - x[0], goal[1] - x[1]);
    let dist = dx.hypot(dy);
    let speed = (gains.k_p * dist).min(gains.cruise);
    let u = match model {
        Model::SingleIntegrator => {
            if dist > 0.0 {
                vec![speed * dx / dist, speed * dy / dist]
            } else {
                vec![0.0, 0.0]
            }
        }
        Model::KinematicUnicycle => {
            let e = wrap_angle(dy.atan2(dx) - x[2]);
            vec![speed * e.cos().max(0.0), gains.k_theta * e]
        }
        Model::Unicycle => {
            let e = wrap_angle(dy.atan2(dx) - x[2]);
            let v_ref = speed * e.cos().max(0.0);
            vec![gains.k_theta * e, gains.k_v * (v_ref - x[3])]
        }
    };
    u.iter()
        .zip(u_min.iter().zip(u_max))
        .map(|(&v, (&lo, &hi))| v.clamp(lo, hi))
        .collect()
}
