//! The result tables of the README and the guides in `docs/` are the `report.json` files (and the ablation's
//! `ablation.json` and the comparison's `comparison.json`, rendered as `ablate` and `compare` render them, and
//! the training-box pilots' `box-pilots.json` from `scripts/pilot_summary.py`) kept in `docs/results/`: every block between
//! `<!-- results: docs/results/NAME.json -->` and `<!-- /results -->` must be the table this test renders from
//! that file, and every file there must be shown somewhere.
//! `LYCHEE_SIM_BLESS=1 cargo test --test readme_figures` rewrites the blocks from the files (after a new
//! measurement is copied into `docs/results/`).

use std::fmt::Write as _;
use std::path::Path;

const OPEN: &str = "<!-- results: ";
const CLOSE: &str = "<!-- /results -->";

/// The table of one `report.json`: per level and overall, counts, rates, the ±15 mm share and cut success.
fn table(report: &serde_json::Value) -> String {
    let mut s = String::from("| detector | seed | level | targets | TP | FP | FN | precision | recall | F1 | TPs within ±15 mm | cut success |\n");
    s.push_str("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    let detector = report["detector"].as_str().unwrap_or("?");
    let seed = &report["seed"];
    for level in ["unobstructed", "slight", "severe", "overall"] {
        let l = if level == "overall" { &report["overall"] } else { &report["levels"][level] };
        let f = |k: &str| l[k].as_f64().unwrap_or(f64::NAN);
        let name = if level == "overall" { "**overall**".to_string() } else { level.to_string() };
        let _ = writeln!(
            s,
            "| {detector} | {seed} | {name} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.1} % | {:.3} |",
            l["targets"],
            l["tp"],
            l["fp"],
            l["fn"],
            f("precision"),
            f("recall"),
            f("f1"),
            100.0 * l["loc_error_m"]["within_15mm"].as_f64().unwrap_or(f64::NAN),
            f("cut_success"),
        );
    }
    s
}

/// The table of the training-box pilots' record (`scripts/pilot_summary.py`): one row per pilot run.
fn pilot_table(record: &serde_json::Value) -> String {
    let mut s = String::from(
        "| model | variant | training box (cm) | epochs | best epoch | positives per box | validation F1 |\n",
    );
    s.push_str("|---|---|---|---:|---:|---:|---:|\n");
    for run in record["runs"].as_array().expect("a pilot record's `runs`") {
        let f = |k: &str| run[k].as_f64().unwrap_or(f64::NAN);
        let b = |i: usize| 100.0 * run["box_m"][i].as_f64().unwrap_or(f64::NAN);
        let tag = run["tag"].as_str().unwrap_or("");
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} × {:.0} × {:.0} | {} | {} | {:.1} | {:.3} |",
            run["model"].as_str().unwrap_or("?"),
            if tag.is_empty() { "–" } else { tag },
            b(0),
            b(1),
            b(2),
            run["epochs"],
            run["best_epoch"],
            f("positives_per_box"),
            f("val_f1"),
        );
    }
    s
}

/// The page with every results block rendered from its file, and the files it shows.
fn rendered(root: &Path, readme: &str) -> (String, Vec<String>) {
    let mut out = String::new();
    let mut shown = Vec::new();
    let mut rest = readme;
    while let Some(start) = rest.find(OPEN) {
        let after = &rest[start + OPEN.len()..];
        let name_end = after.find(" -->").expect("a results marker ends with ` -->`");
        let name = after[..name_end].trim().to_string();
        let body_start = start + OPEN.len() + name_end + " -->".len();
        let close = rest[body_start..].find(CLOSE).unwrap_or_else(|| panic!("results block {name} is not closed"));
        let bytes = std::fs::read(root.join(&name))
            .unwrap_or_else(|e| panic!("README shows {name}, which cannot be read: {e}"));
        let report: serde_json::Value = serde_json::from_slice(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        out.push_str(&rest[..body_start]);
        out.push('\n');
        let format = report.get("format").and_then(|f| f.as_str());
        if format == Some("lychee-sim box pilot 1") {
            out.push_str(&pilot_table(&report));
        } else if format == Some(lychee_sim::train::comparison::COMPARISON_FORMAT) {
            let t =
                lychee_sim::train::comparison::markdown_of_record(&report).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            out.push_str(&t);
        } else if report.get("rows").is_some() {
            let t = lychee_sim::train::ablate::table_of_record(&report).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            out.push_str(&t);
        } else {
            out.push_str(&table(&report));
        }
        out.push_str(CLOSE);
        rest = &rest[body_start + close + CLOSE.len()..];
        shown.push(name);
    }
    out.push_str(rest);
    (out, shown)
}

/// The README and every guide in `docs/`, relative to the repository root.
fn pages(root: &Path) -> Vec<String> {
    let mut pages: Vec<String> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .filter_map(|e| e.ok())
        .map(|e| format!("docs/{}", e.file_name().to_string_lossy()))
        .filter(|n| n.ends_with(".md"))
        .collect();
    pages.sort();
    pages.insert(0, "README.md".into());
    pages
}

#[test]
fn readme_tables_are_the_kept_reports() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bless = std::env::var("LYCHEE_SIM_BLESS").is_ok_and(|v| v == "1");
    let mut shown = Vec::new();
    let mut stale = Vec::new();
    let mut readme_shows = Vec::new();
    for page in pages(root) {
        let text = std::fs::read_to_string(root.join(&page)).unwrap_or_else(|e| panic!("{page}: {e}"));
        let (want, names) = rendered(root, &text);
        if page == "README.md" {
            readme_shows.clone_from(&names);
        }
        shown.extend(names);
        if want != text {
            if bless {
                std::fs::write(root.join(&page), &want).unwrap_or_else(|e| panic!("rewrite {page}: {e}"));
            } else {
                let line = want.lines().zip(text.lines()).position(|(a, b)| a != b).map_or(0, |i| i + 1);
                stale.push(format!("{page} (first at line {line})"));
            }
        }
    }
    if bless {
        return;
    }
    let mut kept: Vec<String> = std::fs::read_dir(root.join("docs/results"))
        .expect("docs/results")
        .filter_map(|e| e.ok())
        .map(|e| format!("docs/results/{}", e.file_name().to_string_lossy()))
        .filter(|n| n.ends_with(".json"))
        .collect();
    kept.sort();
    for k in &kept {
        assert!(shown.contains(k), "{k} is kept but no table of the README or docs/ shows it");
    }
    for default_eval in [
        "docs/results/eval-geometric-seed2023.json",
        "docs/results/eval-fcaf3d-lychee-seed2023.json",
        "docs/results/eval-geometric-seed2024.json",
        "docs/results/eval-fcaf3d-lychee-seed2024.json",
    ] {
        assert!(
            shown.contains(&default_eval.to_string()),
            "no table shows {default_eval} (a default eval of a detector)"
        );
    }
    for headline in ["docs/results/eval-geometric-seed2023.json", "docs/results/eval-fcaf3d-lychee-seed2023.json"] {
        assert!(readme_shows.contains(&headline.to_string()), "the README's headline table of {headline} is missing");
    }
    assert!(
        stale.is_empty(),
        "result tables differ from docs/results/ in {}; re-measure, or bless with LYCHEE_SIM_BLESS=1",
        stale.join(", ")
    );
}
