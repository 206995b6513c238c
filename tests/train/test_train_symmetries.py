"""The square's symmetries as inverse-model augmentation (vpa.train.symmetries)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from support.train_kit import debug_config

from vpa.errors import SpecError, TrainError
from vpa.sim.registry import make_env
from vpa.train.batches import load_train_data
from vpa.train.jobs import make_job
from vpa.train.symmetries import apply_d4, layout_problem, transform, xy_pairs

BITS = [torch.tensor([bits]) for bits in itertools.product((False, True), repeat=3)]


def world(xy: np.ndarray, bits: torch.Tensor) -> np.ndarray:
    """The symmetry of ``bits`` applied to world points (N, 2), as the docstring states it."""
    p = xy.copy()
    t, fx, fy = (bool(b) for b in bits[0])
    if t:
        p = np.stack([-p[:, 1], -p[:, 0]], 1)
    if fx:
        p[:, 0] *= -1
    if fy:
        p[:, 1] *= -1
    return p


def centroids(image: np.ndarray, colours: list[tuple[int, int, int]]) -> np.ndarray:
    out = []
    for rgb in colours:
        ys, xs = np.nonzero(np.abs(image.astype(int) - rgb).max(axis=2) <= 40)
        out.append([xs.mean(), ys.mean()])
    return np.array(out)


def test_each_symmetry_of_a_two_block_pair_is_the_pair_of_the_moved_world() -> None:
    """Turn/mirror the images and the action: the simulator, started from the turned state
    and given the turned action, shows the turned images (to a pixel: the raster's offset)."""
    from vpa.sim.two_block import BLOCK_RGBS

    env = make_env("two-block")
    env.reset(seed=0)
    state = np.array([0.25, -0.3, -0.35, 0.2])  # apart, away from the edges: no contact
    action = np.array([0.0, 0.1, 0.04])  # block 0 by (0.1, 0.04)
    env.set_state(state)
    o = env.observe()
    o1 = env.step(action)[0]
    after = np.array(env.get_state())
    imgs = [torch.as_tensor(x).permute(2, 0, 1)[None] for x in (o, o1)]
    for bits in BITS:
        (t0, t1), act = transform(imgs, torch.as_tensor(action[1:])[None], ((0, 1),), bits)
        want_act = world(action[None, 1:], bits)[0]
        np.testing.assert_allclose(act[0].numpy(), want_act, atol=1e-12)
        env.set_state(world(state.reshape(2, 2), bits).ravel())
        seen0 = env.observe()
        seen1 = env.step(np.concatenate([[0.0], act[0].numpy()]))[0]
        np.testing.assert_allclose(np.array(env.get_state()),
                                   world(after.reshape(2, 2), bits).ravel(), atol=1e-9)
        for mine, sim in ((t0, seen0), (t1, seen1)):
            got = mine[0].permute(1, 2, 0).numpy()
            assert np.abs(centroids(got, BLOCK_RGBS) - centroids(sim, BLOCK_RGBS)).max() <= 1.0


def test_apply_d4_draws_all_eight_and_keeps_rows_consistent() -> None:
    gen = torch.Generator().manual_seed(0)
    b = 400
    o = torch.arange(b * 2 * 4 * 4, dtype=torch.float32).view(b, 2, 4, 4)
    o2 = -o
    action = torch.rand(b, 4, generator=torch.Generator().manual_seed(1)) - 0.5
    (a, a2), act = apply_d4([o, o2], action, ((0, 1), (2, 3)), gen)
    torch.testing.assert_close(a2, -a)  # both images of a row get the same symmetry
    seen = set()
    for r in range(b):
        hits = [k for k, bits in enumerate(BITS)
                if torch.equal(transform([o[r:r + 1]], action[r:r + 1], ((0, 1), (2, 3)),
                                         bits)[0][0], a[r:r + 1])]
        (k,) = hits
        seen.add(k)
        _, want = transform([o[r:r + 1]], action[r:r + 1], ((0, 1), (2, 3)), BITS[k])
        torch.testing.assert_close(act[r:r + 1], want)
    assert seen == set(range(8))
    torch.testing.assert_close(action, torch.rand(b, 4, generator=torch.Generator()
                                                  .manual_seed(1)) - 0.5)  # not in place


def test_layouts() -> None:
    assert xy_pairs(("dx_m", "dy_m")) == ((0, 1),)
    assert xy_pairs(("grasp_x_m", "grasp_y_m", "drop_x_m", "drop_y_m")) == ((0, 1), (2, 3))
    assert xy_pairs(("dy_m", "dx_m")) is None and xy_pairs(("speed",)) is None
    assert layout_problem("two-block", ("dx_m", "dy_m"), (-0.15, -0.15), (0.15, 0.15)) is None
    assert "top-down camera" in str(layout_problem("pr2-rope", ("dx_m", "dy_m"), (-1, -1),
                                                   (1, 1)))
    assert "(x, y) pairs" in str(layout_problem("rope-static", ("a", "b"), (-1, -1), (1, 1)))
    assert "same range centred on 0" in str(
        layout_problem("block-wall", ("dx_m", "dy_m"), (0, -1), (1, 1)))


def test_inverse_job_with_d4(two_block: Path, tmp_path: Path) -> None:
    torch.manual_seed(0)
    data = load_train_data(two_block)
    job: Any = make_job(debug_config("inverse", two_block, tmp_path / "i", symmetries="d4"),
                        data, torch.device("cpu"))
    batch = next(job.batches("train", 0))
    out = job._with_symmetries(batch, torch.Generator().manual_seed(0))
    assert torch.equal(out["action_choice"], batch["action_choice"])  # which block: kept
    torch.testing.assert_close(out["action"].norm(dim=1), batch["action"].norm(dim=1))
    assert not torch.equal(out["obs"], batch["obs"])
    opt = job.optimizers()
    first = job.step(batch, opt, 0, torch.Generator().manual_seed(1))
    for _ in range(10):
        last = job.step(batch, opt, 0, torch.Generator().manual_seed(1))
    assert np.isfinite(first["loss"]) and last["loss"] < first["loss"]
    plain: Any = make_job(debug_config("inverse", two_block, tmp_path / "p"), data,
                          torch.device("cpu"))
    assert plain._with_symmetries(batch, torch.Generator()) is batch
    with pytest.raises(SpecError, match="symmetries 'd8' is not one of"):
        debug_config("inverse", two_block, tmp_path / "x", symmetries="d8")
    with pytest.raises(SpecError, match="is for the inverse model"):
        debug_config("classifier", two_block, tmp_path / "x", symmetries="d4")
    data.domain = "pr2-rope"  # a converted bag: its camera is not known
    with pytest.raises(TrainError, match=r"top-down camera.*train without --symmetries"):
        make_job(debug_config("inverse", two_block, tmp_path / "y", symmetries="d4"), data,
                 torch.device("cpu"))
