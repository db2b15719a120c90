#!/usr/bin/env python3
"""Side-by-side speed of lychee-sim's point-cloud operations and Open3D's, in one sitting.

Interleaves the two programs (Open3D suite, then ours, per round and thread count) on the files of
shared/bench/data, and prints a Markdown table of the medians over rounds with the ratio
Open3D / lychee-sim (> 1: we are faster). Each program's own figure is already a median of its runs.

  python3 scripts/bench_vs_open3d.py --python VENV/bin/python --rounds 3 [--json OUT.json]

VENV is a virtual environment with `open3d-cpu==0.20.0 numpy embreex libusb-package` (see
shared/bench/README.md). Build lychee-sim first: `cargo build --release`.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(os.path.dirname(ROOT), "shared", "bench")
DATA = os.path.join(BENCH, "data")
BIN = os.path.join(ROOT, "target", "release", "lychee-sim")

# (row label, Open3D result name, our bench arguments, our output key, Open3D output key[, our line's name])
ROWS = [
    ("voxel_down_sample(0.01), 300k", "voxel_down_sample_0.01",
     ["voxel", "--input", os.path.join(DATA, "cloud300k.ply")], "n_out", "n_out"),
    ("remove_statistical_outlier(20, 2.0), 300k", "remove_statistical_outlier_20_2.0_full",
     ["sor", "--input", os.path.join(DATA, "cloud300k.ply")], "n_out", "n_out"),
    ("ICP point-to-point, 50k/50k, 30 iterations", "icp_point_to_point_50k_30iter",
     ["icp", "--source", os.path.join(DATA, "icp_source50k.ply"), "--target", os.path.join(DATA, "icp_target50k.ply")],
     "fitness", "fitness"),
    # `bench raycast` prints one line per camera: the sixth field picks ours by name. Each of our backends
    # (parry's BVH, the packet BVH and Embree) is compared with the same Open3D figure.
]
for _backend in ("parry", "bvh", "embree"):
    for _cam, _rays in (("kinect_nfov_640x576", "640x576 (368,640 rays)"), ("hd_1280x720", "1280x720 (921,600 rays)")):
        ROWS.append((f"cast_rays {_rays}, 200k triangles, ours: {_backend}", f"raycast_o3d_cast_{_cam}",
                     ["raycast", "--mesh", os.path.join(DATA, "mesh200k.ply"), "--camera",
                      os.path.join(DATA, "camera.json"), "--backend", _backend],
                     "n_hit", "n_hit", f"raycast_{_cam}"))


def run_open3d(python, threads, work):
    out = os.path.join(work, f"o3d_{threads}.json")
    cmd = [python, os.path.join(BENCH, "bench_open3d.py"), "--data-dir", os.path.join(work, "data"), "--out", out,
           "--threads", str(threads), "--no-embree"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    with open(out) as f:
        return {r["name"]: r for r in json.load(f)["results"]}


def run_ours(args, threads):
    """All the JSON lines of one `lychee-sim bench ARGS --threads N` run."""
    out = subprocess.run([BIN, "bench", *args, "--threads", str(threads)], check=True, capture_output=True,
                         text=True).stdout
    return [json.loads(line) for line in out.strip().splitlines()]


def pick_line(lines, args, pick):
    """The last line, or the one named `pick` for benches that print one line per case."""
    if not pick:
        return lines[-1]
    found = [r for r in lines if r.get("name") == pick[0]]
    if not found:
        sys.exit(f"error: `lychee-sim bench {' '.join(args)}` printed no line named {pick[0]}")
    return found[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--python", required=True, help="python of a venv with open3d-cpu 0.20.0")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", default="2,1")
    ap.add_argument("--json", help="also write the raw figures here")
    a = ap.parse_args()
    if not os.path.exists(BIN):
        sys.exit(f"error: {BIN} not found: run `cargo build --release` first")
    threads = [int(t) for t in a.threads.split(",")]
    o3d = {t: {r[0]: [] for r in ROWS} for t in threads}
    ours = {t: {r[0]: [] for r in ROWS} for t in threads}
    outs = {}
    with tempfile.TemporaryDirectory() as work:
        for k in range(a.rounds):
            for t in threads:
                print(f"round {k + 1}/{a.rounds}, {t} thread(s): Open3D", file=sys.stderr)
                res = run_open3d(a.python, t, work)
                for label, name, args, our_key, o3d_key, *_ in ROWS:
                    o3d[t][label].append(res[name]["median_s"])
                    outs.setdefault((label, "open3d"), res[name].get(o3d_key))
                print(f"round {k + 1}/{a.rounds}, {t} thread(s): lychee-sim", file=sys.stderr)
                cache = {}  # one run of a multi-line bench serves all its rows
                for label, name, args, our_key, o3d_key, *pick in ROWS:
                    if tuple(args) not in cache:
                        cache[tuple(args)] = run_ours(args, t)
                    r = pick_line(cache[tuple(args)], args, pick)
                    ours[t][label].append(r["median_s"])
                    outs.setdefault((label, "ours"), r.get(our_key))
    print("| operation | threads | Open3D 0.20 median (s) | lychee-sim median (s) | ratio | output (Open3D / ours) |")
    print("|---|---:|---:|---:|---:|---|")
    raw = []
    for label, name, *_ in ROWS:
        for t in threads:
            m_o, m_u = statistics.median(o3d[t][label]), statistics.median(ours[t][label])
            print(f"| {label} | {t} | {m_o:.4f} | {m_u:.4f} | {m_o / m_u:.2f}× | {outs[(label, 'open3d')]} / {outs[(label, 'ours')]} |")
            raw.append({"name": name, "row": label, "threads": t, "open3d_s": o3d[t][label], "ours_s": ours[t][label]})
    if a.json:
        with open(a.json, "w") as f:
            json.dump(raw, f, indent=1)


if __name__ == "__main__":
    main()
