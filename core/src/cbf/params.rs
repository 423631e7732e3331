//! The barriers' settings: which constraint is imposed, on which shapes, with which
//! gains and input bounds, and their validation (every field has a default, `validate`
//! names the first bad one).

use crate::model::{Model, ModelError};

/// Which safety constraint is imposed for each barrier.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum CbfOrder {
    /// The paper's constraint `L_f h + L_g h u + γ h >= ε`.
    #[default]
    FirstOrder,
    /// A high-order CBF (Xiao & Belta): `ψ1 = L_f h + α1 h`, imposed as
    /// `L_f ψ1 + L_g ψ1 u + α2 ψ1 >= ε`. For the paper's unicycle `ψ1` depends on the
    /// speed `v`, so the acceleration `a` enters the constraint and the robot can brake.
    /// `∂ψ1/∂x` is analytic: it needs the `(x, y)` rows of the Hessian of `sd`, which
    /// are the pose Jacobian of its normal ([`crate::SignedDistance::normal_dq`]).
    HighOrder {
        /// Gain of the first class-K function.
        alpha1: f64,
        /// Gain of the second class-K function.
        alpha2: f64,
    },
}

impl CbfOrder {
    /// The order under which `model` is kept safe: first order when the input moves the
    /// pose directly (single integrator, kinematic unicycle); high order (`α1 = 1`,
    /// `α2 = 2`) for the unicycle, whose acceleration does not enter the first-order
    /// constraint, so that it can brake.
    pub fn safe_default(model: Model) -> CbfOrder {
        match model {
            Model::SingleIntegrator | Model::KinematicUnicycle => CbfOrder::FirstOrder,
            Model::Unicycle => CbfOrder::HighOrder {
                alpha1: 1.0,
                alpha2: 2.0,
            },
        }
    }
}

/// The shapes the barriers are computed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Geometry {
    /// The exact polygons (the paper's method).
    #[default]
    Polygons,
    /// Each polygon replaced by its bounding circle about its centroid: the usual,
    /// conservative CBF, kept for comparison.
    Circles,
}

/// Parameters of the barriers and their constraints. Every field has a default.
#[derive(Debug, Clone, PartialEq)]
pub struct CbfParams {
    /// Gain `γ` of the linear class-K function, `α(h) = γ h`. Default 1.
    pub gamma: f64,
    /// Safety margin `d_safe >= 0`, metres. Default 0.
    pub d_safe: f64,
    /// Right-hand side `ε >= 0` of the CBF constraint. Default 0.
    pub epsilon: f64,
    /// Lower input bounds; `None` takes the model's defaults.
    pub u_min: Option<Vec<f64>>,
    /// Upper input bounds; `None` takes the model's defaults.
    pub u_max: Option<Vec<f64>>,
    /// First- or high-order constraint. Default first order.
    pub order: CbfOrder,
    /// Exact polygons or bounding circles. Default polygons.
    pub geometry: Geometry,
    /// Skip pairs that provably cannot constrain this tick (see [`barriers`](super::barriers)). Default true.
    pub skip_far: bool,
}

impl Default for CbfParams {
    fn default() -> Self {
        Self {
            gamma: 1.0,
            d_safe: 0.0,
            epsilon: 0.0,
            u_min: None,
            u_max: None,
            order: CbfOrder::FirstOrder,
            geometry: Geometry::Polygons,
            skip_far: true,
        }
    }
}

/// A parameter out of its range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A scalar parameter outside its range.
    #[error("{field} = {value} is out of range: {rule}")]
    OutOfRange {
        /// The parameter's name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// A bound vector of the wrong size or with a NaN.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// `u_min[k] > u_max[k]`.
    #[error("u_min[{index}] = {lo} is above u_max[{index}] = {hi}")]
    EmptyBounds {
        /// The input.
        index: usize,
        /// Its lower bound.
        lo: f64,
        /// Its upper bound.
        hi: f64,
    },
}

impl CbfParams {
    /// Checks every field, naming the first bad one.
    pub fn validate(&self, model: Model) -> Result<(), ParamError> {
        self.validate_gains()?;
        let (lo, hi) = self.bounds(model);
        model.check("u_min", lo, model.input_dim())?;
        model.check("u_max", hi, model.input_dim())?;
        for (index, (&lo, &hi)) in lo.iter().zip(hi).enumerate() {
            if lo > hi {
                return Err(ParamError::EmptyBounds { index, lo, hi });
            }
        }
        Ok(())
    }

    /// The largest class-K gain (`gamma`, `alpha1`, `alpha2`): far above any that makes
    /// sense for a robot (the paper's is 0.3), and low enough that `γ h` and its products
    /// stay finite for every h a polygon within `MAX_COORDINATE` can give.
    pub const MAX_GAIN: f64 = 1e6;

    /// The largest `d_safe` and `epsilon`, by the same reasoning.
    pub const MAX_MARGIN: f64 = 1e6;

    /// Checks what does not depend on the model: the gains, margins and orders, and that
    /// the bounds given are finite (their lengths are the model's business, see
    /// [`validate`](Self::validate)). For defaults that robots of any model will use.
    pub fn validate_gains(&self) -> Result<(), ParamError> {
        let check = |field, value: f64, ok: bool, rule| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(ParamError::OutOfRange { field, value, rule })
            }
        };
        let gain = |v: f64| v > 0.0 && v <= Self::MAX_GAIN;
        let margin = |v: f64| (0.0..=Self::MAX_MARGIN).contains(&v);
        check(
            "gamma",
            self.gamma,
            gain(self.gamma),
            "must be > 0 and at most 1e6",
        )?;
        check(
            "d_safe",
            self.d_safe,
            margin(self.d_safe),
            "must be >= 0 and at most 1e6",
        )?;
        check(
            "epsilon",
            self.epsilon,
            margin(self.epsilon),
            "must be >= 0 and at most 1e6",
        )?;
        if let CbfOrder::HighOrder { alpha1, alpha2 } = self.order {
            check(
                "alpha1",
                alpha1,
                gain(alpha1),
                "must be > 0 and at most 1e6",
            )?;
            check(
                "alpha2",
                alpha2,
                gain(alpha2),
                "must be > 0 and at most 1e6",
            )?;
        }
        for (what, bound) in [("u_min", &self.u_min), ("u_max", &self.u_max)] {
            let bound = bound.as_deref().unwrap_or_default();
            if let Some(index) = bound.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::NonFinite { what, index }.into());
            }
        }
        Ok(())
    }

    /// The input bounds in force: the given ones, or the model's defaults.
    pub fn bounds(&self, model: Model) -> (&[f64], &[f64]) {
        let (lo, hi) = model.bound_slices();
        (
            self.u_min.as_deref().unwrap_or(lo),
            self.u_max.as_deref().unwrap_or(hi),
        )
    }
}
