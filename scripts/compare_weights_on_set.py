#!/usr/bin/env python3
"""Two or more fcaf3d-lychee weight files on the aimed scenes of a generated set (a validation set: never eval's).

Each file's network runs on every scene's cloud as detectors get it (`lychee_sim.read_set`, the stitched cloud
voxelised as the pipeline does) with its own `.detector.json` threshold; detections are matched greedily by score to
the scene's non-hidden targets within 2 cm, and the script prints TP / FP / FN, precision, recall and F1 with recall
per measured level. Scenes the robot did not aim at have no cloud and are left out (every file misses them alike).
Needs the Python package (`pip install ./python`).

Usage: scripts/compare_weights_on_set.py SET_DIR WEIGHTS.safetensors [WEIGHTS.safetensors ...]
"""
import sys

import numpy as np

import lychee_sim

MATCH_RADIUS_M = 0.02


def main(argv):
    if len(argv) < 2:
        raise SystemExit(__doc__)
    root, weights = argv[0], argv[1:]
    counts = {w: [0, 0, 0] for w in weights}
    by_level = {w: {} for w in weights}
    scenes = 0
    for e in lychee_sim.read_set(root):
        if not e.aimed:
            continue
        scenes += 1
        targets = [t for t in e.targets if t["measured_level"] != "hidden"]
        points = np.array([t["picking_point"] for t in targets], dtype=np.float64).reshape(-1, 3)
        for w in weights:
            d = lychee_sim.detect(e.cloud, "fcaf3d-lychee", weights=w)
            d = d[np.argsort(-d[:, 3], kind="stable")]
            matched = np.zeros(len(points), dtype=bool)
            for row in d:
                if len(points) == 0:
                    break
                dist = np.linalg.norm(points - row[:3], axis=1)
                dist[matched] = np.inf
                j = int(np.argmin(dist))
                if dist[j] <= MATCH_RADIUS_M:
                    matched[j] = True
            tp = int(matched.sum())
            c = counts[w]
            c[0] += tp
            c[1] += len(d) - tp
            c[2] += len(points) - tp
            for t, m in zip(targets, matched):
                level = by_level[w].setdefault(t["measured_level"], [0, 0])
                level[0] += int(m)
                level[1] += 1
    print(f"{scenes} aimed scenes of {root}, matched at {MATCH_RADIUS_M} m")
    for w, (tp, fp, fn) in counts.items():
        p = tp / max(tp + fp, 1)
        r = tp / max(tp + fn, 1)
        f1 = 2 * p * r / max(p + r, 1e-12)
        recall = ", ".join(f"{k} {v[0] / v[1]:.3f}" for k, v in sorted(by_level[w].items()))
        print(f"{w}: TP {tp} FP {fp} FN {fn}, precision {p:.3f}, recall {r:.3f}, F1 {f1:.3f}; recall {recall}")


if __name__ == "__main__":
    main(sys.argv[1:])
