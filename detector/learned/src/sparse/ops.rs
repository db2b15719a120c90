//! Sparse tensors and their operations with MinkowskiEngine's coordinate rules: submanifold and stride-2
//! convolution, (generative) transposed convolution, union addition and pruning.

use std::sync::Arc;

use candle_core::{Device, Tensor};

use super::composed::sparse_conv_composed;
use super::conv::sparse_conv;
use super::coords::SparseCoords;
use super::kernel_map::{CoordinateManager, KernelMap, KernelShape};
use crate::error::LearnedError;
use crate::tensors::tensor_err;

/// A sparse tensor: features `(n, c)` (f32) on the rows of a coordinate set.
#[derive(Clone, Debug)]
pub struct SparseTensor {
    /// Features, `(n, c)`; row `i` belongs to `coords.coords()[i]`.
    pub features: Tensor,
    /// The coordinates (shared between tensors on the same set).
    pub coords: Arc<SparseCoords>,
}

impl SparseTensor {
    /// Pairs `features (n, c)` with `coords` (`n` rows). Errors when the shapes differ.
    pub fn new(features: Tensor, coords: Arc<SparseCoords>) -> Result<Self, LearnedError> {
        match features.dims() {
            [n, _] if *n == coords.len() => Ok(Self { features, coords }),
            d => Err(LearnedError::Sparse {
                operation: "SparseTensor::new",
                reason: format!("features {d:?} for {} coordinates: expected ({}, c)", coords.len(), coords.len()),
            }),
        }
    }

    /// Number of rows (voxels).
    pub fn len(&self) -> usize {
        self.coords.len()
    }

    /// Whether the tensor holds no voxel.
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// Feature channels `c`.
    pub fn channels(&self) -> usize {
        self.features.dims().get(1).copied().unwrap_or(0)
    }

    /// The tensor stride, in finest-grid voxels.
    pub fn stride(&self) -> i32 {
        self.coords.stride()
    }

    /// The same coordinates with other features `(n, c')`.
    pub fn with_features(&self, features: Tensor) -> Result<Self, LearnedError> {
        Self::new(features, self.coords.clone())
    }
}

/// The output-coordinate rule of a [`ConvImpl::conv`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConvStride {
    /// Submanifold: output coordinates = input coordinates.
    One,
    /// Stride 2: output coordinates `unique(floor(c / 2s) · 2s)` at stride `2s`.
    Two,
}

/// Which implementation computes a sparse convolution's features.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ConvImpl {
    /// The fused gather-GEMM-scatter custom op ([`sparse_conv`]).
    #[default]
    Fused,
    /// The composed-ops oracle ([`sparse_conv_composed`]): for tests.
    Composed,
}

impl ConvImpl {
    /// Runs this implementation: `xs (map.n_in, c_in)`, `weight (K, c_in, c_out)` → `(map.n_out, c_out)`.
    pub fn run(self, xs: &Tensor, weight: &Tensor, map: &Arc<KernelMap>) -> Result<Tensor, LearnedError> {
        match self {
            Self::Fused => sparse_conv(xs, weight, map),
            Self::Composed => sparse_conv_composed(xs, weight, map),
        }
    }

    /// Sparse convolution of `xs (n, c_in)` with `weight (K, c_in, c_out)`, `K = kernel.volume()`, offsets
    /// scaled by the input stride, by this implementation: `(n', c_out)` on the input coordinates
    /// (`ConvStride::One`) or on the coarser set (`ConvStride::Two`). No bias.
    pub fn conv(
        self,
        xs: &SparseTensor,
        weight: &Tensor,
        kernel: KernelShape,
        stride: ConvStride,
        cm: &CoordinateManager,
    ) -> Result<SparseTensor, LearnedError> {
        let out_coords = match stride {
            ConvStride::One => xs.coords.clone(),
            ConvStride::Two => cm.downsampled(&xs.coords)?,
        };
        let map = cm.kernel_map(&xs.coords, &out_coords, kernel)?;
        SparseTensor::new(self.run(&xs.features, weight, &map)?, out_coords)
    }
}

/// Transposed sparse convolution of `xs` (coarse, stride `2s`) onto the given finer coordinates `fine`
/// (stride `s`), weight `(K, c_in, c_out)`: the swapped kernel map of the forward conv `fine → coarse`.
pub fn conv_transpose(
    xs: &SparseTensor,
    weight: &Tensor,
    kernel: KernelShape,
    fine: &Arc<SparseCoords>,
    cm: &CoordinateManager,
) -> Result<SparseTensor, LearnedError> {
    let map = cm.transposed_kernel_map(&xs.coords, fine, kernel)?;
    SparseTensor::new(sparse_conv(&xs.features, weight, &map)?, fine.clone())
}

/// Generative transposed convolution, kernel 2, stride 2 (FCAF3D's neck): each coarse cell `c` (stride `s`)
/// yields the eight cells `c + {0,1}³ · (s/2)`, child `k` getting `X[c] · W_k`; weight `(8, c_in, c_out)`,
/// output `(8n, c_out)` at stride `s/2`.
pub fn generative_conv_transpose(
    xs: &SparseTensor,
    weight: &Tensor,
    cm: &CoordinateManager,
) -> Result<SparseTensor, LearnedError> {
    let fine = cm.upsampled(&xs.coords)?;
    conv_transpose(xs, weight, KernelShape::K2, &fine, cm)
}

/// Generative transposed convolution, kernel 3, stride 2 (TR3D's neck, MinkowskiEngine's
/// `MinkowskiGenerativeConvolutionTranspose(kernel_size=3, stride=2)`): each coarse cell `c` (stride `s`)
/// reaches the cells `c + d · (s/2)`, `d ∈ {−1, 0, 1}³`, through `W_d`, and each reached cell sums what reaches
/// it; weight `(27, c_in, c_out)`, output on [`SparseCoords::upsampled_k3`] at stride `s/2`.
pub fn generative_conv_transpose_k3(
    xs: &SparseTensor,
    weight: &Tensor,
    cm: &CoordinateManager,
) -> Result<SparseTensor, LearnedError> {
    let fine = cm.upsampled_k3(&xs.coords)?;
    conv_transpose(xs, weight, KernelShape::K3, &fine, cm)
}

/// Addition of two sparse tensors at the same stride over the union of their coordinates (`a`'s rows first,
/// then `b`'s new ones); a voxel present in one only keeps that one's features. Both `(·, c)`.
pub fn union_add(a: &SparseTensor, b: &SparseTensor) -> Result<SparseTensor, LearnedError> {
    const OP: &str = "union_add";
    let t = tensor_err(OP);
    if a.channels() != b.channels() {
        return Err(LearnedError::Sparse {
            operation: OP,
            reason: format!("channels differ: {} vs {}", a.channels(), b.channels()),
        });
    }
    if Arc::ptr_eq(&a.coords, &b.coords) {
        return a.with_features((&a.features + &b.features).map_err(t)?);
    }
    let (union, rows_b) = a.coords.union(&b.coords)?;
    let n = union.len();
    let idx_b = Tensor::from_vec(rows_b, b.len(), &Device::Cpu).map_err(&t)?;
    let features = if n == a.len() {
        // b's coordinates all lie in a: no new rows.
        a.features.index_add(&idx_b, &b.features, 0).map_err(&t)?
    } else {
        let pad = Tensor::zeros((n - a.len(), a.channels()), a.features.dtype(), a.features.device()).map_err(&t)?;
        Tensor::cat(&[&a.features, &pad], 0).and_then(|fa| fa.index_add(&idx_b, &b.features, 0)).map_err(&t)?
    };
    SparseTensor::new(features, Arc::new(union))
}

/// Pruning: the rows of `xs` where `mask` (`(n,)`) is true, in order, on a new coordinate set at the same stride.
pub fn prune(xs: &SparseTensor, mask: &[bool]) -> Result<SparseTensor, LearnedError> {
    const OP: &str = "prune";
    let (coords, rows) = xs.coords.masked(mask)?;
    let m = rows.len();
    let idx = Tensor::from_vec(rows, m, &Device::Cpu).map_err(tensor_err(OP))?;
    SparseTensor::new(xs.features.index_select(&idx, 0).map_err(tensor_err(OP))?, Arc::new(coords))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sparse::testing::{random_coords, random_tensor};

    #[test]
    fn sparse_stride2_conv_lands_on_floor_coords() {
        let cm = CoordinateManager::new();
        let c = Arc::new(random_coords(300, 2, 1, 21));
        let xs = SparseTensor::new(random_tensor((c.len(), 4), 1), c.clone()).expect("xs");
        let w = random_tensor((27, 4, 8), 2);
        let ys = ConvImpl::Fused.conv(&xs, &w, KernelShape::K3, ConvStride::Two, &cm).expect("conv");
        assert_eq!(ys.stride(), 2);
        assert_eq!(ys.features.dims(), &[ys.len(), 8]);
        let mut expect: Vec<_> = c
            .coords()
            .iter()
            .map(|v| [v[0], v[1].div_euclid(2) * 2, v[2].div_euclid(2) * 2, v[3].div_euclid(2) * 2])
            .collect();
        expect.sort_unstable();
        expect.dedup();
        assert_eq!(ys.coords.coords(), &expect[..]);
        // The next stride-2 conv goes to stride 4, on one cached coordinate set.
        let zs = ConvImpl::Fused
            .conv(&ys, &random_tensor((8, 8, 8), 3), KernelShape::K2, ConvStride::Two, &cm)
            .expect("conv");
        assert_eq!(zs.stride(), 4);
        let zs2 = ConvImpl::Fused
            .conv(&ys, &random_tensor((1, 8, 8), 4), KernelShape::K1, ConvStride::Two, &cm)
            .expect("conv");
        assert!(Arc::ptr_eq(&zs.coords, &zs2.coords));
    }

    #[test]
    fn sparse_generative_transpose_yields_children_with_their_weight() {
        let cm = CoordinateManager::new();
        let c = Arc::new(random_coords(200, 2, 1, 5).downsampled().expect("down"));
        let (n, c_in, c_out) = (c.len(), 3, 2);
        let xs = SparseTensor::new(random_tensor((n, c_in), 6), c.clone()).expect("xs");
        let w = random_tensor((8, c_in, c_out), 7);
        let ys = generative_conv_transpose(&xs, &w, &cm).expect("up");
        assert_eq!(ys.stride(), 1);
        assert_eq!(ys.len(), 8 * n);
        let x = xs.features.to_vec2::<f32>().expect("x");
        let y = ys.features.to_vec2::<f32>().expect("y");
        let wv = w.to_vec3::<f32>().expect("w");
        for i in 0..n {
            for k in 0..8 {
                let child = ys.coords.coords()[8 * i + k];
                let parent = c.coords()[i];
                let d = [(k >> 2) & 1, (k >> 1) & 1, k & 1].map(|v| v as i32);
                assert_eq!(child, [parent[0], parent[1] + d[0], parent[2] + d[1], parent[3] + d[2]]);
                for o in 0..c_out {
                    let expect: f32 = (0..c_in).map(|j| x[i][j] * wv[k][j][o]).sum();
                    assert!((y[8 * i + k][o] - expect).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn sparse_generative_transpose_k3_sums_every_cell_that_reaches_a_child() {
        let cm = CoordinateManager::new();
        let c = Arc::new(random_coords(200, 2, 1, 8).downsampled().expect("down"));
        let (n, c_in, c_out) = (c.len(), 3, 2);
        let xs = SparseTensor::new(random_tensor((n, c_in), 9), c.clone()).expect("xs");
        let w = random_tensor((27, c_in, c_out), 10);
        let ys = generative_conv_transpose_k3(&xs, &w, &cm).expect("up");
        assert_eq!(ys.stride(), 1);
        let x = xs.features.to_vec2::<f32>().expect("x");
        let y = ys.features.to_vec2::<f32>().expect("y");
        let wv = w.to_vec3::<f32>().expect("w");
        // By brute force: every (parent, offset) adds X[parent] · W_offset at parent + offset.
        let mut expect: std::collections::BTreeMap<[i32; 4], Vec<f32>> = std::collections::BTreeMap::new();
        for (i, p) in c.coords().iter().enumerate() {
            for (k, d) in KernelShape::K3.unit_offsets().iter().enumerate() {
                let child = [p[0], p[1] + d[0], p[2] + d[1], p[3] + d[2]];
                let e = expect.entry(child).or_insert_with(|| vec![0.0; c_out]);
                for (o, v) in e.iter_mut().enumerate() {
                    *v += (0..c_in).map(|j| x[i][j] * wv[k][j][o]).sum::<f32>();
                }
            }
        }
        assert_eq!(ys.len(), expect.len());
        assert!(ys.len() > 8 * n, "the kernel-3 set also reaches neighbours' children");
        for (r, child) in ys.coords.coords().iter().enumerate() {
            for o in 0..c_out {
                assert!((y[r][o] - expect[child][o]).abs() < 1e-4, "{child:?}");
            }
        }
    }

    #[test]
    fn sparse_union_add_and_prune() {
        let a_c = Arc::new(SparseCoords::new(vec![[0, 0, 0, 0], [0, 1, 0, 0]], 1).expect("a"));
        let b_c = Arc::new(SparseCoords::new(vec![[0, 2, 0, 0], [0, 1, 0, 0]], 1).expect("b"));
        let a = SparseTensor::new(Tensor::new(&[[1f32, 2.], [3., 4.]], &Device::Cpu).expect("t"), a_c).expect("a");
        let b = SparseTensor::new(Tensor::new(&[[10f32, 20.], [30., 40.]], &Device::Cpu).expect("t"), b_c).expect("b");
        let s = union_add(&a, &b).expect("add");
        assert_eq!(s.coords.coords(), &[[0, 0, 0, 0], [0, 1, 0, 0], [0, 2, 0, 0]]);
        assert_eq!(s.features.to_vec2::<f32>().expect("v"), vec![vec![1., 2.], vec![33., 44.], vec![10., 20.]]);
        let p = prune(&s, &[true, false, true]).expect("prune");
        assert_eq!(p.coords.coords(), &[[0, 0, 0, 0], [0, 2, 0, 0]]);
        assert_eq!(p.features.to_vec2::<f32>().expect("v"), vec![vec![1., 2.], vec![10., 20.]]);
        assert!(prune(&s, &[true]).is_err());
        let same = union_add(&a, &a).expect("add");
        assert!(Arc::ptr_eq(&same.coords, &a.coords));
    }
}
