"""A stream for training: shards, DataLoader workers (torch mocked), pickling and spawned workers."""
import multiprocessing
import pickle
import sys
import types

import pytest

import lychee_sim
from conftest import SEED


@pytest.fixture
def fake_torch(monkeypatch):
    """A `torch.utils.data` whose `get_worker_info` says what `worker` holds (torch itself is not installed)."""
    worker = {"info": None}
    torch = types.ModuleType("torch")
    utils = types.ModuleType("torch.utils")
    data = types.ModuleType("torch.utils.data")
    data.get_worker_info = lambda: worker["info"]
    torch.utils, utils.data = utils, data
    for name, module in (("torch", torch), ("torch.utils", utils), ("torch.utils.data", data)):
        monkeypatch.setitem(sys.modules, name, module)
    return worker


def test_shards_take_every_nth_index_as_generate_does():
    assert lychee_sim.stream(SEED, 10).indices() == list(range(10))
    assert lychee_sim.stream(SEED, 10, shard=(1, 3)).indices() == [1, 4, 7]
    parts = [lychee_sim.stream(SEED, 10, shard=(i, 3)).indices() for i in range(3)]
    assert sorted(sum(parts, [])) == list(range(10))


def test_dataloader_workers_split_the_indices_among_themselves(fake_torch):
    s = lychee_sim.stream(SEED, 11, shard=(1, 2))
    assert s.indices() == [1, 3, 5, 7, 9], "outside a worker: the whole shard"
    seen = []
    for worker in range(3):
        fake_torch["info"] = types.SimpleNamespace(id=worker, num_workers=3)
        seen.append(s.indices())
    assert seen == [[1, 7], [3, 9], [5]]
    assert len(s) == 1  # the last worker's share


def test_the_stream_yields_the_episodes_of_its_indices():
    s = lychee_sim.stream(SEED, 2)
    got = list(s)
    assert [e.index for e in got] == [0, 1]
    assert [e.seed for e in got] == [lychee_sim.episode(SEED, i).seed for i in (0, 1)]


def _first_seed(stream):
    return next(iter(stream)).seed


def test_a_stream_pickles_and_works_in_a_spawned_process():
    s = lychee_sim.stream(SEED, 3, shard=(1, 2))
    back = pickle.loads(pickle.dumps(s))
    assert back.indices() == s.indices() == [1]
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        seed = pool.apply(_first_seed, (s,))
    assert seed == lychee_sim.episode(SEED, 1).seed
