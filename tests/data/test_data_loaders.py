"""Torch loaders over the index: observation pairs, labelled triples, start/goal pairs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from vpa.constants import STREAM_EXECUTION, STREAM_LABELLED, STREAM_OBSERVATION
from vpa.data.build import build_index
from vpa.data.index import DatasetIndex
from vpa.data.loaders import (
    BatchLoader,
    LabelledTriples,
    ObservationPairs,
    SortedBatchSampler,
    StartGoalPairs,
    make_dataloader,
)
from vpa.errors import DatasetError
from vpa.images import to_tensor, to_uint8


@pytest.fixture
def index(tmp_dataset: Path, make_episode) -> DatasetIndex:
    for seed in range(3):
        make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=5, seed=seed, size=64)
    for seed in range(3):
        make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=4, seed=seed, size=64)
    make_episode(tmp_dataset, stream=STREAM_EXECUTION, steps=3, size=64)
    build_index(tmp_dataset)
    return DatasetIndex.open(tmp_dataset)


def seed_of(idx: DatasetIndex, episode: int) -> int:
    eid = str(idx.column("episode_id", "episodes")[episode])
    return int(eid.split("-s")[1].split("-")[0])


def as_float(img: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(img).permute(2, 0, 1).float() / 127.5 - 1.0


def test_to_tensor_and_back() -> None:
    x = np.arange(2 * 4 * 4 * 3, dtype=np.uint8).reshape(2, 4, 4, 3) * 2
    f = to_tensor(x)
    assert f.shape == (2, 3, 4, 4) and f.dtype == torch.float32 and f.is_contiguous()
    assert to_tensor(np.array([[[[0]], [[255]]]], np.uint8)).flatten().tolist() == [-1, 1]
    np.testing.assert_array_equal(to_uint8(f), x)


@pytest.mark.parametrize("k", [1, 2])
def test_observation_pairs_are_k_steps_apart_within_an_episode(index: DatasetIndex,
                                                               make_episode, k: int) -> None:
    ds = ObservationPairs(index, k=k, split=None)
    # lengths 3, 5, 5, 5, 4, 4, 4: pairs per episode = L - k
    assert len(ds) == sum(n - k for n in (3, 5, 5, 5, 4, 4, 4))
    batch = ds.get_batch(np.arange(len(ds)))
    assert batch["o"].shape == (len(ds), 3, 64, 64) and batch["o"].dtype == torch.float32
    assert batch["o"].min() >= -1 and batch["o"].max() <= 1
    for i in range(len(ds)):
        e, t = int(batch["episode"][i]), int(batch["step"][i])
        s = seed_of(index, e) if "-s" in str(index.column("episode_id", "episodes")[e]) else 0
        torch.testing.assert_close(batch["o"][i], as_float(make_episode.frame(t, 64, seed=s)))
        torch.testing.assert_close(batch["o_next"][i],
                                   as_float(make_episode.frame(t + k, 64, seed=s)))
    assert set(torch.unique(batch["episode"]).tolist()) == set(range(7))  # every stream


def test_stream_and_split_selection(index: DatasetIndex) -> None:
    obs = ObservationPairs(index, split=None, streams=[STREAM_OBSERVATION])
    assert len(obs) == 9
    train = ObservationPairs(index, split="train")
    val = ObservationPairs(index, split="val")
    assert len(train) + len(val) == len(ObservationPairs(index, split=None))
    assert not set(train.ints["episode"].tolist()) & set(val.ints["episode"].tolist())
    with pytest.raises(DatasetError, match="split 'test' is not one of"):
        ObservationPairs(index, split="test")


def test_labelled_triples_carry_the_action_at_t(index: DatasetIndex, make_episode) -> None:
    ds = LabelledTriples(index, split=None)
    assert len(ds) == 3 * 4  # labelled only (not the execution episode), t with t + 1
    assert ds.action_columns == ["action_dx_m", "action_dy_m"]
    b = ds.get_batch(np.arange(len(ds)))
    streams = index.column("stream", "episodes")
    assert set(streams[b["episode"].numpy()]) == {STREAM_LABELLED}
    for i in range(len(ds)):
        t = int(b["step"][i])
        s = seed_of(index, int(b["episode"][i]))
        np.testing.assert_allclose(b["u"][i].numpy(), make_episode.action(t), atol=1e-7)
        torch.testing.assert_close(b["o_next"][i], as_float(make_episode.frame(t + 1, 64,
                                                                                seed=s)))
    norm = LabelledTriples(index, split=None, normalize=True)
    u = norm.get_batch(np.arange(len(norm)))["u"].numpy()
    np.testing.assert_allclose(u, (b["u"].numpy() - ds.action_mean) / ds.action_std,
                               rtol=1e-5)
    one = ds[0]
    assert one["o"].shape == (3, 64, 64) and one["u"].shape == (2,)


def test_labelled_triples_need_labelled_episodes(tmp_dataset: Path, make_episode) -> None:
    make_episode(tmp_dataset, stream=STREAM_OBSERVATION, steps=3)
    build_index(tmp_dataset)
    with pytest.raises(DatasetError, match=r"no labelled episodes .*observation.: 1"):
        LabelledTriples(tmp_dataset, split=None)
    assert len(ObservationPairs(tmp_dataset, split=None)) == 2


def test_missing_or_stale_index_is_a_clear_error(tmp_dataset: Path, make_episode) -> None:
    make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=3)
    with pytest.raises(DatasetError, match="run `vpa build"):
        ObservationPairs(tmp_dataset)
    build_index(tmp_dataset)
    make_episode(tmp_dataset, stream=STREAM_LABELLED, steps=3, seed=5)
    with pytest.raises(DatasetError, match=r"stale.*run `vpa build"):
        LabelledTriples(tmp_dataset)


def test_context_images(index: DatasetIndex, make_episode) -> None:
    ds = ObservationPairs(index, split=None, streams=[STREAM_EXECUTION], with_context=True)
    b = ds.get_batch(np.arange(len(ds)))
    torch.testing.assert_close(b["context"][0], as_float(make_episode.frame(900, 64)))
    with pytest.raises(DatasetError, match="have no context image"):
        ObservationPairs(index, split=None, with_context=True)


def test_start_goal_pairs(index: DatasetIndex) -> None:
    ds = StartGoalPairs(index, n=50, seed=3, min_gap=2)
    again = StartGoalPairs(index, n=50, seed=3, min_gap=2)
    assert np.array_equal(ds.rows["start"], again.rows["start"])
    b = ds.get_batch(np.arange(50))
    assert (b["goal_step"] - b["start_step"] >= 2).all()
    offsets = index.column("frame_offset", "episodes")
    lengths = index.column("length", "episodes")
    e = b["episode"].numpy()
    for key in ("start", "goal"):
        rows = ds.rows[key]
        assert ((rows >= offsets[e]) & (rows < offsets[e] + lengths[e])).all()
    eid = str(index.column("episode_id", "episodes")[1])
    given = StartGoalPairs(index, pairs=[(eid, 0, 4)])
    g = given[0]
    torch.testing.assert_close(g["start"], to_tensor(index.frames[[offsets[1]]])[0])
    torch.testing.assert_close(g["goal"], to_tensor(index.frames[[offsets[1] + 4]])[0])
    with pytest.raises(DatasetError, match="has no step 9"):
        StartGoalPairs(index, pairs=[(eid, 0, 9)])
    with pytest.raises(DatasetError, match="no episode 'nope'"):
        StartGoalPairs(index, pairs=[("nope", 0, 1)])


def test_batch_loader_covers_every_item_once_per_epoch(index: DatasetIndex) -> None:
    ds = ObservationPairs(index, split=None)
    loader = BatchLoader(ds, batch_size=8, seed=0)
    seen = []
    for b in loader:
        steps = (b["episode"] * 100 + b["step"]).tolist()
        assert steps == sorted(steps)  # a sorted gather
        seen += steps
    assert len(seen) == len(ds) == len(set(seen)) and len(loader) == -(-len(ds) // 8)
    second = [x for b in loader for x in (b["episode"] * 100 + b["step"]).tolist()]
    assert sorted(second) == sorted(seen)
    first_batch = next(iter(BatchLoader(ds, batch_size=8, seed=0)))["step"].tolist()
    other_epoch = BatchLoader(ds, batch_size=8, seed=0)
    other_epoch.set_epoch(1)
    assert next(iter(other_epoch))["step"].tolist() != first_batch or len(ds) <= 8
    assert len(SortedBatchSampler(10, 4, drop_last=True)) == 2


def test_uint8_batches_for_gpu_conversion(index: DatasetIndex) -> None:
    ds = LabelledTriples(index, split=None, as_uint8=True)
    b = ds.get_batch(np.arange(4))
    assert b["o"].dtype == torch.uint8 and b["o"].shape == (4, 64, 64, 3)
    ref = LabelledTriples(index, split=None).get_batch(np.arange(4))
    torch.testing.assert_close(to_tensor(b["o"]), ref["o"])


@pytest.mark.parametrize("workers", [0, 2])
def test_torch_dataloader(index: DatasetIndex, workers: int) -> None:
    ds = LabelledTriples(index, split=None)
    dl = make_dataloader(ds, batch_size=5, num_workers=workers, seed=1)
    batches = list(dl)
    assert sum(b["o"].shape[0] for b in batches) == len(ds)
    assert batches[0]["o"].shape[1:] == (3, 64, 64) and batches[0]["u"].shape[1] == 2
