"""Bad arguments raise the right exceptions, with the CLI's one-line messages."""
import numpy as np
import pytest

import lychee_sim
from conftest import SEED


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: lychee_sim.episode(-1), ValueError, "seed"),
        (lambda: lychee_sim.episode(SEED, index=1.5), ValueError, "index"),
        (lambda: lychee_sim.episode(SEED, level="hidden"), ValueError, "unknown level"),
        (lambda: lychee_sim.episode(SEED, scenario="/no/such/scenario.toml"), OSError, "scenario.toml"),
        (lambda: lychee_sim.episode(SEED, scenario="nope"), OSError, "nope"),
        (lambda: lychee_sim.stream(SEED, 0), ValueError, "count"),
        (lambda: lychee_sim.stream(SEED, 5, shard=(2, 2)), ValueError, "shard"),
        (lambda: list(lychee_sim.read_set("/no/such/set")), OSError, "not a generated set"),
        (lambda: lychee_sim.detect(np.zeros((3, 5))), ValueError, "N×6"),
        (lambda: lychee_sim.detect(np.full((3, 6), np.nan)), ValueError, "non-finite"),
        (lambda: lychee_sim.detect(np.zeros((3, 6)), "nope"), ValueError, "unknown detector `nope`"),
        (lambda: lychee_sim.detect(np.zeros((3, 6)), weights="/no/such.safetensors"), OSError, "/no/such"),
        (lambda: lychee_sim.evaluate(42), ValueError, "callable"),
        (lambda: lychee_sim.evaluate("geometric", scenes_per_level=0), ValueError, "scenes_per_level"),
        (lambda: lychee_sim.evaluate("nope", scenes_per_level=1), ValueError, "unknown detector"),
    ],
)
def test_bad_arguments(call, error, message):
    with pytest.raises(error, match=message):
        call()


def test_a_scenario_that_does_not_parse_is_a_value_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \"bad\"\nlevels = [\"sideways\"]\n")
    with pytest.raises(ValueError, match="sideways"):
        lychee_sim.episode(SEED, scenario=bad)


def test_messages_are_one_line():
    with pytest.raises(OSError) as e:
        lychee_sim.episode(SEED, scenario="/no/such/scenario.toml")
    assert "\n" not in str(e.value)


def test_a_mix_scenario_cannot_be_evaluated():
    import pathlib

    mix = pathlib.Path(__file__).resolve().parents[2] / "assets/scenarios/paper-mix.toml"
    with pytest.raises(ValueError, match=r"\[mix\]"):
        lychee_sim.evaluate("geometric", scenario=mix, scenes_per_level=1, progress=False)
