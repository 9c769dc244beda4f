"""The figure of ``khepera analyze boundary-dimension`` (:mod:`evolve.boundary`): the sequence
map over gamma_task(0) at each resolution with its boundaries drawn, the log-log box-counting
fit beside the smooth and shuffled baselines, and the zoomed maps."""
from __future__ import annotations

from pathlib import Path

from replay.plots import save_figure, sequence_colour, sequence_fraction  # sets Agg first

import numpy as np  # noqa: E402
from matplotlib import pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.gridspec import GridSpec  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

_OTHER = plt.get_cmap("tab10")


def _is_sequence(label: str) -> bool:
    return bool(label) and set(label) <= {"L", "R"}


def label_colours(labels) -> dict:
    """A colour per label: turn sequences, "C" and "-" as in every figure
    (:func:`replay.plots.sequence_colour`); other labels (synthetic maps) from tab10."""
    present = sorted(set(np.asarray(labels).ravel()), key=_order)
    others = [s for s in present if not _is_sequence(s) and s not in ("C", "-", "")]
    out = {s: sequence_colour(s) for s in present if s not in others}
    out.update({s: _OTHER(k % 10) for k, s in enumerate(others)})
    return out


def _order(label: str) -> tuple:
    if _is_sequence(label):
        return (0, -len(label), sequence_fraction(label))
    return (2, 0, 0.0) if label in ("C", "-", "") else (1, 0, label)


def _edges(values: np.ndarray) -> np.ndarray:
    step = values[1] - values[0] if len(values) > 1 else 1.0
    return np.concatenate([values - step / 2, [values[-1] + step / 2]])


def draw_map(ax, labels, values0, values1, colours: dict, lw: float | None = None) -> None:
    """A label map (x: gamma_task1(0) = values1, y: gamma_task0(0) = values0) with a line
    between every two neighbouring cells whose labels differ."""
    lab = np.asarray(labels)
    v0, v1 = np.asarray(values0, float), np.asarray(values1, float)
    e0, e1 = _edges(v0), _edges(v1)
    uniq, inverse = np.unique(lab, return_inverse=True)
    img = np.array([colours[u] for u in uniq], dtype=float)[inverse.ravel()].reshape(
        *lab.shape, 4)
    ax.imshow(img, origin="lower", extent=(e1[0], e1[-1], e0[0], e0[-1]),
              interpolation="nearest", aspect="auto")
    i, j = np.nonzero(lab[:-1, :] != lab[1:, :])  # between rows i and i + 1
    rows = np.stack([np.stack([e1[j], e0[i + 1]], 1), np.stack([e1[j + 1], e0[i + 1]], 1)], 1)
    i, j = np.nonzero(lab[:, :-1] != lab[:, 1:])  # between columns j and j + 1
    cols = np.stack([np.stack([e1[j + 1], e0[i]], 1), np.stack([e1[j + 1], e0[i + 1]], 1)], 1)
    segs = np.concatenate([rows, cols])
    if len(segs):
        n = max(lab.shape)
        ax.add_collection(LineCollection(segs, colors="k",
                                         linewidths=lw or max(0.25, min(1.2, 25 / n))))
    ax.set_xlim(e1[0], e1[-1])
    ax.set_ylim(e0[0], e0[-1])
    ax.set_aspect("equal")


def _window(ax, zoom: dict) -> None:
    (a0, b0), (a1, b1) = zoom["range0"], zoom["range1"]
    ax.add_patch(Rectangle((a1, a0), b1 - a1, b0 - a0, fill=False, ec="white", lw=2.2,
                           zorder=5))
    ax.add_patch(Rectangle((a1, a0), b1 - a1, b0 - a0, fill=False, ec="black", lw=1.0,
                           ls="--", zorder=6))


def _d(fit: dict) -> str:
    if fit["dimension"] is None:
        return "n/a"
    if fit["ci95"] is None:
        return f"{fit['dimension']:.2f}"
    lo, hi = fit["ci95"]
    return f"{fit['dimension']:.2f} [{lo:.2f}, {hi:.2f}]"


_SERIES = (  # (key path, label, colour, marker, marker size): the run last, on top
    (("baselines", "shuffled", "dimension"), "shuffled labels, boxes", "0.45", "o", 5),
    (("baselines", "shuffled", "dimension_grids"), "shuffled labels, across grids", "0.45",
     "s", 5),
    (("baselines", "smooth", "dimension"), "smooth (straight edges), boxes", "C0", "o", 5),
    (("baselines", "smooth", "dimension_grids"), "smooth, across grids", "C0", "s", 5),
    (("dimension",), "this map: boxes in the finest map", "C3", "o", 6.5),
    (("dimension_grids",), "this map: across grids", "C3", "s", 6.5),
)


def draw_fit(ax, result: dict) -> None:
    """log N(eps) against log(1/eps) for the run and the baselines, each with its fitted
    line and its dimension (95 % fit interval) in the legend."""
    for path, name, colour, marker, size in _SERIES:
        fit = result
        for key in path:
            fit = fit[key]
        eps, counts = np.asarray(fit["eps"]), np.asarray(fit["counts"], float)
        keep = counts > 0
        if not keep.any():
            continue
        x, y = np.log10(1 / eps[keep]), np.log10(counts[keep])
        hollow = marker == "s"
        ax.plot(x, y, marker, color=colour, mfc="white" if hollow else colour, ms=size,
                mew=1.4 if hollow else 1.0, label=f"{name}: D = {_d(fit)}")
        if fit["dimension"] is not None:
            xs = np.array([x.min(), x.max()])
            ax.plot(xs, (fit["intercept"] + fit["dimension"] * xs * np.log(10)) / np.log(10),
                    color=colour, lw=1.0, ls="--" if hollow else "-")
    ax.set_xlabel("log10 (1 / box side in γ units)")
    ax.set_ylabel("log10 N (boxes the map changes across)")
    ax.grid(alpha=0.3)
    handles, names = ax.get_legend_handles_labels()
    order = sorted(range(len(names)), key=lambda k: (not names[k].startswith("this"),
                                                     not names[k].startswith("smooth"), k))
    ax.legend([handles[k] for k in order], [names[k] for k in order], fontsize=6.5,
              loc="upper left", framealpha=0.85)
    n = result["grids"][-1]
    lines = [f"box sides {result['dimension'].get('box_sizes')} cells of the {n}x{n} map; "
             f"across grids: {', '.join(map(str, result['grids']))}"]
    if not any(result["dimension"]["counts"]):
        lines.insert(0, "this map has no boundary: a single label everywhere")
    if result.get("by_turns"):
        lines.append("first t turns only: " + ", ".join(
            f"t={t}: {_d(v['dimension'])}" for t, v in result["by_turns"].items()))
    ax.text(0.5, -0.2, "\n".join(lines), transform=ax.transAxes, ha="center", va="top",
            fontsize=6.5)
    ax.set_title("box-counting dimension of the boundaries", fontsize=9)


def plot_boundary_dimension(result: dict, path: str | Path, title: str | None = None) -> Path:
    """Top row: the map at each grid size (the last with the first zoom's window); bottom row:
    the log-log fit with the baselines, then each zoom (with the next one's window)."""
    maps, zooms = result["maps"], result.get("zooms") or []
    every = [m["labels"] for m in maps] + [z["labels"] for z in zooms]
    colours = label_colours(np.concatenate([np.asarray(x).ravel() for x in every]))
    ncol = max(len(maps), 2 + len(zooms), 3)
    fig = plt.figure(figsize=(3.3 * ncol, 7.4))
    gs = GridSpec(2, ncol, figure=fig, hspace=0.32, wspace=0.28)
    for k, m in enumerate(maps):
        ax = fig.add_subplot(gs[0, k])
        draw_map(ax, m["labels"], m["values"], m["values"], colours)
        ax.set_title(f"{m['grid']}x{m['grid']}: {m['boundary_cells']} boundary cells",
                     fontsize=8.5)
        if k == len(maps) - 1 and zooms:
            _window(ax, zooms[0])
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.set_ylabel("γ_task0(0)", fontsize=8)
        ax.set_xlabel("γ_task1(0)", fontsize=8)
    draw_fit(fig.add_subplot(gs[1, 0:2]), result)
    for k, z in enumerate(zooms):
        ax = fig.add_subplot(gs[1, 2 + k])
        draw_map(ax, z["labels"], z["values0"], z["values1"], colours)
        if k + 1 < len(zooms):
            _window(ax, zooms[k + 1])
        ax.plot(z["point"][1], z["point"][0], "x", color="white", ms=7, mew=2.5)
        ax.plot(z["point"][1], z["point"][0], "x", color="black", ms=6, mew=1.2)
        where = "" if z.get("on_boundary", True) else " (no boundary: the middle)"
        ax.set_title(f"zoom {k + 1}: x{z['magnification']:g}{where}, D = "
                     f"{_d(z['dimension'])}\n{len(z['counts'])} labels, "
                     f"{z['boundary_cells']} boundary cells", fontsize=8)
        ax.tick_params(labelsize=6.5)
        ax.set_xlabel("γ_task1(0)", fontsize=8)
        ax.set_ylabel("γ_task0(0)", fontsize=8)
    names = {"C": "C: collision, no goal", "-": "-: no turn, no goal"}
    handles = [Patch(facecolor=c, edgecolor="0.3", label=names.get(s, s))
               for s, c in colours.items()]
    # hung from its top edge, so that a third row of labels grows down, off the fit's notes
    fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 12), fontsize=7,
               frameon=False, bbox_to_anchor=(0.5, 0.006))
    noise = result.get("noise")
    fig.suptitle(title or "Turn sequence over γ_task(0) at increasing resolution: is the "
                 "boundary fractal?" + ("" if noise is None else
                                        " (the run's noise)" if noise else " (noise off)"),
                 fontsize=10)
    return save_figure(fig, path)
