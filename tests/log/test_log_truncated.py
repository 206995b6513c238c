"""Bad bytes everywhere: cut-short episodes, garbage, empty files, foreign MCAP files.

A cut is what a killed recorder leaves on disk. A message survives a cut when the chunk that
holds it lies wholly before the cut (chunks are the unit the writer flushes and the unit whose
CRC proves it complete); the test computes that set independently of vpa, from the original
file's top-level records, and recovery must keep exactly it.
"""

from __future__ import annotations

import io
import shutil
import struct
from pathlib import Path

import pytest
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import breakup_chunk
from mcap.writer import Writer

from vpa.cli import main
from vpa.constants import META_EPISODE, TOPIC_IMAGE
from vpa.errors import LogReadError
from vpa.log import EpisodeReader
from vpa.log.recover import recover
from vpa.log.scan import scan


def _top_level(data: bytes) -> list[tuple[int, int, bytes]]:
    """(opcode, end offset, body) of every top-level record of a complete file."""
    out, pos = [], 8
    while pos < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((opcode, pos + 9 + length, data[pos + 9 : pos + 9 + length]))
        pos += 9 + length
    return out


def _survivors(data: bytes, cut: int) -> tuple[list[tuple[str, int, int, bytes]], bool]:
    """Messages (topic, step, log time, data) of the chunks wholly before ``cut``, and whether
    the ``vpa.episode`` record is wholly before it."""
    topics: dict[int, str] = {}
    kept = []
    header_ok = False
    for opcode, end, body in _top_level(data):
        if end > cut:
            break
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == 0x06:  # Chunk
            for rec in breakup_chunk(Chunk.read(stream), validate_crc=True):
                if isinstance(rec, Message):
                    kept.append((topics[rec.channel_id], rec.sequence, rec.log_time, rec.data))
                elif isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
        elif opcode == 0x0C and Metadata.read(stream).name == META_EPISODE:
            header_ok = True
    return kept, header_ok


def _episode(tmp_path: Path, make_episode) -> Path:
    folder = tmp_path / "src"
    folder.mkdir()
    return make_episode(folder, stream="execution", steps=6, flush_every=1, episode_id="cut")


def _cuts(data: bytes) -> list[int]:
    ends = [end for _, end, _ in _top_level(data)]
    cuts = {0, 1, 7, 8, 9, 20, len(data) - 1, len(data) - 8}
    for end in ends:
        cuts.update((end - 1, end, end + 1))
    cuts.update(range(0, len(data), max(1, len(data) // 40)))
    return sorted(c for c in cuts if 0 <= c < len(data))


def test_cut_short_episode_everywhere(tmp_path: Path, make_episode,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    data = _episode(tmp_path, make_episode).read_bytes()
    cuts = _cuts(data)
    assert len(cuts) > 60
    recovered_some = recovered_none = 0
    for i, cut in enumerate(cuts):
        folder = tmp_path / f"c{i}"
        folder.mkdir()
        bad = folder / "cut.mcap"
        bad.write_bytes(data[:cut])

        assert main(["info", str(bad)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1 and "Traceback" not in err, (cut, err)
        assert any(w in err for w in ("cut short", "empty file", "not an MCAP")), (cut, err)

        with pytest.raises(LogReadError, match=r"cut short|not an MCAP file"):
            EpisodeReader(bad)

        partial = folder / "cut.mcap.partial"
        shutil.copyfile(bad, partial)
        bad.unlink()
        expected, header_ok = _survivors(data, cut)
        if not header_ok or not any(topic == TOPIC_IMAGE for topic, *_ in expected):
            # died before its header, or before its first frame: no step to recover
            with pytest.raises(LogReadError, match="nothing is recoverable"):
                recover(partial)
            assert partial.exists() and not bad.exists()
            recovered_none += 1
            continue
        episode = recover(partial)
        assert episode == bad and not partial.exists()
        ep = EpisodeReader(episode)
        assert ep.status == "recovered" and ep.facts.episode_id == "cut"
        s = scan(episode)
        got = [(s.topic_of(m.channel_id), m.sequence, m.log_time, m.data) for m in s.messages]
        assert got == expected, cut
        assert ep.metadata["vpa.status"][-1]["messages"] == str(len(expected))
        recovered_some += len(expected) > 0
    assert recovered_some > 10 and recovered_none > 5  # both regimes were exercised


@pytest.mark.parametrize(("content", "reason"), [
    (b"", "empty file"),
    (b"\x89MC", "cut short inside the MCAP magic"),
    (b"\x00garbage bytes that are not MCAP at all" * 50, "not an MCAP file"),
    (b"version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 12\n", "Git LFS pointer"),
    (b"\x89MCAP0\r\n" + bytes(range(256)) * 4, "cut short or corrupt"),
])
def test_bad_bytes_give_one_line(tmp_path: Path, content: bytes, reason: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    assert main(["info", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert reason in err and str(bad) in err
    with pytest.raises(LogReadError):
        EpisodeReader(bad)
    partial = tmp_path / "bad.mcap.partial"
    bad.rename(partial)
    assert main(["recover", str(partial)]) == 2
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and "Traceback" not in err
    assert partial.read_bytes() == content  # untouched
    assert not (tmp_path / "bad.mcap").exists()


def _foreign(path: Path) -> Path:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="someone else")
        sid = w.register_schema("Point", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/points", "json", sid)
        for i in range(3):
            w.add_message(cid, i, b'{"x": 1}', i, i)
        w.add_metadata("their.meta", {"k": "v"})
        w.finish()
    return path


def test_foreign_mcap_is_not_a_vpa_episode(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = _foreign(tmp_path / "foreign.mcap")
    with pytest.raises(LogReadError, match="not a vpa episode"):
        EpisodeReader(path)
    assert main(["info", str(path)]) == 0  # any MCAP file is described
    out = capsys.readouterr().out
    assert "not a vpa episode" in out and "/points" in out and "library someone else" in out


def test_foreign_partial_is_not_recovered(tmp_path: Path) -> None:
    partial = tmp_path / "foreign.mcap.partial"
    _foreign(tmp_path / "foreign.mcap").rename(partial)
    with pytest.raises(LogReadError, match=r"no vpa\.episode record.*3 messages"):
        recover(partial)
    assert partial.exists() and not (tmp_path / "foreign.mcap").exists()


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_corrupt_chunk_gives_one_line_and_recovery_keeps_what_precedes_it(
        tmp_path: Path, make_episode, compression: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "src"
    folder.mkdir()
    path = make_episode(folder, stream="labelled", steps=6, flush_every=1, episode_id="flip",
                        compression=compression)
    data = bytearray(path.read_bytes())
    chunks = [(end, len(body)) for op, end, body in _top_level(bytes(data)) if op == 0x06]
    end, length = chunks[2]
    start = end - length  # body of the third chunk
    for i in range(start + 40, start + 60):  # inside its data, past the chunk header
        data[i] ^= 0x5A
    path.write_bytes(bytes(data))
    assert main(["info", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert "cut short or corrupt" in err
    with pytest.raises(LogReadError, match="cut short or corrupt"):
        EpisodeReader(path)
    partial = path.with_name("flip.mcap.partial")
    path.rename(partial)
    expected, header_ok = _survivors(bytes(data), start - 9)  # everything before that chunk
    assert header_ok and expected
    episode = recover(partial)
    s = scan(episode)
    assert [(s.topic_of(m.channel_id), m.sequence, m.log_time, m.data)
            for m in s.messages] == expected
