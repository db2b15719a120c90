#!/usr/bin/env python3
"""An example external detector for `lychee-sim eval --detector cmd:"python3 assets/detectors/centroid.py"`.

It shows the contract (docs/eval.md, "External detectors"), not a useful detector: it reads the stitched cloud
(binary little-endian PLY, x y z float32 metres in the arm base frame, then colour), and reports one picking
point at the mean of the reddish (fruit-coloured) points lifted by `--lift` metres, score 0.5. Standard library
only, so it runs wherever Python 3 does.

Usage: centroid.py [--lift M] INPUT.ply OUTPUT.json
"""
import json
import struct
import sys

SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
         "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
CODES = {"char": "b", "uchar": "B", "int8": "b", "uint8": "B", "short": "h", "ushort": "H", "int16": "h",
         "uint16": "H", "int": "i", "uint": "I", "int32": "i", "uint32": "I", "float": "f", "float32": "f",
         "double": "d", "float64": "d"}


def read_ply(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise SystemExit(f"{path}: not a PLY file")
        count, props, fmt = 0, [], None
        while True:
            line = f.readline().decode("ascii").split()
            if not line:
                continue
            if line[0] == "format":
                fmt = line[1]
            elif line[0] == "element" and line[1] == "vertex":
                count = int(line[2])
            elif line[0] == "property" and line[1] != "list":
                props.append((line[2], line[1]))
            elif line[0] == "end_header":
                break
        if fmt != "binary_little_endian":
            raise SystemExit(f"{path}: expected binary_little_endian, got {fmt}")
        record = struct.Struct("<" + "".join(CODES[t] for _, t in props))
        names = [n for n, _ in props]
        data = f.read(record.size * count)
        return [dict(zip(names, record.unpack_from(data, i * record.size))) for i in range(count)]


def main(argv):
    lift = 0.0
    if len(argv) >= 2 and argv[0] == "--lift":
        lift, argv = float(argv[1]), argv[2:]
    if len(argv) != 2:
        raise SystemExit(__doc__)
    points = read_ply(argv[0])
    red = [p for p in points if p.get("red", 0) > p.get("green", 0) + 30] or points
    detections = []
    if red:
        c = [sum(p[k] for p in red) / len(red) for k in ("x", "y", "z")]
        c[2] += lift
        detections.append({"picking_point_in_base": c, "box_center_in_base": c,
                           "box_size_m": [0.02, 0.02, 0.04], "score": 0.5})
    with open(argv[1], "w") as f:
        json.dump(detections, f)


if __name__ == "__main__":
    main(sys.argv[1:])
