//! One barrier and its constraint rows: `h`, its Lie derivatives, and the first-order
//! (eq. 3, 18) or high-order row built from a pair's signed distance, on the stack.

use nalgebra::{Matrix2x3, Vector2, Vector3};

use super::pair::PairSd;
use super::params::{CbfOrder, CbfParams, ParamError};
use crate::distance::SdError;
use crate::model::{
    Model, ModelError, PaddedInputMatrix, PaddedState, PaddedStateMatrix, StateVector,
};

/// What a barrier keeps the robot off: an index into the obstacle slice or into the
/// mover slice, and for a mover how the constraint is shared (see [`super::mover`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Against {
    /// Obstacle part `k`, fixed in the world.
    Obstacle(usize),
    /// Mover `k`, a peer robot that filters its own input: each robot of the pair carries
    /// its share of the constraint ([`super::Mover::share`]), the two shares summing to 1.
    Peer(usize),
    /// Mover `k`, an agent that does not: the robot carries the whole constraint, the
    /// agent's velocity included.
    Agent(usize),
}

impl Against {
    /// The obstacle's index, if this is an obstacle.
    pub fn obstacle(self) -> Option<usize> {
        match self {
            Against::Obstacle(k) => Some(k),
            Against::Peer(_) | Against::Agent(_) => None,
        }
    }

    /// The mover's index, if this is a mover (peer or agent).
    pub fn mover(self) -> Option<usize> {
        match self {
            Against::Peer(k) | Against::Agent(k) => Some(k),
            Against::Obstacle(_) => None,
        }
    }
}

/// The other body of a pair as a barrier's rows see it.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Other {
    /// What it is.
    pub against: Against,
    /// The pair's `d_safe`.
    pub clearance: f64,
    /// Its position's rate under its drift, world frame; zero for an obstacle.
    pub velocity: Vector2<f64>,
    /// A peer's share of the pair's constraint that this robot carries; 1 otherwise.
    pub share: f64,
}

impl Other {
    /// Obstacle `index`, kept `d_safe` off.
    pub fn obstacle(index: usize, d_safe: f64) -> Self {
        Self {
            against: Against::Obstacle(index),
            clearance: d_safe,
            velocity: Vector2::zeros(),
            share: 1.0,
        }
    }
}

/// One barrier `h = sd − d_safe` and its safety constraint `lhs · u >= rhs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Barrier {
    /// The obstacle or mover the barrier keeps the robot off.
    pub against: Against,
    /// Index of the robot part.
    pub robot_part: usize,
    /// Signed distance of the pair.
    pub sd: f64,
    /// `h = sd − d_safe` (a mover's `clearance` in place of `d_safe`).
    pub h: f64,
    /// `∂h/∂x`, one entry per state: it reads as a slice of the model's state length
    /// (`grad.iter()`, `grad[k]`), and [`StateVector::padded`] gives the fixed-size vector.
    pub grad: StateVector,
    /// `L_f h = ∂h/∂x · f(x)`, the robot's own drift (a mover's is not in it).
    pub lf_h: f64,
    /// `L_g h = ∂h/∂x · g(x)`, one entry per input.
    pub lg_h: Vector2<f64>,
    /// Critical point `z*` in M_D-space.
    pub z_star: Vector2<f64>,
    /// Coefficients of `u` in the constraint.
    pub lhs: Vector2<f64>,
    /// Right-hand side of the constraint.
    pub rhs: f64,
    /// `None` for the pair's own barrier. Where the pair's closest features are an edge
    /// and a vertex, sd is the least gap between the edge's line and the other polygon's
    /// vertices; as the robot turns another vertex can take over, and sd has a kink
    /// there that one gradient cannot see. `Some(k)` is the barrier of the gap to such
    /// a neighbouring vertex `k` (the robot's for an obstacle edge, the obstacle's for a
    /// robot edge), imposed too unless it holds for every input in the bounds.
    pub support: Option<usize>,
    /// High order only, when some input acts on h directly (the unicycle's turn rate
    /// swings the robot's shape): the row `L_g h u >= min(0, ε / α2 − ψ1)`.
    /// `ψ1 = L_f h + α1 h` leaves that term out, so `ψ1 >= 0` alone would let a robot at
    /// rest turn its corner into a shelf. Where the drift leaves room (`ψ1 >= ε / α2`,
    /// where the high-order row keeps ψ1), the row is `ḣ + α1 h >= ε / α2`; where it
    /// does not, the turn may not make it worse while the high-order row brakes. Either
    /// way, not turning satisfies it.
    pub turn: Option<(Vector2<f64>, f64)>,
}

/// Why barriers could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BarrierError {
    /// The state does not fit the model.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A parameter is out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
    /// The signed distance failed.
    #[error(transparent)]
    Sd(#[from] SdError),
    /// A mover's pose, velocity, clearance or shape is not finite, or its clearance is
    /// negative.
    #[error("mover {index}: {field} = {value} {rule}")]
    Mover {
        /// The mover's index in the mover slice.
        index: usize,
        /// `pose.x`, `velocity.y`, `clearance`, `shape`, ...
        field: &'static str,
        /// The bad value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// A scene whose known pairs are not one a mover, or are given for a robot of more
    /// than one part.
    #[error("the scene knows {known} mover pairs for {movers} movers of a robot of one part")]
    KnownPairs {
        /// How many known pairs were given.
        known: usize,
        /// How many movers there are (0 for a robot of several parts).
        movers: usize,
    },
    /// A candidate obstacle index past the obstacle slice.
    #[error("candidate obstacle {index} is out of range: there are {count} obstacles")]
    UnknownObstacle {
        /// The index given.
        index: usize,
        /// How many obstacles there are.
        count: usize,
    },
}

impl Barrier {
    /// How much `u` violates this barrier's constraint (0 when satisfied).
    pub fn violation(&self, u: &[f64]) -> f64 {
        self.rows()
            .map(|(lhs, rhs)| (rhs - lhs.iter().zip(u).map(|(a, b)| a * b).sum::<f64>()).max(0.0))
            .sum()
    }

    /// The constraint rows `lhs · u >= rhs`: the barrier's, then [`turn`](Self::turn)'s.
    pub fn rows(&self) -> impl Iterator<Item = (Vector2<f64>, f64)> {
        std::iter::once((self.lhs, self.rhs)).chain(self.turn)
    }

    /// The barrier of `pair` between robot part `robot_part` and `other`, with the
    /// constraint `params.order` asks for, whole or shared as `other.against` says (see
    /// [`super::mover`] for a mover's rows). `support` is as in [`Barrier::support`].
    pub(crate) fn new(
        at: &StateTerms,
        params: &CbfParams,
        robot_part: usize,
        other: &Other,
        support: Option<usize>,
        pair: &PairSd,
    ) -> Barrier {
        let grad = state_gradient(at.model, &pair.grad_q);
        let h = pair.sd - other.clearance;
        let lf_h = grad.padded().dot(&at.f);
        let lg_h = at.g.tr_mul(grad.padded());
        let (n, v) = (pair.grad_q.xy(), other.velocity);
        let (lhs, rhs, turn) = match params.order {
            CbfOrder::FirstOrder => {
                let rhs = match other.against {
                    Against::Obstacle(_) => params.epsilon - lf_h - params.gamma * h,
                    Against::Peer(_) => other.share * (params.epsilon - params.gamma * h) - lf_h,
                    Against::Agent(_) => params.epsilon - lf_h - params.gamma * h + n.dot(&v),
                };
                (lg_h, rhs, None)
            }
            CbfOrder::HighOrder { alpha1, alpha2 } => {
                // ψ1 with the pair's whole drift: the robot's, and a mover's `−n · v`.
                let psi = match other.against {
                    Against::Obstacle(_) => lf_h + alpha1 * h,
                    Against::Peer(_) | Against::Agent(_) => lf_h - n.dot(&v) + alpha1 * h,
                };
                let relative = Vector2::new(at.f[0], at.f[1]) - v;
                let dpsi = psi1_gradient(at, grad.padded(), &pair.normal_dq, &relative, alpha1);
                let lf_psi = dpsi.dot(&at.f);
                let lg_psi = at.g.tr_mul(&dpsi);
                let room = (params.epsilon / alpha2 - psi).min(0.0);
                let (rhs, room) = match other.against {
                    Against::Obstacle(_) => (params.epsilon - lf_psi - alpha2 * psi, room),
                    Against::Peer(_) => {
                        let share = other.share;
                        (
                            share * (params.epsilon - alpha2 * psi) - lf_psi,
                            share * room,
                        )
                    }
                    Against::Agent(_) => {
                        // ∂ψ1/∂p_a · v_a, with ∂n/∂p_a = −∂n/∂p_i and ∂h/∂p_a = −n.
                        let dn_dp = pair.normal_dq.fixed_columns::<2>(0);
                        let agent = -relative.dot(&(dn_dp * v)) - alpha1 * n.dot(&v);
                        (params.epsilon - lf_psi - agent - alpha2 * psi, room)
                    }
                };
                let turn = lg_h.iter().any(|&c| c != 0.0).then_some((lg_h, room));
                (lg_psi, rhs, turn)
            }
        };
        Barrier {
            against: other.against,
            robot_part,
            sd: pair.sd,
            h,
            grad,
            lf_h,
            lg_h,
            z_star: pair.z_star,
            lhs,
            rhs,
            support,
            turn,
        }
    }
}

/// The model's terms at the state of a tick, evaluated once and shared by every barrier.
#[derive(Debug)]
pub(crate) struct StateTerms {
    /// The robot model.
    pub model: Model,
    /// `f(x)`, zero-padded.
    pub f: PaddedState,
    /// `g(x)`, zero-padded.
    pub g: PaddedInputMatrix,
    /// `∂f/∂x`, zero-padded.
    pub f_jacobian: PaddedStateMatrix,
}

impl StateTerms {
    /// The terms of `model` at `x` (a checked state).
    pub fn new(model: Model, x: &[f64]) -> Self {
        Self {
            model,
            f: model.f_padded(x),
            g: model.g_padded(x),
            f_jacobian: model.f_jacobian_padded(x),
        }
    }
}

/// `(∂q/∂x)ᵀ ∂sd/∂q`: the pose is the first entries of the state (x, y, and θ when the
/// model has it), so the product is a copy.
fn state_gradient(model: Model, grad_q: &Vector3<f64>) -> StateVector {
    let theta = if model == Model::SingleIntegrator {
        0.0
    } else {
        grad_q.z
    };
    StateVector::new(model, PaddedState::new(grad_q.x, grad_q.y, theta, 0.0))
}

/// `∂ψ₁/∂x` of `ψ₁ = L_f h − n · v + α₁ h`, from the pair's derivatives:
///
/// `∂ψ₁/∂x = (∂f/∂x)ᵀ ∇h + (∂∇h/∂x)ᵀ f + α₁ ∇h` for an obstacle (`v = 0`), and for a
/// mover of velocity `v` the same with the Hessian term's drift `f` replaced by the
/// relative one, `(∂n/∂x)ᵀ (f^p − v)`. `relative` is `f^p − v`.
///
/// Of the Hessian `∂∇h/∂x` only the rows that meet a nonzero drift enter. Every model's
/// drift leaves `θ` alone (`θ'` is an input, or the model has no `θ`), so those are the
/// `(x, y)` rows, `∂n/∂x`, which the signed distance provides.
fn psi1_gradient(
    at: &StateTerms,
    grad: &PaddedState,
    normal_dq: &Matrix2x3<f64>,
    relative: &Vector2<f64>,
    alpha1: f64,
) -> PaddedState {
    let f = &at.f;
    let mut d = at.f_jacobian.tr_mul(grad) + grad * alpha1;
    let pose_dims = if at.model == Model::SingleIntegrator {
        2
    } else {
        3
    };
    for j in 0..pose_dims {
        d[j] += relative.x * normal_dq[(0, j)] + relative.y * normal_dq[(1, j)];
    }
    debug_assert!(
        pose_dims == 2 || f[2] == 0.0,
        "a drift that turns θ needs the θ row of the Hessian"
    );
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cbf::barriers;
    use crate::polygon::ConvexPolygon;

    /// The server puts `grad.iter()` and `lg_h.iter()` on the wire: one entry per state and
    /// per input, the padding of the fixed-size vectors left out.
    #[test]
    fn grad_reads_one_entry_per_state() {
        let robot = [ConvexPolygon::rectangle(1.0, 1.0).unwrap()];
        let wall = [ConvexPolygon::rectangle(1.0, 4.0)
            .unwrap()
            .translated([3.0, 0.0].into())];
        let params = CbfParams::default();
        for model in Model::ALL {
            let x = vec![0.0; model.state_dim()];
            let b = &barriers(model, &robot, &wall, &x, &params).unwrap()[0];
            let grad: Vec<f64> = b.grad.iter().copied().collect();
            let lg_h: Vec<f64> = b.lg_h.iter().copied().collect();
            assert_eq!(
                (grad.len(), lg_h.len()),
                (model.state_dim(), 2),
                "{model:?}"
            );
            // The wall 2 m to the right: ∂h/∂x = −1 exactly (an edge against an edge).
            assert_eq!(grad[0], -1.0, "{model:?}");
        }
    }
}
