"""Detectors both ways: a numpy detector scored as a callable and as a `cmd:` program gives the same report."""
import json
import pathlib
import sys

import numpy as np
import pytest

import lychee_sim
import numpy_detector

HERE = pathlib.Path(__file__).resolve().parent
SCENES = dict(seed=2023, scenes_per_level=2, progress=False)
# Fields that name the detector; everything else must match.
NAMING = ("detector",)


def _without(report, keys):
    return {k: v for k, v in report.items() if k not in keys}


@pytest.fixture(scope="module", params=["numpy", "geometric"])
def both_ways(request, tmp_path_factory):
    """The detector scored as a callable and as a `cmd:` program, with eval's outputs of each."""
    out_callable = tmp_path_factory.mktemp("callable")
    out_cmd = tmp_path_factory.mktemp("cmd")
    fn, flag = {"numpy": (numpy_detector.detect, ""), "geometric": (numpy_detector.detect_geometric, " --geometric")}[
        request.param
    ]
    by_callable = lychee_sim.evaluate(fn, out=out_callable, **SCENES)
    command = f'cmd:"{sys.executable}" "{HERE / "numpy_detector.py"}"{flag}'
    by_cmd = lychee_sim.evaluate(command, out=out_cmd, **SCENES)
    return request.param, by_callable, by_cmd, out_callable, out_cmd


def test_a_callable_and_a_cmd_program_score_the_same(both_ways):
    kind, by_callable, by_cmd, _, _ = both_ways
    assert by_callable["detector"].startswith("python:numpy_detector.detect")
    assert by_cmd["detector"].startswith("cmd:")
    assert by_callable["scenes"] == 6
    assert by_callable["overall"]["tp"] + by_callable["overall"]["fp"] > 0, "the detector detected something"
    if kind == "geometric":
        assert by_callable["overall"]["tp"] > 0, "true positives are compared too"
    assert _without(by_callable, NAMING) == _without(by_cmd, NAMING)


def test_out_writes_evals_outputs_and_its_records_match(both_ways):
    _, by_callable, _, out_callable, out_cmd = both_ways
    for name in ("report.json", "report.md", "report.html", "targets.jsonl", "detections.jsonl", "timing.json",
                 "provenance.json"):
        assert (out_callable / name).is_file(), name
    assert json.loads((out_callable / "report.json").read_text()) == by_callable
    for name in ("targets.jsonl", "detections.jsonl"):
        assert (out_callable / name).read_bytes() == (out_cmd / name).read_bytes(), name


def test_a_built_in_detector_by_name_scores_like_its_callable_wrapper():
    # `detect` returns the rows a callable may return: scoring it as a callable matches the name.
    by_name = lychee_sim.evaluate("geometric", scenes_per_level=1, seed=2023, progress=False)
    by_callable = lychee_sim.evaluate(lambda c: lychee_sim.detect(c, "geometric"), scenes_per_level=1,
                                      seed=2023, progress=False)
    assert by_callable["detector"].startswith("python:")
    assert _without(by_name, NAMING) == _without(by_callable, NAMING)


def test_the_callables_own_exception_comes_back():
    class Broken(Exception):
        pass

    def broken(cloud):
        raise Broken("no weights on this machine")

    with pytest.raises(Broken, match="no weights"):
        lychee_sim.evaluate(broken, scenes_per_level=1, progress=False)


def test_a_callable_returning_the_wrong_shape_is_a_value_error():
    with pytest.raises(ValueError, match="M×4"):
        lychee_sim.evaluate(lambda c: np.zeros((2, 5)), scenes_per_level=1, progress=False)


def test_detections_the_scoring_cannot_use_are_refused():
    with pytest.raises(RuntimeError, match="score"):
        lychee_sim.evaluate(lambda c: np.array([[1.0, 0.0, 0.3, 1.5]]), scenes_per_level=1, progress=False)
