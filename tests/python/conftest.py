"""Shared fixtures of the Python package's tests (`pytest tests/python`, after `pip install ./python`).

The comparisons with `lychee-sim generate` run the CLI binary: `$LYCHEE_SIM_BIN`, else the release build of
this checkout (`cargo build --release`). Without it those tests skip, except under CI (`CI` set), where a
missing input fails instead (docs/reliability.md, "Scoring integrity").
"""
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
# A run whose scene 0 the robot could not aim at and whose scene 1 it could (the paper scenario).
SEED = 9
NOT_AIMED_INDEX = 0
AIMED_INDEX = 1


def _binary():
    given = os.environ.get("LYCHEE_SIM_BIN")
    if given:
        return pathlib.Path(given)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target / "release" / "lychee-sim"


@pytest.fixture(scope="session")
def cli():
    path = _binary()
    if not path.is_file():
        message = f"no lychee-sim binary at {path} (cargo build --release, or set LYCHEE_SIM_BIN)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def generated_set(cli, tmp_path_factory):
    """`generate --seed SEED --count 3` (PNG colour) in a temporary folder."""
    out = tmp_path_factory.mktemp("set")
    subprocess.run(
        [str(cli), "generate", "--seed", str(SEED), "--count", "3", "--out", str(out), "--no-progress"],
        check=True,
        capture_output=True,
    )
    return out
