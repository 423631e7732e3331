//! The barriers' settings: which constraint is imposed, on which shapes, with which
//! gains and input bounds, and their validation (every field has a default, `validate`
//! names the first bad one).

use std::borrow::Cow;
use std::ops::Deref;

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
        rule: Cow<'static, str>,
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

impl ParamError {
    /// `Ok(value)` when `value` is finite and `ok`, else [`ParamError::OutOfRange`] naming
    /// `field` and the `rule` it breaks: the one range check of every parameter, the
    /// callers' own (a fleet's margins and lifetimes) included.
    pub fn check(
        field: &'static str,
        value: f64,
        ok: bool,
        rule: impl Into<Cow<'static, str>>,
    ) -> Result<f64, ParamError> {
        if ok && value.is_finite() {
            Ok(value)
        } else {
            Err(ParamError::OutOfRange {
                field,
                value,
                rule: rule.into(),
            })
        }
    }
}

/// [`CbfParams`] checked for one model by [`CbfParams::checked`]: every gain and margin
/// in range, input bounds of the model's length, finite and not empty. What takes it
/// checks nothing again. It reads as the [`CbfParams`] it holds.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedParams {
    model: Model,
    params: CbfParams,
}

impl CheckedParams {
    /// The model they were checked for.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The input bounds in force (see [`CbfParams::bounds`]).
    pub fn input_bounds(&self) -> (&[f64], &[f64]) {
        self.params.bounds(self.model)
    }
}

impl Deref for CheckedParams {
    type Target = CbfParams;

    fn deref(&self) -> &CbfParams {
        &self.params
    }
}

impl CbfParams {
    /// These parameters checked for `model`, or the error naming the first bad field.
    pub fn checked(self, model: Model) -> Result<CheckedParams, ParamError> {
        self.validate(model)?;
        Ok(CheckedParams {
            model,
            params: self,
        })
    }

    /// A margin, metres (`d_safe`, or any clearance kept between two bodies): finite,
    /// `0 <= value <=` [`MAX_MARGIN`](Self::MAX_MARGIN).
    pub fn check_margin(field: &'static str, value: f64) -> Result<f64, ParamError> {
        let ok = (0.0..=Self::MAX_MARGIN).contains(&value);
        ParamError::check(field, value, ok, "must be >= 0 and at most 1e6")
    }

    /// A class-K gain (`gamma`, `alpha1`, `alpha2`): finite,
    /// `0 < value <=` [`MAX_GAIN`](Self::MAX_GAIN).
    pub fn check_gain(field: &'static str, value: f64) -> Result<f64, ParamError> {
        let ok = value > 0.0 && value <= Self::MAX_GAIN;
        ParamError::check(field, value, ok, "must be > 0 and at most 1e6")
    }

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
    /// the bounds given are finite and, at each input both give, not crossed (their
    /// lengths are the model's business, see [`validate`](Self::validate)). For defaults
    /// that robots of any model will use.
    pub fn validate_gains(&self) -> Result<(), ParamError> {
        Self::check_gain("gamma", self.gamma)?;
        Self::check_margin("d_safe", self.d_safe)?;
        Self::check_margin("epsilon", self.epsilon)?;
        if let CbfOrder::HighOrder { alpha1, alpha2 } = self.order {
            Self::check_gain("alpha1", alpha1)?;
            Self::check_gain("alpha2", alpha2)?;
        }
        for (what, bound) in [("u_min", &self.u_min), ("u_max", &self.u_max)] {
            let bound = bound.as_deref().unwrap_or_default();
            if let Some(index) = bound.iter().position(|v| !v.is_finite()) {
                return Err(ModelError::NonFinite { what, index }.into());
            }
        }
        let (lo, hi) = (self.u_min.as_deref(), self.u_max.as_deref());
        for (index, (&lo, &hi)) in lo
            .unwrap_or_default()
            .iter()
            .zip(hi.unwrap_or_default())
            .enumerate()
        {
            if lo > hi {
                return Err(ParamError::EmptyBounds { index, lo, hi });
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

#[cfg(test)]
mod tests {
    use super::*;

    /// What `validate` refuses `checked` refuses with the same error; what it accepts
    /// comes back whole, for the model it was checked for.
    #[test]
    fn checked_params_are_the_validated_ones() {
        let good = CbfParams {
            gamma: 0.3,
            u_min: Some(vec![-1.0, -2.0]),
            u_max: Some(vec![1.0, 2.0]),
            ..CbfParams::default()
        };
        let checked = good.clone().checked(Model::KinematicUnicycle).unwrap();
        assert_eq!(*checked, good);
        assert_eq!(checked.model(), Model::KinematicUnicycle);
        assert_eq!(
            checked.input_bounds(),
            good.bounds(Model::KinematicUnicycle)
        );
        let bad = [
            CbfParams {
                epsilon: -1.0,
                ..good.clone()
            },
            CbfParams {
                u_min: Some(vec![-1.0]),
                ..good.clone()
            },
            CbfParams {
                u_min: Some(vec![3.0, -2.0]),
                ..good.clone()
            },
            CbfParams {
                order: CbfOrder::HighOrder {
                    alpha1: 1.0,
                    alpha2: f64::NAN,
                },
                ..good.clone()
            },
        ];
        for p in bad {
            // Compared as text: an error that keeps a NaN value is not equal to itself.
            let want = p.validate(Model::KinematicUnicycle).unwrap_err();
            let got = p.checked(Model::KinematicUnicycle).unwrap_err();
            assert_eq!(format!("{got:?}"), format!("{want:?}"));
        }
    }

    /// Bounds crossed at an input both give are refused before any model is known (a
    /// map's defaults); bounds of different lengths are compared where both have entries.
    #[test]
    fn crossed_bounds_are_refused_without_a_model() {
        let with = |u_min: Option<Vec<f64>>, u_max: Option<Vec<f64>>| CbfParams {
            u_min,
            u_max,
            ..CbfParams::default()
        };
        assert_eq!(with(Some(vec![-1.0, 2.0]), None).validate_gains(), Ok(()));
        assert_eq!(
            with(Some(vec![-1.0]), Some(vec![1.0, -5.0, 3.0])).validate_gains(),
            Ok(())
        );
        assert_eq!(
            with(Some(vec![-1.0, 2.0]), Some(vec![1.0, 1.5, 9.0])).validate_gains(),
            Err(ParamError::EmptyBounds {
                index: 1,
                lo: 2.0,
                hi: 1.5
            })
        );
    }

    /// A range check names the field and keeps the value, NaN included.
    #[test]
    fn range_checks_name_the_field() {
        assert_eq!(CbfParams::check_margin("robot_d_safe", 0.05), Ok(0.05));
        assert_eq!(CbfParams::check_gain("gamma", CbfParams::MAX_GAIN), Ok(1e6));
        let e = CbfParams::check_margin("robot_d_safe", f64::NAN).unwrap_err();
        assert!(
            matches!(e, ParamError::OutOfRange { field: "robot_d_safe", value, .. } if value.is_nan()),
            "{e}"
        );
        assert!(CbfParams::check_gain("alpha1", 0.0).is_err());
        let e = ParamError::check("ttl", 90.0, false, format!("at most {}", 60)).unwrap_err();
        assert_eq!(e.to_string(), "ttl = 90 is out of range: at most 60");
    }
}
