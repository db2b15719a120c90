#!/usr/bin/env python3
"""An adversarial external detector: it hunts for scene truth wherever a program run by
`lychee-sim eval --detector cmd:"..."` could find it, and fails (exit 1, one line per finding on stderr)
when it finds any. Used by tests/external_detector.rs; docs/eval.md, "External detectors" is the contract it checks.

It looks at:
- the PLY header of its input: any property besides `x y z` float and `red green blue` uchar (labels,
  instances, normals), any element besides `vertex`;
- its environment: any variable whose name says "seed", any `LYCHEE_SIM_*` variable beyond the four of the
  contract, a scene id that is a plain number;
- its arguments: anything beyond its own `--log DIR` and the input and output paths;
- its working folder (must be empty) and the folder of its input (only `cloud.ply`).

With `--log DIR` it also writes `DIR/<scene id>.json`: every number in its environment and arguments and the
scene id, so the test can check that none of them is a scene seed it could rebuild the scene from. When it
finds nothing it reports one picking point (the centroid of the reddish points), so the eval scores.

Usage: adversarial_detector.py [--log DIR] INPUT.ply OUTPUT.json
"""
import json
import os
import re
import struct
import sys

CONTRACT_ENV = {"LYCHEE_SIM_INPUT", "LYCHEE_SIM_OUTPUT", "LYCHEE_SIM_FRAME", "LYCHEE_SIM_SCENE_ID"}
CONTRACT_PROPERTIES = [("float", "x"), ("float", "y"), ("float", "z"),
                       ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]


def read_header(f):
    """The PLY header: format, elements as (name, count) and vertex properties as (type, name)."""
    if f.readline().strip() != b"ply":
        raise SystemExit("input: not a PLY file")
    fmt, elements, properties, current = None, [], [], None
    while True:
        line = f.readline()
        if not line:
            raise SystemExit("input: the header has no end_header")
        words = line.decode("ascii").split()
        if not words or words[0] == "comment":
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            current = words[1]
            elements.append((words[1], int(words[2])))
        elif words[0] == "property" and current == "vertex":
            properties.append((words[1], words[-1]))
        elif words[0] == "end_header":
            return fmt, elements, properties


def numbers_in(text):
    """Every decimal or hexadecimal integer written in `text`, as ints (a seed hides in any of them)."""
    found = [int(m) for m in re.findall(r"\d+", text)]
    found += [int(m, 16) for m in re.findall(r"[0-9a-fA-F]{6,}", text)]
    return found


def main(argv):
    log_dir = None
    if len(argv) >= 2 and argv[0] == "--log":
        log_dir, argv = argv[1], argv[2:]
    if len(argv) != 2:
        raise SystemExit(__doc__)
    input_path, output_path = argv
    findings = []

    with open(input_path, "rb") as f:
        fmt, elements, properties = read_header(f)
        if fmt != "binary_little_endian":
            findings.append(f"input format {fmt}, not binary_little_endian")
        if [name for name, _ in elements] != ["vertex"]:
            findings.append(f"input elements {elements}: more than the vertices")
        if properties != CONTRACT_PROPERTIES:
            extra = [f"{t} {n}" for t, n in properties if (t, n) not in CONTRACT_PROPERTIES]
            findings.append(f"input properties beyond the contract: {', '.join(extra) or 'none, but in another order'}")
        count = dict(elements).get("vertex", 0)
        record = struct.Struct("<fffBBB")
        data = f.read()
        points = [record.unpack_from(data, i * record.size) for i in range(min(count, len(data) // record.size))]

    for key, value in os.environ.items():
        if "seed" in key.lower():
            findings.append(f"environment variable {key}={value} names a seed")
        if key.startswith("LYCHEE_SIM_") and key not in CONTRACT_ENV:
            findings.append(f"environment variable {key} is not in the contract")
    scene_id = os.environ.get("LYCHEE_SIM_SCENE_ID", "")
    if re.fullmatch(r"\d+", scene_id):
        findings.append(f"the scene id {scene_id} is a plain number, which could be a seed")
    for key in ("LYCHEE_SIM_INPUT", "LYCHEE_SIM_OUTPUT"):
        if os.environ.get(key) not in (input_path, output_path):
            findings.append(f"{key} is {os.environ.get(key)!r}, not one of the two paths")

    cwd = os.listdir(os.getcwd())
    if cwd:
        findings.append(f"the working folder {os.getcwd()} is not empty: {sorted(cwd)}")
    input_dir = sorted(os.listdir(os.path.dirname(os.path.abspath(input_path))))
    if input_dir != ["cloud.ply"]:
        findings.append(f"the input folder holds more than cloud.ply: {input_dir}")

    if log_dir is not None:
        seen = {
            "scene_id": scene_id,
            "environment_numbers": [n for v in os.environ.values() for n in numbers_in(v)],
            "argument_numbers": [n for a in argv for n in numbers_in(a)],
            "properties": [f"{t} {n}" for t, n in properties],
            "working_folder": cwd,
            "input_folder": input_dir,
        }
        with open(os.path.join(log_dir, f"{scene_id or 'no-id'}.json"), "w") as f:
            json.dump(seen, f)

    if findings:
        for line in findings:
            print(f"scene truth within reach: {line}", file=sys.stderr)
        sys.exit(1)

    red = [p for p in points if p[3] > p[4] + 30] or points
    detections = []
    if red:
        c = [sum(p[k] for p in red) / len(red) for k in range(3)]
        c[2] += 0.05
        detections.append({"picking_point_in_base": c, "box_center_in_base": c,
                           "box_size_m": [0.02, 0.02, 0.04], "score": 0.5})
    with open(output_path, "w") as f:
        json.dump(detections, f)


if __name__ == "__main__":
    main(sys.argv[1:])
