"""lychee-sim from Python: episodes as numpy arrays, a stream of them for training, and detectors scored
in-process by eval's own matcher and cut test (docs/python.md).

The simulator is the Rust crate `lychee-sim`; this package calls it in-process (``lychee_sim._native``) and
releases the GIL while it works. Errors carry the command line's one-line messages: ``ValueError`` for bad
arguments, ``OSError`` for files, ``RuntimeError`` for anything else.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple, Union

import numpy as np

from . import _native

__version__: str = _native.__version__
"""The version of lychee-sim this package was built from."""

__all__ = [
    "__version__",
    "View",
    "Episode",
    "Stream",
    "episode",
    "stream",
    "read_set",
    "detect",
    "evaluate",
]

LEVELS = ("unobstructed", "slight", "severe")
"""The occlusion levels a scene may request for its primary target."""


@dataclass(frozen=True)
class View:
    """One capture of the Azure Kinect DK on the arm.

    Attributes:
        name: ``frontal``, ``left45`` or ``right45`` (``approach`` for an approach view).
        depth_m: H×W float32, metres of z along the depth optical axis, 0 where invalid
            (``depth.png`` / 1000).
        ir: H×W uint16, active IR (``ir.png``).
        color: h×w×3 uint8, RGB (``color.png``).
        depth_lens: the depth camera's lens, spelled as ``calibration.json`` spells ``depth_camera``
            (``width_px``, ``fx_px``, ..., rational distortion ``k1``-``k6``, ``p1``, ``p2``).
        color_lens: the colour camera's lens, as ``calibration.json``'s ``color_camera``.
        color_from_depth: 4×4 float64, the depth-to-colour extrinsics, metres.
        base_from_depth: 4×4 float64, the depth camera's pose in the arm base frame as the robot knows it:
            the controller's forward kinematics of the reported joints times the hand-eye estimate X̂.
    """

    name: str
    depth_m: np.ndarray
    ir: np.ndarray
    color: np.ndarray
    depth_lens: Dict[str, Any]
    color_lens: Dict[str, Any]
    color_from_depth: np.ndarray
    base_from_depth: np.ndarray


@dataclass(frozen=True)
class Episode:
    """One scene, captured and run through the perception pipeline as ``lychee-sim generate`` does.

    Attributes:
        index: the scene's index in its run (``generate``'s global index).
        seed: the scene's own seed.
        requested_level: the occlusion level requested for the primary target.
        measured_level: the primary target's level measured from the views the robot planned.
        sky: ``clear`` or ``overcast``.
        aimed: whether the robot aimed and took the three close views; a scene it could not aim at has no
            views and empty clouds (docs/episode.md).
        views: the three close views, in capture order.
        approach_views: the approach views the robot aimed from (one or two; none when read from disk).
        cloud: N×6 float32, the pipeline's output as detectors get it: x y z in the arm base frame, metres,
            then r g b in 0-1 (the stitched cloud voxelised at the scenario's voxel size).
        labels: N int32, each point's organ code (the simulator's truth, for training; -1: none).
        instances: N int32, each point's instance (-1: none).
        stitched_cloud: M×6 float32, the stitched, filtered cloud before voxels (``cloud.ply``).
        stitched_labels: M int32, its organ codes (``cloud.ply``'s ``label``).
        stitched_instances: M int32, its instances (``cloud.ply``'s ``instance``).
        targets: one dict per target: ``id``, ``primary``, ``picking_point`` and ``stem_axis`` (base frame,
            metres), ``cut_segment`` (two points), ``requested_level`` (the scene's, for the primary target;
            None for the others), ``measured_level`` and ``occlusion_ratio``.
    """

    index: int
    seed: int
    requested_level: str
    measured_level: str
    sky: str
    aimed: bool
    views: List[View]
    approach_views: List[View]
    cloud: np.ndarray
    labels: np.ndarray
    instances: np.ndarray
    stitched_cloud: np.ndarray
    stitched_labels: np.ndarray
    stitched_instances: np.ndarray
    targets: List[Dict[str, Any]] = field(default_factory=list)


def _view(d: Dict[str, Any]) -> View:
    calibration = json.loads(d["calibration_json"])
    return View(
        name=d["name"],
        depth_m=d["depth_m"],
        ir=d["ir"],
        color=d["color"],
        depth_lens=calibration["depth_camera"],
        color_lens=calibration["color_camera"],
        color_from_depth=np.array(calibration["color_from_depth_row_major_m"], dtype=np.float64),
        base_from_depth=d["base_from_depth"],
    )


def _episode(d: Dict[str, Any]) -> Episode:
    return Episode(
        index=d["index"],
        seed=d["seed"],
        requested_level=d["requested_level"],
        measured_level=d["measured_level"],
        sky=d["sky"],
        aimed=d["aimed"],
        views=[_view(v) for v in d["views"]],
        approach_views=[_view(v) for v in d["approach_views"]],
        cloud=d["cloud"],
        labels=d["labels"],
        instances=d["instances"],
        stitched_cloud=d["stitched_cloud"],
        stitched_labels=d["stitched_labels"],
        stitched_instances=d["stitched_instances"],
        targets=json.loads(d["targets_json"]),
    )


def _check_int(name: str, value: Any, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return int(value)


def _scenario_arg(scenario: Union[str, "os.PathLike[str]"]) -> str:
    if not isinstance(scenario, (str, os.PathLike)):
        raise ValueError(f"scenario must be a built-in name or a TOML path, got {type(scenario).__name__}")
    return os.fspath(scenario)


def episode(
    seed: int,
    index: int = 0,
    level: Optional[str] = None,
    scenario: Union[str, "os.PathLike[str]"] = "paper",
) -> Episode:
    """Scene ``index`` of ``lychee-sim generate --seed SEED``, captured as ``generate`` captures it.

    Args:
        seed: the run seed (``generate --seed``).
        index: the scene's global index in that run.
        level: ``unobstructed``, ``slight`` or ``severe`` to override the scene's requested level (by default
            the scenario's levels in turn, as ``generate`` requests them).
        scenario: a built-in scenario name (``paper``) or a TOML path, as ``--scenario`` takes it.

    The same seed and index give the same arrays, equal to the files ``generate`` writes for that scene.
    """
    seed = _check_int("seed", seed)
    index = _check_int("index", index)
    if level is not None and level not in LEVELS:
        raise ValueError(f"unknown level `{level}` (unobstructed, slight, severe)")
    return _episode(_native.episode(seed, index, level, _scenario_arg(scenario)))


def _worker_split() -> Tuple[int, int]:
    """(worker id, workers) of the PyTorch DataLoader worker this runs in; (0, 1) outside one or without torch."""
    try:
        from torch.utils.data import get_worker_info  # type: ignore[import-not-found]
    except ImportError:
        return 0, 1
    info = get_worker_info()
    if info is None:
        return 0, 1
    return int(info.id), int(info.num_workers)


class Stream:
    """The episodes of ``lychee-sim generate --seed SEED --count COUNT``, made one at a time as they are read.

    Iterating yields :class:`Episode` objects in index order, each deterministic per index. Inside a PyTorch
    ``DataLoader`` (``get_worker_info``), each worker takes every n-th of this stream's indices, so the
    workers together yield each episode once. ``shard=(i, n)`` first keeps the indices ``k`` with
    ``k % n == i``, as ``generate --shard i/n`` does, to split a set across machines. A stream holds only its
    arguments, so it pickles (spawned workers work). Usable as a ``torch.utils.data.IterableDataset``'s
    source: ``IterableDataset`` subclasses may simply return ``iter(stream)``.
    """

    def __init__(
        self,
        seed: int,
        count: int,
        scenario: Union[str, "os.PathLike[str]"] = "paper",
        shard: Optional[Tuple[int, int]] = None,
    ) -> None:
        self.seed = _check_int("seed", seed)
        self.count = _check_int("count", count, minimum=1)
        self.scenario = _scenario_arg(scenario)
        if shard is None:
            shard = (0, 1)
        if not (isinstance(shard, tuple) and len(shard) == 2):
            raise ValueError(f"shard must be a tuple (i, n), got {shard!r}")
        i = _check_int("shard index", shard[0])
        n = _check_int("shard count", shard[1], minimum=1)
        if i >= n:
            raise ValueError(f"bad shard ({i}, {n}): needs 0 <= i < n")
        self.shard = (i, n)

    def indices(self) -> List[int]:
        """The global indices this stream yields in the current process (after the shard and worker split)."""
        i, n = self.shard
        mine = list(range(i, self.count, n))
        worker, workers = _worker_split()
        return mine[worker::workers]

    def __iter__(self) -> Iterator[Episode]:
        for index in self.indices():
            yield episode(self.seed, index, scenario=self.scenario)

    def __len__(self) -> int:
        return len(self.indices())

    def __repr__(self) -> str:
        return f"Stream(seed={self.seed}, count={self.count}, scenario={self.scenario!r}, shard={self.shard})"


def stream(
    seed: int,
    count: int,
    scenario: Union[str, "os.PathLike[str]"] = "paper",
    shard: Optional[Tuple[int, int]] = None,
) -> Stream:
    """The episodes of ``lychee-sim generate --seed SEED --count COUNT`` as a :class:`Stream`."""
    return Stream(seed, count, scenario=scenario, shard=shard)


def read_set(path: Union[str, "os.PathLike[str]"], voxel_size_m: float = 0.01) -> Iterator[Episode]:
    """The complete scenes of a set ``lychee-sim generate`` wrote to ``path``, as :class:`Episode` objects.

    Every file is checked against the SHA-256 ``scene.json`` records. ``cloud.ply`` is voxelised at
    ``voxel_size_m`` (the ``[pipeline] voxel_size_m`` of the scenario the set was made with: 0.01 in every
    built-in one), so ``cloud`` is what detectors got. ``approach_views`` is empty: sets hold the close views
    only.
    """
    root = os.fspath(path)
    voxel = float(voxel_size_m)
    for index in _native.set_indices(root):
        yield _episode(_native.read_scene(root, index, voxel))


def _cloud_arg(cloud: Any) -> np.ndarray:
    a = np.ascontiguousarray(cloud, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != 6:
        raise ValueError(f"the cloud must be an N×6 array (x y z r g b), got shape {a.shape}")
    return a


def detect(cloud: Any, detector: str = "fcaf3d-lychee", weights: Optional[str] = None) -> np.ndarray:
    """Runs a built-in detector on an N×6 cloud (x y z in the base frame, metres; r g b in 0-1).

    Args:
        cloud: the cloud, e.g. :attr:`Episode.cloud`.
        detector: ``fcaf3d-lychee`` (the paper's detector, shipped weights) or ``geometric`` (the baseline).
        weights: another ``.safetensors`` for ``fcaf3d-lychee`` (its ``.json`` beside it).

    Returns:
        An M×7 float32 array: x y z score, then the stem's unit axis (NaN where the detector gives none),
        the rows an :func:`evaluate` callable may return.
    """
    if not isinstance(detector, str):
        raise ValueError(f"detector must be a name, got {type(detector).__name__}")
    return _native.detect(_cloud_arg(cloud), detector, None if weights is None else os.fspath(weights))


def _wrap(fn: Callable[[np.ndarray], Any]) -> Callable[[np.ndarray], np.ndarray]:
    """The callable as the simulator calls it: its result checked and made a contiguous float64 M×4 or M×7."""

    def call(cloud: np.ndarray) -> np.ndarray:
        out = np.asarray(fn(cloud), dtype=np.float64)
        if out.size == 0:
            return np.zeros((0, 4), dtype=np.float64)
        if out.ndim != 2 or out.shape[1] not in (4, 7):
            raise ValueError(
                f"the detector returned shape {out.shape}; expected M×4 (x y z score) or M×7 (and the stem axis)"
            )
        return np.ascontiguousarray(out)

    return call


def _callable_name(fn: Callable[..., Any]) -> str:
    module = getattr(fn, "__module__", None) or ""
    name = getattr(fn, "__qualname__", None) or type(fn).__qualname__
    return f"python:{module}.{name}" if module else f"python:{name}"


def evaluate(
    detector: Union[Callable[[np.ndarray], Any], str],
    scenario: Union[str, "os.PathLike[str]"] = "paper",
    seed: int = 2023,
    scenes_per_level: int = 30,
    out: Optional[Union[str, "os.PathLike[str]"]] = None,
    weights: Optional[str] = None,
    progress: bool = True,
) -> Dict[str, Any]:
    """Scores a detector as ``lychee-sim eval`` does: the same scenes, matcher and cut test.

    Args:
        detector: a callable that takes the N×6 float32 cloud (and only that) and returns an M×4 array
            (x y z score, base frame, scores in (0, 1]) or M×7 with the stem's unit axis; or a name
            ``--detector`` takes (``fcaf3d-lychee``, ``geometric``, ``cmd:"PROGRAM ARGS"``).
        scenario: a built-in scenario name or a TOML path.
        seed: the run seed (``eval --seed``).
        scenes_per_level: scenes per requested level (``eval --scenes-per-level``).
        out: a folder for eval's usual outputs (report.json, report.md, report.html, figures/, targets.jsonl,
            detections.jsonl, timing.json, provenance.json); nothing is written without it.
        weights: another ``.safetensors`` for ``fcaf3d-lychee``.
        progress: show a progress bar on stderr (as ``eval`` does).

    Returns:
        The content of ``report.json`` as a dict. A callable is reported as ``python:MODULE.NAME``.

    The callable runs in this process, and nothing stops it from calling :func:`episode` itself: the scores
    are honest for your own code, and this is not a sandbox (docs/python.md).
    """
    seed = _check_int("seed", seed)
    scenes = _check_int("scenes_per_level", scenes_per_level, minimum=1)
    scenario_s = _scenario_arg(scenario)
    out_s = None if out is None else os.fspath(out)
    if isinstance(detector, str):
        text = _native.evaluate_named(
            detector, None if weights is None else os.fspath(weights), scenario_s, seed, scenes, out_s, progress
        )
    elif callable(detector):
        if weights is not None:
            raise ValueError("weights are for the `fcaf3d-lychee` detector, not for a callable")
        text = _native.evaluate_callable(
            _wrap(detector), _callable_name(detector), scenario_s, seed, scenes, out_s, progress
        )
    else:
        raise ValueError(f"detector must be a callable or a detector name, got {type(detector).__name__}")
    return json.loads(text)
