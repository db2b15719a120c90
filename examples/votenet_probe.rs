//! A diagnostic of VoteNet's overfit check (docs/learned-detector.md): trains VoteNet on the first scenes of a
//! generated set, as `train --no-augment` does, and every few steps scores those same scenes twice, with the
//! batch norms in training mode (the scene's own statistics) and in evaluation mode (the running ones), so that
//! the gap between the two shows. Per mode: the best F1 over the validation thresholds (eval's matching), the
//! targets with a detection within the match radius at any score, and the mean object probability of the
//! positive and the negative proposals.
//!
//! ```text
//! cargo run --release --example votenet_probe -- SET SCENES STEPS EVERY BOX_W LR [BATCH] [room]
//! ```
//!
//! `room`: the vote and centre losses in room units (`VoteNetConfig::room_unit_losses`).

use anyhow::{Context, Result};
use learned::fcaf3d::AdamW;
use learned::fcaf3d::TrainSample;
use learned::votenet::{inference, sample_points, sampling_seed, ProposalSampling, VoteNet, VoteNetConfig};
use lychee_sim::metrics::ScoredDetection;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;
use lychee_sim::train::best_threshold;
use lychee_sim::train::samples::{load_set, CloudInput, Sample};

/// What one mode does on the probed scenes.
struct ModeFigures {
    best_f1: f64,
    best_threshold: f32,
    reached: usize,
    targets: usize,
    p_positive: f32,
    p_negative: f32,
}

/// `scenes[k]` with its training sample `samples[k]`.
fn probe(
    model: &VoteNet,
    scenes: &[&Sample],
    samples: &[TrainSample],
    train_mode: bool,
    radius_m: f32,
) -> Result<ModeFigures> {
    let cfg = &model.config;
    let (mut all_targets, mut all_dets, mut reached, mut targets) = (Vec::new(), Vec::new(), 0, 0);
    let (mut p_pos, mut n_pos, mut p_neg, mut n_neg) = (0f32, 0usize, 0f32, 0usize);
    for (s, ts) in scenes.iter().zip(samples) {
        let inputs = [sample_points(&ts.points, cfg.input_points, sampling_seed(&ts.points, cfg.seed))];
        let out = model.forward(&inputs, ProposalSampling::Seeds, train_mode)?;
        let obj = out.objectness.to_vec2::<f32>()?;
        for (r, q) in out.proposals.host.iter().enumerate() {
            let d = ts.boxes.iter().map(|b| learned::fcaf3d::boxes::distance2(b.center_m, *q).sqrt());
            let d = d.fold(f32::INFINITY, f32::min);
            let p = 1.0 / (1.0 + (obj[r][0] - obj[r][1]).exp());
            if d < cfg.pos_distance_m {
                (p_pos, n_pos) = (p_pos + p, n_pos + 1);
            } else if d > cfg.neg_distance_m {
                (p_neg, n_neg) = (p_neg + p, n_neg + 1);
            }
        }
        let dets: Vec<ScoredDetection> =
            inference::detect(&out, &inputs, &inference::inference_config(), cfg.train_box())?
                .remove(0)
                .iter()
                .map(|d| ScoredDetection {
                    picking_point: glam::Vec3::from_array(d.picking_point_in_base),
                    score: d.score,
                })
                .collect();
        let scored = s.scored_targets();
        for t in scored.iter().filter(|t| t.level.is_some()) {
            targets += 1;
            reached += usize::from(dets.iter().any(|d| d.picking_point.distance(t.picking_point) <= radius_m));
        }
        all_targets.push(scored);
        all_dets.push(dets);
    }
    let (threshold, f1, _) = best_threshold(&all_targets, &all_dets, radius_m);
    Ok(ModeFigures {
        best_f1: f1,
        best_threshold: threshold,
        reached,
        targets,
        p_positive: p_pos / n_pos.max(1) as f32,
        p_negative: p_neg / n_neg.max(1) as f32,
    })
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [set, scenes, steps, every, box_w, lr, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: votenet_probe SET SCENES STEPS EVERY BOX_W LR [BATCH] [room]");
    };
    let (scenes, steps, every): (usize, usize, usize) = (scenes.parse()?, steps.parse()?, every.parse()?);
    let (box_w, lr): (f32, f64) = (box_w.parse()?, lr.parse()?);
    let batch: usize = rest.first().map_or(Ok(1), |b| b.parse()).context("BATCH")?;
    let ctx = RunContext::new(Scenario::load("assets/scenarios/paper-mix.toml")?)?;
    let set = load_set(&ctx, std::path::Path::new(set), CloudInput::Voxelised, &|| {})?;
    let chosen: Vec<&Sample> = set.iter().filter(|s| !s.cloud.is_empty()).take(scenes).collect();
    let room_unit_losses = match rest.get(1).map(String::as_str) {
        None => false,
        Some("room") => true,
        Some(other) => anyhow::bail!("the eighth argument is `room` or nothing, not `{other}`"),
    };
    let config =
        VoteNetConfig { train_box_m: Some([box_w, box_w, 2.0 * box_w]), room_unit_losses, ..VoteNetConfig::cpu() };
    let samples: Vec<_> = chosen.iter().map(|s| s.train_sample(config.train_box())).collect();
    let model = VoteNet::new(config)?;
    let mut opt = AdamW::new(model.vars(), lr, 1e-4, 10.0);
    let t0 = std::time::Instant::now();
    for step in 1..=steps {
        let b: Vec<_> = (0..batch).map(|k| &samples[((step - 1) * batch + k) % samples.len()]).collect();
        let st = learned::votenet::train::train_step(&model, &mut opt, &b)?;
        if step % every != 0 && step != steps {
            continue;
        }
        let f = &st.losses;
        println!(
            "step {step} ({:.0} s): loss {:.3} (vote {:.3}, objectness {:.3}, centre and size {:.4}), {:.1} positives/box",
            t0.elapsed().as_secs_f64(),
            f.loss,
            f.vote,
            f.focal,
            f.bbox,
            st.n_pos as f32 / st.n_boxes.max(1) as f32
        );
        for train_mode in [true, false] {
            let m = probe(&model, &chosen, &samples, train_mode, ctx.scenario.match_radius_m)?;
            println!(
                "  {}: F1 {:.3} at score ≥ {:.2}; {} of {} targets with a detection within the radius; object probability: positives {:.2}, negatives {:.2}",
                if train_mode { "training-mode norms" } else { "evaluation-mode norms" },
                m.best_f1,
                m.best_threshold,
                m.reached,
                m.targets,
                m.p_positive,
                m.p_negative
            );
        }
    }
    Ok(())
}
