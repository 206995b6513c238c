"""Run artifacts people look at: metrics as Parquet, the loss-curve PNG, sample grids."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq


class MetricsLog:
    """Long-format metrics (epoch, step, split, name, value), appended and kept on resume."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[tuple[int, int, str, str, float]] = []
        if path.is_file():
            t = pq.read_table(path).to_pylist()
            self.rows = [(r["epoch"], r["step"], r["split"], r["name"], r["value"]) for r in t]

    def add(self, epoch: int, step: int, split: str, name: str, value: float) -> None:
        """Record one value (a re-run epoch replaces its earlier rows on flush)."""
        self.rows.append((epoch, step, split, name, float(value)))

    def frame(self) -> dict[str, list]:
        """Columns (later rows for the same epoch/split/name win)."""
        latest: dict[tuple[int, str, str], tuple[int, int, str, str, float]] = {}
        for r in self.rows:
            latest[(r[0], r[2], r[3])] = r
        rows = sorted(latest.values())
        return {"epoch": [r[0] for r in rows], "step": [r[1] for r in rows],
                "split": [r[2] for r in rows], "name": [r[3] for r in rows],
                "value": [r[4] for r in rows]}

    def flush(self) -> None:
        """Write atomically."""
        cols = self.frame()
        table = pa.table({"epoch": pa.array(cols["epoch"], pa.int32()),
                          "step": pa.array(cols["step"], pa.int64()),
                          "split": pa.array(cols["split"], pa.string()),
                          "name": pa.array(cols["name"], pa.string()),
                          "value": pa.array(cols["value"], pa.float64())})
        tmp = self.path.with_name(self.path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)


def save_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB uint8 image as PNG (scaled up 3× so 64-px frames can be seen)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    big = cv2.resize(rgb, (rgb.shape[1] * 3, rgb.shape[0] * 3), interpolation=cv2.INTER_NEAREST)
    tmp = path.with_name(path.stem + ".tmp.png")
    cv2.imwrite(str(tmp), big[:, :, ::-1])
    os.replace(tmp, path)


def plot_losses(cols: dict[str, list], path: Path, title: str) -> None:
    """One panel per metric name, train and val lines against epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted(set(cols["name"]))
    if not names:
        return
    ncol = min(4, len(names))
    nrow = (len(names) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.4 * nrow), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for split in ("train", "val"):
            xs = [e for e, s, n in zip(cols["epoch"], cols["split"], cols["name"], strict=True)
                  if s == split and n == name]
            ys = [v for v, s, n in zip(cols["value"], cols["split"], cols["name"], strict=True)
                  if s == split and n == name]
            if xs:
                ax.plot(np.asarray(xs) + 1, ys, marker=".", label=split)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    os.replace(tmp, path)
