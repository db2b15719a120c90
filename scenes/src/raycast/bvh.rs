//! The default ray caster: a BVH2 built by obvhs's PLOC builder (in parallel), traversed here one ray at a time
//! or up to 64 rays at a time (an 8 × 8 pixel tile is one packet: neighbouring rays visit the same nodes), with
//! AVX2 intrinsics chosen at run time (`packet_avx2`) and a portable path elsewhere.
//!
//! A coherent packet (one origin, every direction in one octant, as a camera tile's) tests inner boxes once for
//! all its rays, by interval arithmetic over its reciprocal directions, and tests its rays one by one only at
//! the leaves; other packets (shadow rays from many origins) test every ray at every box.
//!
//! The hit does not depend on the tree: it is the nearest triangle by [`PreparedTriangle::hit`] among those
//! closer than the distance limit (strictly, as parry's), ties going to the lower face index, and the box
//! tests are padded so that they never cull a triangle the ray meets (Ize, "Robust BVH Ray Traversal", 2013:
//! the far slab distance times 1 + 2γ₃, here a wider margin that also covers the triangle test's rounding).

use glam::{Vec3, Vec3A};
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use super::hit::RayHit;
use super::packet::{lane_max, lane_min, Lanes, Node, PacketBounds, PacketRays, BOX_MARGIN};
#[cfg(target_arch = "x86_64")]
use super::packet_avx2;
use super::triangle::PreparedTriangle;
use crate::error::SceneError;
use crate::mesh::SceneMesh;

/// Most rays in one packet: an 8 × 8 pixel tile of a camera's rays. Wider packets share each node's visit
/// among more rays (a coherent packet's inner boxes are tested once for all its rays).
pub const PACKET: usize = 64;

/// The BVH build: obvhs's slow preset, which splits long triangles (thin stems) across several boxes, with
/// leaves of up to 16 triangles and the collapse's traversal cost doubled (3 → 6). A coherent packet tests an
/// inner box once for all its rays but each leaf triangle in every lane, so fewer, fuller leaves pay; the tree
/// never changes a hit (the module's doc), only the time (docs/benchmarks.md has the comparison).
const BUILD_PARAMS: BvhBuildParams =
    BvhBuildParams { max_prims_per_leaf: 16, collapse_traversal_cost: 6.0, ..BvhBuildParams::slow_build() };

/// A leaf reached by at most this many of a packet's rays tests them one by one rather than all lanes.
const SPARSE_LANES: u32 = 3;

/// A BVH over a [`SceneMesh`]'s triangles (all of them, or a chosen subset).
pub struct BvhRaycaster {
    /// Empty for an empty subset: every cast misses.
    nodes: Vec<Node>,
    /// The triangles in leaf order.
    triangles: Vec<PreparedTriangle>,
    /// Mesh face index of each of `triangles`.
    faces: Vec<u32>,
    /// Distinct faces in the BVH (a split face has several leaf entries).
    num_faces: usize,
    /// Triangles of the mesh it was built over ([`Self::refit`] needs a mesh with as many).
    mesh_triangles: usize,
    /// Whether this CPU runs the AVX2 path.
    avx2: bool,
}

/// The per-ray state of a traversal: the best distance so far (the limit until something is hit) and the
/// triangle slot of the best hit.
struct Best<const N: usize> {
    dist: [f32; N],
    slot: [u32; N],
}

/// The operations a traversal runs on all lanes of a packet at once: [`Portable`] for any width, the AVX2
/// intrinsics for 16 lanes. Both give the same bits.
trait LaneOps<const N: usize>: Copy {
    /// The largest of `x`.
    fn lane_max(self, x: &[f32; N]) -> f32;

    /// The nearest entry distance into `node`'s box over the lanes whose ray meets it before their best
    /// distance (`∞` if none does), and those lanes (bit i: lane i).
    fn box_near(self, node: &Node, rays: &PacketRays<'_, N>, best: &[f32; N]) -> (f32, Lanes);

    /// [`PacketBounds::entry`] of two sibling boxes (a usable packet's).
    fn child_entries(self, bounds: &PacketBounds, children: &[Node; 2], limit: f32) -> [Option<f32>; 2];

    /// Tests triangle slot `s` on the lanes of `lanes` (and maybe others: a true hit is kept whichever lane
    /// finds it), keeping it where it is nearer than the best; returns the lanes where it is exactly as near as
    /// the best (ties, settled by face index).
    fn leaf_triangle(
        self,
        tri: &PreparedTriangle,
        s: u32,
        lanes: Lanes,
        rays: &PacketRays<'_, N>,
        best: &mut Best<N>,
    ) -> Lanes;
}

/// [`LaneOps`] in plain Rust, lane by lane (the compiler vectorises the loops).
#[derive(Clone, Copy)]
struct Portable;

/// [`LaneOps`] in AVX2 intrinsics; made only where the CPU has AVX2, by code compiled with it.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx2(());

impl<const N: usize> LaneOps<N> for Portable {
    #[inline(always)]
    fn lane_max(self, x: &[f32; N]) -> f32 {
        lane_max(x)
    }

    #[inline(always)]
    fn box_near(self, node: &Node, rays: &PacketRays<'_, N>, best: &[f32; N]) -> (f32, Lanes) {
        let (o, inv) = (rays.o, &rays.inv);
        // Lane by lane first (selects, no reduction, so the loop vectorises), then the minimum over lanes.
        let mut entry = [0f32; N];
        for i in 0..N {
            let mut t_near = 0f32;
            let mut t_far = best[i] * (1.0 + BOX_MARGIN);
            for a in 0..3 {
                let t0 = (node.min[a] - o[a][i]) * inv[a][i];
                let t1 = (node.max[a] - o[a][i]) * inv[a][i];
                let (lo, hi) = if t0 < t1 { (t0, t1) } else { (t1, t0) };
                t_near = if lo > t_near { lo } else { t_near };
                let hi = hi * (1.0 + BOX_MARGIN);
                t_far = if hi < t_far { hi } else { t_far };
            }
            entry[i] = if t_near <= t_far { t_near } else { f32::INFINITY };
        }
        let mut lanes: Lanes = 0;
        for (i, &e) in entry.iter().enumerate() {
            lanes |= Lanes::from(e < f32::INFINITY) << i;
        }
        (lane_min(&entry), lanes)
    }

    #[inline(always)]
    fn child_entries(self, bounds: &PacketBounds, children: &[Node; 2], limit: f32) -> [Option<f32>; 2] {
        [bounds.entry(&children[0], limit), bounds.entry(&children[1], limit)]
    }

    #[inline(always)]
    fn leaf_triangle(
        self,
        tri: &PreparedTriangle,
        s: u32,
        _lanes: Lanes,
        rays: &PacketRays<'_, N>,
        best: &mut Best<N>,
    ) -> Lanes {
        let dist = tri.hit_lanes(rays.o, rays.d);
        let mut ties: Lanes = 0;
        for (i, ((&t, b), slot)) in dist.iter().zip(&mut best.dist).zip(&mut best.slot).enumerate() {
            let better = t < *b;
            ties |= Lanes::from(t == *b) << i;
            *b = if better { t } else { *b };
            *slot = if better { s } else { *slot };
        }
        ties
    }
}

#[cfg(target_arch = "x86_64")]
impl<const N: usize> LaneOps<N> for Avx2 {
    #[inline(always)]
    fn lane_max(self, x: &[f32; N]) -> f32 {
        // SAFETY: an `Avx2` exists only where the CPU has AVX2.
        unsafe { packet_avx2::lane_max(x) }
    }

    #[inline(always)]
    fn box_near(self, node: &Node, rays: &PacketRays<'_, N>, best: &[f32; N]) -> (f32, Lanes) {
        // SAFETY: as above.
        unsafe { packet_avx2::box_near(node, rays, best) }
    }

    #[inline(always)]
    fn child_entries(self, bounds: &PacketBounds, children: &[Node; 2], limit: f32) -> [Option<f32>; 2] {
        // SAFETY: as above.
        unsafe { packet_avx2::child_entries(bounds, children, limit) }
    }

    #[inline(always)]
    fn leaf_triangle(
        self,
        tri: &PreparedTriangle,
        s: u32,
        lanes: Lanes,
        rays: &PacketRays<'_, N>,
        best: &mut Best<N>,
    ) -> Lanes {
        // SAFETY: as above.
        unsafe { packet_avx2::leaf_triangle(tri, s, lanes, rays, &mut best.dist, &mut best.slot) }
    }
}

impl BvhRaycaster {
    /// Builds the BVH over every triangle. Fails on a mesh without triangles.
    pub fn new(mesh: &SceneMesh) -> Result<Self, SceneError> {
        if mesh.triangles.is_empty() {
            return Err(SceneError::EmptyMesh);
        }
        Ok(Self::over_faces(mesh, |_| true))
    }

    /// Builds the BVH over the faces `keep(face)` selects only; hits still name mesh face indices. A ray that
    /// could meet a left-out face gets a wrong answer, so the caller must keep every face its rays can reach.
    /// An empty subset is allowed: every cast misses.
    pub fn over_faces(mesh: &SceneMesh, keep: impl Fn(usize) -> bool) -> Self {
        let kept: Vec<u32> = (0..mesh.triangles.len()).filter(|&f| keep(f)).map(|f| f as u32).collect();
        let vertex = |f: u32, k: usize| mesh.vertices[mesh.triangles[f as usize][k] as usize];
        let avx2 = avx2_available();
        if kept.is_empty() {
            let mesh_triangles = mesh.triangles.len();
            return Self {
                nodes: Vec::new(),
                triangles: Vec::new(),
                faces: Vec::new(),
                num_faces: 0,
                mesh_triangles,
                avx2,
            };
        }
        let tris: Vec<Triangle> = kept
            .iter()
            .map(|&f| Triangle { v0: vertex(f, 0).into(), v1: vertex(f, 1).into(), v2: vertex(f, 2).into() })
            .collect();
        let mut build_time = std::time::Duration::ZERO;
        let bvh = build_bvh2_from_tris(&tris, BUILD_PARAMS, &mut build_time);
        let mut faces = Vec::with_capacity(bvh.primitive_indices.len());
        let mut triangles = Vec::with_capacity(bvh.primitive_indices.len());
        for &p in &bvh.primitive_indices {
            let f = kept[p as usize];
            faces.push(f);
            triangles.push(PreparedTriangle::new(vertex(f, 0), vertex(f, 1), vertex(f, 2)));
        }
        let nodes = bvh
            .nodes
            .iter()
            .map(|n| {
                let (min, max) = padded(n.aabb.min, n.aabb.max);
                Node { min, count: n.prim_count, max, first: n.first_index }
            })
            .collect();
        Self { nodes, triangles, faces, num_faces: kept.len(), mesh_triangles: mesh.triangles.len(), avx2 }
    }

    /// Moves the BVH onto `mesh`, the mesh it was built over with its vertices moved (the same faces in the same
    /// order, e.g. clusters swayed): every triangle is prepared again and every box recomputed bottom-up around
    /// whole triangles, the tree kept. Hits are a fresh build's, since they never depend on the tree; only
    /// traversal slows as the geometry drifts from the tree, which a sway of centimetres keeps small.
    ///
    /// # Errors
    /// [`SceneError::Mesh`] when `mesh` has another number of triangles.
    pub fn refit(&mut self, mesh: &SceneMesh) -> Result<(), SceneError> {
        if mesh.triangles.len() != self.mesh_triangles {
            return Err(SceneError::Mesh {
                reason: format!(
                    "cannot refit a BVH of a {}-triangle mesh to one of {} triangles",
                    self.mesh_triangles,
                    mesh.triangles.len()
                ),
            });
        }
        let vertex = |f: u32, k: usize| mesh.vertices[mesh.triangles[f as usize][k] as usize];
        for (t, &f) in self.triangles.iter_mut().zip(&self.faces) {
            *t = PreparedTriangle::new(vertex(f, 0), vertex(f, 1), vertex(f, 2));
        }
        if self.nodes.is_empty() {
            return Ok(());
        }
        // Post-order over the tree (children before parents, whatever the node order), unpadded boxes first.
        let mut bounds = vec![(Vec3::INFINITY, Vec3::NEG_INFINITY); self.nodes.len()];
        let mut stack = vec![(0usize, false)];
        while let Some((n, children_done)) = stack.pop() {
            let node = self.nodes[n];
            let first = node.first as usize;
            if node.count > 0 {
                let (mut lo, mut hi) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
                for &f in &self.faces[first..first + node.count as usize] {
                    for k in 0..3 {
                        (lo, hi) = (lo.min(vertex(f, k)), hi.max(vertex(f, k)));
                    }
                }
                bounds[n] = (lo, hi);
            } else if children_done {
                let ((lo0, hi0), (lo1, hi1)) = (bounds[first], bounds[first + 1]);
                bounds[n] = (lo0.min(lo1), hi0.max(hi1));
            } else {
                stack.extend([(n, true), (first, false), (first + 1, false)]);
            }
        }
        for (node, (lo, hi)) in self.nodes.iter_mut().zip(bounds) {
            (node.min, node.max) = padded(lo.into(), hi.into());
        }
        Ok(())
    }

    /// Number of triangles in the BVH.
    pub fn num_triangles(&self) -> usize {
        self.num_faces
    }

    /// First hit along `origin + t·dir_unit` for `0 ≤ t < max_distance_m` (no back-face culling).
    pub fn cast(&self, origin: Vec3, dir_unit: Vec3, max_distance_m: f32) -> Option<RayHit> {
        let mut hit = [None];
        self.cast_lanes::<1>(&[origin], &[dir_unit], max_distance_m, &mut hit);
        hit[0]
    }

    /// First hits of up to [`PACKET`] rays (`origins.len()` is 1 or `dirs_unit.len()`: one origin for all, or
    /// one per ray), traced together; `hits[k]` is [`Self::cast`] of ray `k`.
    pub fn cast_packet(&self, origins: &[Vec3], dirs_unit: &[Vec3], max_distance_m: f32, hits: &mut [Option<RayHit>]) {
        // The narrowest width that holds the rays: every lane costs in the box and triangle tests.
        match dirs_unit.len() {
            0..=16 => self.cast_lanes::<16>(origins, dirs_unit, max_distance_m, hits),
            17..=32 => self.cast_lanes::<32>(origins, dirs_unit, max_distance_m, hits),
            _ => self.cast_lanes::<PACKET>(origins, dirs_unit, max_distance_m, hits),
        }
    }

    /// Whether each of up to [`PACKET`] rays (origins as in [`Self::cast_packet`]) meets any triangle closer
    /// than `max_distance_m`: `occluded[k]` is `self.cast(..).is_some()`.
    pub fn occluded_packet(&self, origins: &[Vec3], dirs_unit: &[Vec3], max_distance_m: f32, occluded: &mut [bool]) {
        let mut hits = [None; PACKET];
        // A first-hit query answers the any-hit one exactly; the limit already bounds the search.
        self.cast_packet(origins, dirs_unit, max_distance_m, &mut hits[..dirs_unit.len()]);
        for (o, h) in occluded.iter_mut().zip(&hits) {
            *o = h.is_some();
        }
    }

    fn cast_lanes<const N: usize>(
        &self,
        origins: &[Vec3],
        dirs_unit: &[Vec3],
        max_distance_m: f32,
        hits: &mut [Option<RayHit>],
    ) {
        let n = dirs_unit.len();
        debug_assert!(N <= Lanes::BITS as usize, "a lane mask holds every lane");
        assert!(n <= N && hits.len() == n && (origins.len() == 1 || origins.len() == n), "packet shape");
        if self.nodes.is_empty() || n == 0 {
            hits.fill(None);
            return;
        }
        // Unused lanes start with a negative limit: no box passes.
        let mut o = [[0f32; N]; 3];
        let mut d = [[0f32; N]; 3];
        let mut best = Best { dist: [-1.0; N], slot: [u32::MAX; N] };
        for k in 0..n {
            let (ok, dk) = (origins[if origins.len() == 1 { 0 } else { k }], dirs_unit[k]);
            for a in 0..3 {
                o[a][k] = ok[a];
                d[a][k] = dk[a];
            }
            best.dist[k] = max_distance_m;
        }
        // Unused lanes repeat ray 0 (their limit keeps them out), so that the packet's bounds stay its rays'.
        for k in n..N {
            for a in 0..3 {
                o[a][k] = o[a][0];
                d[a][k] = d[a][0];
            }
        }
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU reports AVX2.
            unsafe { self.traverse_avx2(&o, &d, &mut best) };
        } else {
            self.traverse(Portable, &o, &d, &mut best);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.traverse(Portable, &o, &d, &mut best);
        for (k, h) in hits.iter_mut().enumerate() {
            *h = (best.slot[k] != u32::MAX).then(|| {
                let tri = &self.triangles[best.slot[k] as usize];
                let origin = origins[if origins.len() == 1 { 0 } else { k }];
                RayHit {
                    distance_m: best.dist[k],
                    triangle: self.faces[best.slot[k] as usize],
                    normal: tri.facing_normal(tri.origin_behind(origin), dirs_unit[k]),
                }
            });
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn traverse_avx2<const N: usize>(&self, o: &[[f32; N]; 3], d: &[[f32; N]; 3], best: &mut Best<N>) {
        if N.is_multiple_of(packet_avx2::WIDTH) {
            self.traverse(Avx2(()), o, d, best);
        } else {
            self.traverse(Portable, o, d, best);
        }
    }

    /// Depth-first traversal of the packet, nearer child first.
    #[inline(always)]
    fn traverse<const N: usize>(&self, ops: impl LaneOps<N>, o: &[[f32; N]; 3], d: &[[f32; N]; 3], best: &mut Best<N>) {
        let rays = PacketRays::new(o, d);
        let bounds = PacketBounds::new(o, &rays.inv);
        // Entries: node, nearest entry over the lanes that meet its box, and those lanes (bit i: lane i). A
        // coherent packet (one origin, one direction octant) tests inner boxes with its bounds alone, a test for
        // all its rays at once that is tight for an 8 × 8 tile, and settles its lanes at the leaves.
        let mut stack: Vec<(u32, f32, Lanes)> = Vec::with_capacity(64);
        let all_lanes = Lanes::MAX >> (Lanes::BITS as usize - N);
        let (root_near, root_lanes) = if bounds.usable {
            bounds.entry(&self.nodes[0], ops.lane_max(&best.dist)).map_or((f32::INFINITY, 0), |near| (near, all_lanes))
        } else {
            ops.box_near(&self.nodes[0], &rays, &best.dist)
        };
        if root_lanes != 0 {
            stack.push((0, root_near, root_lanes));
        }
        while let Some((index, near, lanes)) = stack.pop() {
            // The box was reached before some lanes found nearer hits: drop it when no lane can still use it.
            let far_limit = ops.lane_max(&best.dist);
            if near > far_limit * (1.0 + BOX_MARGIN) {
                continue;
            }
            let node = &self.nodes[index as usize];
            if node.count > 0 {
                let range = node.first..node.first + node.count;
                let lanes = if bounds.usable { ops.box_near(node, &rays, &best.dist).1 } else { lanes };
                if lanes.count_ones() <= SPARSE_LANES {
                    // Few rays reach this leaf: test those alone (the scalar test has the lanes' bits).
                    let mut m = lanes;
                    while m != 0 {
                        let i = m.trailing_zeros() as usize;
                        m &= m - 1;
                        let (oi, di) = (lane(o, i), lane(d, i));
                        for s in range.clone() {
                            if let Some((dist, _)) = self.triangles[s as usize].hit(oi, di) {
                                self.offer(best, i, dist, s);
                            }
                        }
                    }
                    continue;
                }
                for s in range {
                    let mut ties = ops.leaf_triangle(&self.triangles[s as usize], s, lanes, &rays, best);
                    while ties != 0 {
                        let i = ties.trailing_zeros() as usize;
                        ties &= ties - 1;
                        self.offer(best, i, best.dist[i], s);
                    }
                }
                continue;
            }
            let (l, r) = (node.first, node.first + 1);
            let children: &[Node; 2] = self.nodes[l as usize..l as usize + 2].try_into().expect("two children");
            let ((near_l, lanes_l), (near_r, lanes_r)) = if bounds.usable {
                let [el, er] = ops.child_entries(&bounds, children, far_limit);
                let entry = |e: Option<f32>| e.map_or((f32::INFINITY, 0), |near| (near, all_lanes));
                (entry(el), entry(er))
            } else {
                (ops.box_near(&children[0], &rays, &best.dist), ops.box_near(&children[1], &rays, &best.dist))
            };
            let (first, second) = if near_l <= near_r {
                ((l, near_l, lanes_l), (r, near_r, lanes_r))
            } else {
                ((r, near_r, lanes_r), (l, near_l, lanes_l))
            };
            if second.2 != 0 {
                stack.push(second);
            }
            if first.2 != 0 {
                stack.push(first);
            }
        }
    }

    /// Offers lane `i` a hit at `dist` on slot `s`: it becomes the best if nearer, or as near on a lower face
    /// (so the hit does not depend on the tree: ties are rays through a shared edge or vertex).
    #[inline(always)]
    fn offer<const N: usize>(&self, best: &mut Best<N>, i: usize, dist: f32, s: u32) {
        let slot = best.slot[i];
        let tie =
            dist == best.dist[i] && slot != u32::MAX && slot != s && self.faces[s as usize] < self.faces[slot as usize];
        if dist < best.dist[i] || tie {
            best.dist[i] = dist;
            best.slot[i] = s;
        }
    }
}

/// A box grown by a hair on every side: a ray along a face (a zero direction component, origin on the plane)
/// then starts strictly inside the slab, where the reciprocal stand-in for 1/0 gives ±∞-like distances
/// rather than 0, and the f32 clipping of split triangles' boxes cannot shave off a hit.
fn padded(min: Vec3A, max: Vec3A) -> ([f32; 3], [f32; 3]) {
    let (mut lo, mut hi) = ([0f32; 3], [0f32; 3]);
    for a in 0..3 {
        let pad = (min[a].abs().max(max[a].abs()) + (max[a] - min[a])) * (1.0 / 1_048_576.0) + 1e-12;
        lo[a] = min[a] - pad;
        hi[a] = max[a] + pad;
    }
    (lo, hi)
}

/// Lane `i` of components `v[axis][lane]`.
#[inline(always)]
fn lane<const N: usize>(v: &[[f32; N]; 3], i: usize) -> Vec3 {
    Vec3::new(v[0][i], v[1][i], v[2][i])
}

fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::raycast::SceneRaycaster;

    fn random_soup(n: usize, seed: u64) -> SceneMesh {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for k in 0..n {
            let c = Vec3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.5..2.5));
            for _ in 0..3 {
                let j =
                    Vec3::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1));
                vertices.push(c + j);
            }
            let b = 3 * k as u32;
            triangles.push([b, b + 1, b + 2]);
            // Every tenth triangle shares an edge with a neighbour: rays through shared edges.
            if k % 10 == 0 {
                vertices.push(c + Vec3::new(0.05, 0.12, 0.01));
                triangles.push([b + 1, b, vertices.len() as u32 - 1]);
            }
        }
        SceneMesh { vertices, triangles, ..SceneMesh::default() }
    }

    #[test]
    fn hits_equal_parrys_for_single_rays_and_packets() {
        let mesh = random_soup(3000, 11);
        let parry = SceneRaycaster::new(&mesh).expect("parry");
        let simd = BvhRaycaster::new(&mesh).expect("bvh");
        // The portable lane operations too, wherever this runs.
        let portable = BvhRaycaster { avx2: false, ..BvhRaycaster::new(&mesh).expect("bvh") };
        let (w, h) = (96, 64);
        let dir = |x: usize, y: usize| {
            let (x, y) = (x as f32 / w as f32 - 0.5, y as f32 / h as f32 - 0.5);
            Vec3::new(x * 1.2, y * 1.2, 1.0).normalize()
        };
        // Square tiles of every packet width (coherent where a tile keeps to one octant, not where it straddles
        // an axis), row runs, and partial packets.
        let mut packets: Vec<Vec<Vec3>> = Vec::new();
        for side in [8, 4, 2] {
            for y0 in (0..h).step_by(side) {
                for x0 in (0..w).step_by(side) {
                    packets.push((y0..y0 + side).flat_map(|y| (x0..x0 + side).map(move |x| dir(x, y))).collect());
                }
            }
        }
        let rows: Vec<Vec3> = (0..w * h).map(|p| dir(p % w, p / w)).collect();
        for len in [PACKET, 33, 17, 5, 1] {
            packets.extend(rows.chunks(len).map(<[Vec3]>::to_vec));
        }
        let mut hits = 0;
        for (k, packet_dirs) in packets.iter().enumerate() {
            let limit = if k % 3 == 0 { 1.5 } else { f32::MAX };
            let want: Vec<Option<RayHit>> = packet_dirs.iter().map(|d| parry.cast(Vec3::ZERO, *d, limit)).collect();
            hits += want.iter().flatten().count();
            for bvh in [&simd, &portable] {
                let mut packet = vec![None; packet_dirs.len()];
                bvh.cast_packet(&[Vec3::ZERO], packet_dirs, limit, &mut packet);
                assert_eq!(packet, want, "packet {k} of {} rays (avx2: {})", packet_dirs.len(), bvh.avx2);
                let mut occluded = vec![false; packet_dirs.len()];
                bvh.occluded_packet(&[Vec3::ZERO], packet_dirs, limit, &mut occluded);
                assert!(occluded.iter().zip(&want).all(|(o, w)| *o == w.is_some()), "occlusion of packet {k}");
            }
            if k % 7 == 0 {
                for (d, w) in packet_dirs.iter().zip(&want) {
                    assert_eq!(simd.cast(Vec3::ZERO, *d, limit), *w, "single ray {d}");
                }
            }
        }
        let rays: usize = packets.iter().map(Vec::len).sum();
        assert!(hits > rays / 4, "{hits} hits of {rays} rays");
        // Rays from many origins (shadow rays): the per-ray box tests at every node.
        let origins: Vec<Vec3> = (0..PACKET).map(|i| Vec3::new(0.01 * i as f32, -0.02 * (i % 5) as f32, 0.0)).collect();
        let dirs: Vec<Vec3> = (0..PACKET).map(|i| dir(40 + i % 8, 30 + i / 8)).collect();
        for bvh in [&simd, &portable] {
            let mut packet = vec![None; PACKET];
            bvh.cast_packet(&origins, &dirs, f32::MAX, &mut packet);
            for ((o, d), got) in origins.iter().zip(&dirs).zip(&packet) {
                assert_eq!(*got, parry.cast(*o, *d, f32::MAX), "ray from {o}");
            }
        }
    }

    #[test]
    fn a_ray_through_a_shared_edge_hits_the_lower_face_whatever_the_order() {
        // Two triangles in the plane z = 1 sharing the edge y = 0: the ray up the z axis meets both at t = 1.
        let (a, b) = ([-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]);
        let above = [a, b, [0.0, 1.0, 1.0]];
        let below = [b, a, [0.0, -1.0, 1.0]];
        for order in [[above, below], [below, above]] {
            let vertices: Vec<Vec3> = order.iter().flatten().map(|&v| Vec3::from_array(v)).collect();
            let mesh = SceneMesh { vertices, triangles: vec![[0, 1, 2], [3, 4, 5]], ..SceneMesh::default() };
            let hit = BvhRaycaster::new(&mesh).expect("bvh").cast(Vec3::ZERO, Vec3::Z, f32::MAX).expect("hit");
            assert_eq!((hit.distance_m, hit.triangle), (1.0, 0));
            let mut packet = [None; 3];
            BvhRaycaster::new(&mesh).expect("bvh").cast_packet(&[Vec3::ZERO], &[Vec3::Z; 3], f32::MAX, &mut packet);
            assert!(packet.iter().all(|h| h.map(|h| h.triangle) == Some(0)), "{packet:?}");
        }
    }

    #[test]
    fn subsets_and_edge_cases() {
        let mesh = random_soup(200, 3);
        let all = BvhRaycaster::new(&mesh).expect("bvh");
        assert_eq!(all.num_triangles(), mesh.triangles.len());
        let none = BvhRaycaster::over_faces(&mesh, |_| false);
        assert_eq!(none.cast(Vec3::ZERO, Vec3::Z, f32::MAX), None);
        let half = BvhRaycaster::over_faces(&mesh, |f| f % 2 == 0);
        let parry_half = SceneRaycaster::over_faces(&mesh, |f| f % 2 == 0).expect("parry");
        for k in 0..500 {
            let dir = Vec3::new((k % 25) as f32 / 25.0 - 0.5, (k / 25) as f32 / 20.0 - 0.5, 1.0).normalize();
            assert_eq!(half.cast(Vec3::ZERO, dir, f32::MAX), parry_half.cast(Vec3::ZERO, dir, f32::MAX));
        }
        // Axis-aligned rays (zero direction components) and a zero limit.
        for dir in [Vec3::Z, Vec3::X, -Vec3::Y] {
            assert_eq!(
                all.cast(Vec3::new(0.0, 0.0, 1.0), dir, f32::MAX).map(|h| h.triangle),
                SceneRaycaster::new(&mesh)
                    .expect("parry")
                    .cast(Vec3::new(0.0, 0.0, 1.0), dir, f32::MAX)
                    .map(|h| h.triangle)
            );
        }
        assert_eq!(all.cast(Vec3::ZERO, Vec3::Z, 0.0), None);
        assert!(matches!(BvhRaycaster::new(&SceneMesh::default()), Err(SceneError::EmptyMesh)));
    }

    #[test]
    fn a_refitted_bvh_hits_what_a_fresh_build_hits() {
        let mesh = random_soup(3000, 5);
        let mut bvh = BvhRaycaster::new(&mesh).expect("bvh");
        // Sway the triangles of one side by a few centimetres (and a turn), as wind moves the clusters.
        let turn = glam::Quat::from_rotation_z(0.05);
        let mut moved = mesh.clone();
        for v in moved.vertices.iter_mut().filter(|v| v.x > 0.0) {
            *v = turn * *v + Vec3::new(0.03, -0.02, 0.04);
        }
        bvh.refit(&moved).expect("refit");
        let fresh = SceneRaycaster::new(&moved).expect("parry");
        let (w, h) = (96, 64);
        let dirs: Vec<Vec3> = (0..w * h)
            .map(|p| Vec3::new((p % w) as f32 / w as f32 - 0.5, (p / w) as f32 / h as f32 - 0.5, 0.8).normalize())
            .collect();
        let mut hits = 0;
        for chunk in dirs.chunks(PACKET) {
            let mut packet = vec![None; chunk.len()];
            bvh.cast_packet(&[Vec3::ZERO], chunk, f32::MAX, &mut packet);
            for (dir, got) in chunk.iter().zip(&packet) {
                let want = fresh.cast(Vec3::ZERO, *dir, f32::MAX);
                assert_eq!(*got, want, "ray {dir}");
                hits += usize::from(want.is_some());
            }
        }
        assert!(hits > dirs.len() / 4, "{hits} hits");
        // Another mesh cannot be refitted onto.
        assert!(matches!(bvh.refit(&random_soup(10, 1)), Err(SceneError::Mesh { .. })));
    }
}
