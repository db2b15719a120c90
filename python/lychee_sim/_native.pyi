"""Type stubs of the native module ``lychee_sim._native`` (the Rust side; use the functions of ``lychee_sim``)."""

from os import PathLike
from typing import Any, Callable, Dict, List, Optional, Union

import numpy as np

__version__: str
COMMIT: str

def episode(seed: int, index: int, level: Optional[str], scenario: str) -> Dict[str, Any]:
    """Scene ``index`` of ``generate --seed SEED`` as a dict of arrays (``lychee_sim.episode`` wraps it)."""

def set_indices(path: Union[str, PathLike[str]]) -> List[int]:
    """The indices of the complete scenes of a generated set, ascending."""

def read_scene(path: Union[str, PathLike[str]], index: int, voxel_size_m: float) -> Dict[str, Any]:
    """Scene ``index`` of a generated set as a dict of arrays (``lychee_sim.read_set`` wraps it)."""

def detect(cloud: np.ndarray, name: str, weights: Optional[str]) -> np.ndarray:
    """A built-in detector on a contiguous N×6 float32 cloud; M×7 float32 detections."""

def evaluate_named(
    name: str,
    weights: Optional[str],
    scenario: str,
    seed: Optional[int],
    scenes_per_level: Optional[int],
    out: Optional[str],
    progress: bool,
) -> str:
    """``eval`` with a named detector; ``report.json``'s text."""

def evaluate_callable(
    callable: Callable[[np.ndarray], np.ndarray],
    name: str,
    scenario: str,
    seed: Optional[int],
    scenes_per_level: Optional[int],
    out: Optional[str],
    progress: bool,
) -> str:
    """``eval`` with an in-process callable reported as ``name``; ``report.json``'s text."""
