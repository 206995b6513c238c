"""Screenshots of a replay as the Rerun web viewer draws it (headless Chromium).

    python tools/screenshot_replay.py RRD --out DIR [--size 1600x1000] [--timeout 240]

For each shot: ``rerun --serve-web`` (the CLI of the installed rerun-sdk) serves the recording
on 127.0.0.1, on free ports of its own (never Rerun's default 9876, which other processes may
be streaming to), together with a blueprint file (``.rbl``) that opens the view the shot wants;
headless Chromium loads the web viewer with the time cursor set by the URL's ``#when=step@N``
and is driven over the Chrome DevTools protocol; the PNG is saved once two consecutive
captures are identical (WebGL through SwiftShader takes ~40-70 s to settle). Shots:

- ``opening.png``: the view the recording opens on (at its last step);
- ``task-early.png``, ``task-late.png``: the first task's methods side by side at a quarter
  of its longest run and at its end;
- ``detail.png``: one execution's own tab at half its run;
- for a recording without executions: ``opening.png``, ``opening-late.png`` (the opening
  view at the first episode's last step) and ``episode.png`` (its own tab).

The step of each shot is printed beside its file.

Needs Debian's ``chromium`` (``apt-get install -y chromium``) and aiohttp (the ``shots``
extra: ``pip install -e .[shots]``). Prints what it saved, and a JSON line at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow.compute as pc
import rerun as rr
from rerun.chunk import Chunk, RrdReader

from vpa.replay.blueprint import Focus, make_blueprint
from vpa.replay.index import read_index
from vpa.replay.layout import APPLICATION_ID, TIMELINE_STEP

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--hide-scrollbars",
                  "--mute-audio", "--use-angle=swiftshader", "--enable-unsafe-swiftshader")


@dataclass(frozen=True)
class Shot:
    """One screenshot: a file name, the view to open (None: the recording's own), a step."""

    name: str
    focus: Focus | None
    step: int


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the OS picks it, so never 9876 unless free)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port != 9876:
            return port


def chromium_binary() -> str:
    """The Chromium executable, or exit with how to install it."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    sys.exit("screenshot_replay: no chromium on PATH; apt-get update && apt-get install -y "
             "chromium")


def rerun_cli() -> list[str]:
    """The rerun CLI of the installed rerun-sdk (the one that wrote the recording)."""
    return [sys.executable, "-m", "rerun_cli"]


def wait_http(url: str, timeout_s: float) -> None:
    """Wait until ``url`` answers (raises TimeoutError)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not answer in {timeout_s:.0f} s") from None
            time.sleep(0.3)


@contextlib.contextmanager
def process(cmd: list[str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """Run ``cmd`` in its own process group; stop that group (only) on exit."""
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


async def _capture(devtools_port: int, url: str, width: int, height: int, out: Path,
                   timeout_s: float, settle_s: float) -> float:
    import aiohttp

    with urllib.request.urlopen(f"http://127.0.0.1:{devtools_port}/json/list", timeout=5) as r:
        pages = [p for p in json.load(r) if p.get("type") == "page"]
    ws_url = pages[0]["webSocketDebuggerUrl"]
    async with aiohttp.ClientSession() as session, \
            session.ws_connect(ws_url, max_msg_size=0) as ws:
        counter = 0

        async def call(method: str, **params: Any) -> dict[str, Any]:
            nonlocal counter
            counter += 1
            await ws.send_json({"id": counter, "method": method, "params": params})
            while True:
                msg = await ws.receive_json()
                if msg.get("id") == counter:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    return dict(msg.get("result", {}))

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                   deviceScaleFactor=1, mobile=False)
        await call("Page.enable")
        await call("Page.navigate", url=url)
        t0 = time.monotonic()
        await asyncio.sleep(settle_s)
        # Done when the page has not changed for `stable` captures in a row: SwiftShader
        # draws slowly and the data streams in after the layout, so one repeat is not enough.
        previous, same, stable = b"", 0, 3
        while True:
            shot = base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"])
            waited = time.monotonic() - t0
            same = same + 1 if shot == previous else 0
            if same >= stable - 1 or waited > timeout_s:
                out.write_bytes(shot)
                return waited
            previous = shot
            await asyncio.sleep(10.0)


def focused_copy(rrd: Path, out: Path, focus: Focus, step: int) -> None:
    """``rrd`` up to ``step``, with a layout that opens on ``focus``.

    The viewer opens a recording at its last step and its blueprint has no field for the time
    cursor, so the copy leaves out every row after ``step``: the views show that step, as
    they do while a run is at it (the plots end there).
    """
    index = read_index(rrd)
    reader = RrdReader(rrd)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=index.recording_id)
    rec.save(out)
    for store in reader.recordings():
        for chunk in reader.stream(store=store):
            if chunk.is_static or TIMELINE_STEP not in chunk.timeline_names:
                rec.send_chunks(chunk)
                continue
            batch = chunk.to_record_batch()
            keep = pc.less_equal(batch.column(TIMELINE_STEP), step)
            if pc.any(keep).as_py():
                rec.send_chunks(Chunk.from_record_batch(batch.filter(keep)))
    rec.send_blueprint(make_blueprint(index.episodes, index.max_tabs, focus=focus),
                       make_active=True, make_default=True)
    rec.flush()
    rec.disconnect()


def take(rrd: Path, shot: Shot, out_dir: Path, work: Path, size: tuple[int, int],
         timeout_s: float) -> Path:
    """Serve ``rrd`` (with the shot's blueprint), load it in Chromium, save the PNG."""
    source = rrd
    if shot.focus is not None:
        source = work / f"{shot.name}.rrd"
        focused_copy(rrd, source, shot.focus, shot.step)
    web, grpc, devtools = free_port(), free_port(), free_port()
    serve = [*rerun_cli(), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc),
             "--web-viewer-port", str(web), "--memory-limit", "2GB", str(source)]
    profile = Path(tempfile.mkdtemp(prefix="chromium-", dir=work))
    browser = [chromium_binary(), *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
               f"--remote-debugging-port={devtools}", "--remote-debugging-address=127.0.0.1",
               f"--window-size={size[0]},{size[1]}", "about:blank"]
    data = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
    url = f"http://127.0.0.1:{web}/?url={data}" + os.environ.get("SHOT_FRAGMENT", "")
    target = out_dir / f"{shot.name}.png"
    with process(serve, work / f"{shot.name}.rerun.log"), \
            process(browser, work / f"{shot.name}.chromium.log"):
        wait_http(f"http://127.0.0.1:{web}/", 60)
        wait_http(f"http://127.0.0.1:{devtools}/json/version", 60)
        waited = asyncio.run(_capture(devtools, url, size[0], size[1], target, timeout_s,
                                      settle_s=45.0))
    print(f"{target}: step {shot.step}, drawn in {waited:.0f} s", flush=True)
    return target


def plan_shots(rrd: Path) -> list[Shot]:
    """The shots of a recording: opening view, a task at two steps, one execution's detail."""
    index = read_index(rrd)
    executions = [ep for ep in index.episodes if ep.is_execution and not ep.is_plan_review]
    if not executions:
        first = index.episodes[0]
        last = max(first.last_step, 1)
        return [Shot("opening", None, 0), Shot("opening-late", Focus(), last),
                Shot("episode", Focus(episode=first.root), last // 2)]
    task = executions[0].task
    longest = max(ep.last_step for ep in executions if ep.task == task)
    early, late = max(1, longest // 4), longest
    detail = next((ep for ep in executions if ep.task == task and ep.plans), executions[0])
    return [Shot("opening", None, 0),
            Shot("task-early", Focus(task=task), early),
            Shot("task-late", Focus(task=task), late),
            Shot("detail", Focus(episode=detail.root), max(1, detail.last_step // 2))]


def main(argv: list[str] | None = None) -> int:
    """Run the tool."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rrd", type=Path, help="a recording written by `vpa replay`/`vpa demo`")
    parser.add_argument("--out", type=Path, required=True, help="folder for the PNGs")
    parser.add_argument("--size", default="1600x1000", help="window size WxH (default "
                                                            "1600x1000)")
    parser.add_argument("--timeout", type=float, default=240.0,
                        help="seconds to wait for a view to settle (default 240)")
    parser.add_argument("--only", default="", help="only shots whose name contains this")
    parser.add_argument("--colors", type=int, default=0,
                        help="save with a palette of this many colours (smaller files for "
                             "docs; Pillow, a dependency of matplotlib); 0 keeps full colour")
    args = parser.parse_args(argv)
    if not args.rrd.is_file():
        sys.exit(f"screenshot_replay: {args.rrd}: no such file")
    w, _, h = args.size.partition("x")
    size = (int(w), int(h))
    args.out.mkdir(parents=True, exist_ok=True)
    saved = []
    with tempfile.TemporaryDirectory(prefix="vpa-shots-") as tmp:
        for shot in plan_shots(args.rrd):
            if args.only and args.only not in shot.name:
                continue
            png = take(args.rrd, shot, args.out, Path(tmp), size, args.timeout)
            if args.colors:
                from PIL import Image

                with Image.open(png) as image:
                    small = image.convert("RGB").quantize(colors=args.colors,
                                                          method=Image.Quantize.MEDIANCUT)
                small.save(png, optimize=True)
            saved.append(str(png))
    print(json.dumps({"rrd": str(args.rrd), "saved": saved}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
