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


# Loss-curve panels, drawn with OpenCV: milliseconds per picture where matplotlib took
# seconds (a debug run was mostly plotting), so the PNG can be redrawn after every epoch.
PANEL_W, PANEL_H, MARGIN = 300, 170, 34
SPLIT_COLOURS = {"train": (31, 119, 180), "val": (255, 127, 14)}  # RGB
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img: np.ndarray, text: str, xy: tuple[int, int], scale: float = 0.38,
          colour: tuple[int, int, int] = (40, 40, 40)) -> None:
    cv2.putText(img, text, xy, FONT, scale, colour, 1, cv2.LINE_AA)


def _panel(name: str, series: dict[str, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """One metric: a box, its lines per split, value range on the left, epochs below."""
    img = np.full((PANEL_H, PANEL_W, 3), 255, np.uint8)
    x0, x1, y0, y1 = MARGIN + 16, PANEL_W - 8, 20, PANEL_H - 22  # plot area
    cv2.rectangle(img, (x0, y0), (x1, y1), (160, 160, 160), 1)
    _text(img, name, (x0, 14), 0.42)
    xs = np.concatenate([x for x, _ in series.values()])
    ys = np.concatenate([y for _, y in series.values()])
    finite = ys[np.isfinite(ys)]
    if not finite.size:
        return img
    lo, hi = float(finite.min()), float(finite.max())
    pad = (hi - lo) * 0.05 or max(abs(hi) * 0.05, 1e-12)
    lo, hi = lo - pad, hi + pad
    e0, e1 = float(xs.min()), float(xs.max())
    for split, (x, y) in series.items():
        ok = np.isfinite(y)
        u = x0 + (x[ok] - e0) / ((e1 - e0) or 1.0) * (x1 - x0)
        v = y1 - (y[ok] - lo) / (hi - lo) * (y1 - y0)
        pts = np.stack([u, v], axis=1).round().astype(np.int32)
        colour = SPLIT_COLOURS.get(split, (0, 0, 0))
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, colour, 1, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, (int(p[0]), int(p[1])), 2, colour, -1, cv2.LINE_AA)
    _text(img, f"{hi:.4g}", (2, y0 + 8), 0.32)
    _text(img, f"{lo:.4g}", (2, y1), 0.32)
    _text(img, f"{e0:.0f}", (x0 - 3, PANEL_H - 8), 0.32)
    _text(img, f"epoch {e1:.0f}", (x1 - 52, PANEL_H - 8), 0.32)
    return img


def plot_losses(cols: dict[str, list], path: Path, title: str) -> None:
    """One panel per metric name, train and val lines against epoch (1-based)."""
    names = sorted(set(cols["name"]))
    if not names:
        return
    epoch = np.asarray(cols["epoch"], float) + 1
    value = np.asarray(cols["value"], float)
    split = np.asarray(cols["split"])
    name = np.asarray(cols["name"])
    panels = []
    for n in names:
        series = {}
        for sp in SPLIT_COLOURS:
            m = (name == n) & (split == sp)
            if m.any():
                order = np.argsort(epoch[m], kind="stable")
                series[sp] = (epoch[m][order], value[m][order])
        panels.append(_panel(n, series))
    ncol = min(4, len(panels))
    nrow = -(-len(panels) // ncol)
    blank = np.full_like(panels[0], 255)
    panels += [blank] * (nrow * ncol - len(panels))
    body = np.concatenate([np.concatenate(panels[r * ncol:(r + 1) * ncol], axis=1)
                           for r in range(nrow)], axis=0)
    head = np.full((26, body.shape[1], 3), 255, np.uint8)
    _text(head, title, (8, 18), 0.5)
    x = body.shape[1] - 120
    for sp, colour in SPLIT_COLOURS.items():
        cv2.line(head, (x, 13), (x + 16, 13), colour, 2)
        _text(head, sp, (x + 20, 18), 0.42)
        x += 60
    picture = np.concatenate([head, body], axis=0)  # (H, W, 3) RGB
    tmp = path.with_name(path.stem + ".tmp.png")
    cv2.imwrite(str(tmp), picture[:, :, ::-1])
    os.replace(tmp, path)
