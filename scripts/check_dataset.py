#!/usr/bin/env python3
"""Format check of a `lychee-sim generate` set (docs/datasets.md).

    python3 scripts/check_dataset.py DIR

Loads what users' tools load and checks it the way they would:
- mmdet3d: both info pickles with `pickle` (metainfo + data_list, 7-float bbox_3d lists, label 0, same keys
  per instance), every points/*.bin a whole number of float32 x 6 rows, colour in 0-1;
- PLY: every scenes/*/cloud.ply with Open3D's tensor reader, `label` and `instance` present with one value
  per point (falls back to a header check when open3d is missing);
- YOLO-pose: data.yaml keys, every label line exactly 8 columns, class 0, values in [0, 1], v in {0, 1, 2},
  one label file per image;
- COCO: the keys pycocotools needs (images, annotations with keypoints/num_keypoints/bbox/area/iscrowd,
  categories with keypoints and skeleton), image files present;
- manifest.json: the SHA-256 of every file it lists.

Exit status: 0 all checks passed; 1 a check failed; 3 everything else passed but open3d is not importable
(the PLY files were only checked by their headers).
"""
import glob
import hashlib
import json
import os
import pickle
import struct
import sys


def fail(msg):
    print(f"check_dataset: FAIL: {msg}")
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def check_pickles(root):
    n_frames = 0
    for split in ("train", "val"):
        path = os.path.join(root, "mmdet3d", f"lychee_infos_{split}.pkl")
        with open(path, "rb") as f:
            infos = pickle.load(f)
        check(isinstance(infos, dict) and set(infos) >= {"metainfo", "data_list"}, f"{path}: needs metainfo and data_list")
        meta = infos["metainfo"]
        check(meta.get("categories") == {"picking_point": 0}, f"{path}: categories {meta.get('categories')}")
        for info in infos["data_list"]:
            lp = info["lidar_points"]
            check(lp["num_pts_feats"] == 6, f"{path}: num_pts_feats {lp['num_pts_feats']}")
            bin_path = os.path.join(root, "mmdet3d", "points", lp["lidar_path"])
            size = os.path.getsize(bin_path)
            check(size % 24 == 0, f"{bin_path}: {size} bytes is not N x 6 float32")
            with open(bin_path, "rb") as f:
                head = f.read(24 * 64)
            vals = struct.unpack(f"<{len(head) // 4}f", head)
            for i in range(0, len(vals), 6):
                check(all(0.0 <= c <= 1.0 for c in vals[i + 3:i + 6]), f"{bin_path}: colour outside 0-1")
            keys = None
            for inst in info["instances"]:
                b = inst["bbox_3d"]
                check(isinstance(b, list) and len(b) == 7 and all(isinstance(x, float) for x in b), f"{path}: bbox_3d {b!r}")
                check(b[3] > 0 and b[4] > 0 and b[5] > 0, f"{path}: box sizes {b[3:6]}")
                check(inst["bbox_label_3d"] == 0, f"{path}: bbox_label_3d {inst['bbox_label_3d']}")
                check(keys is None or set(inst) == keys, f"{path}: instances with different keys")
                keys = set(inst)
            n_frames += 1
    return n_frames


def ply_header(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    count = next(int(l.split()[2]) for l in lines if l.startswith("element vertex"))
    props = [l.split() for l in lines if l.startswith("property")]
    return count, props, len(data) - end


def check_plys(root):
    try:
        import open3d as o3d
    except ImportError:
        o3d = None
    paths = sorted(glob.glob(os.path.join(root, "scenes", "*", "cloud.ply")))
    check(paths, "no scenes/*/cloud.ply")
    for path in paths:
        count, props, body = ply_header(path)
        names = [p[-1] for p in props]
        types = {p[-1]: p[1] for p in props}
        check(names == ["x", "y", "z", "red", "green", "blue", "label", "instance"], f"{path}: properties {names}")
        check(types["label"] == "int" and types["instance"] == "int" and types["red"] == "uchar", f"{path}: types {types}")
        check(body == 23 * count, f"{path}: {body} bytes of records for {count} points")
        if o3d is None or count == 0:
            continue
        pcd = o3d.t.io.read_point_cloud(path)
        n = pcd.point.positions.shape[0]
        check(n == count, f"{path}: Open3D read {n} of {count} points")
        for attr in ("label", "instance", "colors"):
            check(attr in pcd.point, f"{path}: Open3D's tensor reader has no `{attr}`")
            check(pcd.point[attr].shape[0] == n, f"{path}: `{attr}` has {pcd.point[attr].shape[0]} of {n} values")
        labels = pcd.point["label"].numpy().ravel()
        check(labels.min() >= -1 and labels.max() <= 6, f"{path}: labels outside -1..6")
        check((labels == 5).any(), f"{path}: no fruit-labelled point (label 5)")
    return len(paths), o3d is not None


def check_yolo(root):
    with open(os.path.join(root, "yolo", "data.yaml")) as f:
        yaml = f.read()
    for needle in ("train: images/train", "val: images/val", "kpt_shape: [1, 3]", "flip_idx: [0]", "0: picking_point"):
        check(needle in yaml, f"data.yaml lacks `{needle}`")
    images = sorted(glob.glob(os.path.join(root, "yolo", "images", "*", "*")))
    check(images, "no YOLO images")
    lines = 0
    for img in images:
        label = os.path.splitext(img.replace(os.sep + "images" + os.sep, os.sep + "labels" + os.sep))[0] + ".txt"
        check(os.path.isfile(label), f"{img} has no label file {label}")
        with open(label) as f:
            for line in f:
                cols = line.split()
                check(len(cols) == 8, f"{label}: {len(cols)} columns in `{line.strip()}` (need 5 + 3)")
                check(cols[0] == "0", f"{label}: class {cols[0]}")
                vals = [float(c) for c in cols[1:7]]
                check(all(0.0 <= v <= 1.0 for v in vals), f"{label}: values outside [0, 1]: {line.strip()}")
                check(cols[7] in ("0", "1", "2"), f"{label}: visibility {cols[7]}")
                lines += 1
    return len(images), lines


def check_coco(root):
    n = 0
    for split in ("train", "val"):
        path = os.path.join(root, "coco", f"{split}.json")
        with open(path) as f:
            coco = json.load(f)
        check(set(coco) >= {"images", "annotations", "categories"}, f"{path}: keys {sorted(coco)}")
        cats = coco["categories"]
        check(len(cats) == 1 and cats[0]["keypoints"] == ["picking_point"] and cats[0]["skeleton"] == [], f"{path}: categories {cats}")
        ids = set()
        for im in coco["images"]:
            check({"id", "file_name", "width", "height"} <= set(im), f"{path}: image keys {sorted(im)}")
            check(os.path.isfile(os.path.join(root, im["file_name"])), f"{path}: missing image {im['file_name']}")
            ids.add(im["id"])
        for a in coco["annotations"]:
            for k in ("id", "image_id", "category_id", "keypoints", "num_keypoints", "bbox", "area", "iscrowd"):
                check(k in a, f"{path}: annotation lacks `{k}`")
            check(a["image_id"] in ids and len(a["keypoints"]) == 3 and a["keypoints"][2] in (0, 1, 2), f"{path}: annotation {a}")
            check(len(a["bbox"]) == 4 and a["iscrowd"] == 0 and a["area"] >= 0, f"{path}: annotation {a}")
            n += 1
    return n


def check_manifest(root):
    with open(os.path.join(root, "manifest.json")) as f:
        m = json.load(f)
    files = dict(m["files"])
    for s in m["scenes"]:
        files.update(s["files"])
    for rel, want in sorted(files.items()):
        with open(os.path.join(root, rel), "rb") as f:
            got = hashlib.sha256(f.read()).hexdigest()
        check(got == want, f"manifest: {rel} has sha256 {got}, manifest says {want}")
    check(len(m["scenes"]) == m["count"], f"manifest: {len(m['scenes'])} scenes of {m['count']}")
    return len(files)


def main():
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    root = sys.argv[1]
    frames = check_pickles(root)
    plys, with_o3d = check_plys(root)
    images, lines = check_yolo(root)
    anns = check_coco(root)
    files = check_manifest(root)
    print(f"check_dataset: OK: {frames} mmdet3d frames, {plys} PLY clouds, {images} YOLO images ({lines} labels), "
          f"{anns} COCO annotations, {files} checksums")
    if not with_o3d:
        print("check_dataset: open3d is not importable: PLY files checked by their headers only")
        sys.exit(3)


if __name__ == "__main__":
    main()
