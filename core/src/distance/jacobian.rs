//! `∂z*/∂q` by implicit differentiation of the KKT conditions (eq. 15–17, Remark 4).
//!
//! In both cases `z*` is the projection of the origin on the affine set of the active
//! constraints, `min |z|^2 s.t. A_act z = b_act`: outside, that is QP (10) restricted to
//! its active set; inside, it is eq. (13) for the facet that is active in LP (12). Its KKT
//! conditions `G(z, λ) = [2z + A_actᵀλ; A_act z − b_act] = 0` are differentiated with
//! respect to `q`:
//!
//! ```text
//! [ 2I     A_actᵀ ] [∂z]     [ (∂A_act)ᵀ λ          ]
//! [ A_act  0      ] [∂λ] = − [ (∂A_act) z − ∂b_act  ]
//! ```
//!
//! which is eq. (16)–(17) with the rows of inactive constraints removed (they have
//! `λ_k = 0`) and the active rows divided by `λ_k`.
//!
//! Both systems are small enough to solve by hand, per pose coordinate: with one active
//! constraint by eliminating `∂z`, with two from their constraint rows alone.

use nalgebra::{Matrix2, Matrix2x3, Vector2, Vector3};

use super::{Active, Critical};
use crate::configuration_obstacle::{facet_derivative, plane, Facet};
use crate::polygon::ConvexPolygon;
use crate::pose::{PlacedRobot, Pose};

/// How the facet derivatives `∂A^c/∂q`, `∂b^c/∂q` that enter eq. (16) are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum JacobianMethod {
    /// From the facets' features (see [`crate::configuration_obstacle`]): exact.
    #[default]
    Analytic,
    /// Central differences of each active facet's plane, as the paper does under rotation.
    /// `step` is the perturbation of each pose coordinate (metres, radians).
    CentralDifference {
        /// Perturbation of each coordinate of `q`.
        step: f64,
    },
}

type FacetDerivative = (Matrix2x3<f64>, Vector3<f64>);

/// `(∂z*/∂q, ∂n/∂q)`: the Jacobians of the critical point and of the unit normal `n`
/// (the first two entries of `∂sd/∂q`).
///
/// On one active facet `n` is its normal `a`, so `∂n/∂q = ∂a/∂q`. At a CO vertex outside,
/// `n = −z*/|z*|`, so `∂n/∂q = −(I − n nᵀ) ∂z*/∂q / |z*|`: the normal turns as the
/// projection slides round the vertex, the faster the nearer it is.
#[inline]
pub(crate) fn critical_point_jacobian(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    c: &Critical,
    normal: &Vector2<f64>,
    method: JacobianMethod,
) -> (Matrix2x3<f64>, Matrix2x3<f64>) {
    let derivative = |f: &Facet| match method {
        JacobianMethod::Analytic => facet_derivative(robot, obstacle, f),
        JacobianMethod::CentralDifference { step } => {
            numeric_facet_derivative(robot, obstacle, f, step)
        }
    };
    let z = c.z_star;
    match c.active {
        Active::Facet { facet, .. } => {
            let d = derivative(&facet);
            (single(&facet, d, &z), d.0)
        }
        Active::Vertex { before, after } => {
            let d_after = derivative(&after);
            let dz = pair(&before, &after, derivative(&before), d_after, &z)
                .unwrap_or_else(|| single(&after, d_after, &z));
            let distance = z.norm();
            let dn = if c.inside || distance == 0.0 {
                d_after.0
            } else {
                -(Matrix2::identity() - normal * normal.transpose()) * dz * (1.0 / distance)
            };
            (dz, dn)
        }
    }
}

/// One active constraint: the 3×3 KKT system per pose coordinate, solved in closed form.
/// With `r = −λ ∂a` and `s = ∂b − ∂a · z`, the rows `2 ∂z + a ∂λ = r`, `a · ∂z = s` give
/// `∂λ = (a · r − 2s) / |a|²` and `∂z = (r − a ∂λ) / 2`.
fn single(f: &Facet, (da, db): FacetDerivative, z: &Vector2<f64>) -> Matrix2x3<f64> {
    let a = f.a;
    // One division, shared: the divider is the slow unit here, and each quotient has the
    // rounding of one more product.
    let inv_a2 = 1.0 / a.norm_squared();
    let lambda = -2.0 * a.dot(z) * inv_a2;
    let mut dz = Matrix2x3::zeros();
    for c in 0..3 {
        let dac = Vector2::new(da[(0, c)], da[(1, c)]);
        let r = dac * -lambda;
        let s = db[c] - dac.dot(z);
        let dlambda = (a.dot(&r) - 2.0 * s) * inv_a2;
        dz.set_column(c, &((r - a * dlambda) * 0.5));
    }
    dz
}

/// Two active constraints (a CO vertex): of the 4×4 KKT system per pose coordinate, the
/// rows of the constraints alone fix `∂z`, `A_act ∂z = ∂b − (∂A_act) z`, two equations in
/// two unknowns (`∂λ` follows from the others and is not needed).
/// `None` when the two normals are parallel.
fn pair(
    f: &Facet,
    g: &Facet,
    (da_f, db_f): FacetDerivative,
    (da_g, db_g): FacetDerivative,
    z: &Vector2<f64>,
) -> Option<Matrix2x3<f64>> {
    let det = f.a.x * g.a.y - f.a.y * g.a.x;
    if det == 0.0 {
        return None;
    }
    let inv_det = 1.0 / det;
    let mut dz = Matrix2x3::zeros();
    for c in 0..3 {
        let sf = db_f[c] - (da_f[(0, c)] * z.x + da_f[(1, c)] * z.y);
        let sg = db_g[c] - (da_g[(0, c)] * z.x + da_g[(1, c)] * z.y);
        dz[(0, c)] = (g.a.y * sf - f.a.y * sg) * inv_det;
        dz[(1, c)] = (f.a.x * sg - g.a.x * sf) * inv_det;
    }
    Some(dz)
}

/// `(∂a/∂q, ∂b/∂q)` of one facet by central differences of its plane, the features held.
fn numeric_facet_derivative(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolygon,
    facet: &Facet,
    step: f64,
) -> FacetDerivative {
    let q = robot.pose.to_vector();
    let mut da = Matrix2x3::zeros();
    let mut db = Vector3::zeros();
    for c in 0..3 {
        let mut plus = q;
        let mut minus = q;
        plus[c] += step;
        minus[c] -= step;
        let rp = PlacedRobot::new(robot.shape, Pose::from_vector(&plus));
        let rm = PlacedRobot::new(robot.shape, Pose::from_vector(&minus));
        let (ap, bp) = plane(&rp, obstacle, facet.feature);
        let (am, bm) = plane(&rm, obstacle, facet.feature);
        da.set_column(c, &((ap - am) / (2.0 * step)));
        db[c] = (bp - bm) / (2.0 * step);
    }
    (da, db)
}
