"""Two detectors usable both ways: as callables for `lychee_sim.evaluate`, and as an external program for
`eval --detector cmd:"python3 numpy_detector.py [--geometric]"` (reads cloud.ply, writes detections.json). The
tests score each both ways and compare the reports.

- `detect`: numpy alone. It is not a good detector: it lifts the centroids of the three most populated 5 cm cells
  of reddish points. Every step runs in float32 on the same values either way, so both ways give the same
  detections bit for bit.
- `detect_geometric`: the package's geometric baseline (`lychee_sim.detect`), with stem axes, so that the
  comparison also covers true positives and the cut test's use of the axis.
"""
import json
import sys

import numpy as np

CELL_M = np.float32(0.05)
LIFT_M = np.float32(0.03)


def detect(cloud):
    """N×6 float32 (x y z, r g b in 0-1) → M×4 float32 (x y z score)."""
    cloud = np.asarray(cloud, dtype=np.float32)
    xyz, rgb = cloud[:, :3], cloud[:, 3:]
    red = xyz[rgb[:, 0] > rgb[:, 1] + np.float32(0.1)]
    if len(red) == 0:
        return np.zeros((0, 4), dtype=np.float32)
    cells = np.floor(red / CELL_M).astype(np.int64)
    keys, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    order = np.lexsort((keys[:, 2], keys[:, 1], keys[:, 0], -counts))[:3]
    out = []
    for k in order:
        members = red[inverse == k]
        centre = members.sum(axis=0, dtype=np.float32) / np.float32(len(members))
        centre[2] += LIFT_M
        score = np.float32(counts[k]) / np.float32(counts.max())
        out.append([centre[0], centre[1], centre[2], score])
    return np.array(out, dtype=np.float32)


def detect_geometric(cloud):
    """N×6 float32 → M×7 float32 (x y z score, stem axis): the geometric baseline through the package."""
    import lychee_sim

    return lychee_sim.detect(cloud, "geometric")


def read_cloud_ply(path):
    """The external-detector cloud: binary little-endian PLY, float x y z then uchar red green blue."""
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline().decode("ascii").strip()
            header.append(line)
            if line == "end_header":
                break
        count = next(int(h.split()[2]) for h in header if h.startswith("element vertex"))
        dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"), ("b", "u1")])
        data = np.frombuffer(f.read(dtype.itemsize * count), dtype=dtype, count=count)
    cloud = np.empty((count, 6), dtype=np.float32)
    for i, k in enumerate("xyz"):
        cloud[:, i] = data[k]
    for i, k in enumerate("rgb"):
        cloud[:, 3 + i] = data[k].astype(np.float32) / np.float32(255.0)
    return cloud


def main(argv):
    geometric = argv[:1] == ["--geometric"]
    input_ply, output_json = argv[1:] if geometric else argv
    cloud = read_cloud_ply(input_ply)
    dets = detect_geometric(cloud) if geometric else detect(cloud)
    records = []
    for row in dets:
        point = [float(v) for v in row[:3]]
        record = {"picking_point_in_base": point, "box_center_in_base": point,
                  "box_size_m": [0.02, 0.02, 0.04], "score": float(row[3])}
        if len(row) == 7 and not np.isnan(row[4:]).all():
            record["stem_axis_in_base"] = [float(v) for v in row[4:]]
        records.append(record)
    with open(output_json, "w") as f:
        json.dump(records, f)


if __name__ == "__main__":
    main(sys.argv[1:])
