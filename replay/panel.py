"""The neuron panel: one MuJoCo figure per neuron group of a trial's annotations (control and
task neurons, as the paper's Fig. 4, or control and motor neurons for a T-maze controller),
activity against time, the junctions passed as grey vertical lines. The video draws it under
the maze view (:mod:`replay.video`, painted by :class:`replay.raster.PanelPainter`), the
viewer in its window (:mod:`replay.viewer`)."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from replay.annotate import Annotations

__all__ = ["NeuronPanel", "panel_height", "PANEL_FRACTION"]

PANEL_FRACTION = 0.4  # the neuron panel's height, as a fraction of the maze view's


def panel_height(height: int) -> int:
    """The neuron panel's height (even) under a maze view ``height`` pixels tall."""
    return 2 * max(int(round(height * PANEL_FRACTION / 2)), 40)


_LINE_RGB = {"control": ((0.95, 0.35, 0.25), (0.3, 0.65, 1.0)),
             "task": ((1.0, 0.75, 0.15), (0.75, 0.45, 1.0)),
             "motor": ((0.35, 0.9, 0.45), (0.95, 0.55, 0.85))}
_OTHER_RGB = ((0.95, 0.95, 0.95), (0.6, 0.9, 0.9), (0.9, 0.9, 0.5), (0.9, 0.6, 0.4))


class NeuronPanel:
    """One MuJoCo figure per neuron group of the annotations, activity against time over the
    whole trial (``steps`` control steps), drawn up to a step by :meth:`update`."""

    def __init__(self, annotations: Annotations, steps: int | None = None,
                 max_points: int = mujoco.mjMAXLINEPNT - 1):
        groups = annotations.panel_groups()
        if not groups:
            raise ValueError("the neuron panel needs annotations with neuron activities")
        dt = annotations.control_dt
        steps = max(len(a) for _, a in groups) if steps is None else max(int(steps), 1)
        self.steps = steps
        self.control_dt = dt
        self.figures: list[mujoco.MjvFigure] = []
        self._lines: list[tuple[mujoco.MjvFigure, int, np.ndarray]] = []
        self.activity: dict[tuple[int, int], np.ndarray] = {}  # (id(figure), line) -> (T,)
        junctions = [s for s, k, _ in annotations.events if k == "junction"]
        self._junctions: list[tuple[mujoco.MjvFigure, int, int]] = []
        for name, a in groups:
            fig = mujoco.MjvFigure()
            mujoco.mjv_defaultFigure(fig)
            fig.title = f"{name} neurons"
            fig.xlabel = ""
            fig.flg_extend = 0
            fig.flg_legend = 1
            fig.flg_ticklabel[:] = [1, 1]
            fig.gridsize[:] = [5, 2]
            fig.xformat, fig.yformat = "%.0f s", "%.0f"
            fig.range[0] = [0.0, steps * dt]
            fig.range[1] = [0.0, 1.0]
            fig.linewidth = 2.0
            fig.figurergba[:] = [0.07, 0.07, 0.09, 1.0]
            fig.panergba[:] = [0.12, 0.12, 0.15, 1.0]
            fig.legendrgba[:] = [0.0, 0.0, 0.0, 0.5]
            stride = max(math.ceil(len(a) / min(max_points, mujoco.mjMAXLINEPNT - 1)), 1)
            idx = np.arange(0, len(a), stride)
            colours = _LINE_RGB.get(name, _OTHER_RGB)
            k = min(a.shape[1], mujoco.mjMAXLINE - len(junctions))
            for j in range(k):
                fig.linedata[j, 0:2 * len(idx):2] = idx * dt
                fig.linedata[j, 1:2 * len(idx):2] = a[idx, j]
                fig.linergb[j] = colours[j % len(colours)]
                fig.linename[j] = f"{name[0]}{j + 1}"
                fig.linepnt[j] = 0
                self._lines.append((fig, j, idx))
                self.activity[(id(fig), j)] = a[:, j]
            for i, s in enumerate(junctions[:mujoco.mjMAXLINE - k]):
                line = k + i
                fig.linedata[line, :4] = [s * dt, 0.0, s * dt, 1.0]
                fig.linergb[line] = (0.55, 0.55, 0.55)
                fig.linename[line] = ""
                fig.linepnt[line] = 0
                self._junctions.append((fig, line, s))
            self.figures.append(fig)
        self.update(0)

    def update(self, step: int) -> None:
        for fig, j, idx in self._lines:
            fig.linepnt[j] = int(np.searchsorted(idx, step, side="right"))
        for fig, line, s in self._junctions:
            fig.linepnt[line] = 2 if s <= step else 0

    def rects(self, left: int, bottom: int, width: int, height: int) -> list[mujoco.MjrRect]:
        """The figures' viewports side by side in the given rectangle (GL coordinates)."""
        n = len(self.figures)
        xs = [left + (width * i) // n for i in range(n + 1)]
        return [mujoco.MjrRect(xs[i], bottom, xs[i + 1] - xs[i], height) for i in range(n)]
