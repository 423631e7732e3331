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

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix4, Vector2, Vector3, Vector4};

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
                -(Matrix2::identity() - normal * normal.transpose()) * dz / distance
            };
            (dz, dn)
        }
    }
}

/// One active constraint: a 3×3 KKT system per pose coordinate.
fn single(f: &Facet, (da, db): FacetDerivative, z: &Vector2<f64>) -> Matrix2x3<f64> {
    let a = f.a;
    let lambda = -2.0 * a.dot(z) / a.norm_squared();
    let kkt = Matrix3::new(2.0, 0.0, a.x, 0.0, 2.0, a.y, a.x, a.y, 0.0);
    // |a| = 1, so det = -2 |a|^2 != 0.
    let inv = kkt.try_inverse().unwrap_or_else(Matrix3::zeros);
    let mut dz = Matrix2x3::zeros();
    for c in 0..3 {
        let dac = da.column(c);
        let rhs = -Vector3::new(lambda * dac[0], lambda * dac[1], dac.dot(z) - db[c]);
        let sol = inv * rhs;
        dz.set_column(c, &Vector2::new(sol[0], sol[1]));
    }
    dz
}

/// Two active constraints (a CO vertex): a 4×4 KKT system per pose coordinate.
/// `None` when the two normals are (numerically) parallel.
fn pair(
    f: &Facet,
    g: &Facet,
    (da_f, db_f): FacetDerivative,
    (da_g, db_g): FacetDerivative,
    z: &Vector2<f64>,
) -> Option<Matrix2x3<f64>> {
    let a = Matrix2::new(f.a.x, f.a.y, g.a.x, g.a.y);
    // Stationarity 2z + Aᵀλ = 0.
    let lambda = -(a.transpose().try_inverse()? * z * 2.0);
    #[rustfmt::skip]
    let kkt = Matrix4::new(
        2.0, 0.0, f.a.x, g.a.x,
        0.0, 2.0, f.a.y, g.a.y,
        f.a.x, f.a.y, 0.0, 0.0,
        g.a.x, g.a.y, 0.0, 0.0,
    );
    let inv = kkt.try_inverse()?;
    let mut dz = Matrix2x3::zeros();
    for c in 0..3 {
        let (dfc, dgc) = (da_f.column(c), da_g.column(c));
        let stat = dfc * lambda[0] + dgc * lambda[1];
        let rhs = -Vector4::new(stat[0], stat[1], dfc.dot(z) - db_f[c], dgc.dot(z) - db_g[c]);
        let sol = inv * rhs;
        dz.set_column(c, &Vector2::new(sol[0], sol[1]));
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
