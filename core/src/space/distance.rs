//! The signed distance of two convex polyhedra in M_D-space, and its pose gradient by
//! implicit differentiation of the KKT conditions (eq. 15–17).
//!
//! Outside, `z*` is QP (10)'s projection of the origin on the CO, with one to three active
//! facets (a facet, an edge or a corner of the CO). Inside, it is eq. (13)'s projection on
//! the facet of least offset, LP (12)'s answer. Either way it is the projection on the
//! active facets' planes, `min ½ |z|² s.t. A_act z = b_act`, whose KKT conditions
//! `z + A_actᵀ λ = 0`, `A_act z = b_act` differentiate, per pose coordinate, to
//!
//! ```text
//! [ I      A_actᵀ ] [∂z]     [ (∂A_act)ᵀ λ          ]
//! [ A_act  0      ] [∂λ] = − [ (∂A_act) z − ∂b_act  ]
//! ```
//!
//! solved by eliminating `∂z`: `(A Aᵀ) ∂λ = −A (∂A)ᵀ λ − (∂b − (∂A) z)`, then
//! `∂z = −(∂A)ᵀ λ − Aᵀ ∂λ`. With `n` the CO's outward unit normal at `z*` (`−z*/|z*|`
//! outside, the active facet's normal inside), `∂sd/∂q = −nᵀ ∂z*/∂q`.
//!
//! # Outside, from the closest points
//!
//! The facets active at `z*` are made by features that hold the closest points: write
//! `z* = o* − r*` with `o* ∈ O`, `r* ∈ R`; a facet `a · z <= b` through `z*` has
//! `a · o* − a · r* = b = max_O a · o + max_R (−a · r)`, so `o*` is on its obstacle
//! feature and `r*` on its robot feature, whichever pair `(o*, r*)` is taken. An obstacle
//! face facet needs `o*` on that face, a robot face facet `r*` on that face, and an edge
//! pair `o*` on both faces of the obstacle's edge and `r*` on both of the robot's. So when
//! GJK on the corners finds the bodies apart, QP (10) is solved on the facets of the faces
//! through GJK's closest points only (within `1e-9` of the bodies' size): a subset of the
//! facets that holds every active one, whose projection is therefore `z*` itself, and the
//! same active set. The answer is checked: its witnesses must lie in their bodies (within
//! `1e-10` of the size), which puts `z*` in the CO; else, and when GJK finds the bodies
//! touching, overlapping or does not settle, every facet is built.

use nalgebra::{Matrix3, Matrix3x6, Point3, Vector3, Vector6};

use super::configuration_obstacle::{
    facet_derivative_through, facets_into, facets_of_faces_into, least_facets_into, plane, FaceSet,
    Facet, FacetDerivative, Feature,
};
use super::polyhedron::ConvexPolyhedron;
use super::pose::{PlacedRobot, Pose};
use super::projection::{closest_points, project_origin, Projection};
use crate::distance::{JacobianMethod, SdError, SdMethod, SdOptions};

/// The facets active at `z*`: one to three, named by the features that make them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActiveSet {
    features: [Feature; 3],
    len: usize,
}

impl ActiveSet {
    /// The active facets' features.
    pub fn features(&self) -> &[Feature] {
        &self.features[..self.len]
    }

    /// How many facets are active: 1 (`z*` inside a CO facet, or inside the CO), 2 (on a
    /// CO edge) or 3 (a CO corner).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Never true: some facet is always active.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// The answer to a signed-distance query between a robot and a polyhedron in space.
#[derive(Debug, Clone, PartialEq)]
pub struct SignedDistance {
    /// `sd(R(q), O)`: distance if disjoint (> 0), minus penetration depth if overlapping.
    pub sd: f64,
    /// Critical point `z*` in M_D-space (eq. 10 outside, eq. 13 inside); `|z*| = |sd|`.
    pub z_star: Vector3<f64>,
    /// The active constraints at `z*`.
    pub active: ActiveSet,
    /// Unit vector, world frame, from the obstacle towards the robot: `∂sd/∂p`, and the
    /// CO's outward normal at `z*`.
    pub normal: Vector3<f64>,
    /// The robot's point (world frame) closest to the obstacle, or deepest inside it.
    pub witness_robot: Point3<f64>,
    /// The obstacle's point closest to the robot, or deepest inside it;
    /// `witness_obstacle − witness_robot = z*`.
    pub witness_obstacle: Point3<f64>,
    /// `∂sd/∂q`: `∂sd/∂p` then `∂sd/∂ω` for a world rotation vector `ω`
    /// (see [`Pose`]).
    pub grad: Vector6<f64>,
    /// `∂z*/∂q` (eq. 16).
    pub dz_dq: Matrix3x6<f64>,
    /// `∂n/∂q` of [`normal`](Self::normal): the position rows of the Hessian of `sd`.
    pub normal_dq: Matrix3x6<f64>,
}

/// The signed distance between two robots, with the gradient for each one's pose.
#[derive(Debug, Clone, PartialEq)]
pub struct PosedSignedDistance {
    /// `sd(R(q), R'(q'))`, the same either way round.
    pub sd: f64,
    /// Critical point `z*` with the other robot as the obstacle.
    pub z_star: Vector3<f64>,
    /// Unit vector from the other robot towards this one.
    pub normal: Vector3<f64>,
    /// This robot's point closest to (or deepest in) the other.
    pub witness_robot: Point3<f64>,
    /// The other's point closest to (or deepest in) this robot.
    pub witness_other: Point3<f64>,
    /// `∂sd/∂q` for the first robot.
    pub grad: Vector6<f64>,
    /// `∂sd/∂q'` for the other.
    pub grad_other: Vector6<f64>,
}

/// Signed distance between `robot` (body frame) at `pose` and `obstacle` (world frame),
/// with its pose gradient.
///
/// ```
/// use polycbf_core::space::{signed_distance, ConvexPolyhedron, Pose};
/// use polycbf_core::SdOptions;
/// let drone = ConvexPolyhedron::cuboid(0.3, 0.3, 0.1).unwrap();
/// let wall = ConvexPolyhedron::cuboid(0.1, 2.0, 2.0).unwrap();
/// let sd = signed_distance(&drone, &Pose::from_yaw([-1.0, 0.0, 0.0], 0.0), &wall, &SdOptions::default()).unwrap();
/// assert!((sd.sd - 0.6).abs() < 1e-12);
/// assert!((sd.grad[0] + 1.0).abs() < 1e-12); // moving towards the wall closes the gap
/// ```
pub fn signed_distance(
    robot: &ConvexPolyhedron,
    pose: &Pose,
    obstacle: &ConvexPolyhedron,
    options: &SdOptions,
) -> Result<SignedDistance, SdError> {
    let placed = PlacedRobot::new(robot, *pose);
    let mut facets = FACETS.take();
    let out = signed_distance_placed(&placed, obstacle, options, &mut facets);
    FACETS.set(facets);
    out
}

thread_local! {
    /// [`signed_distance`]'s facet buffer, kept across calls so a query allocates nothing.
    static FACETS: std::cell::Cell<Vec<Facet>> = const { std::cell::Cell::new(Vec::new()) };
}

/// [`signed_distance`] for a robot already placed, with a facet buffer the caller keeps
/// across queries (left holding the facets the query used: outside, those of the features
/// at the closest points, or all of the CO's; inside, all but the edge pairs that cannot
/// be the least).
pub fn signed_distance_placed(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    options: &SdOptions,
    facets: &mut Vec<Facet>,
) -> Result<SignedDistance, SdError> {
    let q = robot.pose.to_array();
    if q.iter().any(|c| !c.is_finite()) {
        return Err(SdError::NonFiniteSpatialPose(q));
    }
    if options.method == SdMethod::Exact {
        if let Some(out) = outside_near(robot, obstacle, options.jacobian, facets) {
            return Ok(out);
        }
    }
    from_every_facet(robot, obstacle, options, facets)
}

/// The answer from the full construction of the CO: QP (10) or LP (12–13) on every facet
/// (LP 12 on every facet that can be least, see [`least_facets_into`]).
fn from_every_facet(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    options: &SdOptions,
    facets: &mut Vec<Facet>,
) -> Result<SignedDistance, SdError> {
    let critical = match options.method {
        SdMethod::Exact => {
            let pruned = least_facets_into(robot, obstacle, facets);
            match inside(facets) {
                Some(depth) => depth,
                None => {
                    if pruned {
                        // An edge pair's facet has the origin outside: QP (10) needs all.
                        facets_into(robot, obstacle, facets);
                    }
                    projection(facets)?
                }
            }
        }
        SdMethod::Clarabel => {
            facets_into(robot, obstacle, facets);
            super::clarabel::critical_point(facets)?
        }
    };
    Ok(answer(robot, obstacle, facets, &critical, options.jacobian))
}

/// Signed distance between two robots, each at its pose, with both gradients. Each side's
/// gradient is the other taken as the obstacle, placed in the world.
pub fn signed_distance_posed(
    robot: &ConvexPolyhedron,
    pose: &Pose,
    other: &ConvexPolyhedron,
    other_pose: &Pose,
    options: &SdOptions,
) -> Result<PosedSignedDistance, SdError> {
    let first = signed_distance(robot, pose, &other.transformed(other_pose), options)?;
    let second = signed_distance(other, other_pose, &robot.transformed(pose), options)?;
    Ok(PosedSignedDistance {
        sd: first.sd,
        z_star: first.z_star,
        normal: first.normal,
        witness_robot: first.witness_robot,
        witness_other: first.witness_obstacle,
        grad: first.grad,
        grad_other: second.grad,
    })
}

/// How near GJK's closest points a face must pass to be taken, and how far apart the
/// bodies must be for GJK's answer to be used, as a fraction of the scene's size.
const NEAR_EPS: f64 = 1e-9;

/// How far outside its body a witness may be for the answer from the closest points'
/// facets to stand, as a fraction of the scene's size.
const WITNESS_EPS: f64 = 1e-10;

/// The answer when the bodies are apart, from the facets of the features at GJK's closest
/// points (see the module's documentation); `None` when the full construction must decide.
fn outside_near(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    jacobian: JacobianMethod,
    facets: &mut Vec<Facet>,
) -> Option<SignedDistance> {
    let scale = 1.0 + obstacle.radius() + robot.shape.radius() + robot.pose.position.norm();
    let near = NEAR_EPS * scale;
    let towards = obstacle.centroid().coords - robot.pose.position;
    let points = closest_points(obstacle.vertices(), robot.vertices(), near, &towards)?;
    let mut obstacle_faces: FaceSet = 0;
    for (k, f) in obstacle.faces().iter().enumerate() {
        if f.normal.dot(&points.obstacle) >= f.offset - near {
            obstacle_faces |= 1 << k;
        }
    }
    // The robot's faces in its body frame: one dot each.
    let robot_point = robot.to_body(&points.robot);
    let mut robot_faces: FaceSet = 0;
    for (k, f) in robot.shape.faces().iter().enumerate() {
        if f.normal.dot(&robot_point) >= f.offset - near {
            robot_faces |= 1 << k;
        }
    }
    facets_of_faces_into(robot, obstacle, obstacle_faces, robot_faces, facets);
    let Projection {
        z,
        active,
        lambda,
        len,
    } = project_origin(facets)?;
    let critical = Critical {
        z,
        active,
        lambda,
        len,
        inside: false,
    };
    let at = witnessed(robot, obstacle, facets, &critical);
    let slack = WITNESS_EPS * scale;
    let inside = match at.outside {
        Some(outside) => outside <= slack,
        None => {
            let robot_point = robot.to_body(&at.witness_robot.coords);
            (obstacle.faces().iter())
                .all(|f| f.normal.dot(&at.witness_obstacle.coords) - f.offset <= slack)
                && (robot.shape.faces().iter())
                    .all(|f| f.normal.dot(&robot_point) - f.offset <= slack)
        }
    };
    inside.then(|| finish(robot, obstacle, &critical, &at, jacobian))
}

/// `z*`, the active facets and their multipliers (eq. 10 outside, eq. 12–13 inside).
pub(crate) struct Critical {
    pub z: Vector3<f64>,
    pub active: [usize; 3],
    pub lambda: [f64; 3],
    pub len: usize,
    pub inside: bool,
}

impl Critical {
    /// Inside: eq. (13), the projection on facet `k`, the one of least offset.
    pub(crate) fn depth(facets: &[Facet], k: usize) -> Self {
        let f = &facets[k];
        Self {
            z: f.a * f.b,
            active: [k, 0, 0],
            // z + λ a = 0 with z = b a.
            lambda: [-f.b, 0.0, 0.0],
            len: 1,
            inside: true,
        }
    }
}

/// Eq. (13) when the origin is inside every facet: the projection on the one of least
/// offset (the first of equals).
fn inside(facets: &[Facet]) -> Option<Critical> {
    let (least, b) = facets
        .iter()
        .enumerate()
        .map(|(k, f)| (k, f.b))
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .expect("a CO has facets");
    (b >= 0.0).then(|| Critical::depth(facets, least))
}

/// QP (10) on the facets, the origin outside them.
fn projection(facets: &[Facet]) -> Result<Critical, SdError> {
    let Projection {
        z,
        active,
        lambda,
        len,
    } = project_origin(facets).ok_or(SdError::Solver {
        problem: "QP (10)",
        status: "the active-set method stalled".to_owned(),
    })?;
    Ok(Critical {
        z,
        active,
        lambda,
        len,
        inside: false,
    })
}

/// The answer at the critical point `c` of `facets`.
fn answer(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    facets: &[Facet],
    c: &Critical,
    method: JacobianMethod,
) -> SignedDistance {
    let at = witnessed(robot, obstacle, facets, c);
    finish(robot, obstacle, c, &at, method)
}

/// The active facets with their corners those at the critical point (see
/// [`at_critical_point`]), whether others tied, and the witnesses.
struct Witnessed {
    active: [Facet; 3],
    tied: [bool; 3],
    witness_robot: Point3<f64>,
    witness_obstacle: Point3<f64>,
    /// How far outside its body the further witness is, when [`witnesses`] measured it.
    outside: Option<f64>,
}

fn witnessed(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    facets: &[Facet],
    c: &Critical,
) -> Witnessed {
    let mut active = [facets[c.active[0]]; 3];
    let mut tied = [false; 3];
    for ((slot, tie), &k) in active.iter_mut().zip(&mut tied).zip(&c.active[..c.len]) {
        (*slot, *tie) = at_critical_point(robot, obstacle, facets[k], &c.z);
    }
    let (witness_robot, witness_obstacle, outside) =
        witnesses(robot, obstacle, &active[..c.len], &c.z);
    Witnessed {
        active,
        tied,
        witness_robot,
        witness_obstacle,
        outside,
    }
}

/// The answer from the witnessed active facets: `sd`, the normal and the derivatives.
#[inline]
fn finish(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    c: &Critical,
    at: &Witnessed,
    method: JacobianMethod,
) -> SignedDistance {
    let active = &at.active[..c.len];
    let (witness_robot, witness_obstacle) = (at.witness_robot, at.witness_obstacle);
    let distance = c.z.norm();
    let normal = if c.inside || c.len == 1 || distance == 0.0 {
        active[0].a
    } else {
        -c.z / distance
    };
    let sd = if c.inside { -distance } else { distance };
    let derivative = |f: &Facet, tie: bool| {
        // A face facet whose corner ties with others turns with the point at `z*`.
        let through = match f.feature {
            Feature::ObstacleFace { .. } if tie => Some(witness_robot.coords),
            Feature::RobotFace { .. } if tie => Some(witness_obstacle.coords),
            _ => None,
        };
        match method {
            JacobianMethod::Analytic => facet_derivative_through(robot, obstacle, f, through),
            JacobianMethod::CentralDifference { step } => {
                numeric_derivative(robot, obstacle, f, through, step)
            }
        }
    };
    let first = derivative(&active[0], at.tied[0]);
    let dz = match c.len {
        1 => critical_point_jacobian(active, &[first], &c.lambda[..1], &c.z),
        2 => {
            let second = derivative(&active[1], at.tied[1]);
            critical_point_jacobian(active, &[first, second], &c.lambda[..2], &c.z)
        }
        _ => {
            let second = derivative(&active[1], at.tied[1]);
            let third = derivative(&active[2], at.tied[2]);
            critical_point_jacobian(active, &[first, second, third], &c.lambda[..3], &c.z)
        }
    };
    let grad = (-normal.transpose() * dz).transpose();
    let normal_dq = if c.inside || c.len == 1 || distance == 0.0 {
        first.0
    } else {
        -(Matrix3::identity() - normal * normal.transpose()) * dz / distance
    };
    let mut features = [active[0].feature; 3];
    for (slot, f) in features.iter_mut().zip(active) {
        *slot = f.feature;
    }
    SignedDistance {
        sd,
        z_star: c.z,
        active: ActiveSet {
            features,
            len: c.len,
        },
        normal,
        witness_robot,
        witness_obstacle,
        grad,
        dz_dq: dz,
        normal_dq,
    }
}

/// `facet` with its corner the one at `z*`, and whether other corners tie with it. A face
/// facet names the other body's corner
/// least along the face's normal; where several tie (a face or an edge of that body parallel
/// to the face), the facet is the same plane whichever is named, but its derivative under
/// rotation, and the witness, are those of the corner at the critical point: the one `c`
/// with `c + z*` (or `c − z*`) in the face's body. Taken as the tied corner that puts that
/// point least outside the body (they all lie in the face's plane).
fn at_critical_point(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    mut facet: Facet,
    z: &Vector3<f64>,
) -> (Facet, bool) {
    let scale = 1.0 + obstacle.radius() + robot.shape.radius() + robot.pose.position.norm();
    let tie = TIE_EPS * scale;
    let w = robot.vertices();
    let o = obstacle.vertices();
    let mut tied = false;
    let outside_obstacle = |p: Vector3<f64>| {
        (obstacle.faces().iter())
            .map(|f| f.normal.dot(&p) - f.offset)
            .fold(0.0, f64::max)
    };
    let outside_robot = |p: Vector3<f64>| {
        (0..robot.shape.faces().len())
            .map(|k| robot.normal(k).dot(&p) - robot.offset(k))
            .fold(0.0, f64::max)
    };
    match &mut facet.feature {
        Feature::ObstacleFace { face, robot_vertex } => {
            let n = obstacle.faces()[*face].normal;
            let named = *robot_vertex;
            let least = n.dot(&w[named].coords);
            let mut best = None;
            for (j, v) in w.iter().enumerate() {
                if j != named && n.dot(&v.coords) - least <= tie {
                    tied = true;
                    let (at_best, _) =
                        *best.get_or_insert_with(|| (outside_obstacle(w[named].coords + z), named));
                    let out = outside_obstacle(v.coords + z);
                    if out < at_best {
                        best = Some((out, j));
                    }
                }
            }
            if let Some((_, j)) = best {
                *robot_vertex = j;
            }
        }
        Feature::RobotFace {
            face,
            obstacle_vertex,
        } => {
            let m = robot.normal(*face);
            let named = *obstacle_vertex;
            let least = m.dot(&o[named].coords);
            let mut best = None;
            for (i, v) in o.iter().enumerate() {
                if i != named && m.dot(&v.coords) - least <= tie {
                    tied = true;
                    let (at_best, _) =
                        *best.get_or_insert_with(|| (outside_robot(o[named].coords - z), named));
                    let out = outside_robot(v.coords - z);
                    if out < at_best {
                        best = Some((out, i));
                    }
                }
            }
            if let Some((_, i)) = best {
                *obstacle_vertex = i;
            }
        }
        Feature::Edges { .. } => {}
    }
    (facet, tied)
}

/// `(r, r + z*)` for the point `r` of `R ∩ (O − z*)` nearest `guess`, by QP (10)'s method
/// on the two bodies' faces shifted to `guess` (`guess` itself if that fails: the set is
/// empty but for rounding).
fn common_point(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    z: &Vector3<f64>,
    guess: Point3<f64>,
) -> (Point3<f64>, Point3<f64>) {
    let any = Feature::ObstacleFace {
        face: 0,
        robot_vertex: 0,
    };
    let robot_faces = (0..robot.shape.faces().len()).map(|k| (robot.normal(k), robot.offset(k)));
    let obstacle_faces = (obstacle.faces().iter()).map(|f| (f.normal, f.offset - f.normal.dot(z)));
    let faces: Vec<Facet> = robot_faces
        .chain(obstacle_faces)
        .map(|(a, b)| Facet {
            a,
            b: b - a.dot(&guess.coords),
            feature: any,
        })
        .collect();
    let shift = project_origin(&faces).map_or(Vector3::zeros(), |p| p.z);
    let r = guess + shift;
    (r, r + z)
}

/// Candidate witnesses from the corners of one body or the other.
enum OnFace<A, B> {
    Obstacle(A),
    Robot(B),
}

/// Two corners tie along a face's normal within this fraction of the scene's size.
const TIE_EPS: f64 = 1e-12;

/// `∂z*/∂q` from the KKT system of the module's documentation, for `K` active facets.
fn critical_point_jacobian<const K: usize>(
    active: &[Facet],
    derivatives: &[FacetDerivative; K],
    lambda: &[f64],
    z: &Vector3<f64>,
) -> Matrix3x6<f64> {
    let a: [Vector3<f64>; K] = std::array::from_fn(|i| active[i].a);
    let lambda: [f64; K] = std::array::from_fn(|i| lambda[i]);
    let mut dz = Matrix3x6::zeros();
    // A Aᵀ, K × K, and its inverse (the active normals are independent: the active-set
    // method keeps them so, and inside there is one).
    let mut gram = [[0.0; 3]; 3];
    for i in 0..K {
        for j in 0..K {
            gram[i][j] = a[i].dot(&a[j]);
        }
    }
    let inverse = invert(&gram, K);
    for col in 0..6 {
        let mut da_lambda = Vector3::zeros();
        for i in 0..K {
            da_lambda += derivatives[i].0.column(col) * lambda[i];
        }
        // rhs_i = −a_i · (∂A)ᵀλ − (∂b_i − ∂a_i · z)
        let mut rhs = [0.0; K];
        for i in 0..K {
            let s = derivatives[i].1[col] - derivatives[i].0.column(col).dot(z);
            rhs[i] = -a[i].dot(&da_lambda) - s;
        }
        let mut column = -da_lambda;
        for i in 0..K {
            let mut dlambda = 0.0;
            for j in 0..K {
                dlambda += inverse[i][j] * rhs[j];
            }
            column -= a[i] * dlambda;
        }
        dz.set_column(col, &column);
    }
    dz
}

/// The inverse of the leading `k × k` block of a symmetric positive definite Gram matrix.
fn invert(g: &[[f64; 3]; 3], k: usize) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    match k {
        1 => out[0][0] = 1.0 / g[0][0],
        2 => {
            let det = g[0][0] * g[1][1] - g[0][1] * g[1][0];
            out[0][0] = g[1][1] / det;
            out[1][1] = g[0][0] / det;
            out[0][1] = -g[0][1] / det;
            out[1][0] = -g[1][0] / det;
        }
        _ => {
            let m = Matrix3::from_fn(|i, j| g[i][j]);
            let inv = m.try_inverse().unwrap_or_else(Matrix3::zeros);
            for (i, row) in out.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = inv[(i, j)];
                }
            }
        }
    }
    out
}

/// `(robot's point, obstacle's point)` with `obstacle − robot = z*`: from an active facet
/// that names a corner of one body, else from the closest points of an edge pair's lines.
/// Third, for a pair checked against both bodies' faces, how far outside its body the
/// further of the two is (the most of `a · x − b` over both bodies' faces).
fn witnesses(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    active: &[Facet],
    z: &Vector3<f64>,
) -> (Point3<f64>, Point3<f64>, Option<f64>) {
    let w = robot.vertices();
    let o = obstacle.vertices();
    let scale = 1.0 + obstacle.radius() + robot.shape.radius() + robot.pose.position.norm();
    let slack = TIE_EPS * 1e3 * scale;
    let outside = |(r, p): &(Point3<f64>, Point3<f64>)| {
        let of_obstacle = (obstacle.faces().iter())
            .map(|f| f.normal.dot(&p.coords) - f.offset)
            .fold(f64::NEG_INFINITY, f64::max);
        let r = robot.to_body(&r.coords);
        (robot.shape.faces().iter())
            .map(|f| f.normal.dot(&r) - f.offset)
            .fold(of_obstacle, f64::max)
    };
    let in_both = |pair: (Point3<f64>, Point3<f64>)| {
        let out = outside(&pair);
        (out <= slack).then_some((pair.0, pair.1, Some(out)))
    };
    // A face facet's corner, then, for two faces parallel (whose facet names one body's
    // corner, though the critical point may be at one of the other's), the other body's
    // corners on the face.
    let mut first = None;
    for f in active {
        let (corner, others) = match f.feature {
            Feature::ObstacleFace { face, robot_vertex } => {
                let n = obstacle.faces()[face].normal;
                let top = obstacle.faces()[face].offset;
                let on_face = (o.iter())
                    .filter(move |v| n.dot(&v.coords) >= top - slack)
                    .map(|v| (v - z, *v));
                (
                    (w[robot_vertex], w[robot_vertex] + z),
                    OnFace::Obstacle(on_face),
                )
            }
            Feature::RobotFace {
                face,
                obstacle_vertex,
            } => {
                let m = robot.normal(face);
                let top = robot.offset(face);
                let on_face = (w.iter())
                    .filter(move |v| m.dot(&v.coords) >= top - slack)
                    .map(|v| (*v, v + z));
                (
                    (o[obstacle_vertex] - z, o[obstacle_vertex]),
                    OnFace::Robot(on_face),
                )
            }
            Feature::Edges { .. } => continue,
        };
        if let Some(found) = in_both(corner) {
            return found;
        }
        first.get_or_insert(corner);
        let found = match others {
            OnFace::Obstacle(mut it) => it.find_map(in_both),
            OnFace::Robot(mut it) => it.find_map(in_both),
        };
        if let Some(found) = found {
            return found;
        }
    }
    if active
        .iter()
        .all(|f| !matches!(f.feature, Feature::Edges { .. }))
    {
        let first = first.expect("some facet is active");
        // Two faces parallel and overlapping, no corner of either in the other (they
        // cross): a point of their overlap, as the projection of the named corner on
        // `R ∩ (O − z*)`.
        let (r, p) = common_point(robot, obstacle, z, first.0);
        return (r, p, None);
    }
    let edges = active
        .iter()
        .find(|f| matches!(f.feature, Feature::Edges { .. }))
        .expect("an edge pair is active");
    let Feature::Edges {
        obstacle_edge,
        robot_edge,
        ..
    } = edges.feature
    else {
        unreachable!("`edges` was found as an edge pair");
    };
    let e = obstacle.edges()[obstacle_edge];
    let g = robot.shape.edges()[robot_edge];
    let u = o[e.end] - o[e.start];
    let v = w[g.end] - w[g.start];
    // z = (o_e + s u) − (w_g + t v): solve s u − t v = z − (o_e − w_g) in least squares.
    let d = z - (o[e.start] - w[g.start]);
    let (uu, uv, vv) = (u.dot(&u), u.dot(&v), v.dot(&v));
    let (du, dv) = (d.dot(&u), d.dot(&v));
    let det = uu * vv - uv * uv;
    let s = if det > 0.0 {
        (du * vv - dv * uv) / det
    } else {
        0.0
    };
    let point = o[e.start] + u * s;
    (point - z, point, None)
}

/// `(∂a/∂q, ∂b/∂q)` of one facet by central differences of its plane, the features held.
fn numeric_derivative(
    robot: &PlacedRobot<'_>,
    obstacle: &ConvexPolyhedron,
    facet: &Facet,
    through: Option<Vector3<f64>>,
    step: f64,
) -> FacetDerivative {
    // A face facet taken through a point: a robot point moves with the robot (held in its
    // body frame), an obstacle point stays.
    let base = robot.pose;
    let body = through.map(|r| base.rotation.inverse() * (r - base.position));
    let plane_at = |placed: &PlacedRobot<'_>| match (facet.feature, through, body) {
        (Feature::ObstacleFace { face, .. }, Some(_), Some(body)) => {
            let f = &obstacle.faces()[face];
            let r = placed.pose.position + placed.pose.rotation * body;
            (f.normal, f.offset - f.normal.dot(&r))
        }
        (Feature::RobotFace { face, .. }, Some(o), _) => {
            let m = placed.normal(face);
            (-m, placed.offset(face) - m.dot(&o))
        }
        _ => plane(placed, obstacle, facet.feature),
    };
    let mut da = Matrix3x6::zeros();
    let mut db = Vector6::zeros();
    for c in 0..6 {
        let mut delta = Vector6::zeros();
        delta[c] = step;
        let plus = PlacedRobot::new(robot.shape, base.perturbed(&delta));
        let minus = PlacedRobot::new(robot.shape, base.perturbed(&-delta));
        let (ap, bp) = plane_at(&plus);
        let (am, bm) = plane_at(&minus);
        da.set_column(c, &((ap - am) / (2.0 * step)));
        db[c] = (bp - bm) / (2.0 * step);
    }
    (da, db)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_pair(robot_at: [f64; 3], quaternion: [f64; 4]) -> SignedDistance {
        let robot = ConvexPolyhedron::cuboid(0.5, 0.5, 0.5).unwrap();
        let obstacle = ConvexPolyhedron::cuboid(1.0, 1.0, 1.0).unwrap();
        let pose = Pose::new(robot_at, quaternion).unwrap();
        signed_distance(&robot, &pose, &obstacle, &SdOptions::default()).unwrap()
    }

    #[test]
    fn boxes_face_to_face_edge_to_edge_and_corner_to_corner() {
        let face = box_pair([2.5, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert!((face.sd - 1.0).abs() < 1e-12);
        // Face to face, sd is not differentiable under rotation (either way round brings a
        // corner nearer): only the translation part is fixed.
        assert!((face.grad.fixed_rows::<3>(0) - Vector3::x()).amax() < 1e-12);
        let corner = box_pair([2.5, 2.5, 2.5], [1.0, 0.0, 0.0, 0.0]);
        assert!((corner.sd - 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(corner.active.len(), 3);
        let edge = box_pair([2.5, 2.5, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert!((edge.sd - 2f64.sqrt()).abs() < 1e-12);
        let inside = box_pair([1.25, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]);
        assert!((inside.sd + 0.25).abs() < 1e-12);
        assert!((inside.grad[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_gradient_matches_central_differences_of_sd() {
        let robot = ConvexPolyhedron::cuboid(0.5, 0.3, 0.2).unwrap();
        let obstacle = ConvexPolyhedron::new(&[
            [1.0, 0.1, -0.3],
            [2.2, 0.0, 0.1],
            [1.5, 1.1, 0.0],
            [1.6, 0.4, 1.2],
            [1.4, -0.6, 0.7],
        ])
        .unwrap();
        for (at, q) in [
            ([0.1, 0.2, -0.1], [0.9, 0.2, -0.3, 0.25]),
            ([0.6, 0.3, 0.3], [0.7, 0.1, 0.5, -0.2]),
            ([1.4, 0.3, 0.3], [0.3, 0.8, -0.1, 0.2]),
            ([-0.5, 0.8, 0.9], [0.5, 0.5, 0.5, 0.5]),
        ] {
            let pose = Pose::normalized(at, q);
            let sd = signed_distance(&robot, &pose, &obstacle, &SdOptions::default()).unwrap();
            let h = 1e-6;
            for c in 0..6 {
                let mut d = Vector6::zeros();
                d[c] = h;
                let f = |p: Pose| {
                    signed_distance(&robot, &p, &obstacle, &SdOptions::default())
                        .unwrap()
                        .sd
                };
                let fd = (f(pose.perturbed(&d)) - f(pose.perturbed(&-d))) / (2.0 * h);
                assert!(
                    (fd - sd.grad[c]).abs() < 1e-6,
                    "sd {} coordinate {c}: {} vs fd {fd}",
                    sd.sd,
                    sd.grad[c]
                );
            }
            assert!((sd.witness_obstacle - sd.witness_robot - sd.z_star).norm() < 1e-12);
        }
    }

    /// A seeded stream of uniforms in [0, 1) (splitmix64).
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }

        fn unit(&mut self) -> Vector3<f64> {
            loop {
                let v = Vector3::new(self.next(), self.next(), self.next()) * 2.0
                    - Vector3::repeat(1.0);
                let n = v.norm();
                if n > 0.1 && n <= 1.0 {
                    return v / n;
                }
            }
        }
    }

    /// A box of random extents, or `n` random corners on a sphere (all of them corners).
    fn random_shape(rng: &mut Rng, n: usize) -> ConvexPolyhedron {
        if n == 8 {
            let e = [(); 3].map(|_| 0.1 + 0.9 * rng.next());
            return ConvexPolyhedron::cuboid(e[0], e[1], e[2]).unwrap();
        }
        let r = 0.3 + rng.next();
        let points: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                let u = rng.unit() * r;
                [u.x, u.y, u.z]
            })
            .collect();
        ConvexPolyhedron::new(&points).unwrap()
    }

    /// The answer from the closest points' facets is the full construction's: the same
    /// active features, and `sd`, `z*` and every derivative to 1e-12 (both are exact
    /// projections on the same facets; the active-set method's path differs, and with it
    /// the rounding, near 1e-15 of the size). Boxes and random polyhedra of 4 to 20
    /// corners, 400 pairs at random poses, most apart, some overlapping.
    #[test]
    fn the_closest_points_facets_give_the_full_constructions_answer() {
        let mut rng = Rng(0x0c0f_fee5);
        let options = SdOptions::default();
        let (mut near, mut apart) = (0, 0);
        for case in 0..400 {
            let n = [8, 4, 6, 12, 20][case % 5];
            let robot = random_shape(&mut rng, n);
            let obstacle = random_shape(&mut rng, [8, 20, 5, 8, 10][case % 5]);
            let d = 3.0 * rng.next();
            let axis = rng.unit() * std::f64::consts::PI * rng.next();
            let pose =
                Pose::identity().perturbed(&Vector6::new(0.0, 0.0, 0.0, axis.x, axis.y, axis.z));
            let pose = Pose {
                position: rng.unit() * d,
                ..pose
            };
            let placed = PlacedRobot::new(&robot, pose);
            let mut buffer = Vec::new();
            let full = from_every_facet(&placed, &obstacle, &options, &mut buffer).unwrap();
            let fast = signed_distance(&robot, &pose, &obstacle, &options).unwrap();
            if full.sd > 0.0 {
                apart += 1;
                near += usize::from(
                    outside_near(&placed, &obstacle, options.jacobian, &mut buffer).is_some(),
                );
            }
            let mut features = fast.active.features().to_vec();
            let mut expected = full.active.features().to_vec();
            let key = |f: &Feature| format!("{f:?}");
            features.sort_by_key(key);
            expected.sort_by_key(key);
            assert_eq!(features, expected, "case {case}: sd {}", full.sd);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
            assert!(
                close(fast.sd, full.sd),
                "case {case}: {} vs {}",
                fast.sd,
                full.sd
            );
            for (x, y) in (fast.z_star.iter().chain(&fast.grad).chain(&fast.dz_dq))
                .chain(&fast.normal_dq)
                .zip(
                    (full.z_star.iter().chain(&full.grad).chain(&full.dz_dq))
                        .chain(&full.normal_dq),
                )
            {
                assert!(close(*x, *y), "case {case}: {x} vs {y}");
            }
        }
        // The closest points' facets answer nearly every pair that is apart.
        assert!(apart >= 200, "{apart} pairs apart");
        assert!(
            near * 100 >= apart * 95,
            "{near} of {apart} from the closest points"
        );
    }

    /// Inside, leaving out the edge pairs whose offset is bounded above the least face
    /// facet's (see [`least_facets_into`]) gives the full construction's answer exactly:
    /// the same least facet, so every number equal, not merely close. Boxes and random
    /// polyhedra of 4 to 20 corners, 400 overlapping pairs, some barely, at random poses.
    #[test]
    fn leaving_out_edge_pairs_that_cannot_be_least_keeps_the_depth() {
        let mut rng = Rng(0xdee9_0ff5);
        let options = SdOptions::default();
        let (mut inside_count, mut left_out) = (0, 0);
        for case in 0..400 {
            let robot = random_shape(&mut rng, [8, 4, 6, 12, 20][case % 5]);
            let obstacle = random_shape(&mut rng, [8, 20, 5, 8, 10][case % 5]);
            let axis = rng.unit() * std::f64::consts::PI * rng.next();
            let pose =
                Pose::identity().perturbed(&Vector6::new(0.0, 0.0, 0.0, axis.x, axis.y, axis.z));
            let pose = Pose {
                position: rng.unit() * (1.2 * rng.next()),
                ..pose
            };
            let placed = PlacedRobot::new(&robot, pose);
            let mut all = Vec::new();
            facets_into(&placed, &obstacle, &mut all);
            let full = match inside(&all) {
                Some(depth) => depth,
                None => projection(&all).unwrap(),
            };
            let full = answer(&placed, &obstacle, &all, &full, options.jacobian);
            let mut some = Vec::new();
            let pruned = from_every_facet(&placed, &obstacle, &options, &mut some).unwrap();
            assert_eq!(pruned, full, "case {case}");
            if full.sd < 0.0 {
                inside_count += 1;
                left_out += usize::from(some.len() < all.len());
            }
        }
        assert!(inside_count >= 300, "{inside_count} pairs overlapping");
        // The bound leaves some edge pairs out of nearly every overlapping pair.
        assert!(
            left_out * 100 >= inside_count * 90,
            "{left_out} of {inside_count} pruned"
        );
    }
}
