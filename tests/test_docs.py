"""The documentation: a short README, links that resolve in a clone, no development history.

The README is for users (at most 200 lines); results, findings and design live in ``docs/``.
Every relative link of README.md and docs/*.md must name a file or folder of the repository
(nothing outside it, so a clone has them all). No tracked text file speaks of how the project
was developed (which numbered sitting measured what, which numbered issue asked for it): a
comment gives its reason, and a measurement goes to docs/findings.md with the command that
makes it.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 200

# [text](target) and [text]: target; images too. Code spans are removed first.
_INLINE_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.MULTILINE)
_CODE_BLOCK = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_EXTERNAL = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|//)", re.IGNORECASE)  # http:, mailto:, ...

# Development history, not the project: the word session, issue or ticket followed by a
# number (examples below, in test_history_pattern_flags_history), or a session's notes. A
# recording session, pytest's session-scoped fixtures or a ``record/session`` path carry no
# number and are not matched.
HISTORY = re.compile(
    r"\b(?:sessions?[ -]+\d|issues?[ -]+#?\d|tickets?[ -]+#?\d|session[ -]notes?\b)",
    re.IGNORECASE,
)


def markdown_files() -> list[Path]:
    """README.md and every Markdown file under docs/."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]


def relative_links(text: str) -> list[str]:
    """The link targets of a Markdown text that are not URLs or in-page anchors."""
    text = _CODE_SPAN.sub("", _CODE_BLOCK.sub("", text))
    targets = _INLINE_LINK.findall(text) + _REF_LINK.findall(text)
    return [t for t in targets if not _EXTERNAL.match(t) and not t.startswith("#")]


def tracked_text_files() -> list[Path]:
    """Every file git tracks (or would add) that reads as UTF-8 text."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT, capture_output=True, check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: git ls-files lists nothing")
    files = []
    for name in out.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue  # binary
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        files.append(path)
    return files


def history_mentions(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line that names development history."""
    return [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1)
            if HISTORY.search(line)]


def test_readme_is_short() -> None:
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines, at most {README_MAX_LINES}: move detail to docs/")


def test_readme_starts_with_the_two_commands() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    first_block = _CODE_BLOCK.search(text)
    assert first_block is not None, "README.md has no command block"
    commands = [line.split("#")[0].strip() for line in first_block.group(0).splitlines()[1:-1]]
    assert commands == ["make demo", "make test"]


@pytest.mark.parametrize("doc", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve_inside_the_repository(doc: Path) -> None:
    assert doc.is_file(), f"{doc.relative_to(ROOT)} is missing"
    broken = []
    for target in relative_links(doc.read_text(encoding="utf-8")):
        path = target.split("#", 1)[0]
        if not path:
            continue
        resolved = (doc.parent / path).resolve()
        if not resolved.is_relative_to(ROOT) or not resolved.exists():
            broken.append(target)
    assert not broken, f"{doc.relative_to(ROOT)}: links outside the repository or to nothing: " \
        f"{broken}"


def test_no_tracked_file_speaks_of_development_history() -> None:
    found = [f"{path.relative_to(ROOT)}:{n}: {line[:100]}"
             for path in tracked_text_files()
             for n, line in history_mentions(path.read_text(encoding="utf-8"))]
    assert not found, ("development history in tracked files (give the reason instead; "
                       "measurements go to docs/findings.md):\n" + "\n".join(found))


# Written with {} placeholders so that this file does not match its own scan.
@pytest.mark.parametrize("line", [
    f"Measured in session {6}: 94%",
    f"rows before sessions {4}-6 were planned without it",
    f"the session-{6} tracker",
    f"still short of issue {6}'s 5x",
    f"(See tools/bench_train.py and issue #{5}.)",
    "tools-free probe, Session{}note".format(" "),
])
def test_history_pattern_flags_history(line: str) -> None:
    assert history_mentions(line) == [(1, line)]


@pytest.mark.parametrize("line", [
    "a recording session of the rope",
    '@pytest.fixture(scope="session")',
    "trained once per test session",
    "from vpa.record.session import run",
    "issues one error line",
    "6 of 20 tasks",
])
def test_history_pattern_leaves_the_project_alone(line: str) -> None:
    assert history_mentions(line) == []


def test_link_finder_skips_urls_anchors_and_code() -> None:
    text = ("[a](docs/design.md) [b](https://example.org) [c](#install) "
            "`[d](nowhere.md)`\n```\n[e](nowhere.md)\n```\n[f]: datasets/README.md\n"
            "![g](docs/x.png#frag)")
    assert sorted(relative_links(text)) == ["datasets/README.md", "docs/design.md",
                                             "docs/x.png#frag"]
