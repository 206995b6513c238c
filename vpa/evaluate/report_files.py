"""A report's files: ``report.json`` and ``report.md`` (:mod:`vpa.evaluate.report`) and the
figure ``report.png`` (:mod:`vpa.evaluate.figure`), each written under a temporary name and
renamed.

    paths = write_report(build_report("runs/bw"), "runs/bw")
"""

from __future__ import annotations

import os
from pathlib import Path

from vpa.evaluate.report import REPORT_JSON, REPORT_MD, REPORT_PNG, Report


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(report: Report, out: str | Path | None = None, *, figure: bool = True,
                 strip: int = 3) -> dict[str, Path]:
    """Write ``report.json``, ``report.md`` and (with ``figure``) ``report.png``.

    Args:
        report: the report.
        out: the folder (default: the run folder).
        figure: draw the PNG (matplotlib).
        strip: executions shown as plan-vs-execution strips in the figure.

    Returns:
        The paths written, by kind (``json``, ``markdown``, ``figure``).
    """
    folder = Path(out) if out is not None else report.run
    folder.mkdir(parents=True, exist_ok=True)
    paths = {"json": folder / REPORT_JSON, "markdown": folder / REPORT_MD}
    _write_text(paths["json"], report.to_json())
    _write_text(paths["markdown"], report.markdown())
    if figure and report.outcomes:
        from vpa.evaluate.figure import draw_figure  # matplotlib: only when drawing

        paths["figure"] = draw_figure(report, folder / REPORT_PNG, strip=strip)
    return paths
