#!/usr/bin/env python3
"""The training-box pilots' figures as one JSON record (kept as docs/results/box-pilots.json, whose tables
tests/readme_figures.rs renders): for every run folder OUT_DIR/MODEL-wW[TAG] that scripts/box_size_pilot.sh made,
the model, the box W x W x 2W, the tag, and from its history.json the best validation epoch, its F1 and the
training positives per box at that epoch.

    scripts/pilot_summary.py OUT_DIR > docs/results/box-pilots.json
"""
import json
import pathlib
import re
import sys


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    out = pathlib.Path(sys.argv[1])
    runs = []
    for run in sorted(out.iterdir()):
        m = re.fullmatch(r"(?P<model>[a-z0-9-]+?)-w(?P<w>[0-9.]+)(?P<tag>-.*)?", run.name)
        history = run / "history.json"
        if not m or not history.is_file():
            continue
        epochs = json.loads(history.read_text())
        if not epochs:
            continue
        best = max(epochs, key=lambda e: (e["val_f1"], -e["epoch"]))
        w = float(m["w"])
        runs.append({
            "model": m["model"],
            "tag": (m["tag"] or "").lstrip("-"),
            "box_m": [w, w, round(2 * w, 6)],
            "epochs": len(epochs),
            "best_epoch": best["epoch"],
            "val_f1": best["val_f1"],
            "val_threshold": best["val_threshold"],
            "positives_per_box": best["positives_per_box"],
        })
    if not runs:
        print(f"{out}: no pilot runs (MODEL-wW folders with a history.json)", file=sys.stderr)
        return 1
    json.dump({"format": "lychee-sim box pilot 1", "runs": runs}, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
