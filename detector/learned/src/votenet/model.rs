//! The VoteNet network: a PointNet++ backbone (four set-abstraction and two feature-propagation layers) whose
//! seeds vote for object centres, the votes' aggregation into proposals, and the proposal head.

use candle_core::{Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{VoteNetConfig, ROOM_TO_CLUSTER};
use super::pointnet2::{farthest_point_sample, FeaturePropagation, NamedParts, PointSet, SetAbstraction, SharedMlp};
use crate::error::LearnedError;
use crate::sparse::SparseBatchNorm;
use crate::tensors::{const_var, normal_var, tensor_err};

/// How the aggregation picks its proposals (mmdetection3d's `sample_mod`): by farthest-point sampling of the
/// votes in training, of the seeds at test time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProposalSampling {
    /// FPS on the votes' positions (`vote`, training).
    Votes,
    /// FPS on the seeds' positions (`seed`, test).
    Seeds,
}

/// What the network predicts for a batch.
#[derive(Debug)]
pub struct VoteNetOutput {
    /// The seeds (the second feature-propagation layer's points), positions on the host.
    pub seeds: PointSet,
    /// The votes' positions, `(seeds, 3)`, metres.
    pub vote_xyz: Tensor,
    /// The proposals' aggregated positions (the sampled votes), `(proposals, 3)`, and where each scene's start.
    pub proposals: PointSet,
    /// Objectness logits (background, object), `(proposals, 2)`.
    pub objectness: Tensor,
    /// Predicted box centres, `(proposals, 3)`, metres.
    pub centers: Tensor,
    /// Predicted size residuals relative to the size template, `(proposals, 3)`: size = template · (1 + r).
    pub size_residuals: Tensor,
}

/// VoteNet.
#[derive(Debug)]
pub struct VoteNet {
    /// The configuration it was built from.
    pub config: VoteNetConfig,
    /// The four set-abstraction layers.
    pub sa: Vec<SetAbstraction>,
    /// The two feature-propagation layers (SA4 → SA3, then → SA2).
    pub fp: Vec<FeaturePropagation>,
    /// The voting module's hidden layers.
    pub vote_mlp: SharedMlp,
    /// Its output layer (offset and feature residual), weight `(c, 3 + c)` and bias.
    pub vote_out: (Var, Var),
    /// The vote aggregation.
    pub aggregation: SetAbstraction,
    /// The proposal head's shared layers.
    pub head_mlp: SharedMlp,
    /// Its output layer, weight `(c, 8)` and bias ([`VoteNetConfig::HEAD_OUTPUTS`]).
    pub head_out: (Var, Var),
}

impl VoteNet {
    /// A freshly initialised network (seeded Kaiming-normal layers, output layers N(0, 0.01²)).
    pub fn new(config: VoteNetConfig) -> Result<Self, LearnedError> {
        config.validate()?;
        let s = config.seed;
        let mut sa = Vec::with_capacity(4);
        let mut c_in = 1; // the height feature
        for k in 0..4 {
            sa.push(SetAbstraction {
                radius_m: config.sa_radius_m[k],
                samples: config.sa_samples[k],
                mlp: SharedMlp::new(3 + c_in, &config.sa_channels[k], s + 100 * (k as u64 + 1))?,
            });
            c_in = config.sa_channels[k][2];
        }
        let c = |k: usize| config.sa_channels[k][2];
        let fp0 = SharedMlp::new(c(3) + c(2), &config.fp_channels[0], s + 600)?;
        let fp1 = SharedMlp::new(config.fp_channels[0][1] + c(1), &config.fp_channels[1], s + 700)?;
        let seed_c = config.fp_channels[1][1];
        let vote_mlp = SharedMlp::new(seed_c, &config.vote_channels, s + 800)?;
        let vc = config.vote_channels[1];
        let agg_c = config.aggregation_channels[2];
        let head_mlp = SharedMlp::new(agg_c, &config.head_channels, s + 1000)?;
        let hc = config.head_channels[1];
        Ok(Self {
            sa,
            fp: vec![FeaturePropagation { mlp: fp0 }, FeaturePropagation { mlp: fp1 }],
            vote_out: (normal_var(&[vc, 3 + seed_c], 0.01, s + 850)?, const_var(&[3 + seed_c], 0.0)?),
            vote_mlp,
            aggregation: SetAbstraction {
                radius_m: config.aggregation_radius_m,
                samples: config.aggregation_samples,
                mlp: SharedMlp::new(3 + seed_c, &config.aggregation_channels, s + 900)?,
            },
            head_mlp,
            head_out: (
                normal_var(&[hc, VoteNetConfig::HEAD_OUTPUTS], 0.01, s + 1050)?,
                const_var(&[VoteNetConfig::HEAD_OUTPUTS], 0.0)?,
            ),
            config,
        })
    }

    /// Runs the network on a batch of scenes (`scenes[b]`: positions, metres, z up), each already sampled to
    /// [`VoteNetConfig::input_points`] ([`sample_points`]). `train` selects batch statistics.
    pub fn forward(
        &self,
        scenes: &[Vec<[f32; 3]>],
        sampling: ProposalSampling,
        train: bool,
    ) -> Result<VoteNetOutput, LearnedError> {
        const OP: &str = "VoteNet::forward";
        let t = tensor_err(OP);
        if scenes.is_empty() || scenes.iter().any(Vec::is_empty) {
            return Err(LearnedError::Sparse { operation: OP, reason: "an empty scene".into() });
        }
        let input = input_set(scenes)?;
        let mut levels = vec![input];
        for (k, layer) in self.sa.iter().enumerate() {
            let prev = &levels[k];
            let centroids: Vec<Vec<u32>> = (0..prev.batch_size())
                .map(|b| farthest_point_sample(prev.scene(b), self.config.sa_points[k]))
                .collect();
            let next = layer.forward(prev, &centroids, train)?;
            levels.push(next);
        }
        let l3 = self.fp[0].forward(&levels[3], &levels[4], train)?;
        let seeds = self.fp[1].forward(&levels[2], &l3, train)?;
        let seed_f =
            seeds.features.clone().ok_or(LearnedError::Sparse { operation: OP, reason: "no seed features".into() })?;
        // Voting: an offset and a feature residual per seed; the vote features are L2-normalised.
        let h = self.vote_mlp.forward(&seed_f, train)?;
        let out = h
            .matmul(self.vote_out.0.as_tensor())
            .and_then(|y| y.broadcast_add(self.vote_out.1.as_tensor()))
            .map_err(&t)?;
        let c = seed_f.dims()[1];
        // Offsets come out in room units, as the authors' layers would predict them, scaled to the cluster.
        let offsets = out.narrow(1, 0, 3).and_then(|o| o.affine(f64::from(ROOM_TO_CLUSTER), 0.0)).map_err(&t)?;
        let vote_xyz = (&seeds.xyz + offsets).map_err(&t)?;
        let vote_f = (&seed_f + out.narrow(1, 3, c).map_err(&t)?).map_err(&t)?;
        let norm = vote_f.sqr().and_then(|x| x.sum_keepdim(1)?.sqrt()?.affine(1.0, 1e-12)).map_err(&t)?;
        let vote_f = vote_f.broadcast_div(&norm).map_err(&t)?;
        let vote_host: Vec<[f32; 3]> =
            vote_xyz.detach().to_vec2::<f32>().map_err(&t)?.into_iter().map(|v| [v[0], v[1], v[2]]).collect();
        let votes =
            PointSet { xyz: vote_xyz.clone(), host: vote_host, features: Some(vote_f), offsets: seeds.offsets.clone() };
        let centroids: Vec<Vec<u32>> = (0..votes.batch_size())
            .map(|b| {
                let from = match sampling {
                    ProposalSampling::Votes => votes.scene(b),
                    ProposalSampling::Seeds => seeds.scene(b),
                };
                farthest_point_sample(from, self.config.proposals)
            })
            .collect();
        let proposals = self.aggregation.forward(&votes, &centroids, train)?;
        let pf = proposals
            .features
            .clone()
            .ok_or(LearnedError::Sparse { operation: OP, reason: "no proposal features".into() })?;
        let h = self.head_mlp.forward(&pf, train)?;
        let y = h
            .matmul(self.head_out.0.as_tensor())
            .and_then(|y| y.broadcast_add(self.head_out.1.as_tensor()))
            .map_err(&t)?;
        Ok(VoteNetOutput {
            objectness: y.narrow(1, 0, 2).map_err(&t)?,
            centers: (&proposals.xyz
                + y.narrow(1, 2, 3).and_then(|o| o.affine(f64::from(ROOM_TO_CLUSTER), 0.0)).map_err(&t)?)
            .map_err(&t)?,
            size_residuals: y.narrow(1, 5, 3).map_err(&t)?,
            seeds,
            vote_xyz,
            proposals,
        })
    }

    /// Every trainable variable with its name, in a fixed order.
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        self.named().0
    }

    /// Every batch norm with its name, in a fixed order.
    pub fn named_norms(&self) -> Vec<(String, &SparseBatchNorm)> {
        self.named().1
    }

    fn named(&self) -> NamedParts<'_> {
        let mut mlps: Vec<(String, &SharedMlp)> = Vec::new();
        mlps.extend(self.sa.iter().enumerate().map(|(k, sa)| (format!("sa{}", k + 1), &sa.mlp)));
        mlps.extend(self.fp.iter().enumerate().map(|(k, fp)| (format!("fp{}", k + 1), &fp.mlp)));
        mlps.push(("vote".into(), &self.vote_mlp));
        mlps.push(("aggregation".into(), &self.aggregation.mlp));
        mlps.push(("head".into(), &self.head_mlp));
        let (mut vars, mut norms) = (Vec::new(), Vec::new());
        for (prefix, mlp) in mlps {
            let (v, n) = mlp.named(&prefix);
            vars.extend(v);
            norms.extend(n);
        }
        for (name, (w, b)) in [("vote.out", &self.vote_out), ("head.out", &self.head_out)] {
            vars.push((format!("{name}.weight"), w));
            vars.push((format!("{name}.bias"), b));
        }
        (vars, norms)
    }

    /// The trainable variables, in the order of [`Self::named_vars`].
    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v.clone()).collect()
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.named_vars().iter().map(|(_, v)| v.elem_count()).sum()
    }
}

/// The batch's input set: positions, and the height above the floor as the one feature (VoteNet's
/// `shift_height`: z minus the 0.99th percentile of the scene's z), in room units (÷ [`ROOM_TO_CLUSTER`]).
fn input_set(scenes: &[Vec<[f32; 3]>]) -> Result<PointSet, LearnedError> {
    let t = tensor_err("VoteNet::input");
    let mut host = Vec::new();
    let mut height = Vec::new();
    let mut offsets = vec![0];
    for s in scenes {
        let mut z: Vec<f32> = s.iter().map(|p| p[2]).collect();
        z.sort_by(f32::total_cmp);
        let floor = z[((z.len() - 1) as f32 * 0.0099).round() as usize];
        host.extend_from_slice(s);
        height.extend(s.iter().map(|p| (p[2] - floor) / ROOM_TO_CLUSTER));
        offsets.push(host.len());
    }
    let n = host.len();
    let xyz =
        Tensor::from_vec(host.iter().flatten().copied().collect::<Vec<f32>>(), (n, 3), &Device::Cpu).map_err(&t)?;
    let features = Tensor::from_vec(height, (n, 1), &Device::Cpu).map_err(&t)?;
    Ok(PointSet { xyz, host, features: Some(features), offsets })
}

/// The seed of the draw [`sample_points`] makes from `points`: an FNV-1a hash of the points' bits mixed with
/// `seed`, so the same cloud is drawn the same way in training and at inference, and a cloud augmented afresh is
/// drawn afresh.
#[must_use]
pub fn sampling_seed(points: &[[f32; 3]], seed: u64) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in points.iter().flatten() {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h ^ seed
}

/// `n` points of `points` drawn from `seed` (mmdetection3d's `PointSample`): without replacement when there are
/// at least `n`, otherwise every point once and the rest drawn with replacement.
#[must_use]
pub fn sample_points(points: &[[f32; 3]], n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = points.len();
    if m == 0 {
        return Vec::new();
    }
    if m >= n {
        let mut idx: Vec<usize> = (0..m).collect();
        for i in 0..n {
            let j = rng.random_range(i..m);
            idx.swap(i, j);
        }
        idx[..n].iter().map(|&i| points[i]).collect()
    } else {
        let mut out = points.to_vec();
        out.extend((m..n).map(|_| points[rng.random_range(0..m)]));
        out
    }
}
