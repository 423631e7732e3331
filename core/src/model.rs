//! Control-affine robot models `x' = f(x) + g(x) u` (paper eq. 1).

use std::ops::Deref;

use nalgebra::{DMatrix, DVector, SMatrix, SVector};

use crate::pose::Pose;

/// A state-sized vector on the stack: entries past the model's state are zero.
pub type PaddedState = SVector<f64, { Model::MAX_STATE_DIM }>;

/// `g(x)` on the stack, `MAX_STATE_DIM × INPUT_DIM`: rows past the model's state are zero.
pub type PaddedInputMatrix = SMatrix<f64, { Model::MAX_STATE_DIM }, { Model::INPUT_DIM }>;

/// `∂f/∂x` on the stack, `MAX_STATE_DIM × MAX_STATE_DIM`: rows and columns past the
/// model's state are zero.
pub type PaddedStateMatrix = SMatrix<f64, { Model::MAX_STATE_DIM }, { Model::MAX_STATE_DIM }>;

/// A vector with one entry per state of a model (a gradient `∂h/∂x`), kept on the stack.
///
/// It reads as the slice of the model's state length (`v.len()`, `v[k]`, `v.iter()`);
/// [`padded`](Self::padded) gives the zero-padded fixed-size vector for arithmetic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateVector {
    padded: PaddedState,
    len: usize,
}

impl StateVector {
    /// `model`'s state-sized vector of the padded `v`; entries past the state are zeroed.
    pub fn new(model: Model, mut v: PaddedState) -> Self {
        let len = model.state_dim();
        v.as_mut_slice()[len..].fill(0.0);
        Self { padded: v, len }
    }

    /// The zero-padded fixed-size vector.
    pub fn padded(&self) -> &PaddedState {
        &self.padded
    }

    /// The entries, one per state.
    pub fn as_slice(&self) -> &[f64] {
        &self.padded.as_slice()[..self.len]
    }
}

impl Deref for StateVector {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

/// A state of a model, parsed: [`Model::state_dim`] finite entries. Only [`Model::state`]
/// makes one, so what takes it checks nothing again. It reads as the slice of the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    model: Model,
    x: StateVector,
}

impl State {
    /// The model it is a state of.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The entries, one per state.
    pub fn as_slice(&self) -> &[f64] {
        self.x.as_slice()
    }

    /// The pose of the robot's body frame.
    pub fn pose(&self) -> Pose {
        self.model.pose(self.as_slice())
    }
}

impl Deref for State {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        self.as_slice()
    }
}

/// An input of a model, parsed: [`Model::INPUT_DIM`] finite entries. Only
/// [`Model::input`] makes one. It reads as the slice of the input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    u: [f64; Model::INPUT_DIM],
}

impl Deref for Input {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        &self.u
    }
}

/// The robot models the filter supports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Model {
    /// `x = [x, y]`, `u = [vx, vy]`, `x' = u`: pure translation at a fixed heading of 0
    /// (paper Case I).
    SingleIntegrator,
    /// `x = [x, y, θ, v]`, `u = [ω, a]`: `x' = v cos θ`, `y' = v sin θ`, `θ' = ω`, `v' = a`
    /// (paper Case II).
    Unicycle,
    /// `x = [x, y, θ]`, `u = [v, ω]`: the `cmd_vel` of a differential-drive robot.
    KinematicUnicycle,
}

/// Why a state or input does not fit a model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// Wrong number of entries.
    #[error("{what} has {got} entries, the {model} model takes {want}")]
    Dimension {
        /// "state", "u_nom", "u_min", ...
        what: &'static str,
        /// The model's name.
        model: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected.
        want: usize,
    },
    /// A NaN or infinite entry.
    #[error("{what}[{index}] is not finite")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Which entry.
        index: usize,
    },
}

impl Model {
    /// Every model, for tests and listings.
    pub const ALL: [Model; 3] = [
        Model::SingleIntegrator,
        Model::Unicycle,
        Model::KinematicUnicycle,
    ];

    /// The wire and file name: `single_integrator`, `unicycle`, `kinematic_unicycle`.
    pub fn name(self) -> &'static str {
        match self {
            Model::SingleIntegrator => "single_integrator",
            Model::Unicycle => "unicycle",
            Model::KinematicUnicycle => "kinematic_unicycle",
        }
    }

    /// The model called `name`, if any.
    pub fn from_name(name: &str) -> Option<Model> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The longest state of any model: a bound for state buffers on the stack.
    pub const MAX_STATE_DIM: usize = 4;

    /// Dimension `n` of the state.
    pub fn state_dim(self) -> usize {
        match self {
            Model::SingleIntegrator => 2,
            Model::Unicycle => 4,
            Model::KinematicUnicycle => 3,
        }
    }

    /// Every model's input has two entries.
    pub const INPUT_DIM: usize = 2;

    /// Dimension `q` of the input.
    pub fn input_dim(self) -> usize {
        Self::INPUT_DIM
    }

    /// Default input bounds `(u_min, u_max)`: Case I's `|u| <= 5 m/s`, Case II's
    /// `|ω| <= 5 rad/s`, `|a| <= 8 m/s^2`, and `|v| <= 1 m/s`, `|ω| <= 2 rad/s` for `cmd_vel`.
    pub fn default_bounds(self) -> (Vec<f64>, Vec<f64>) {
        let (lo, hi) = self.bound_slices();
        (lo.to_vec(), hi.to_vec())
    }

    /// [`default_bounds`](Self::default_bounds), borrowed.
    pub fn bound_slices(self) -> (&'static [f64], &'static [f64]) {
        match self {
            Model::SingleIntegrator => (&[-5.0, -5.0], &[5.0, 5.0]),
            Model::Unicycle => (&[-5.0, -8.0], &[5.0, 8.0]),
            Model::KinematicUnicycle => (&[-1.0, -2.0], &[1.0, 2.0]),
        }
    }

    /// Checks that `v` has `want` finite entries.
    pub fn check(self, what: &'static str, v: &[f64], want: usize) -> Result<(), ModelError> {
        check_entries(self.name(), what, v, want)
    }

    /// Checks a state vector.
    pub fn check_state(self, x: &[f64]) -> Result<(), ModelError> {
        self.check("state", x, self.state_dim())
    }

    /// `x` as a state of this model, or the error naming what is wrong with it.
    pub fn state(self, x: &[f64]) -> Result<State, ModelError> {
        self.check_state(x)?;
        let mut padded = PaddedState::zeros();
        padded.as_mut_slice()[..x.len()].copy_from_slice(x);
        Ok(State {
            model: self,
            x: StateVector::new(self, padded),
        })
    }

    /// `u` as an input of this model; `what` names it in the error (`"u_nom"`, ...).
    pub fn input(self, what: &'static str, u: &[f64]) -> Result<Input, ModelError> {
        self.check(what, u, self.input_dim())?;
        let mut input = Input {
            u: [0.0; Self::INPUT_DIM],
        };
        input.u.copy_from_slice(u);
        Ok(input)
    }

    /// The pose of the robot's body frame at state `x`.
    pub fn pose(self, x: &[f64]) -> Pose {
        match self {
            Model::SingleIntegrator => Pose::new(x[0], x[1], 0.0),
            Model::Unicycle | Model::KinematicUnicycle => Pose::new(x[0], x[1], x[2]),
        }
    }

    /// The drift `f(x)`, n entries.
    pub fn f(self, x: &[f64]) -> DVector<f64> {
        DVector::from_column_slice(&self.f_padded(x).as_slice()[..self.state_dim()])
    }

    /// The input matrix `g(x)`, n × q.
    pub fn g(self, x: &[f64]) -> DMatrix<f64> {
        let g = self.g_padded(x);
        DMatrix::from_fn(self.state_dim(), Self::INPUT_DIM, |i, j| g[(i, j)])
    }

    /// [`f`](Self::f) on the stack, zero past the state: the barriers' hot path.
    pub fn f_padded(self, x: &[f64]) -> PaddedState {
        match self {
            Model::SingleIntegrator | Model::KinematicUnicycle => PaddedState::zeros(),
            Model::Unicycle => {
                let (s, c) = x[2].sin_cos();
                PaddedState::new(x[3] * c, x[3] * s, 0.0, 0.0)
            }
        }
    }

    /// The position part `(ẋ, ẏ)` of the drift `f(x)`, world frame: how a robot of this
    /// model moves with no input, the `velocity` of a peer [`crate::cbf::Mover`].
    pub fn position_drift(self, x: &[f64]) -> nalgebra::Vector2<f64> {
        let f = self.f_padded(x);
        nalgebra::Vector2::new(f[0], f[1])
    }

    /// [`g`](Self::g) on the stack, zero past the state.
    pub fn g_padded(self, x: &[f64]) -> PaddedInputMatrix {
        let mut g = PaddedInputMatrix::zeros();
        match self {
            Model::SingleIntegrator => {
                g[(0, 0)] = 1.0;
                g[(1, 1)] = 1.0;
            }
            Model::Unicycle => {
                g[(2, 0)] = 1.0;
                g[(3, 1)] = 1.0;
            }
            Model::KinematicUnicycle => {
                let (s, c) = x[2].sin_cos();
                g[(0, 0)] = c;
                g[(1, 0)] = s;
                g[(2, 1)] = 1.0;
            }
        }
        g
    }

    /// The drift's Jacobian `∂f/∂x` on the stack, zero past the state.
    pub fn f_jacobian_padded(self, x: &[f64]) -> PaddedStateMatrix {
        let mut j = PaddedStateMatrix::zeros();
        if self == Model::Unicycle {
            // f = (v cos θ, v sin θ, 0, 0).
            let (s, c) = x[2].sin_cos();
            j[(0, 2)] = -x[3] * s;
            j[(0, 3)] = c;
            j[(1, 2)] = x[3] * c;
            j[(1, 3)] = s;
        }
        j
    }

    /// `x' = f(x) + g(x) u`.
    pub fn dynamics(self, x: &[f64], u: &[f64]) -> DVector<f64> {
        let mut dx = DVector::zeros(self.state_dim());
        self.dynamics_into(x, u, dx.as_mut_slice());
        dx
    }

    /// `x' = f(x) + g(x) u` written into `dx` (of the state's length), in closed form and
    /// without allocating: the simulator's inner loop.
    pub fn dynamics_into(self, x: &[f64], u: &[f64], dx: &mut [f64]) {
        match self {
            Model::SingleIntegrator => dx[..2].copy_from_slice(&u[..2]),
            Model::Unicycle => {
                let (s, c) = x[2].sin_cos();
                dx[..4].copy_from_slice(&[x[3] * c, x[3] * s, u[0], u[1]]);
            }
            Model::KinematicUnicycle => {
                let (s, c) = x[2].sin_cos();
                dx[..3].copy_from_slice(&[u[0] * c, u[0] * s, u[1]]);
            }
        }
    }

    /// An upper bound on how fast the pose can move: `(|p'|, |θ'|)` over every input in
    /// the bounds, at state `x`. Used to skip obstacles that cannot matter this tick.
    pub fn pose_rate_bound(self, x: &[f64], u_min: &[f64], u_max: &[f64]) -> (f64, f64) {
        let m = |k: usize| u_min[k].abs().max(u_max[k].abs());
        match self {
            Model::SingleIntegrator => (m(0).hypot(m(1)), 0.0),
            Model::Unicycle => (x[3].abs(), m(0)),
            Model::KinematicUnicycle => (m(0), m(1)),
        }
    }
}

/// Checks that `v`, the `what` of a `model` robot, has `want` finite entries.
pub(crate) fn check_entries(
    model: &'static str,
    what: &'static str,
    v: &[f64],
    want: usize,
) -> Result<(), ModelError> {
    if v.len() != want {
        return Err(ModelError::Dimension {
            what,
            model,
            got: v.len(),
            want,
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(ModelError::NonFinite { what, index }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3xX;

    /// `∂q/∂x`: 3 × n, how the pose moves with the state.
    fn pose_jacobian(m: Model) -> Matrix3xX<f64> {
        let n = m.state_dim();
        let mut j = Matrix3xX::zeros(n);
        j[(0, 0)] = 1.0;
        j[(1, 1)] = 1.0;
        if m != Model::SingleIntegrator {
            j[(2, 2)] = 1.0;
        }
        j
    }

    #[test]
    fn names_round_trip() {
        for m in Model::ALL {
            assert_eq!(Model::from_name(m.name()), Some(m));
        }
        assert_eq!(Model::from_name("bicycle"), None);
    }

    #[test]
    fn dimensions_agree() {
        for m in Model::ALL {
            let x = vec![0.3; m.state_dim()];
            assert_eq!(m.f(&x).len(), m.state_dim());
            assert!(m.state_dim() <= Model::MAX_STATE_DIM);
            assert_eq!(m.g(&x).shape(), (m.state_dim(), m.input_dim()));
            assert_eq!(pose_jacobian(m).ncols(), m.state_dim());
            let (lo, hi) = m.default_bounds();
            assert_eq!((lo.len(), hi.len()), (m.input_dim(), m.input_dim()));
        }
    }

    #[test]
    fn bad_states_are_errors() {
        let m = Model::Unicycle;
        assert!(matches!(
            m.check_state(&[0.0; 3]),
            Err(ModelError::Dimension {
                got: 3,
                want: 4,
                ..
            })
        ));
        assert_eq!(
            m.check_state(&[0.0, f64::NAN, 0.0, 0.0]),
            Err(ModelError::NonFinite {
                what: "state",
                index: 1
            })
        );
    }

    /// What parses is the checked vector, entry for entry; what does not is the error
    /// [`Model::check`] gives.
    #[test]
    fn states_and_inputs_parse_or_name_the_entry() {
        let m = Model::KinematicUnicycle;
        let x = m.state(&[1.0, -2.0, 0.5]).unwrap();
        assert_eq!((x.model(), x.as_slice()), (m, &[1.0, -2.0, 0.5][..]));
        assert_eq!(x.pose(), m.pose(&[1.0, -2.0, 0.5]));
        assert_eq!(
            m.state(&[0.0; 4]),
            Err(m.check_state(&[0.0; 4]).unwrap_err())
        );
        assert_eq!(&*m.input("u_nom", &[0.3, -0.1]).unwrap(), &[0.3, -0.1]);
        assert_eq!(
            m.input("u_nom", &[0.0, f64::INFINITY]),
            Err(ModelError::NonFinite {
                what: "u_nom",
                index: 1
            })
        );
    }

    #[test]
    fn closed_form_dynamics_is_f_plus_g_u() {
        for m in Model::ALL {
            let x: Vec<f64> = (0..m.state_dim()).map(|i| 0.7 - 0.4 * i as f64).collect();
            let u: Vec<f64> = (0..m.input_dim()).map(|i| 1.3 + 0.9 * i as f64).collect();
            let want = m.f(&x) + m.g(&x) * DVector::from_column_slice(&u);
            let got = m.dynamics(&x, &u);
            assert!((got - &want).amax() < 1e-15, "{m:?}");
        }
    }

    #[test]
    fn unicycle_moves_along_its_heading() {
        let dx =
            Model::Unicycle.dynamics(&[0.0, 0.0, std::f64::consts::FRAC_PI_2, 2.0], &[0.5, 1.0]);
        assert!((dx[0]).abs() < 1e-15 && (dx[1] - 2.0).abs() < 1e-15);
        assert_eq!((dx[2], dx[3]), (0.5, 1.0));
    }

    /// The position drift is the position part of `f(x)` exactly (the same arithmetic):
    /// a unicycle's speed along its heading, zero for the kinematic models.
    #[test]
    fn position_drift_is_the_position_part_of_f() {
        for m in Model::ALL {
            let x: Vec<f64> = (0..m.state_dim()).map(|i| 0.7 - 0.4 * i as f64).collect();
            let f = m.f(&x);
            assert_eq!(
                m.position_drift(&x),
                nalgebra::Vector2::new(f[0], f[1]),
                "{m:?}"
            );
        }
        let x = [1.0, 2.0, 0.3, 1.5];
        let want = nalgebra::Vector2::new(1.5 * 0.3f64.cos(), 1.5 * 0.3f64.sin());
        assert_eq!(Model::Unicycle.position_drift(&x), want);
        assert_eq!(
            Model::KinematicUnicycle.position_drift(&x[..3]),
            nalgebra::Vector2::zeros()
        );
    }
}
