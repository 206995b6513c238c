"""Writer → reader round trips over every stream and topic, and the writer's refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vpa.constants import (
    IMAGE_TOPICS,
    STATUS_COMPLETE,
    STATUS_INCOMPLETE,
    STREAMS,
    TOPIC_ACTION,
    TOPIC_EVENT,
    TOPIC_PLAN_LATENT,
    TOPIC_PLAN_SCORE,
    TOPIC_STATE,
)
from vpa.errors import LogReadError, LogWriteError
from vpa.log import EpisodeFacts, EpisodeReader, EpisodeWriter
from vpa.log.metadata import sha256_text
from vpa.log.schema import IMAGE_TYPE, decode_image_msg, encode_image_msg, typestore

STEPS = 5
SPEC = "a = 1\n"


def _facts(stream: str, channels: int, episode_id: str = "ep") -> EpisodeFacts:
    return EpisodeFacts(
        episode_id=episode_id, stream=stream, domain="rope", source="sim", spec_name="spec",
        spec_sha256=sha256_text(SPEC), seed=7, env_params={"obstacles": [[0.1, 0.2]], "k": 1.5},
        action_names=("gx", "gy", "dx", "dy"), state_names=("a", "b"),
        image_shape=(12, 10, channels), extra={"note": "ünïcode"})


@pytest.mark.parametrize("channels", [1, 3])
@pytest.mark.parametrize("stream", STREAMS)
def test_roundtrip_every_topic(tmp_dataset: Path, stream: str, channels: int) -> None:
    rng = np.random.default_rng(len(stream) * 10 + channels)
    facts = _facts(stream, channels)
    images = {topic: rng.integers(0, 256, (STEPS, 12, 10, channels), dtype=np.uint8)
              for topic in IMAGE_TOPICS}
    actions = rng.normal(size=(STEPS - 1, 4))
    states = rng.normal(size=(STEPS, 2))
    latents = rng.normal(size=(STEPS, 6)).astype(np.float32)
    t0 = 1_000_000_000_123
    with EpisodeWriter(tmp_dataset, facts, spec_text=SPEC, flush_every=2) as w:
        for t in range(STEPS):
            now = t0 + t * 50_000_000
            for topic, frames in images.items():
                w.image(t, frames[t], topic, log_time_ns=now)
            w.state(t, states[t], log_time_ns=now)
            if t < STEPS - 1:
                w.action(t, actions[t], log_time_ns=now)
            w.plan_latent(t, plan=3, index=t, latent=latents[t], log_time_ns=now)
            w.plan_score(t, plan=3, name=f"score{t}", value=t * 0.25, log_time_ns=now)
            w.event(t, "note", {"t": t, "arr": np.arange(2)}, log_time_ns=now)
    path = tmp_dataset / "ep.mcap"
    assert sorted(p.name for p in tmp_dataset.iterdir()) == ["ep.mcap"]

    ep = EpisodeReader(path)
    assert ep.facts == facts
    assert ep.status == STATUS_COMPLETE and not ep.truncated
    assert ep.spec_text == "a = 1\n"
    assert ep.steps == STEPS
    assert ep.time_span_ns == (t0, t0 + (STEPS - 1) * 50_000_000)
    assert ep.topics == {**{t: STEPS for t in IMAGE_TOPICS}, TOPIC_ACTION: STEPS - 1,
                         TOPIC_STATE: STEPS, TOPIC_PLAN_LATENT: STEPS, TOPIC_PLAN_SCORE: STEPS,
                         TOPIC_EVENT: STEPS}
    for topic, frames in images.items():
        steps, got = ep.frames(topic)
        np.testing.assert_array_equal(steps, np.arange(STEPS))
        np.testing.assert_array_equal(got, frames)
        assert [m.step for m in ep.messages(topic)] == list(range(STEPS))
    steps, got_actions = ep.actions()
    np.testing.assert_array_equal(steps, np.arange(STEPS - 1))
    np.testing.assert_array_equal(got_actions, actions)
    steps, got_states = ep.states(start=1, stop=3)
    np.testing.assert_array_equal(steps, [1, 2])
    np.testing.assert_array_equal(got_states, states[1:3])
    got_latents = ep.plan_latents()
    assert [(s, p, i) for s, p, i, _ in got_latents] == [(t, 3, t) for t in range(STEPS)]
    np.testing.assert_array_equal(np.stack([v for *_, v in got_latents]), latents)
    assert ep.plan_scores() == [(t, 3, f"score{t}", t * 0.25) for t in range(STEPS)]
    events = ep.events()
    assert [(e.step, e.kind, e.detail) for e in events] == [
        (t, "note", {"t": t, "arr": [0, 1]}) for t in range(STEPS)]
    np.testing.assert_array_equal(ep.context(), images[IMAGE_TOPICS[1]][0])
    status = ep.metadata["vpa.status"][-1]
    assert (status["steps"], status["messages"]) == (str(STEPS), str(len(IMAGE_TOPICS) * STEPS
                                                                     + 5 * STEPS - 1))


def test_steps_are_sequences_not_file_order(tmp_dataset: Path) -> None:
    with EpisodeWriter(tmp_dataset, _facts("observation", 1)) as w:
        for t in (4, 2, 9):
            w.image(t, np.full((12, 10, 1), t, np.uint8), log_time_ns=100 + t)
    ep = EpisodeReader(tmp_dataset / "ep.mcap")
    steps, frames = ep.frames()
    assert steps.tolist() == [4, 2, 9]
    assert frames[:, 0, 0, 0].tolist() == [4, 2, 9]
    assert [m.log_time_ns for m in ep.messages("/observation/image")] == [104, 102, 109]
    assert [m.step for m in ep.messages("/observation/image", start=3, stop=9)] == [4]
    assert ep.metadata["vpa.status"][-1]["steps"] == "10"  # highest step + 1


@pytest.mark.parametrize("fmt", ["png", "jpeg", "x"])
@pytest.mark.parametrize("payload_len", [0, 1, 2, 3, 4, 117])
@pytest.mark.parametrize("stamp_ns", [0, 1_700_000_000_999_999_999, 5])
def test_hand_written_image_cdr_equals_rosbags(stamp_ns: int, payload_len: int,
                                               fmt: str) -> None:
    store = typestore()
    payload = bytes(range(payload_len))
    image_cls = store.types[IMAGE_TYPE]
    header_cls = store.types["std_msgs/msg/Header"]
    time_cls = store.types["builtin_interfaces/msg/Time"]
    msg = image_cls(
        header=header_cls(stamp=time_cls(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
                          frame_id="camera"),
        format=fmt, data=np.frombuffer(payload, dtype=np.uint8))
    ours = encode_image_msg(payload, stamp_ns, fmt)
    assert ours == bytes(store.serialize_cdr(msg, IMAGE_TYPE))
    back = decode_image_msg(ours)
    assert (back.stamp_ns, back.format, bytes(back.data)) == (stamp_ns, fmt, payload)


def test_writer_refuses_to_overwrite_an_episode(tmp_dataset: Path, make_episode) -> None:
    path = make_episode(tmp_dataset, episode_id="same")
    before = path.read_bytes()
    facts = EpisodeFacts(episode_id="same", stream="observation", domain="d", source="sim")
    with pytest.raises(LogWriteError, match=r"same\.mcap already exists; recorded data is never"):
        EpisodeWriter(tmp_dataset, facts).open()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_dataset.iterdir()) == ["same.mcap"]


def test_writer_refuses_an_existing_partial(tmp_dataset: Path, make_episode) -> None:
    partial = make_episode(tmp_dataset, episode_id="same", finish=False)
    before = partial.read_bytes()
    facts = EpisodeFacts(episode_id="same", stream="observation", domain="d", source="sim")
    with pytest.raises(LogWriteError, match=r"same\.mcap\.partial already exists .*vpa recover"):
        EpisodeWriter(tmp_dataset, facts).open()
    assert partial.read_bytes() == before
    assert sorted(p.name for p in tmp_dataset.iterdir()) == ["same.mcap.partial"]


def test_exception_inside_writer_leaves_only_a_partial(tmp_dataset: Path) -> None:
    facts = _facts("labelled", 3)
    with pytest.raises(RuntimeError, match="boom"), \
            EpisodeWriter(tmp_dataset, facts, flush_every=1) as w:
        for t in range(3):
            w.image(t, np.zeros((12, 10, 3), np.uint8))
        raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_dataset.iterdir()) == ["ep.mcap.partial"]
    with pytest.raises(LogReadError, match=r"a \.partial is an unfinished recording, not data"):
        EpisodeReader(tmp_dataset / "ep.mcap.partial")
    ep = EpisodeReader(tmp_dataset / "ep.mcap.partial", allow_partial=True)
    assert ep.status == STATUS_INCOMPLETE and ep.truncated
    assert ep.facts == facts
    assert ep.steps >= 2  # everything up to the last flush reached the disk


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_action_or_state_is_refused(tmp_dataset: Path, bad: float) -> None:
    with EpisodeWriter(tmp_dataset, _facts("labelled", 3)) as w:
        with pytest.raises(LogWriteError, match="action has non-finite values"):
            w.action(0, [0.0, bad, 0.0, 0.0])
        with pytest.raises(LogWriteError, match="state has non-finite values"):
            w.state(0, [bad, 1.0])
        with pytest.raises(LogWriteError, match="not finite"):
            w.plan_score(0, 0, "s", bad)
        w.state(0, [1.0, 2.0])
    ep = EpisodeReader(tmp_dataset / "ep.mcap")
    assert ep.topics == {TOPIC_STATE: 1}  # nothing of the refused messages was written


def test_wrong_action_length_is_refused(tmp_dataset: Path) -> None:
    with EpisodeWriter(tmp_dataset, _facts("labelled", 3)) as w:
        with pytest.raises(LogWriteError, match=r"action has 3 values, the episode declares 4 "
                                                r"\(gx, gy, dx, dy\)"):
            w.action(0, [0.0, 1.0, 2.0])
        with pytest.raises(LogWriteError, match=r"state has 1 values, the episode declares 2"):
            w.state(0, [0.0])


def test_writer_refuses_misuse(tmp_dataset: Path) -> None:
    w = EpisodeWriter(tmp_dataset, _facts("labelled", 3))
    with pytest.raises(LogWriteError, match="not opened"):
        w.state(0, [1.0, 2.0])
    w.open()
    image = np.zeros((12, 10, 3), np.uint8)
    with pytest.raises(LogWriteError, match=r"step must be in \[0, 2147483647\], got -1"):
        w.image(-1, image)
    with pytest.raises(LogWriteError, match=r"step must be in \[0, 2147483647\], got 2147483648"):
        w.image(2**31, image)  # the index stores int32 steps
    with pytest.raises(LogWriteError, match=r"step must be in \[0, 2147483647\], got -1"):
        w.state(-1, [1.0, 2.0])  # was a bare struct.error
    with pytest.raises(LogWriteError, match=r"cannot encode vpa_msgs/msg/PlanLatent"):
        w.plan_latent(0, plan=-1, index=0, latent=np.zeros(2))
    with pytest.raises(LogWriteError, match=r"log_time_ns must be in \[0, 2\*\*64\)"):
        w.state(0, [1.0, 2.0], log_time_ns=-5)
    with pytest.raises(LogWriteError, match="not an image topic"):
        w.image(0, image, topic="/action")
    with pytest.raises(LogWriteError, match="uint8"):
        w.image(0, np.zeros((12, 10, 3), np.float32))
    w.state(0, [1.0, 2.0])
    w.finish()
    with pytest.raises(LogWriteError, match="already finished"):
        w.state(1, [1.0, 2.0])
    ep = EpisodeReader(tmp_dataset / "ep.mcap")
    assert ep.topics == {TOPIC_STATE: 1}  # the refused messages left no trace
    assert ep.metadata["vpa.status"][-1]["messages"] == "1"


def test_numpy_values_in_facts_are_stored_as_json(tmp_dataset: Path) -> None:
    facts = EpisodeFacts(episode_id="np", stream="labelled", domain="d", source="sim",
                         env_params={"n": np.int64(3), "pos": np.array([0.5, 1.0])},
                         image_shape=(np.int64(8), 8, 3))  # type: ignore[arg-type]
    with EpisodeWriter(tmp_dataset, facts) as w:  # was a bare TypeError from json
        w.image(0, np.zeros((8, 8, 3), np.uint8))
    back = EpisodeReader(tmp_dataset / "np.mcap").facts
    assert back.env_params == {"n": 3, "pos": [0.5, 1.0]} and back.image_shape == (8, 8, 3)


def test_facts_that_are_not_json_are_refused_before_any_file(tmp_dataset: Path) -> None:
    facts = EpisodeFacts(episode_id="bad", stream="labelled", domain="d", source="sim",
                         env_params={"f": object()})
    with pytest.raises(LogWriteError, match=r"episode fact env_params = .* is not JSON data"):
        EpisodeWriter(tmp_dataset, facts).open()
    assert list(tmp_dataset.iterdir()) == []  # no stray .partial blocking the id


@pytest.mark.parametrize("values", [[], [0.0], [1.5, -2.25, 3e300], list(range(7))])
@pytest.mark.parametrize("step", [0, 1, 2**32 - 1])
def test_hand_written_vector_cdr_equals_rosbags(step: int, values: list[float]) -> None:
    from vpa.log.schema import ACTION_TYPE, STATE_TYPE, encode_msg, encode_vector_msg

    data = np.asarray(values, dtype=np.float64)
    for msgtype in (ACTION_TYPE, STATE_TYPE):
        assert encode_vector_msg(step, data) == encode_msg(msgtype, step=step, data=data)
