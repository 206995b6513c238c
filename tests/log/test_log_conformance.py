"""The public MCAP conformance suite through ``vpa info``.

In this copy of the suite the ``.mcap`` files are Git LFS pointer files, so (a) each must give
one clear line naming the pointer, and (b) each case is rebuilt from its ``.json`` (the records
a reader must see) into real MCAP bytes, record by record with ``mcap.records`` (a port of the
suite's own generator, ``tests/conformance/scripts/generate-inputs.ts``, including the ``pad``
variant that no ``mcap.writer.Writer`` option covers). The rebuilt bytes are checked against the
sha256 and size in the LFS pointer, so they *are* the suite's files; then ``vpa info --json``
must report exactly the counts the ``.json`` lists.
"""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path
from typing import Any

import pytest
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from vpa.cli import main

SUITE = Path(__file__).parents[2] / ".." / "shared" / "external" / "mcap-conformance"
CASES = sorted(SUITE.glob("*/*.json")) if SUITE.is_dir() else []
MAGIC = b"\x89MCAP0\r\n"
PAD = b"\x01\xff\xff"  # what the suite's record builder appends to every paddable record
UNPADDABLE = {Opcode.MESSAGE, Opcode.CHUNK, Opcode.FOOTER, Opcode.DATA_END}

pytestmark = pytest.mark.skipif(not CASES, reason=f"no conformance suite at {SUITE}")


# --- rebuilding a case -------------------------------------------------------------------------


def _encode(record: McapRecord, pad: bool = False) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    data = builder.end()
    if pad and data[0] not in UNPADDABLE:
        data = data[:1] + struct.pack("<Q", len(data) - 9 + len(PAD)) + data[9:] + PAD
    return data


def _parse(kind: str, fields: list[list[Any]]) -> McapRecord:
    values: dict[str, Any] = {}
    for name, value in fields:
        if name == "data":
            values[name] = bytes(int(v) for v in value)
        elif name == "metadata":
            values[name] = dict(value)
        elif name in ("profile", "library", "name", "encoding", "topic", "message_encoding",
                      "media_type"):
            values[name] = value
        else:
            values[name] = int(value)
    classes: dict[str, type[McapRecord]] = {
        "Header": Header, "Schema": Schema, "Channel": Channel, "Message": Message,
        "Attachment": Attachment, "Metadata": Metadata}
    return classes[kind](**values)


def build_case(spec: dict[str, Any]) -> bytes:
    """The MCAP bytes of one case: its data records, laid out as its variant flags say."""
    features = set(spec["meta"]["variant"]["features"])
    records: list[McapRecord] = []
    for r in spec["records"]:
        if r["type"] == "DataEnd":
            break  # what follows is the summary, rebuilt below
        if r["type"] != "Header":
            records.append(_parse(r["type"], r["fields"]))
    pad = "pad" in features
    out = bytearray(MAGIC)
    out += _encode(Header(profile="", library=""), pad)
    chunk = bytearray() if "ch" in features else None
    indexes: dict[int, list[tuple[int, int]]] = {}
    schemas = [r for r in records if isinstance(r, Schema)]
    channels = [r for r in records if isinstance(r, Channel)]
    counts: dict[int, int] = {}
    times: list[int] = []
    attachment_indexes: list[AttachmentIndex] = []
    metadata_indexes: list[MetadataIndex] = []
    n_attachments = n_metadata = 0
    for r in records:
        if isinstance(r, Schema | Channel | Message):
            if isinstance(r, Channel) and "mx" in features:
                indexes.setdefault(r.id, [])
            if isinstance(r, Message):
                counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                times.append(r.log_time)
                if chunk is not None and "mx" in features:
                    indexes.setdefault(r.channel_id, []).append((r.log_time, len(chunk)))
            if chunk is not None:
                chunk += _encode(r)  # records inside a chunk are never padded
            else:
                out += _encode(r, pad)
        elif isinstance(r, Attachment):
            n_attachments += 1
            offset, data = len(out), _encode(r, pad)
            out += data
            if "ax" in features:
                attachment_indexes.append(AttachmentIndex(
                    offset=offset, length=len(data), log_time=r.log_time,
                    create_time=r.create_time, data_size=len(r.data), name=r.name,
                    media_type=r.media_type))
        elif isinstance(r, Metadata):
            n_metadata += 1
            offset, data = len(out), _encode(r, pad)
            out += data
            if "mdx" in features:
                metadata_indexes.append(MetadataIndex(offset=offset, length=len(data),
                                                      name=r.name))
    chunk_indexes: list[ChunkIndex] = []
    if chunk is not None:
        start = len(out)
        chunk_record = _encode(Chunk(
            compression="", data=bytes(chunk), message_start_time=min(times, default=0),
            message_end_time=max(times, default=0), uncompressed_crc=zlib.crc32(chunk),
            uncompressed_size=len(chunk)))
        out += chunk_record
        offsets: dict[int, int] = {}
        index_start = len(out)
        for cid, entries in indexes.items():
            offsets[cid] = len(out)
            out += _encode(MessageIndex(channel_id=cid, records=entries), pad)
        if "chx" in features:
            chunk_indexes.append(ChunkIndex(
                message_start_time=min(times, default=0), message_end_time=max(times, default=0),
                chunk_start_offset=start, chunk_length=len(chunk_record),
                message_index_offsets=offsets, message_index_length=len(out) - index_start,
                compression="", compressed_size=len(chunk), uncompressed_size=len(chunk)))
    out += _encode(DataEnd(data_section_crc=zlib.crc32(out)))

    summary_start = len(out)
    groups: list[tuple[int, int, int]] = []  # opcode, start, length

    def group(opcode: int, items: list[McapRecord]) -> None:
        start = len(out)
        for item in items:
            out.extend(_encode(item, pad))
        groups.append((opcode, start, len(out) - start))

    group(Opcode.SCHEMA, list(schemas) if "rsh" in features else [])
    group(Opcode.CHANNEL, list(channels) if "rch" in features else [])
    group(Opcode.STATISTICS, [Statistics(
        message_count=len(times), schema_count=len(schemas), channel_count=len(channels),
        attachment_count=n_attachments, metadata_count=n_metadata,
        chunk_count=1 if chunk is not None else 0, message_start_time=min(times, default=0),
        message_end_time=max(times, default=0), channel_message_counts=counts)]
        if "st" in features else [])
    group(Opcode.METADATA_INDEX, list(metadata_indexes))
    group(Opcode.ATTACHMENT_INDEX, list(attachment_indexes))
    group(Opcode.CHUNK_INDEX, list(chunk_indexes))
    has_summary = len(out) != summary_start
    summary_offset_start = 0
    if "sum" in features:
        summary_offset_start = len(out)
        for opcode, start, length in groups:
            if length:
                out += _encode(SummaryOffset(group_opcode=opcode, group_start=start,
                                             group_length=length), pad)
    footer_start = summary_start if has_summary else 0
    crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, footer_start, summary_offset_start),
                     zlib.crc32(out[summary_start:]))
    out += _encode(Footer(summary_start=footer_start, summary_offset_start=summary_offset_start,
                          summary_crc=crc))
    out += MAGIC
    return bytes(out)


def _pointer(path: Path) -> tuple[str, int]:
    fields = dict(line.split(" ", 1) for line in path.read_text().splitlines())
    return fields["oid"].removeprefix("sha256:"), int(fields["size"])


def _expected(spec: dict[str, Any]) -> dict[str, int]:
    """The counts a reader of the case must report, from its record list."""
    data = spec["records"]
    ids = {kind: {dict(map(tuple, r["fields"]))["id"] for r in data if r["type"] == kind}
           for kind in ("Schema", "Channel")}
    return {"message_count": sum(r["type"] == "Message" for r in data),
            "schema_count": len(ids["Schema"]), "channel_count": len(ids["Channel"]),
            "attachment_count": sum(r["type"] == "Attachment" for r in data),
            "metadata_count": sum(r["type"] == "Metadata" for r in data)}


def _info_json(path: Path, capsys: pytest.CaptureFixture[str]) -> dict[str, Any]:
    rc = main(["info", "--json", str(path)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)


# --- (a) the LFS pointers ------------------------------------------------------------------------


def test_every_lfs_pointer_gives_one_clear_line(capsys: pytest.CaptureFixture[str]) -> None:
    pointers = sorted(SUITE.glob("*/*.mcap"))
    assert len(pointers) == len(CASES) > 400
    for path in pointers:
        assert path.read_bytes().startswith(b"version https://git-lfs.github.com/spec/v1")
        assert main(["info", str(path)]) == 2
        out, err = capsys.readouterr()
        oid, _ = _pointer(path)
        assert out == ""
        assert err.count("\n") == 1 and "Traceback" not in err
        assert "Git LFS pointer" in err and oid in err and str(path) in err


def test_lfs_pointer_in_a_real_process() -> None:
    path = SUITE / "OneMessage" / "OneMessage.mcap"
    proc = subprocess.run([sys.executable, "-m", "vpa", "info", str(path)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.startswith("vpa info: error: ") and proc.stderr.count("\n") == 1
    assert "Git LFS pointer" in proc.stderr and "Traceback" not in proc.stderr


# --- (b) rebuilt cases ---------------------------------------------------------------------------


@pytest.mark.parametrize("case", CASES, ids=[c.stem for c in CASES])
def test_rebuilt_case_matches_suite_and_info_counts(case: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    spec = json.loads(case.read_text())
    data = build_case(spec)
    oid, size = _pointer(case.with_suffix(".mcap"))
    assert (hashlib.sha256(data).hexdigest(), len(data)) == (oid, size), "not the suite's bytes"
    path = tmp_path / f"{case.stem}.mcap"
    path.write_bytes(data)
    info = _info_json(path, capsys)
    features = set(spec["meta"]["variant"]["features"])
    assert {k: info[k] for k in _expected(spec)} == _expected(spec)
    assert info["complete"] and info["stop_reason"] == ""
    assert info["chunked"] == ("ch" in features)
    assert info["layout"]["statistics"] == ("st" in features)
    assert info["layout"]["message_indexes"] == ("ch" in features and "mx" in features)
    assert info["is_episode"] is False and info["episode"] is None
    by_channel = {c["id"]: c["messages"] for c in info["channels"]}
    expected_by_channel: dict[int, int] = {}
    for r in spec["records"]:
        if r["type"] == "Message":
            cid = int(dict(map(tuple, r["fields"]))["channel_id"])
            expected_by_channel[cid] = expected_by_channel.get(cid, 0) + 1
    assert {k: v for k, v in by_channel.items() if v} == expected_by_channel


def test_rebuilt_case_in_a_real_process(tmp_path: Path) -> None:
    case = SUITE / "TenMessages" / "TenMessages-ch-chx-mx-pad-rch-rsh-st-sum.json"
    path = tmp_path / "ten.mcap"
    path.write_bytes(build_case(json.loads(case.read_text())))
    proc = subprocess.run([sys.executable, "-m", "vpa", "info", "--json", str(path)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert (info["message_count"], info["channel_count"], info["schema_count"]) == (10, 1, 1)
    assert info["start_ns"] == 0 and info["end_ns"] == 9
