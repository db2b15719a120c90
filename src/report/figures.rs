//! What the report's figures are drawn from beyond `report.json`: the evaluation's per-detection scores and
//! outcomes, the true positives' errors and the preview scenes ([`ReportFigures`]), and the precision–recall
//! curves made of them ([`NamedCurve`]).

use std::collections::BTreeMap;

use glam::Vec3;
use scenes::OcclusionLevel;

use crate::metrics::{average_precision, pr_curve, DetectionOutcome, PrPoint};
use crate::report::preview::ScenePreview;

/// What the plots need beyond `report.json`, gathered by the evaluation at the headline match radius.
#[derive(Clone, Debug, Default)]
pub struct ReportFigures {
    /// Match radius of the headline figures, metres.
    pub match_radius_m: f32,
    /// Every true positive's error `detected − truth` (metres, `base`) with its target's level, in scene order.
    pub tp_errors: Vec<(OcclusionLevel, Vec3)>,
    /// Every detection's score and what the matching made of it, in scene order.
    pub detections: Vec<(f32, DetectionOutcome)>,
    /// Scored targets per level.
    pub targets: BTreeMap<OcclusionLevel, usize>,
    /// Preview scenes: the first scene of each requested level, in level order.
    pub previews: Vec<ScenePreview>,
    /// Every target's and every detection's record, in scene order (`targets.jsonl`, `detections.jsonl`).
    pub records: (Vec<crate::report::records::TargetLine>, Vec<crate::report::records::DetectionLine>),
}

/// A named precision–recall curve with its average precision.
#[derive(Clone, Debug)]
pub struct NamedCurve {
    /// `unobstructed`, `slight`, `severe` or `overall`.
    pub name: &'static str,
    /// The curve, highest threshold first.
    pub points: Vec<PrPoint>,
    /// Its average precision ([`average_precision`]).
    pub ap: f64,
    /// Scored targets it is measured against.
    pub targets: usize,
}

impl ReportFigures {
    /// The precision–recall curves per scored level and overall. A level's curve takes its TPs and the FPs
    /// attributed to it; the overall curve takes all TPs and FPs (unattributed ones too); detections on hidden
    /// targets are in none.
    pub fn pr_curves(&self) -> Vec<NamedCurve> {
        let mut curves = Vec::new();
        for l in OcclusionLevel::SCORED {
            let dets: Vec<(f32, bool)> = self
                .detections
                .iter()
                .filter_map(|&(s, o)| match o {
                    DetectionOutcome::Tp(x) if x == l => Some((s, true)),
                    DetectionOutcome::Fp(Some(x)) if x == l => Some((s, false)),
                    _ => None,
                })
                .collect();
            let targets = self.targets.get(&l).copied().unwrap_or(0);
            let points = pr_curve(&dets, targets);
            curves.push(NamedCurve { name: l.name(), ap: average_precision(&points), points, targets });
        }
        let all: Vec<(f32, bool)> = self
            .detections
            .iter()
            .filter_map(|&(s, o)| match o {
                DetectionOutcome::Tp(_) => Some((s, true)),
                DetectionOutcome::Fp(_) => Some((s, false)),
                DetectionOutcome::Hidden => None,
            })
            .collect();
        let targets = self.targets.values().sum();
        let points = pr_curve(&all, targets);
        curves.push(NamedCurve { name: "overall", ap: average_precision(&points), points, targets });
        curves
    }
}
