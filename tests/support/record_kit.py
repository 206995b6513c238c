"""Helpers shared by the recorder tests (tiny spec texts, episode contents, running vpa)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from vpa.log.reader import EpisodeReader

STREAM_OF = {"random-poke": "labelled", "human": "observation"}


def tiny_spec_text(domain: str = "block-wall", policy: str = "random-poke", episodes: int = 3,
                   steps: int = 4, seed: int = 0, flush_every: int = 2,
                   params: str = "") -> str:
    """A recorder spec small enough to record in milliseconds (rope: ~0.1 s per step)."""
    return (f'description = "tiny test spec"\n'
            f'[source]\ndomain = "{domain}"\nimage_size = 64\n'
            f'[source.params]\n{params}\n'
            f'[policy]\nname = "{policy}"\n'
            f'[record]\nstream = "{STREAM_OF[policy]}"\nepisodes = {episodes}\n'
            f'steps_per_episode = {steps}\nseed = {seed}\nflush_every = {flush_every}\n')


def content(path: Path) -> tuple[bytes, ...]:
    """What the seed determines in an episode: frames, actions, states, context, seed, params."""
    ep = EpisodeReader(path)
    context = ep.context()
    return (ep.frames()[1].tobytes(), ep.actions()[1].tobytes(), ep.states()[1].tobytes(),
            context.tobytes() if context is not None else b"",
            str(ep.facts.seed).encode(), repr(ep.facts.env_params).encode())


def run_vpa(*args: str | Path, cwd: Path | None = None, timeout: float = 60
            ) -> subprocess.CompletedProcess[str]:
    """Run ``python -m vpa ARGS``, capturing its output."""
    return subprocess.run([sys.executable, "-m", "vpa", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=timeout)


def our_stderr(stderr: str) -> str:
    """stderr without the banner pybullet's C extension prints on import."""
    return "".join(line for line in stderr.splitlines(keepends=True)
                   if not line.startswith("pybullet build time:"))
