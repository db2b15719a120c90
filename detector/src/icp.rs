//! Iterative closest point registration with Open3D's `registration_icp` semantics.
//!
//! Point-to-point ICP (Besl & McKay 1992, doi:10.1109/34.121791) fits each increment in closed form with
//! Umeyama's method (1991, doi:10.1109/34.88573, eqs. (38)–(42), without scaling). Point-to-plane ICP (Chen &
//! Medioni 1992, doi:10.1016/0262-8856(92)90066-C) solves the small-angle linearisation of Low (2004, TR04-004,
//! eq. (8)) as 6×6 normal equations, optionally re-weighted by a robust kernel (IRLS).

use glam::Vec3;
use nalgebra::{Cholesky, Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};
use rayon::prelude::*;

use crate::error::DetectorError;
use crate::spatial::{morton_order, PointIndex};

const OP: &str = "registration_icp";

/// Source points per parallel work item. Partial sums are combined in chunk order, so the result does not
/// depend on the number of threads.
const CHUNK: usize = 1024;

/// A robust loss for point-to-plane residuals (Open3D's `robust_kernel`); the weight of a residual `r` (metres)
/// in iteratively re-weighted least squares.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum RobustKernel {
    /// Plain least squares: weight 1.
    #[default]
    None,
    /// Huber loss: weight `k / max(|r|, k)`.
    Huber {
        /// Threshold in metres between the quadratic and the linear part.
        k_m: f32,
    },
    /// Tukey's biweight: weight `(1 − (r/k)²)²` for `|r| ≤ k`, 0 beyond.
    Tukey {
        /// Residual in metres beyond which a correspondence is ignored.
        k_m: f32,
    },
}

impl RobustKernel {
    fn weight(self, r: f64) -> f64 {
        match self {
            Self::None => 1.0,
            Self::Huber { k_m } => {
                let k = f64::from(k_m);
                k / r.abs().max(k)
            }
            Self::Tukey { k_m } => {
                let k = f64::from(k_m);
                if r.abs() > k {
                    0.0
                } else {
                    let e = 1.0 - (r / k) * (r / k);
                    e * e
                }
            }
        }
    }

    fn validate(self) -> Result<(), DetectorError> {
        match self {
            Self::None => Ok(()),
            Self::Huber { k_m } | Self::Tukey { k_m } if k_m > 0.0 && k_m.is_finite() => Ok(()),
            Self::Huber { k_m } | Self::Tukey { k_m } => Err(DetectorError::InvalidParameter {
                name: "kernel.k_m",
                value: k_m.to_string(),
                reason: "must be positive and finite",
            }),
        }
    }
}

/// What each ICP increment minimises.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum IcpMethod {
    /// Sum of squared point distances (Open3D's `TransformationEstimationPointToPoint(with_scaling=False)`).
    #[default]
    PointToPoint,
    /// Sum of squared distances to the target's tangent planes (Open3D's
    /// `TransformationEstimationPointToPlane`); needs target normals.
    PointToPlane {
        /// Robust re-weighting of the plane residuals.
        kernel: RobustKernel,
    },
}

/// Parameters of [`registration_icp`], with Open3D's `ICPConvergenceCriteria` semantics.
///
/// After each iteration, ICP stops early when `|Δfitness| < relative_fitness` **and** `|Δinlier_rmse| <
/// relative_rmse` (Open3D calls these "relative" but compares absolute changes; RMSE in metres). Set both to 0
/// to run exactly `max_iterations` iterations, as the Open3D bench does.
///
/// ```
/// use detector::icp::IcpConfig;
/// let bench = IcpConfig { relative_fitness: 0.0, relative_rmse: 0.0, ..IcpConfig::default() };
/// assert_eq!(bench.max_iterations, 30);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpConfig {
    /// Source points farther than this (metres) from their nearest target point have no correspondence.
    pub max_correspondence_distance_m: f32,
    /// Most iterations (transform updates).
    pub max_iterations: usize,
    /// Early stop threshold on the change of fitness.
    pub relative_fitness: f64,
    /// Early stop threshold on the change of inlier RMSE (metres).
    pub relative_rmse: f64,
    /// Point-to-point or point-to-plane.
    pub method: IcpMethod,
}

impl Default for IcpConfig {
    /// 0.02 m, 30 iterations, 1e-6 / 1e-6 (Open3D's defaults), point-to-point.
    fn default() -> Self {
        Self {
            max_correspondence_distance_m: 0.02,
            max_iterations: 30,
            relative_fitness: 1e-6,
            relative_rmse: 1e-6,
            method: IcpMethod::PointToPoint,
        }
    }
}

/// The outcome of [`registration_icp`].
#[derive(Clone, Debug, PartialEq)]
pub struct IcpResult {
    /// Maps source-frame points into the target frame.
    pub target_from_source: Isometry3<f64>,
    /// Source points with a correspondence (nearest target point closer than the maximum distance) divided
    /// by all source points, evaluated at `target_from_source`.
    pub fitness: f64,
    /// Root mean square distance (metres) over those correspondences; 0 when there are none.
    pub inlier_rmse: f64,
    /// Transform updates made (≤ `max_iterations`).
    pub iterations: usize,
}

/// Registers `source` onto `target` by ICP, starting from `init_target_from_source` (Open3D's
/// `registration_icp`).
///
/// `source`: (n,) points in the source frame; `target`: (m,) points in the target frame; `target_normals`: (m,)
/// normals of `target`, required by [`IcpMethod::PointToPlane`] (see
/// [`estimate_normals`](crate::normals::estimate_normals)), ignored otherwise. Metres throughout.
///
/// Like Open3D, every iteration matches each transformed source point to its nearest target point (kept when
/// closer than `max_correspondence_distance_m`), computes an increment from those pairs, and composes it on
/// the left; the returned fitness and RMSE are those of the correspondences at the returned transform. An
/// iteration without correspondences changes nothing (so a fitness of 0 in the result means "no overlap").
/// Fewer than 3 point-to-point correspondences give a translation-only increment; a singular point-to-plane
/// system gives none. The target's kd-tree is built once; the searches run in parallel with rayon and the
/// result is bitwise independent of the thread count.
///
/// Errors on empty or non-finite inputs, mismatched normals, missing normals for point-to-plane, a
/// non-positive distance, negative stop thresholds, a non-positive kernel threshold or a non-finite
/// initial transform.
pub fn registration_icp(
    source: &[Vec3],
    target: &[Vec3],
    target_normals: Option<&[Vec3]>,
    init_target_from_source: &Isometry3<f64>,
    config: &IcpConfig,
) -> Result<IcpResult, DetectorError> {
    let d = config.max_correspondence_distance_m;
    if !(d > 0.0 && d.is_finite()) {
        return Err(DetectorError::InvalidParameter {
            name: "max_correspondence_distance_m",
            value: d.to_string(),
            reason: "must be positive and finite",
        });
    }
    for (name, value) in [("relative_fitness", config.relative_fitness), ("relative_rmse", config.relative_rmse)] {
        if value.is_nan() || value < 0.0 {
            return Err(DetectorError::InvalidParameter {
                name,
                value: value.to_string(),
                reason: "must be non-negative",
            });
        }
    }
    if let IcpMethod::PointToPlane { kernel } = config.method {
        kernel.validate()?;
        if target_normals.is_none() {
            return Err(missing_normals());
        }
    }
    let init = init_target_from_source;
    if !(init.translation.vector.iter().all(|v| v.is_finite()) && init.rotation.coords.iter().all(|v| v.is_finite())) {
        return Err(DetectorError::NonFiniteTransform { name: "init_target_from_source" });
    }
    for (input, points) in [("source", source), ("target", target)] {
        if points.is_empty() {
            return Err(DetectorError::EmptyCloud { operation: OP, input });
        }
        check_finite(input, points)?;
    }
    if let Some(normals) = target_normals {
        if normals.len() != target.len() {
            return Err(DetectorError::InvalidParameter {
                name: "target_normals",
                value: format!("{} normals for {} target points", normals.len(), target.len()),
                reason: "needs one normal per target point",
            });
        }
        check_finite("target_normals", normals)?;
    }
    let Some(tree) = PointIndex::new(target) else {
        return Err(DetectorError::CloudTooLarge {
            operation: OP,
            reason: format!("{} target points do not fit the kd-tree", target.len()),
        });
    };
    // Sums run in this order, fixed by the input: deterministic, and bitwise independent of the threads.
    let ordered = spatially_ordered(source);
    let search = Search { source: &ordered, target, tree: &tree, max_sq_distance: decimal_f64(d).powi(2) };
    Ok(match config.method {
        IcpMethod::PointToPoint => {
            // Sums are taken relative to the target's centroid, so that far-from-origin clouds keep precision.
            let sum: Vector3<f64> = target.iter().map(|&p| to_f64(p)).sum();
            let reference = sum / target.len() as f64;
            iterate(&search, &PointToPoint { reference }, init, config)
        }
        IcpMethod::PointToPlane { kernel } => {
            let Some(normals) = target_normals else {
                return Err(missing_normals());
            };
            iterate(&search, &PointToPlane { normals, kernel }, init, config)
        }
    })
}

/// The points sorted along a Morton curve ([`morton_order`]), so that consecutive nearest-neighbour
/// queries walk the same part of the kd-tree, which is faster than the input's (random) order.
fn spatially_ordered(points: &[Vec3]) -> Vec<Vec3> {
    morton_order(points).iter().map(|&i| points[i]).collect()
}

fn missing_normals() -> DetectorError {
    DetectorError::InvalidParameter {
        name: "target_normals",
        value: "None".to_owned(),
        reason: "point-to-plane ICP needs target normals (see estimate_normals)",
    }
}

fn check_finite(input: &'static str, points: &[Vec3]) -> Result<(), DetectorError> {
    match points.iter().position(|p| !p.is_finite()) {
        Some(index) => Err(DetectorError::NonFiniteInput { operation: OP, input, index }),
        None => Ok(()),
    }
}

#[inline(always)]
fn to_f64(p: Vec3) -> Vector3<f64> {
    Vector3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z))
}

/// The f64 nearest to the shortest decimal that names `x` (0.02f32 → 0.02f64), so that a distance written
/// as 0.02 gates correspondences exactly as Open3D's double 0.02 does.
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(f64::from(x))
}

/// What the correspondence search needs, fixed for the whole registration.
struct Search<'a> {
    source: &'a [Vec3],
    target: &'a [Vec3],
    tree: &'a PointIndex,
    max_sq_distance: f64,
}

/// Correspondence statistics of one chunk (or, merged, of all chunks) and the method's sums.
#[derive(Clone, Copy)]
struct Partial<S> {
    inliers: usize,
    sq_distance: f64,
    sums: S,
}

impl<S: Copy> Partial<S> {
    fn fitness(&self, n_source: usize) -> f64 {
        self.inliers as f64 / n_source as f64
    }

    fn inlier_rmse(&self) -> f64 {
        if self.inliers == 0 {
            0.0
        } else {
            (self.sq_distance / self.inliers as f64).sqrt()
        }
    }
}

/// One ICP variant: what it sums over the correspondences and how it turns the sums into an increment.
trait Estimation: Sync {
    type Sums: Copy + Send + Sync;
    fn zero(&self) -> Self::Sums;
    /// Adds the correspondence of transformed source point `p` with target point `q` (index `j`).
    fn add(&self, sums: &mut Self::Sums, p: Vector3<f64>, q: Vector3<f64>, j: usize);
    fn merge(&self, into: &mut Self::Sums, other: &Self::Sums);
    /// The increment `target_from_target'` that moves the transformed source onto the target.
    fn update(&self, total: &Partial<Self::Sums>) -> Isometry3<f64>;
}

fn iterate<E: Estimation>(search: &Search<'_>, estimation: &E, init: &Isometry3<f64>, config: &IcpConfig) -> IcpResult {
    let n = search.source.len();
    let empty = Partial { inliers: 0, sq_distance: 0.0, sums: estimation.zero() };
    let mut partials = vec![empty; n.div_ceil(CHUNK)];
    let mut target_from_source = *init;
    let mut current = correspond(search, estimation, &target_from_source, &mut partials);
    let mut iterations = 0;
    while iterations < config.max_iterations {
        let update = estimation.update(&current);
        target_from_source = update * target_from_source;
        // Keep the quaternion unit over many compositions.
        target_from_source.rotation = UnitQuaternion::new_normalize(target_from_source.rotation.into_inner());
        let previous = current;
        current = correspond(search, estimation, &target_from_source, &mut partials);
        iterations += 1;
        if (previous.fitness(n) - current.fitness(n)).abs() < config.relative_fitness
            && (previous.inlier_rmse() - current.inlier_rmse()).abs() < config.relative_rmse
        {
            break;
        }
    }
    IcpResult { target_from_source, fitness: current.fitness(n), inlier_rmse: current.inlier_rmse(), iterations }
}

/// Matches every source point, moved by `target_from_source`, to its nearest target point and sums the
/// correspondences; `partials` is per-chunk scratch (one slot per [`CHUNK`] source points).
fn correspond<E: Estimation>(
    search: &Search<'_>,
    estimation: &E,
    target_from_source: &Isometry3<f64>,
    partials: &mut [Partial<E::Sums>],
) -> Partial<E::Sums> {
    let rotation: Matrix3<f64> = target_from_source.rotation.to_rotation_matrix().into_inner();
    let translation = target_from_source.translation.vector;
    let Search { source, target, tree, max_sq_distance } = *search;
    source.par_chunks(CHUNK).zip(partials.par_iter_mut()).for_each(|(chunk, slot)| {
        let mut acc = Partial { inliers: 0, sq_distance: 0.0, sums: estimation.zero() };
        for &s in chunk {
            let p = rotation * to_f64(s) + translation;
            let (j, _) = tree.nearest_one(Vec3::new(p.x as f32, p.y as f32, p.z as f32));
            let q = to_f64(target[j]);
            let sq = (p - q).norm_squared();
            // Strict, as Open3D's hybrid search.
            if sq < max_sq_distance {
                acc.inliers += 1;
                acc.sq_distance += sq;
                estimation.add(&mut acc.sums, p, q, j);
            }
        }
        *slot = acc;
    });
    let mut total = Partial { inliers: 0, sq_distance: 0.0, sums: estimation.zero() };
    for part in partials.iter() {
        total.inliers += part.inliers;
        total.sq_distance += part.sq_distance;
        estimation.merge(&mut total.sums, &part.sums);
    }
    total
}

/// Umeyama's closed-form rigid fit; sums are of points relative to `reference`.
struct PointToPoint {
    reference: Vector3<f64>,
}

#[derive(Clone, Copy)]
struct PointSums {
    p: Vector3<f64>,
    q: Vector3<f64>,
    /// Σ q pᵀ.
    qp: Matrix3<f64>,
}

impl Estimation for PointToPoint {
    type Sums = PointSums;

    fn zero(&self) -> PointSums {
        PointSums { p: Vector3::zeros(), q: Vector3::zeros(), qp: Matrix3::zeros() }
    }

    #[inline(always)]
    fn add(&self, sums: &mut PointSums, p: Vector3<f64>, q: Vector3<f64>, _j: usize) {
        let p = p - self.reference;
        let q = q - self.reference;
        sums.p += p;
        sums.q += q;
        sums.qp += q * p.transpose();
    }

    fn merge(&self, into: &mut PointSums, other: &PointSums) {
        into.p += other.p;
        into.q += other.q;
        into.qp += other.qp;
    }

    fn update(&self, total: &Partial<PointSums>) -> Isometry3<f64> {
        if total.inliers == 0 {
            return Isometry3::identity();
        }
        let n = total.inliers as f64;
        let mean_p = total.sums.p / n;
        let mean_q = total.sums.q / n;
        let shift = Isometry3::translation(mean_q.x - mean_p.x, mean_q.y - mean_p.y, mean_q.z - mean_p.z);
        if total.inliers < 3 {
            return shift;
        }
        // Cross-covariance, Umeyama eq. (38).
        let sigma = total.sums.qp / n - mean_q * mean_p.transpose();
        let svd = sigma.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return shift;
        };
        // Eq. (39)–(40): flip the axis of the smallest singular value when the best orthogonal fit is a reflection.
        let mut s = Vector3::new(1.0, 1.0, 1.0);
        if u.determinant() * v_t.determinant() < 0.0 {
            s[svd.singular_values.imin()] = -1.0;
        }
        let r = u * Matrix3::from_diagonal(&s) * v_t;
        // Eq. (41), back in absolute coordinates.
        let t = (mean_q + self.reference) - r * (mean_p + self.reference);
        Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        )
    }
}

/// Gauss–Newton on the point-to-plane residual `r = (p − q)·n`, Jacobian `[p × n, n]` (Low 2004, eq. (8)).
struct PointToPlane<'a> {
    normals: &'a [Vec3],
    kernel: RobustKernel,
}

#[derive(Clone, Copy)]
struct PlaneSums {
    /// Σ w J Jᵀ.
    jtj: Matrix6<f64>,
    /// Σ w J r.
    jtr: Vector6<f64>,
}

impl Estimation for PointToPlane<'_> {
    type Sums = PlaneSums;

    fn zero(&self) -> PlaneSums {
        PlaneSums { jtj: Matrix6::zeros(), jtr: Vector6::zeros() }
    }

    #[inline(always)]
    fn add(&self, sums: &mut PlaneSums, p: Vector3<f64>, q: Vector3<f64>, j: usize) {
        let n = to_f64(self.normals[j]);
        let r = (p - q).dot(&n);
        let c = p.cross(&n);
        let jac = Vector6::new(c.x, c.y, c.z, n.x, n.y, n.z);
        let w = self.kernel.weight(r);
        let wj = jac * w;
        sums.jtj += wj * jac.transpose();
        sums.jtr += wj * r;
    }

    fn merge(&self, into: &mut PlaneSums, other: &PlaneSums) {
        into.jtj += other.jtj;
        into.jtr += other.jtr;
    }

    fn update(&self, total: &Partial<PlaneSums>) -> Isometry3<f64> {
        if total.inliers == 0 {
            return Isometry3::identity();
        }
        let Some(x) = Cholesky::new(total.sums.jtj).map(|c| c.solve(&(-total.sums.jtr))) else {
            return Isometry3::identity();
        };
        if !x.iter().all(|v| v.is_finite()) {
            return Isometry3::identity();
        }
        // Open3D's TransformVector6dToMatrix4d: R = Rz(γ) Ry(β) Rx(α).
        let rotation = Rotation3::from_euler_angles(x[0], x[1], x[2]);
        Isometry3::from_parts(Translation3::new(x[3], x[4], x[5]), UnitQuaternion::from_rotation_matrix(&rotation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::normals::{estimate_normals, NormalSearch};

    /// SplitMix64: a tiny deterministic generator for test clouds.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f32 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        }
        fn unit(&mut self) -> Vec3 {
            loop {
                let d = Vec3::new(self.uniform(), self.uniform(), self.uniform()) * 2.0 - 1.0;
                if d.length_squared() <= 1.0 {
                    if let Some(d) = d.try_normalize() {
                        return d;
                    }
                }
            }
        }
    }

    /// Three tilted planar patches and a dozen spheres around (0, 0, 1) m: well constrained in all six dofs.
    /// `seed` picks the sphere layout; `sample` the points drawn on it.
    fn scene(seed: u64, sample: u64, n: usize) -> Vec<Vec3> {
        let mut rng = Rng(seed);
        let centre = Vec3::new(0.0, 0.0, 1.0);
        let planes = [
            Vec3::new(0.1, 0.2, 1.0).normalize(),
            Vec3::new(1.0, -0.2, 0.3).normalize(),
            Vec3::new(-0.3, 1.0, 0.2).normalize(),
        ];
        let spheres: Vec<(Vec3, f32)> = (0..12)
            .map(|_| {
                let c = centre + (Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) - 0.5) * 0.3;
                (c, 0.015 + 0.01 * rng.uniform())
            })
            .collect();
        let mut rng = Rng(sample.wrapping_mul(0x5851_F42D_4C95_7F2D) ^ seed);
        (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    let nrm = planes[(i / 2) % 3];
                    let u = nrm.any_orthonormal_vector();
                    let v = nrm.cross(u);
                    centre - 0.12 * nrm + (rng.uniform() - 0.5) * 0.25 * u + (rng.uniform() - 0.5) * 0.25 * v
                } else {
                    let (c, r) = spheres[(i / 2) % spheres.len()];
                    c + r * rng.unit()
                }
            })
            .collect()
    }

    fn transform(a_from_b: &Isometry3<f64>, points: &[Vec3]) -> Vec<Vec3> {
        points
            .iter()
            .map(|&p| {
                let q = a_from_b * nalgebra::Point3::from(to_f64(p));
                Vec3::new(q.x as f32, q.y as f32, q.z as f32)
            })
            .collect()
    }

    /// Translation (m) and rotation (degrees) between two transforms.
    fn errors(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
        ((a.translation.vector - b.translation.vector).norm(), a.rotation.angle_to(&b.rotation).to_degrees())
    }

    fn true_target_from_source() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.004, -0.003, 0.005),
            UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(Vector3::new(1.0, -2.0, 0.5)),
                2f64.to_radians(),
            ),
        )
    }

    #[test]
    fn recovers_a_small_rigid_transform_both_methods() {
        let source = scene(7, 0, 6000);
        let truth = true_target_from_source();
        let target = transform(&truth, &source);
        let normals = estimate_normals(&target, NormalSearch::Knn(12)).expect("normals");
        for method in [IcpMethod::PointToPoint, IcpMethod::PointToPlane { kernel: RobustKernel::None }] {
            let config =
                IcpConfig { max_correspondence_distance_m: 0.05, max_iterations: 100, method, ..IcpConfig::default() };
            let result =
                registration_icp(&source, &target, Some(&normals), &Isometry3::identity(), &config).expect("icp");
            let (dt, dr) = errors(&result.target_from_source, &truth);
            eprintln!(
                "{method:?}: {} iterations, fitness {:.4}, rmse {:.2e} m, error {dt:.2e} m {dr:.2e} deg",
                result.iterations, result.fitness, result.inlier_rmse
            );
            assert!(dt < 1e-4 && dr < 1e-3, "{method:?}: {dt} m, {dr} deg");
            assert!(result.fitness > 0.99);
            assert!(result.iterations <= 100);
        }
    }

    #[test]
    fn huber_point_to_plane_tolerates_ten_percent_outliers() {
        let clean = scene(11, 0, 6000);
        let truth = true_target_from_source();
        let target = transform(&truth, &scene(11, 1, 6000));
        let normals = estimate_normals(&target, NormalSearch::Knn(12)).expect("normals");
        // 10 % of the source replaced by clutter within 1.5 cm of the surface, all on one side (+z): it
        // finds correspondences and, unweighted, pulls the fit.
        let mut rng = Rng(13);
        let source: Vec<Vec3> = clean
            .iter()
            .enumerate()
            .map(|(i, &p)| if i % 10 == 0 { p + Vec3::new(0.0, 0.0, 0.005 + 0.01 * rng.uniform()) } else { p })
            .collect();
        let run = |kernel| {
            let config = IcpConfig {
                max_correspondence_distance_m: 0.03,
                max_iterations: 60,
                method: IcpMethod::PointToPlane { kernel },
                ..IcpConfig::default()
            };
            let result =
                registration_icp(&source, &target, Some(&normals), &Isometry3::identity(), &config).expect("icp");
            let e = errors(&result.target_from_source, &truth);
            eprintln!("{kernel:?}: {} iterations, error {:.2e} m {:.2e} deg", result.iterations, e.0, e.1);
            e
        };
        let (dt_plain, _) = run(RobustKernel::None);
        let (dt, dr) = run(RobustKernel::Huber { k_m: 0.001 });
        assert!(dt < 3e-4 && dr < 0.03, "Huber: {dt} m, {dr} deg");
        assert!(dt < 0.2 * dt_plain, "Huber {dt} m vs plain {dt_plain} m");
        // Tukey ignores residuals beyond k, so k must exceed the initial misalignment (here ~8 mm).
        let (dt, dr) = run(RobustKernel::Tukey { k_m: 0.01 });
        assert!(dt < 5e-4 && dr < 0.05, "Tukey: {dt} m, {dr} deg");
        assert!(dt < 0.5 * dt_plain, "Tukey {dt} m vs plain {dt_plain} m");
    }

    #[test]
    fn deterministic_across_thread_counts() {
        let source = scene(21, 0, 5000);
        let target = transform(&true_target_from_source(), &scene(21, 1, 5000));
        let config = IcpConfig {
            max_correspondence_distance_m: 0.03,
            relative_fitness: 0.0,
            relative_rmse: 0.0,
            ..IcpConfig::default()
        };
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool")
                .install(|| registration_icp(&source, &target, None, &Isometry3::identity(), &config))
                .expect("icp")
        };
        let one = run(1);
        assert_eq!(one.iterations, 30);
        assert_eq!(one, run(3));
        assert_eq!(one, run(1));
    }

    #[test]
    fn spatial_order_is_a_permutation() {
        let pts = scene(51, 0, 3000);
        let mut a: Vec<[u32; 3]> = pts.iter().map(|p| p.to_array().map(f32::to_bits)).collect();
        let mut b: Vec<[u32; 3]> = spatially_ordered(&pts).iter().map(|p| p.to_array().map(f32::to_bits)).collect();
        a.sort_unstable();
        b.sort_unstable();
        assert_eq!(a, b);
        assert_eq!(spatially_ordered(&[Vec3::ONE; 3]), vec![Vec3::ONE; 3]);
    }

    #[test]
    fn zero_iterations_evaluate_the_initial_guess() {
        let source = scene(31, 0, 2000);
        let config = IcpConfig { max_iterations: 0, ..IcpConfig::default() };
        let r = registration_icp(&source, &source, None, &Isometry3::identity(), &config).expect("icp");
        assert_eq!(r.iterations, 0);
        assert_eq!(r.fitness, 1.0);
        assert_eq!(r.inlier_rmse, 0.0);
        assert_eq!(r.target_from_source, Isometry3::identity());
        // Far apart: no correspondence, fitness 0, transform unchanged, no error.
        let far = Isometry3::translation(10.0, 0.0, 0.0);
        let r = registration_icp(&source, &source, None, &far, &IcpConfig::default()).expect("icp");
        assert_eq!((r.fitness, r.inlier_rmse), (0.0, 0.0));
        assert_eq!(r.target_from_source, far);
    }

    #[test]
    fn bad_input_is_an_error() {
        let pts = scene(41, 0, 100);
        let id = Isometry3::identity();
        let ok = IcpConfig::default();
        let icp = |s: &[Vec3], t: &[Vec3], n: Option<&[Vec3]>, init: &Isometry3<f64>, c: &IcpConfig| {
            registration_icp(s, t, n, init, c)
        };
        assert!(matches!(icp(&[], &pts, None, &id, &ok), Err(DetectorError::EmptyCloud { input: "source", .. })));
        assert!(matches!(icp(&pts, &[], None, &id, &ok), Err(DetectorError::EmptyCloud { input: "target", .. })));
        let mut nan = pts.clone();
        nan[5].y = f32::NAN;
        assert!(matches!(
            icp(&pts, &nan, None, &id, &ok),
            Err(DetectorError::NonFiniteInput { input: "target", index: 5, .. })
        ));
        assert!(matches!(
            icp(&nan, &pts, None, &id, &ok),
            Err(DetectorError::NonFiniteInput { input: "source", index: 5, .. })
        ));
        for d in [0.0, -0.01, f32::NAN, f32::INFINITY] {
            let c = IcpConfig { max_correspondence_distance_m: d, ..ok };
            assert!(icp(&pts, &pts, None, &id, &c).is_err());
        }
        let c = IcpConfig { relative_rmse: f64::NAN, ..ok };
        assert!(icp(&pts, &pts, None, &id, &c).is_err());
        let plane = IcpConfig { method: IcpMethod::PointToPlane { kernel: RobustKernel::None }, ..ok };
        assert!(matches!(
            icp(&pts, &pts, None, &id, &plane),
            Err(DetectorError::InvalidParameter { name: "target_normals", .. })
        ));
        assert!(icp(&pts, &pts, Some(&pts[..10]), &id, &plane).is_err());
        let mut bad_normals = vec![Vec3::Z; pts.len()];
        bad_normals[3] = Vec3::INFINITY;
        assert!(matches!(
            icp(&pts, &pts, Some(&bad_normals), &id, &plane),
            Err(DetectorError::NonFiniteInput { input: "target_normals", index: 3, .. })
        ));
        let huber = IcpConfig { method: IcpMethod::PointToPlane { kernel: RobustKernel::Huber { k_m: 0.0 } }, ..ok };
        assert!(icp(&pts, &pts, Some(&vec![Vec3::Z; pts.len()]), &id, &huber).is_err());
        let mut bad_init = id;
        bad_init.translation.vector.x = f64::NAN;
        assert!(matches!(icp(&pts, &pts, None, &bad_init, &ok), Err(DetectorError::NonFiniteTransform { .. })));
    }

    // ---------------------------------------------------------------------------------------------------
    // The Open3D reference (the benchmark data, `crate::bench_data_file`): point-to-point, 50k vs 50k, exactly 30 iterations.

    /// The positions of a bench PLY, or `None` where the file is absent (one that is there must read).
    fn read_bench_positions(path: &std::path::Path) -> Option<Vec<Vec3>> {
        path.exists().then(|| crate::read_ply(path).unwrap_or_else(|e| panic!("{e}")).positions)
    }

    fn pose_from_json(m: &serde_json::Value) -> Isometry3<f64> {
        let rows = <[[f64; 4]; 4] as serde::Deserialize>::deserialize(m).expect("a 4×4 matrix");
        interchange::isometry_from_rows(
            &rows,
            interchange::frames::ROTATION_TOLERANCE,
            interchange::RotationFit::AsWritten,
        )
        .expect("a rigid transform")
    }

    struct Bench {
        source: Vec<Vec3>,
        target: Vec<Vec3>,
        expected_target_from_source: Isometry3<f64>,
        manifest: serde_json::Value,
    }

    /// The bench ICP pair, or `None` where the bench data is absent ([`crate::bench_data_file`]); a file that is
    /// there but unreadable fails the test.
    fn load_bench() -> Option<Bench> {
        let manifest_path = crate::bench_data_file("manifest.json")?;
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&manifest_path).expect("manifest.json"))
                .expect("manifest.json is JSON");
        let icp = &manifest["icp"];
        let pair = |key: &str| {
            let name = icp[key].as_str().expect("manifest names the ICP pair");
            let path = crate::bench_data_file(name)?;
            Some(read_bench_positions(&path).unwrap_or_else(|| panic!("{name} reads")))
        };
        let (source, target) = (pair("source")?, pair("target")?);
        // The source was moved by T_offset, so target_from_source is its inverse.
        let offset = pose_from_json(&icp["T_offset"]);
        let expected = offset.inverse();
        let (dt, dr) = errors(&expected, &pose_from_json(&icp["T_expected_source_to_target"]));
        assert!(dt < 1e-12 && dr < 1e-9, "manifest inconsistent: {dt} {dr}");
        Some(Bench { source, target, expected_target_from_source: expected, manifest })
    }

    fn bench_config(manifest: &serde_json::Value) -> IcpConfig {
        IcpConfig {
            max_correspondence_distance_m: manifest["icp"]["max_correspondence_distance"].as_f64().expect("distance")
                as f32,
            max_iterations: manifest["icp"]["max_iteration"].as_u64().expect("iterations") as usize,
            // As bench_open3d.py: relative criteria 0, so exactly max_iterations iterations.
            relative_fitness: 0.0,
            relative_rmse: 0.0,
            method: IcpMethod::PointToPoint,
        }
    }

    /// Open3D's own 30-iteration transform, when its results file sits beside the data folder (the bench's
    /// layout; an extra check, so its absence is no skip).
    fn open3d_transform() -> Option<Isometry3<f64>> {
        let manifest = crate::bench_data_file("manifest.json")?;
        let results = manifest.parent()?.join("../open3d_results_1thread.json");
        let text = std::fs::read_to_string(results).ok()?;
        let json: serde_json::Value = serde_json::from_str(&text).ok()?;
        let row = json["results"].as_array()?.iter().find(|r| r["name"] == "icp_point_to_point_50k_30iter")?;
        Some(pose_from_json(&row["transformation"]))
    }

    #[test]
    fn matches_open3d_icp_on_the_bench_pair() {
        let Some(bench) = load_bench() else {
            return;
        };
        assert_eq!((bench.source.len(), bench.target.len()), (50_000, 50_000));
        let config = bench_config(&bench.manifest);
        assert_eq!((config.max_correspondence_distance_m, config.max_iterations), (0.02, 30));
        let result =
            registration_icp(&bench.source, &bench.target, None, &Isometry3::identity(), &config).expect("icp");
        let (dt, dr) = errors(&result.target_from_source, &bench.expected_target_from_source);
        eprintln!(
            "bench ICP: {} iterations, error {:.4} mm {:.5} deg, fitness {:.4} (Open3D 0.9838), \
             rmse {:.4} mm (Open3D 4.035 mm)",
            result.iterations,
            dt * 1e3,
            dr,
            result.fitness,
            result.inlier_rmse * 1e3
        );
        if let Some(o3d) = open3d_transform() {
            let (ot, or) = errors(&result.target_from_source, &o3d);
            eprintln!("bench ICP vs Open3D's transform: {:.2e} mm, {:.2e} deg", ot * 1e3, or);
        }
        assert_eq!(result.iterations, 30);
        assert!(dt < 1e-4 && dr < 0.01, "{dt} m, {dr} deg");
        assert!((result.fitness - 0.9838).abs() < 5e-4, "fitness {}", result.fitness);
        assert!((result.inlier_rmse - 4.035e-3).abs() < 0.02e-3, "rmse {}", result.inlier_rmse);

        // Open3D's default criteria stop it after 11 iterations on this pair.
        let early = registration_icp(&bench.source, &bench.target, None, &Isometry3::identity(), &IcpConfig::default())
            .expect("icp");
        let (dt, dr) = errors(&early.target_from_source, &bench.expected_target_from_source);
        eprintln!(
            "bench ICP, default criteria: {} iterations (Open3D 11), error {:.4} mm {:.5} deg, \
             fitness {:.4}, rmse {:.4} mm",
            early.iterations,
            dt * 1e3,
            dr,
            early.fitness,
            early.inlier_rmse * 1e3
        );
    }

    /// This process's user + system CPU time in seconds (Linux; `None` elsewhere).
    fn cpu_seconds() -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        let fields: Vec<&str> = stat.rsplit_once(") ")?.1.split_whitespace().collect();
        let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
        Some(ticks / 100.0)
    }

    /// Rough timing of the bench ICP on 1 and 2 threads (no assertion; wall and CPU seconds, so that a busy
    /// machine shows as wall ≫ CPU / threads):
    /// `cargo test --release -p detector -- --ignored --nocapture icp_bench_timing`.
    #[test]
    #[ignore = "timing; run by hand"]
    fn icp_bench_timing() {
        let Some(bench) = load_bench() else {
            return;
        };
        let config = bench_config(&bench.manifest);
        let runs = 7;
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            let cpu0 = cpu_seconds();
            let mut times: Vec<f64> = (0..runs)
                .map(|_| {
                    let t0 = std::time::Instant::now();
                    let r = pool
                        .install(|| {
                            registration_icp(&bench.source, &bench.target, None, &Isometry3::identity(), &config)
                        })
                        .expect("icp");
                    assert_eq!(r.iterations, 30);
                    t0.elapsed().as_secs_f64()
                })
                .collect();
            let cpu = cpu_seconds().zip(cpu0).map(|(b, a)| (b - a) / runs as f64);
            times.sort_by(f64::total_cmp);
            eprintln!(
                "bench ICP 30 iterations, {threads} thread(s): median {:.3} s (min {:.3}, max {:.3}), \
                 CPU {:.3} s per run; Open3D {} s",
                times[runs / 2],
                times[0],
                times[runs - 1],
                cpu.unwrap_or(f64::NAN),
                if threads == 1 { "0.92" } else { "0.56" }
            );
        }
    }
}
