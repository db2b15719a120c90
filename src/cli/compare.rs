//! `lychee-sim compare`: the paper's Table 1 in simulation — trained detectors and the geometric baseline
//! scored on one held-out set, with intervals, paired differences and the paper's pairwise orders
//! (docs/learned-detector.md).

use std::path::PathBuf;

use anyhow::Result;
use lychee_sim::runner::RunContext;
use lychee_sim::scenario::Scenario;
use lychee_sim::train::comparison::{compare, default_rows, markdown, RowSpec};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario whose pipeline and match radius the test set is read and scored with (`paper` or a TOML
    /// file): the set's own.
    #[arg(long, default_value = "paper")]
    scenario: String,
    /// The test set: a folder `lychee-sim generate` wrote (every complete scene is scored).
    #[arg(long, value_name = "DIR")]
    test_from_set: PathBuf,
    /// A row: DETECTOR (a built-in detector, learned ones with their shipped weights), LABEL=DETECTOR or
    /// LABEL=DETECTOR@WEIGHTS. Repeatable; default: fcaf3d-lychee, fcaf3d, tr3d, votenet, geometric. Rows
    /// labelled with Table 1's model names are compared with the paper.
    #[arg(long = "row", value_name = "ROW", value_parser = RowSpec::parse)]
    rows: Vec<RowSpec>,
    /// Output folder: comparison.json, comparison.md and ROW/test_scenes.json.
    #[arg(long, default_value = "out/compare")]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let ctx = RunContext::new(Scenario::load(&args.scenario)?)?;
    let rows = if args.rows.is_empty() { default_rows() } else { args.rows };
    let comparison = compare(&ctx, &args.test_from_set, &rows, &args.out)?;
    print!("{}", markdown(&comparison));
    println!("→ {}", args.out.join("comparison.json").display());
    Ok(())
}
