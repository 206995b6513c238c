"""One recorded episode: what it holds, that it replays, that it is reproducible from the
seed, and that an index already present is never recorded again."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from support.record_kit import content

from vpa.constants import TOPIC_ACTION, TOPIC_CONTEXT, TOPIC_EVENT, TOPIC_IMAGE, TOPIC_STATE
from vpa.log.dataset import list_episodes, list_partials
from vpa.log.reader import EpisodeReader
from vpa.log.recover import recover
from vpa.record.episode import (
    Stopped,
    episode_id,
    episode_seeds,
    indices_present,
    next_index,
    parse_episode_id,
    record_episode,
)
from vpa.record.policies import make_policy
from vpa.record.recorder import record
from vpa.record.spec import RecorderSpec, check_env
from vpa.sim import ENV_NAMES, make_env

CASES = [(d, p) for d in ENV_NAMES for p in ("random-poke", "human")]


def _record_one(spec: RecorderSpec, folder: Path, index: int = 0) -> EpisodeReader:
    env = check_env(spec)
    try:
        result = record_episode(env, make_policy(spec.policy), spec, folder, index)
    finally:
        env.close()
    assert result is not None
    return EpisodeReader(result.path)


@pytest.mark.parametrize(("domain", "policy"), CASES)
def test_episode_holds_what_the_format_says(domain: str, policy: str, tmp_path: Path,
                                            tiny_spec: Callable[..., RecorderSpec]) -> None:
    steps = 3
    spec = tiny_spec(domain=domain, policy=policy, steps=steps, seed=11)
    ep = _record_one(spec, tmp_path, index=2)
    labelled = policy == "random-poke"
    env = make_env(domain)
    try:
        assert ep.status == "complete" and not ep.truncated
        f = ep.facts
        assert f.episode_id == episode_id(domain, spec.stream, 11, 2) == ep.path.stem
        assert (f.stream, f.domain, f.source) == (spec.stream, domain, "sim")
        assert (f.spec_name, f.spec_sha256) == ("tiny", spec.sha256)
        assert f.seed == episode_seeds(11, 2)[0]
        assert f.extra["spec_seed"] == 11 and f.extra["episode_index"] == 2
        assert f.action_names == (env.action_names if labelled else ())
        assert f.state_names == env.state_names
        assert f.image_shape == env.image_shape
        assert ep.spec_text == spec.text
        expected_topics = {TOPIC_IMAGE: steps + 1, TOPIC_STATE: steps + 1, TOPIC_EVENT: 1}
        if labelled:
            expected_topics[TOPIC_ACTION] = steps
        if env.has_context:
            expected_topics[TOPIC_CONTEXT] = 1
        assert ep.topics == expected_topics
        (event,) = ep.events()
        assert (event.step, event.kind) == (0, "reset")
        assert event.detail["reset_seed"] == f.seed and event.detail["params"] == f.env_params
        # Replaying the recorded seed and actions reproduces the frames and states.
        obs, info = env.reset(f.seed)
        assert f.env_params == info["params"]
        steps_i, frames = ep.frames()
        assert steps_i.tolist() == list(range(steps + 1))
        np.testing.assert_array_equal(frames[0], obs)
        _, states = ep.states()
        np.testing.assert_array_equal(states[0], info["state"])
        if env.has_context:
            np.testing.assert_array_equal(ep.context(), env.context())
        if labelled:
            a_steps, actions = ep.actions()
            assert a_steps.tolist() == list(range(steps))
            assert np.all(actions >= env.action_low) and np.all(actions <= env.action_high)
            for t in range(steps):
                obs, *_ = env.step(actions[t])
                np.testing.assert_array_equal(frames[t + 1], obs)
                np.testing.assert_array_equal(states[t + 1], env.get_state())
        assert frames[0].tobytes() != frames[-1].tobytes()  # the object moved
    finally:
        env.close()
    assert list_partials(tmp_path) == []


@pytest.mark.parametrize("domain", ["two-block", "rope-moving"])
def test_same_seed_same_episode(domain: str, tmp_path: Path,
                                tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(domain=domain, steps=3, episodes=2, seed=5)
    a = record(spec, tmp_path / "a", progress=False)
    b = record(spec, tmp_path / "b", progress=False)
    assert a.episode_ids == b.episode_ids
    for eid in a.episode_ids:
        assert content(tmp_path / "a" / f"{eid}.mcap") == content(tmp_path / "b" / f"{eid}.mcap")
    first, second = (content(tmp_path / "a" / f"{eid}.mcap") for eid in a.episode_ids)
    assert first[0] != second[0]  # different indices, different episodes
    other = record(spec.with_overrides(seed=6), tmp_path / "c", progress=False)
    assert content(tmp_path / "c" / f"{other.episode_ids[0]}.mcap")[0] != first[0]


def test_episode_seeds_are_the_spawned_seed_sequence() -> None:
    import numpy as np

    ss = np.random.SeedSequence(7).spawn(4)[3]
    env_ss, policy_ss = ss.spawn(2)
    reset_seed, rng = episode_seeds(7, 3)
    assert reset_seed == int(env_ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))
    assert rng.random() == np.random.default_rng(policy_ss).random()
    assert episode_seeds(7, 3)[0] == reset_seed and episode_seeds(7, 4)[0] != reset_seed


def test_episode_ids_round_trip() -> None:
    for domain in ENV_NAMES:
        for stream in ("labelled", "observation"):
            eid = episode_id(domain, stream, 12, 345)
            assert parse_episode_id(eid) == (domain, stream, 12, 345)
    assert eid == "rope-moving-observation-s12-e00345"
    assert parse_episode_id("two-block-labelled-s1-e7-extra") is None
    assert parse_episode_id("something-else") is None


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.iterdir()}


def test_rerun_adds_episodes_and_never_overwrites(tmp_path: Path,
                                                  tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(episodes=3, steps=2)
    first = record(spec, tmp_path, progress=False)
    before = _digest(tmp_path)
    again = record(spec, tmp_path, progress=False)  # nothing missing: nothing recorded
    assert (again.episodes, again.present, again.episode_ids) == (0, 3, ())
    assert again.lines() == [
        f"nothing to record: the 3 labelled episodes of block-wall (tiny, seed 0) are in "
        f"{tmp_path}; raise --episodes, or --add, to record more"]
    second = record(spec.with_overrides(episodes=2), tmp_path, progress=False, add=True)
    assert [parse_episode_id(e)[3] for e in first.episode_ids] == [0, 1, 2]  # type: ignore[index]
    assert [parse_episode_id(e)[3] for e in second.episode_ids] == [3, 4]  # type: ignore[index]
    after = _digest(tmp_path)
    assert {k: after[k] for k in before} == before  # the first run's files are untouched
    assert len(list_episodes(tmp_path)) == 5
    # Other seeds and streams have their own index sequence.
    other = record(spec.with_overrides(seed=9, episodes=1), tmp_path, progress=False)
    assert other.episode_ids == ("block-wall-labelled-s9-e00000",)
    assert next_index(tmp_path, "block-wall", "labelled", 0) == 5


def test_rerun_of_a_killed_recording_finishes_it(tmp_path: Path,
                                                 tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(episodes=5, steps=2)
    record(spec, tmp_path, progress=False)
    ids = [episode_id(spec.domain, spec.stream, spec.seed, i) for i in range(5)]
    # what a killed run leaves: episode 1 cut short as a partial, 3 and 4 never started
    (tmp_path / f"{ids[1]}.mcap").rename(tmp_path / f"{ids[1]}.mcap.partial")
    for i in (3, 4):
        (tmp_path / f"{ids[i]}.mcap").unlink()
    kept = _digest(tmp_path)
    rerun = record(spec, tmp_path, progress=False)
    assert rerun.episode_ids == (ids[3], ids[4])
    assert (rerun.present, rerun.skipped_partials) == (2, (ids[1],))
    assert "skipped 1 index(es) held by a .partial (block-wall-labelled-s0-e00001)" in (
        "\n".join(rerun.lines()))
    after = _digest(tmp_path)
    assert {k: after[k] for k in kept} == kept
    assert len(list_episodes(tmp_path)) == 4


def test_a_taken_index_is_skipped_not_overwritten(tmp_path: Path,
                                                  tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(steps=2)
    eid1 = episode_id(spec.domain, spec.stream, spec.seed, 1)
    partial = tmp_path / f"{eid1}.mcap.partial"
    partial.write_bytes(b"someone else's recording")
    env = check_env(spec)
    try:
        assert record_episode(env, make_policy(spec.policy), spec, tmp_path, 1) is None
    finally:
        env.close()
    assert partial.read_bytes() == b"someone else's recording"
    assert indices_present(tmp_path, spec.domain, spec.stream, spec.seed) == [1]
    assert indices_present(tmp_path, spec.domain, spec.stream, spec.seed,
                           finished_only=True) == []
    summary = record(spec.with_overrides(episodes=2), tmp_path, progress=False, add=True)
    assert [parse_episode_id(e)[3] for e in summary.episode_ids] == [2, 3]  # type: ignore[index]
    finish = record(spec.with_overrides(episodes=3), tmp_path, progress=False)
    assert [parse_episode_id(e)[3] for e in finish.episode_ids] == [0]  # type: ignore[index]
    assert finish.skipped_partials == (eid1,)
    assert partial.read_bytes() == b"someone else's recording"


def test_a_publish_between_the_two_looks_still_counts_as_taken(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Another recorder publishes (link partial -> final, then unlink the partial) just after
    # we look at one of the two names: the claim test must still see the episode as taken
    # (CI race with two recorders into one folder).
    from vpa.log.container import publish
    from vpa.record import episode as session

    final = tmp_path / "block-wall-labelled-s0-e00001.mcap"
    partial = tmp_path / (final.name + ".partial")
    partial.write_bytes(b"their episode")
    real_exists = Path.exists

    def exists(self: Path, *args: object, **kwargs: object) -> bool:
        answer = real_exists(self)
        if real_exists(partial):
            publish(partial, final)  # the other recorder finishes right after this look
        return answer

    monkeypatch.setattr(Path, "exists", exists)
    assert session._taken(final)
    monkeypatch.undo()
    assert final.read_bytes() == b"their episode" and not partial.exists()


def test_stopping_mid_episode_leaves_a_recoverable_partial(
        tmp_path: Path, tiny_spec: Callable[..., RecorderSpec]) -> None:
    spec = tiny_spec(policy="human", steps=10, flush_every=1)
    calls = []

    def check() -> None:
        calls.append(1)
        if len(calls) == 5:
            raise Stopped("test")

    env = check_env(spec)
    try:
        with pytest.raises(Stopped):
            record_episode(env, make_policy(spec.policy), spec, tmp_path, 0, check=check)
    finally:
        env.close()
    assert list_episodes(tmp_path) == []
    (partial,) = list_partials(tmp_path)
    ep = EpisodeReader(partial, allow_partial=True)
    assert ep.facts.episode_id == partial.name.removesuffix(".mcap.partial")
    assert ep.status == "incomplete"
    assert ep.steps == 4  # steps 0..3 were written before the fifth check
    done = EpisodeReader(recover(partial))
    assert done.status == "recovered" and done.steps == 4
    # The recovered episode counts as present: a rerun of one episode has nothing to do,
    # and --add continues after it.
    assert record(spec.with_overrides(episodes=1), tmp_path, progress=False).present == 1
    assert record(spec.with_overrides(episodes=1), tmp_path, progress=False,
                  add=True).episode_ids == (episode_id(spec.domain, spec.stream, spec.seed, 1),)
