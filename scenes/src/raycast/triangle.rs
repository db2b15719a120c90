//! The ray–triangle test of every ray caster: parry3d's `local_ray_intersection_with_triangle`, operation for
//! operation (the same products, sums and comparisons in the same order, no fused multiply-add), so that a hit
//! found here has the bits of the hit parry finds. Edges are inclusive (a ray through a shared edge meets both
//! triangles) and there is no back-face culling.
//!
//! [`PreparedTriangle::hit_lanes`] runs it on many rays at once, lane by lane with the same operations: each
//! lane's result is the scalar one, bit for bit, whatever instructions the compiler picks.

use glam::Vec3;

/// A triangle with the quantities the test reuses for every ray: vertex `a`, edges `ab = b − a`, `ac = c − a`
/// and the unnormalised normal `n = ab × ac` (metres, metres²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PreparedTriangle {
    /// First vertex.
    pub a: Vec3,
    /// `b − a`.
    pub ab: Vec3,
    /// `c − a`.
    pub ac: Vec3,
    /// `ab × ac`.
    pub n: Vec3,
}

impl PreparedTriangle {
    /// The triangle `a, b, c` (in the mesh's vertex order: the order fixes the normal's sign).
    #[must_use]
    pub fn new(a: Vec3, b: Vec3, c: Vec3) -> Self {
        let (ab, ac) = (b - a, c - a);
        Self { a, ab, ac, n: ab.cross(ac) }
    }

    /// Distance along `origin + t·dir` to the hit, and whether the ray meets the side `n` points away from
    /// (parry's `t < 0` branch); `None` for a miss or a ray parallel to the plane. Any `t ≥ 0` counts; the
    /// caller compares with its best distance.
    #[inline]
    #[must_use]
    pub fn hit(&self, origin: Vec3, dir: Vec3) -> Option<(f32, bool)> {
        let n = self.n;
        let d = n.dot(dir);
        if d == 0.0 {
            return None;
        }
        let ap = origin - self.a;
        let t = ap.dot(n);
        if (t < 0.0 && d < 0.0) || (t > 0.0 && d > 0.0) {
            return None;
        }
        let d = d.abs();
        let e = -dir.cross(ap);
        let back = t < 0.0;
        let (v, w) = if back { (-self.ac.dot(e), self.ab.dot(e)) } else { (self.ac.dot(e), -self.ab.dot(e)) };
        if v < 0.0 || v > d || w < 0.0 || v + w > d {
            return None;
        }
        let invd = 1.0 / d;
        Some((if back { -t * invd } else { t * invd }, back))
    }

    /// The unit normal parry reports for a hit on side `back` ([`Self::hit`]), turned to face a ray along
    /// `dir` as [`super::RayHit::normal`] is.
    #[must_use]
    pub fn facing_normal(&self, back: bool, dir: Vec3) -> Vec3 {
        let n = if back { -self.n.normalize() } else { self.n.normalize() };
        if n.dot(dir) > 0.0 {
            -n
        } else {
            n
        }
    }

    /// Whether `origin` is on the side `n` points away from: the side [`Self::hit`] reports (the same
    /// arithmetic).
    #[must_use]
    pub fn origin_behind(&self, origin: Vec3) -> bool {
        (origin - self.a).dot(self.n) < 0.0
    }

    /// [`Self::hit`]'s distance for `N` rays given by components (`origins[axis][lane]`, `dirs[axis][lane]`):
    /// lane `i` is the distance of `hit(origin_i, dir_i)`, or `f32::INFINITY` for a miss. (The side, needed for
    /// the best hit only, is [`Self::origin_behind`].)
    #[inline(always)]
    #[must_use]
    pub fn hit_lanes<const N: usize>(&self, origins: &[[f32; N]; 3], dirs: &[[f32; N]; 3]) -> [f32; N] {
        let (a, ab, ac, n) = (self.a, self.ab, self.ac, self.n);
        let mut dist = [f32::INFINITY; N];
        for i in 0..N {
            let (dx, dy, dz) = (dirs[0][i], dirs[1][i], dirs[2][i]);
            // n · dir, ap · n and the cross products written out as glam computes them.
            let d = (n.x * dx) + (n.y * dy) + (n.z * dz);
            let (px, py, pz) = (origins[0][i] - a.x, origins[1][i] - a.y, origins[2][i] - a.z);
            let t = (px * n.x) + (py * n.y) + (pz * n.z);
            // e = −(dir × ap)
            let ex = -(dy * pz - py * dz);
            let ey = -(dz * px - pz * dx);
            let ez = -(dx * py - px * dy);
            let is_back = t < 0.0;
            let ad = d.abs();
            let ac_e = (ac.x * ex) + (ac.y * ey) + (ac.z * ez);
            let ab_e = (ab.x * ex) + (ab.y * ey) + (ab.z * ez);
            let v = if is_back { -ac_e } else { ac_e };
            let w = if is_back { ab_e } else { -ab_e };
            let miss =
                d == 0.0 || (t < 0.0 && d < 0.0) || (t > 0.0 && d > 0.0) || v < 0.0 || v > ad || w < 0.0 || v + w > ad;
            let invd = 1.0 / ad;
            let toi = if is_back { -t * invd } else { t * invd };
            dist[i] = if miss { f32::INFINITY } else { toi };
        }
        dist
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parry3d::query::{Ray, RayCast};
    use parry3d::shape::Triangle;
    use rand::{Rng, SeedableRng};

    /// Rays at random triangles, many of them aimed at edges and vertices (where inclusive edges matter).
    #[test]
    fn the_test_is_parrys_bit_for_bit_scalar_and_in_lanes() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut v = || Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let (mut hits, mut cases) = (0, 0);
        for _ in 0..2000 {
            let (a, b, c) = (v(), v(), v());
            let tri = PreparedTriangle::new(a, b, c);
            let parry_tri = Triangle::new(a, b, c);
            let origins: Vec<Vec3> = (0..16).map(|_| v() * 3.0).collect();
            let targets = [
                a,
                b,
                c,
                (a + b) * 0.5,
                (b + c) * 0.5,
                (a + c) * 0.5,
                (a + b + c) / 3.0,
                v(),
                v(),
                v(),
                a,
                b,
                (a + b) * 0.5,
                v(),
                v(),
                v(),
            ];
            let dirs: Vec<Vec3> = origins.iter().zip(targets).map(|(o, t)| (t - *o).normalize()).collect();
            let lanes = |f: &dyn Fn(Vec3) -> f32, p: &[Vec3]| -> [f32; 16] { std::array::from_fn(|i| f(p[i])) };
            let o3 = [lanes(&|p| p.x, &origins), lanes(&|p| p.y, &origins), lanes(&|p| p.z, &origins)];
            let d3 = [lanes(&|p| p.x, &dirs), lanes(&|p| p.y, &dirs), lanes(&|p| p.z, &dirs)];
            let dist = tri.hit_lanes(&o3, &d3);
            for i in 0..16 {
                cases += 1;
                let ray = Ray::new(origins[i], dirs[i]);
                let want = parry_tri.cast_local_ray_and_get_normal(&ray, f32::MAX, false);
                let got = tri.hit(origins[i], dirs[i]);
                match (want, got) {
                    (None, None) => assert_eq!(dist[i], f32::INFINITY),
                    (Some(w), Some((t, is_back))) => {
                        hits += 1;
                        assert_eq!(w.time_of_impact.to_bits(), t.to_bits());
                        assert_eq!(dist[i].to_bits(), t.to_bits());
                        assert_eq!(tri.origin_behind(origins[i]), is_back);
                        let n = if is_back { -tri.n.normalize() } else { tri.n.normalize() };
                        assert_eq!(w.normal, n);
                    }
                    (w, g) => panic!("parry {w:?}, ours {g:?}"),
                }
            }
        }
        assert!(hits > cases / 5, "{hits} hits of {cases}: the rays must exercise the hit branch");
    }
}
