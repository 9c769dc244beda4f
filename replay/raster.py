"""Painting into a rendered frame with numpy, where a draw call a segment would cost more than
the rest of the frame under llvmpipe: the top camera's trail (:class:`RasterTrail`) and the
neuron panel's traces (:class:`PanelPainter`). Buffers are as ``mujoco.mjr_readPixels`` gives
them: GL rows, bottom up."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from replay.panel import NeuronPanel
from replay.scene import TRAIL_Z_M, TopView

__all__ = ["RasterTrail", "PanelPainter", "stamp", "pen"]


def stamp(points: np.ndarray, disc: np.ndarray, step_px: float) -> np.ndarray:
    """Integer pixels (n, 2) covered by a polyline through ``points`` (k, 2) drawn with the
    pen ``disc`` (offsets (m, 2)), pen positions at most ``step_px`` apart."""
    if len(points) == 1:
        centres = points
    else:
        seg = np.diff(points, axis=0)
        counts = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step_px), 1).astype(int)
        frac = np.concatenate([np.arange(1, c + 1) / c for c in counts])
        start = np.repeat(points[:-1], counts, axis=0)
        centres = start + np.repeat(seg, counts, axis=0) * frac[:, None]
    return (np.floor(centres)[:, None, :].astype(np.int64) + disc[None]).reshape(-1, 2)


def pen(radius: float) -> np.ndarray:
    """The pixel offsets (m, 2) of a round pen of ``radius`` pixels (at least one pixel)."""
    r = max(float(radius), 0.5)
    span = int(math.ceil(r))
    dy, dx = np.mgrid[-span:span + 1, -span:span + 1]
    keep = dx.astype(float) ** 2 + dy.astype(float) ** 2 <= r * r + 0.25
    return np.stack([dx[keep], dy[keep]], axis=1)


class RasterTrail:
    """The robot's path painted into the rendered image (the top camera: fixed, so a world
    point is always the same pixel): a mask of the pixels the path covers, grown as points
    come, and painted over the floor and the flat geoms (goal markers) wherever the frame
    shows them as the empty scene does, i.e. under the robot, its rays, the overlay and the
    walls. One mask update and one indexed write a frame, against a draw call per segment
    (about 8 us each under llvmpipe: 700 segments cost more than the rest of the frame)."""

    def __init__(self, view: TopView, width: int, height: int, row0: int, width_px: float,
                 background: np.ndarray, paintable: np.ndarray, rgb, z: float = TRAIL_Z_M):
        self.view, self.width, self.height, self.row0 = view, int(width), int(height), int(row0)
        self.z = float(z)
        self._pen = pen(float(width_px) / 2)
        self._step_px = max(float(width_px) / 2, 0.5)
        self._bg = background.reshape(-1, 3)  # the empty scene, GL rows (bottom up)
        self._paintable = paintable.reshape(-1)
        self.rgb = np.asarray(rgb, dtype=np.uint8)
        self.reset()

    def reset(self) -> None:
        self._mask = np.zeros(self._paintable.shape, dtype=bool)
        self._idx = np.zeros(0, dtype=np.int64)
        self._last: np.ndarray | None = None
        self.points = 0

    def add(self, x: float, y: float) -> None:
        (u, v), = self.view.project([[x, y, self.z]], self.width, self.height)
        p = np.array([u, v])
        if self._last is not None and np.array_equal(p, self._last):
            return
        pts = p[None] if self._last is None else np.stack([self._last, p])
        self._last = p
        self.points += 1
        pix = stamp(pts, self._pen, self._step_px)
        ok = (pix[:, 0] >= 0) & (pix[:, 0] < self.width) & (pix[:, 1] >= 0) \
            & (pix[:, 1] < self.height)
        pix = pix[ok]
        flat = (self.row0 + self.height - 1 - pix[:, 1]) * self.width + pix[:, 0]
        flat = np.unique(flat)
        flat = flat[~self._mask[flat] & self._paintable[flat]]
        if len(flat):
            self._mask[flat] = True
            self._idx = np.concatenate([self._idx, flat])

    def paint(self, buf: np.ndarray) -> None:
        """Paint the trail into ``buf`` (the frame as read back: GL rows, bottom up)."""
        if not len(self._idx):
            return
        flat = buf.reshape(-1, 3)
        idx = self._idx
        same = (flat[idx] == self._bg[idx]).all(axis=1)
        flat[idx[same]] = self.rgb


class PanelPainter:
    """The neuron panel of a video, drawn by MuJoCo once (axes, grid, titles, legends, no
    traces) and then traced into the frame buffer with numpy a step at a time, the traces
    under the legends: the figures cost a quarter of a frame each when MuJoCo draws them."""

    def __init__(self, panel: NeuronPanel, rects, con, buf: np.ndarray, width: int,
                 height: int):
        self.panel, self.width, self.height = panel, int(width), int(height)
        full = mujoco.MjrRect(0, 0, self.width, self.height)
        saved = [(fig, j, int(fig.linepnt[j])) for fig in panel.figures
                 for j in range(mujoco.mjMAXLINE)]
        for fig, j, _ in saved:
            fig.linepnt[j] = 0
        bg = np.empty((self.height, self.width, 3), np.uint8)
        nolegend = np.empty_like(bg)
        try:
            for rect, fig in zip(rects, panel.figures):
                mujoco.mjr_figure(rect, fig, con)
            mujoco.mjr_readPixels(bg, None, full, con)
            for fig in panel.figures:
                fig.flg_legend = 0
            for rect, fig in zip(rects, panel.figures):
                mujoco.mjr_figure(rect, fig, con)
            mujoco.mjr_readPixels(nolegend, None, full, con)
        finally:
            for fig in panel.figures:
                fig.flg_legend = 1
            for fig, j, n in saved:
                fig.linepnt[j] = n
        self.background = bg  # GL rows, bottom up
        paintable = np.zeros((self.height, self.width), bool)
        self._areas = {}
        for fig in panel.figures:
            x0, x1 = (int(v) for v in fig.xaxispixel)
            y0, y1 = (int(v) for v in fig.yaxispixel)
            paintable[y0:y1 + 1, x0:x1 + 1] = True
            self._areas[id(fig)] = (x0, x1, y0, y1)
        paintable &= (bg == nolegend).all(axis=2)
        self._paintable = paintable.reshape(-1)
        self._pen = pen(max(float(panel.figures[0].linewidth) / 2, 0.75))
        self._lines = []  # (pixels (T, 2) of every step, rgb)
        for fig, j, idx in panel._lines:
            a = panel.activity[(id(fig), j)]
            self._lines.append((self._to_px(fig, np.arange(len(a)) * panel.control_dt, a),
                                np.round(np.asarray(fig.linergb[j]) * 255).astype(np.uint8)))
        self._junctions = []
        for fig, line, s in panel._junctions:
            x0, x1, y0, y1 = self._areas[id(fig)]
            (x, _), = self._to_px(fig, np.array([s * panel.control_dt]), np.array([0.0]))
            ys = np.arange(y0, y1 + 1)
            pix = np.stack([np.full(len(ys), int(np.floor(x))), ys], axis=1)
            self._junctions.append((s, pix, np.round(np.asarray(fig.linergb[line])
                                                     * 255).astype(np.uint8)))
        self.reset(buf)

    def _to_px(self, fig, t: np.ndarray, a: np.ndarray) -> np.ndarray:
        x0, x1, y0, y1 = self._areas[id(fig)]
        (tx0, tx1), (ay0, ay1) = fig.range
        u = x0 + (t - tx0) / (tx1 - tx0) * (x1 - x0)
        v = y0 + (np.clip(a, ay0, ay1) - ay0) / (ay1 - ay0) * (y1 - y0)
        return np.stack([u, v], axis=1) + 0.5

    def reset(self, buf: np.ndarray) -> None:
        buf[:self.height] = self.background
        self.step = -1

    def _paint(self, flat: np.ndarray, pix: np.ndarray, rgb) -> None:
        ok = (pix[:, 0] >= 0) & (pix[:, 0] < self.width) & (pix[:, 1] >= 0) \
            & (pix[:, 1] < self.height)
        idx = pix[ok, 1] * self.width + pix[ok, 0]
        flat[idx[self._paintable[idx]]] = rgb

    def paint(self, buf: np.ndarray, step: int) -> None:
        """Bring the traces in ``buf`` (GL rows: the panel at the bottom) to ``step``."""
        if step < self.step:
            self.reset(buf)
        if step == self.step:
            return
        flat = buf[:self.height].reshape(-1, 3)
        first = max(self.step, 0)
        for pixels, rgb in self._lines:
            last = min(step, len(pixels) - 1)
            if last >= first:
                self._paint(flat, stamp(pixels[first:last + 1], self._pen, 0.7), rgb)
        for s, pix, rgb in self._junctions:
            if self.step < s <= step:
                self._paint(flat, pix, rgb)
        self.step = step
