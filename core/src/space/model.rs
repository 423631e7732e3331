//! Robot models in space: control-affine `ẋ = f(x) + g(x) u`, the pose each state puts the
//! body at, and how a state change moves that pose.
//!
//! The pose tangent map `∂q/∂x` (6 × n) turns a state change into a pose change `(δp, ω)`
//! (see [`Pose`]): position states map to `δp`, the yaw `ψ` to `ω_z` (a turn about the world
//! z axis), velocities to nothing. A barrier's state gradient is then
//! `∂h/∂x = (∂sd/∂q) (∂q/∂x)`.

use nalgebra::{DMatrix, DVector, Vector3};

use super::pose::Pose;
use crate::model::ModelError;

/// A robot model in space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SpaceModel {
    /// `x = (x, y, z)`, `u = (v_x, v_y, v_z)`, `ẋ = u`; the orientation is the identity.
    SingleIntegrator,
    /// The velocity interface of a multirotor (PX4's offboard velocity setpoints):
    /// `x = (x, y, z, ψ)`, `u = (v_x, v_y, v_z, ψ̇)`, world-frame velocities, `ẋ = u`; the
    /// pose is the position turned by the yaw `ψ` about the world z axis.
    MultirotorVelocity,
    /// The acceleration interface, second order (for the high-order CBF):
    /// `x = (x, y, z, ψ, v_x, v_y, v_z)`, `u = (a_x, a_y, a_z, ψ̇)`,
    /// `ṗ = v`, `ψ̇ = u_3`, `v̇ = (a_x, a_y, a_z)`.
    MultirotorAcceleration,
}

impl SpaceModel {
    /// Every model, for tests and listings.
    pub const ALL: [SpaceModel; 3] = [
        SpaceModel::SingleIntegrator,
        SpaceModel::MultirotorVelocity,
        SpaceModel::MultirotorAcceleration,
    ];

    /// The wire name: `single_integrator_3d`, `multirotor_velocity`,
    /// `multirotor_acceleration`.
    pub fn name(self) -> &'static str {
        match self {
            SpaceModel::SingleIntegrator => "single_integrator_3d",
            SpaceModel::MultirotorVelocity => "multirotor_velocity",
            SpaceModel::MultirotorAcceleration => "multirotor_acceleration",
        }
    }

    /// The model of a wire name, if it is one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// Number of state entries: 3, 4, 7.
    pub fn state_dim(self) -> usize {
        match self {
            SpaceModel::SingleIntegrator => 3,
            SpaceModel::MultirotorVelocity => 4,
            SpaceModel::MultirotorAcceleration => 7,
        }
    }

    /// Number of input entries: 3, 4, 4.
    pub fn input_dim(self) -> usize {
        match self {
            SpaceModel::SingleIntegrator => 3,
            _ => 4,
        }
    }

    /// Whether the state holds a yaw `ψ` (entry 3).
    pub fn has_yaw(self) -> bool {
        self != SpaceModel::SingleIntegrator
    }

    /// `(u_min, u_max)`, symmetric drone limits: 2 m/s horizontal, 1 m/s vertical,
    /// 1.5 rad/s yaw rate; 3 m/s² acceleration on every axis for the second-order model.
    pub fn default_bounds(self) -> (Vec<f64>, Vec<f64>) {
        let hi = match self {
            SpaceModel::SingleIntegrator => vec![2.0, 2.0, 1.0],
            SpaceModel::MultirotorVelocity => vec![2.0, 2.0, 1.0, 1.5],
            SpaceModel::MultirotorAcceleration => vec![3.0, 3.0, 3.0, 1.5],
        };
        (hi.iter().map(|h| -h).collect(), hi)
    }

    /// A state of the right length with every entry finite, or the error naming it.
    pub fn check_state(self, x: &[f64]) -> Result<(), ModelError> {
        self.check("state", x, self.state_dim())
    }

    /// An input (`what`: "u_nom", "u_min", ...) of the right length, every entry finite.
    pub fn check_input(self, what: &'static str, u: &[f64]) -> Result<(), ModelError> {
        self.check(what, u, self.input_dim())
    }

    /// `v` has `want` entries, all finite, or the error naming `what`.
    pub(crate) fn check(
        self,
        what: &'static str,
        v: &[f64],
        want: usize,
    ) -> Result<(), ModelError> {
        crate::model::check_entries(self.name(), what, v, want)
    }

    /// The body's pose at state `x` (checked by the caller).
    pub fn pose(self, x: &[f64]) -> Pose {
        let p = [x[0], x[1], x[2]];
        match self {
            SpaceModel::SingleIntegrator => Pose::from_yaw(p, 0.0),
            _ => Pose::from_yaw(p, x[3]),
        }
    }

    /// The drift of the body's position, `ṗ` with no input: the velocity states of the
    /// second-order model, zero for the others.
    pub fn position_drift(self, x: &[f64]) -> Vector3<f64> {
        match self {
            SpaceModel::MultirotorAcceleration => Vector3::new(x[4], x[5], x[6]),
            _ => Vector3::zeros(),
        }
    }

    /// The drift `f(x)`.
    pub fn f(self, x: &[f64]) -> DVector<f64> {
        let mut f = DVector::zeros(self.state_dim());
        if self == SpaceModel::MultirotorAcceleration {
            f.rows_mut(0, 3).copy_from(&self.position_drift(x));
        }
        f
    }

    /// The input matrix `g(x)`, state_dim × input_dim (constant for these models).
    pub fn g(self, _x: &[f64]) -> DMatrix<f64> {
        let mut g = DMatrix::zeros(self.state_dim(), self.input_dim());
        match self {
            SpaceModel::SingleIntegrator | SpaceModel::MultirotorVelocity => {
                g.fill_with_identity();
            }
            SpaceModel::MultirotorAcceleration => {
                g[(3, 3)] = 1.0;
                for k in 0..3 {
                    g[(4 + k, k)] = 1.0;
                }
            }
        }
        g
    }

    /// The pose tangent map `∂q/∂x`, 6 × state_dim: `∂p/∂(x, y, z) = I`, `∂ω_z/∂ψ = 1`,
    /// velocities move no pose.
    pub fn pose_jacobian(self, _x: &[f64]) -> DMatrix<f64> {
        let mut j = DMatrix::zeros(6, self.state_dim());
        for k in 0..3 {
            j[(k, k)] = 1.0;
        }
        if self.has_yaw() {
            j[(5, 3)] = 1.0;
        }
        j
    }

    /// The state after `dt` seconds at constant input `u`, integrated exactly (the models
    /// are linear with constant `g`): `p + v dt + ½ a dt²` and `v + a dt` for the
    /// second-order model, `x + u dt` for the others. The yaw is not wrapped.
    pub fn step(self, x: &[f64], u: &[f64], dt: f64) -> Vec<f64> {
        let mut next = x.to_vec();
        match self {
            SpaceModel::SingleIntegrator | SpaceModel::MultirotorVelocity => {
                for (xi, ui) in next.iter_mut().zip(u) {
                    *xi += ui * dt;
                }
            }
            SpaceModel::MultirotorAcceleration => {
                for k in 0..3 {
                    next[k] += x[4 + k] * dt + 0.5 * u[k] * dt * dt;
                    next[4 + k] += u[k] * dt;
                }
                next[3] += u[3] * dt;
            }
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_bad_states_are_named() {
        for m in SpaceModel::ALL {
            assert_eq!(SpaceModel::from_name(m.name()), Some(m));
            assert_eq!(m.f(&vec![0.0; m.state_dim()]).len(), m.state_dim());
        }
        assert_eq!(SpaceModel::from_name("unicycle"), None);
        let m = SpaceModel::MultirotorVelocity;
        assert!(matches!(
            m.check_state(&[0.0; 3]),
            Err(ModelError::Dimension {
                got: 3,
                want: 4,
                ..
            })
        ));
        assert!(matches!(
            m.check_input("u_nom", &[0.0, f64::NAN, 0.0, 0.0]),
            Err(ModelError::NonFinite { index: 1, .. })
        ));
    }
}
