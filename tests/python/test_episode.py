"""Episodes as arrays: shapes and dtypes, determinism, and equality with `generate`'s files."""
import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import lychee_sim
from conftest import AIMED_INDEX, NOT_AIMED_INDEX, SEED


def test_version_is_the_crates(cli):
    out = subprocess.run([str(cli), "--version"], check=True, capture_output=True, text=True).stdout
    assert out.split()[-1] == lychee_sim.__version__


def test_an_aimed_episode_has_three_views_and_a_labelled_cloud():
    e = lychee_sim.episode(SEED, AIMED_INDEX)
    assert e.aimed and e.index == AIMED_INDEX
    assert [v.name for v in e.views] == ["frontal", "left45", "right45"]
    assert len(e.approach_views) >= 1 and all(v.name == "approach" for v in e.approach_views)
    for v in e.views + e.approach_views:
        h, w = v.depth_lens["height_px"], v.depth_lens["width_px"]
        assert v.depth_m.shape == (h, w) and v.depth_m.dtype == np.float32
        assert v.ir.shape == (h, w) and v.ir.dtype == np.uint16
        ch, cw = v.color_lens["height_px"], v.color_lens["width_px"]
        assert v.color.shape == (ch, cw, 3) and v.color.dtype == np.uint8
        assert v.base_from_depth.shape == (4, 4) and v.base_from_depth.dtype == np.float64
        assert v.color_from_depth.shape == (4, 4)
        assert np.allclose(v.base_from_depth[:3, :3] @ v.base_from_depth[:3, :3].T, np.eye(3), atol=1e-9)
        assert (v.depth_m > 0).any() and (v.depth_m >= 0).all()
    n = len(e.cloud)
    assert n > 100 and e.cloud.shape == (n, 6) and e.cloud.dtype == np.float32
    assert e.labels.shape == (n,) and e.labels.dtype == np.int32
    assert e.instances.shape == (n,) and e.instances.dtype == np.int32
    assert ((e.cloud[:, 3:] >= 0) & (e.cloud[:, 3:] <= 1)).all()
    assert len(e.stitched_cloud) > n and e.stitched_labels.shape == (len(e.stitched_cloud),)
    primary = [t for t in e.targets if t["primary"]]
    assert len(primary) == 1 and primary[0]["requested_level"] == e.requested_level
    assert all(t["requested_level"] is None for t in e.targets if not t["primary"])
    assert {"id", "picking_point", "cut_segment", "measured_level", "occlusion_ratio"} <= set(primary[0])


def test_a_scene_the_robot_did_not_aim_at_has_no_views_and_an_empty_cloud():
    e = lychee_sim.episode(SEED, NOT_AIMED_INDEX)
    assert not e.aimed and e.views == []
    assert len(e.approach_views) == 2, "it looked twice before giving up"
    assert e.cloud.shape == (0, 6) and e.labels.shape == (0,)


def test_level_overrides_the_requested_level():
    e = lychee_sim.episode(SEED, AIMED_INDEX, level="severe")
    assert e.requested_level == "severe"
    assert e.seed == lychee_sim.episode(SEED, AIMED_INDEX).seed, "the scene's seed is the index's"


def _digest(e):
    h = hashlib.sha256()
    for a in [e.cloud, e.labels, e.instances, e.stitched_cloud] + [x for v in e.views for x in (v.depth_m, v.ir, v.color, v.base_from_depth)]:
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps(e.targets, sort_keys=True).encode())
    return h.hexdigest()


def test_the_same_seed_gives_the_same_arrays_whatever_the_thread_count():
    here = _digest(lychee_sim.episode(SEED, AIMED_INDEX))
    assert here == _digest(lychee_sim.episode(SEED, AIMED_INDEX))
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import lychee_sim, test_episode as t; "
        f"print(t._digest(lychee_sim.episode({SEED}, {AIMED_INDEX})))"
    )
    for threads in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", code, os.path.dirname(__file__)], env=env, check=True,
                             capture_output=True, text=True).stdout.strip()
        assert out == here, f"{threads} threads"


def _read_ply(path):
    """A binary little-endian PLY's vertices as a structured array (numpy only)."""
    types = {"float": "<f4", "uchar": "u1", "int": "<i4", "uint": "<u4", "double": "<f8"}
    with open(path, "rb") as f:
        fields, count = [], 0
        while True:
            line = f.readline().decode("ascii").split()
            if line[:2] == ["element", "vertex"]:
                count = int(line[2])
            elif line and line[0] == "property":
                fields.append((line[2], types[line[1]]))
            elif line == ["end_header"]:
                break
        return np.frombuffer(f.read(), dtype=np.dtype(fields), count=count)


def test_arrays_equal_the_files_generate_writes(generated_set):
    for index in range(3):
        e = lychee_sim.episode(SEED, index)
        scene = generated_set / "scenes" / f"{index:06d}"
        record = json.loads((scene / "scene.json").read_text())
        assert record["seed"] == e.seed and record["requested_level"] == e.requested_level
        assert record["measured_level"] == e.measured_level and record["sky"] == e.sky
        assert len(record["views"]) == len(e.views)
        for k, v in enumerate(e.views):
            d = scene / f"view_{k}"
            depth_mm = np.array(Image.open(d / "depth.png"), dtype=np.uint16)
            assert np.array_equal(v.depth_m, depth_mm.astype(np.float32) / np.float32(1000.0))
            assert np.array_equal(v.ir, np.array(Image.open(d / "ir.png"), dtype=np.uint16))
            assert np.array_equal(v.color, np.array(Image.open(d / "color.png").convert("RGB")))
            view = json.loads((d / "view.json").read_text())
            assert view["name"] == v.name
            assert np.array_equal(v.base_from_depth, np.array(view["base_from_depth"]))
            calibration = json.loads((d / "calibration.json").read_text())
            assert v.depth_lens == calibration["depth_camera"] and v.color_lens == calibration["color_camera"]
        ply = _read_ply(scene / "cloud.ply")
        assert len(ply) == len(e.stitched_cloud) == record["points"]
        xyz = np.stack([ply["x"], ply["y"], ply["z"]], axis=1)
        rgb = np.stack([ply["red"], ply["green"], ply["blue"]], axis=1).astype(np.float32) / np.float32(255.0)
        assert np.array_equal(e.stitched_cloud, np.concatenate([xyz, rgb], axis=1).astype(np.float32))
        assert np.array_equal(e.stitched_labels, ply["label"]) and np.array_equal(e.stitched_instances, ply["instance"])
        targets = json.loads((scene / "targets.json").read_text())
        assert [t["picking_point"] for t in targets] == [t["picking_point"] for t in e.targets]
        assert [t["occlusion_level"] for t in targets] == [t["measured_level"] for t in e.targets]


def test_read_set_yields_the_episodes_fields(generated_set):
    read = list(lychee_sim.read_set(generated_set))
    assert [e.index for e in read] == [0, 1, 2]
    for r in read:
        e = lychee_sim.episode(SEED, r.index)
        assert r.approach_views == []
        for name in ("cloud", "labels", "instances", "stitched_cloud", "stitched_labels", "stitched_instances"):
            assert np.array_equal(getattr(r, name), getattr(e, name)), name
        for a, b in zip(r.views, e.views):
            for name in ("name", "depth_lens", "color_lens"):
                assert getattr(a, name) == getattr(b, name)
            for name in ("depth_m", "ir", "color", "base_from_depth", "color_from_depth"):
                assert np.array_equal(getattr(a, name), getattr(b, name)), name
        for a, b in zip(r.targets, e.targets):
            assert a == b
        assert (r.seed, r.requested_level, r.measured_level, r.sky, r.aimed) == (
            e.seed, e.requested_level, e.measured_level, e.sky, e.aimed)


def test_the_voxelised_cloud_is_what_the_detectors_get():
    e = lychee_sim.episode(SEED, AIMED_INDEX)
    d = lychee_sim.detect(e.cloud, "geometric")
    assert d.ndim == 2 and d.shape[1] == 7 and d.dtype == np.float32 and len(d) > 0
    assert ((d[:, 3] > 0) & (d[:, 3] <= 1)).all()
    learned = lychee_sim.detect(e.cloud)
    assert learned.shape[1] == 7
    assert np.array_equal(learned, lychee_sim.detect(e.cloud, "fcaf3d-lychee"), equal_nan=True), "deterministic"
    assert lychee_sim.detect(np.zeros((0, 6), np.float32), "geometric").shape == (0, 7)
