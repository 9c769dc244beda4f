"""Is the map from gamma_task(0) to turn sequences fractal? (issue 17; the paper, section 4.2:
"it would be interesting to see if fractal structure could be found in controllers branching
out to larger numbers of goals").

The measure is the box-counting dimension of the *boundary set* of a sequence map: the cells
whose label differs from that of their neighbour above (i + 1) or to the right (j + 1). One
side of each differing pair is marked, so a straight boundary is one cell thick. Every label
counts: a turn sequence of any depth, "C" (a collision without a goal) or "-" (no turn).

Two estimates, each a least-squares fit of log N(eps) against log(1/eps), eps in units of
gamma_task(0):

* **box** (:func:`box_dimension`, the headline number) — within one map: for a box side of
  s cells, N(s) is the number of s x s boxes across which the map changes, counted from one
  sample per box and averaged over the s^2 placements of the box grid (:func:`box_counts`:
  the cells whose label differs from the cell s above or s to the right, / s^2); eps = s
  times the cell spacing; s = 1, 2, 4, ... up to an eighth of the map's side (a quarter in
  maps too small for three sizes; :func:`box_sizes`). This is D = 2 - alpha, alpha the
  uncertainty exponent of McDonald, Grebogi, Ott & Yorke (1985, Physica D 17:125) for basin
  boundaries: the fraction of cells whose label changes within eps scales as eps^alpha.
  It gives 1.00 for straight edges at any angle and for a circle, 1.26 for a rasterised Koch
  snowflake, 1.51-1.52 for the quadratic Koch island (1.5) and 2.01 for random labels (see
  tests/test_boundary.py); counting the boxes that cover the boundary cells instead gives
  0.76-1.0 for straight edges, by their angle to the grid.
* **grids** (:func:`grid_dimension`) — across maps swept at different resolutions over the
  same range: N the boundary cells of each map, eps its cell spacing (range / (n - 1)).

The interval is the fit's: slope +- t(0.975, k - 2) x its standard error (k points), a 95 %
interval for the slope of a straight line through the points. It measures how far the points
are from a power law, not how the map would change with other noise; box counts at nested
scales are not independent, so read it beside the baselines, not as a sampling error.

Baselines, the same measure on maps of known kind at the same cells: a smooth map (the same
number of labels in straight-edged sectors around a point: dimension 1) and the run's own
labels shuffled over the grid (no spatial order: dimension 2 when few cells share a
neighbour's label).

The sweeps (:func:`boundary_dimension`) run the controller in the run's own maze over a grid
of gamma_task(0) per grid size (as Figure 5, :func:`evolve.analysis.task_phase`), then zoom:
each zoom sweeps a window ``ZOOM_FACTOR`` times narrower than the last map, at the finest
grid's cell count, around the last map's boundary cell where most labels meet, and measures
the dimension inside it. A fractal boundary keeps its dimension (and its labels) under the
zoom; a smooth one tends to a single straight line, dimension 1.

:func:`koch_snowflake` and :func:`minkowski_island` (with :func:`polygon_labels`) make label
maps with boundaries of known dimension, log 4 / log 3 and 3 / 2, to test the estimator.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from khepera_mj.controller import Controller, load_controller
from khepera_mj.files import atomic_write_text
from evolve.analysis import COLLISION, label_counts, refuse_existing, sequence_grid
from evolve.config import Config
from evolve.run import RunError, load_run

DEFAULT_GRIDS = (21, 41, 81, 161)
ZOOM_FACTOR = 4  # each zoom's window is this many times narrower than the map it zooms into
KOCH_DIMENSION = math.log(4) / math.log(3)  # 1.2619
MINKOWSKI_DIMENSION = 1.5  # log 8 / log 4
METHOD_BOX = ("box counting within one map: N(s) = cells whose label differs from the cell s "
              "above or s to the right, / s^2 (boxes of s x s cells the map changes across, "
              "one sample per box, mean over box placements), s = 1, 2, 4, ... <= side / 8 "
              "(side / 4 in small maps); least-squares slope of log N against log(1/eps), "
              "eps = s x cell spacing; 95% interval slope +- t(0.975, k-2) x standard error")
METHOD_GRIDS = ("across grid sizes: N the boundary cells of each sweep over the same range, "
                "eps its cell spacing; least-squares slope of log N against log(1/eps); 95% "
                "interval slope +- t(0.975, k-2) x standard error")


# ---------------------------------------------------------------------- the measure
def boundary_mask(labels) -> np.ndarray:
    """True where a cell's label differs from its neighbour's at [i + 1, j] or [i, j + 1]."""
    lab = np.asarray(labels)
    mask = np.zeros(lab.shape, dtype=bool)
    mask[:-1, :] |= lab[:-1, :] != lab[1:, :]
    mask[:, :-1] |= lab[:, :-1] != lab[:, 1:]
    return mask


def box_sizes(n: int) -> list[int]:
    """The box sides, in cells, of a map n cells a side: 1, 2, 4, ... <= n / 8 (up to n / 4
    when that gives fewer than three)."""
    def upto(m):
        return [2 ** k for k in range(int(math.log2(max(1, m))) + 1)]
    sizes = upto(n // 8)
    return sizes if len(sizes) >= 3 else upto(n // 4)


def box_counts(labels, sizes) -> list[float]:
    """For each box side s (cells): the cells whose label differs from the label s cells
    above or s cells to the right, divided by s^2 — the mean, over the s^2 placements of a
    grid of s x s boxes, of the boundary cells (:func:`boundary_mask`) of the map sampled
    once per box (scaled up for the s x s corner cells that have no partner). s = 1: the
    boundary cells, nearly."""
    lab = np.asarray(labels)
    out = []
    for s in sizes:
        differs = np.zeros(lab.shape, dtype=bool)
        differs[:-s, :] |= lab[:-s, :] != lab[s:, :]
        differs[:, :-s] |= lab[:, :-s] != lab[:, s:]
        paired = lab.size - s * s  # the cells with a partner s away (all but a corner)
        out.append(float(differs.sum()) * lab.size / max(paired, 1) / s ** 2)
    return out


def fit_dimension(eps, counts, method: str = "") -> dict:
    """The slope of log N against log(1/eps) by least squares, its standard error and a 95 %
    interval (slope +- t(0.975, k - 2) x standard error; none with two points). Points with
    N = 0 are left out; with fewer than two left the dimension is None."""
    eps, counts = np.asarray(eps, float), np.asarray(counts, float)
    keep = counts > 0
    out = {"eps": eps.tolist(), "counts": [float(c) for c in counts], "dimension": None,
           "stderr": None, "ci95": None, "points": int(keep.sum()), "method": method}
    if keep.sum() < 2:
        return out
    x, y = np.log(1.0 / eps[keep]), np.log(counts[keep])
    xm = x - x.mean()
    slope = float(xm @ (y - y.mean()) / (xm @ xm))
    intercept = float(y.mean() - slope * x.mean())
    out.update(dimension=slope, intercept=intercept)
    dof = len(x) - 2
    if dof > 0:
        from scipy.stats import t as student_t  # scipy comes with dm-control

        resid = y - (intercept + slope * x)
        se = float(math.sqrt(resid @ resid / dof / (xm @ xm)))
        t = float(student_t.ppf(0.975, dof))
        out.update(stderr=se, ci95=[slope - t * se, slope + t * se], t=t)
    return out


def box_dimension(labels, sizes=None, spacing: float = 1.0) -> dict:
    """The box-counting dimension of a label map's boundary set (:func:`boundary_mask`),
    within the map: box sides ``sizes`` in cells (default :func:`box_sizes`), eps = side x
    ``spacing`` (the cell spacing, in the map's units). See :func:`fit_dimension`."""
    lab = np.asarray(labels)
    mask = boundary_mask(lab)
    sizes = list(sizes) if sizes is not None else box_sizes(min(mask.shape))
    out = fit_dimension([s * spacing for s in sizes], box_counts(lab, sizes), METHOD_BOX)
    out["box_sizes"] = sizes
    out["boundary_cells"] = int(mask.sum())
    out["cells"] = int(mask.size)
    return out


def grid_dimension(maps, spacings) -> dict:
    """The box-counting dimension across maps of one range swept at different resolutions:
    N the boundary cells of each map, eps its cell spacing. See :func:`fit_dimension`."""
    return fit_dimension(spacings, [int(boundary_mask(m).sum()) for m in maps], METHOD_GRIDS)


def prefixes(labels, k: int) -> np.ndarray:
    """Each turn sequence cut to its first k turns ("C" and "-" unchanged)."""
    lab = np.asarray(labels)
    return np.vectorize(lambda s: s if s in (COLLISION, "-") else s[:k], otypes=[object])(
        lab).astype(str)


# ---------------------------------------------------------------------- maps of known kind
def smooth_labels(values0, values1, k: int, centre: tuple[float, float],
                  turn: float = 0.3) -> np.ndarray:
    """k labels in equal angular sectors around ``centre`` (gamma_task0, gamma_task1), the
    first starting ``turn`` radians off the grid's axes: a map whose boundaries are straight
    rays (dimension 1)."""
    g0, g1 = np.meshgrid(np.asarray(values0, float), np.asarray(values1, float), indexing="ij")
    angle = (np.arctan2(g0 - centre[0], g1 - centre[1]) + np.pi + turn) % (2 * np.pi)
    sector = np.minimum((angle / (2 * np.pi) * k).astype(int), k - 1)
    return np.char.add("s", sector.astype(str))


def shuffled_labels(labels, rng: np.random.Generator) -> np.ndarray:
    """The same labels in random cells (no spatial order)."""
    lab = np.asarray(labels)
    return rng.permutation(lab.ravel()).reshape(lab.shape)


def koch_snowflake(level: int) -> np.ndarray:
    """The closed polygon (vertices, first = last) of the Koch snowflake after ``level``
    iterations, centred on the origin, about 1.15 wide; its limit has box dimension
    log 4 / log 3 (:data:`KOCH_DIMENSION`)."""
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2], [0.0, 0.0]])[::-1]
    rot = np.array([[0.5, -math.sqrt(3) / 2], [math.sqrt(3) / 2, 0.5]])
    for _ in range(level):
        a, b = p[:-1], p[1:]
        d = (b - a) / 3
        q1, q3 = a + d, a + 2 * d
        p = np.vstack([np.stack([a, q1, q1 + d @ rot.T, q3], axis=1).reshape(-1, 2), p[-1:]])
    return p - (p.max(0) + p.min(0)) / 2


def minkowski_island(level: int, angle: float = 0.35) -> np.ndarray:
    """The closed polygon of the quadratic Koch island (Minkowski sausage on each side of the
    unit square) after ``level`` iterations, rotated by ``angle`` radians about its centre,
    about 1.45 wide; its limit has box dimension log 8 / log 4 = 1.5."""
    p = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]])
    steps = np.array([[1, 0], [0, 1], [1, 0], [0, -1], [0, -1], [1, 0], [0, 1], [1, 0]],
                     float) / 4
    cum = np.vstack([[0.0, 0.0], np.cumsum(steps, axis=0)])[:-1]
    for _ in range(level):
        a, d = p[:-1], p[1:] - p[:-1]
        perp = np.stack([-d[:, 1], d[:, 0]], axis=1)
        pts = a[:, None] + cum[None, :, :1] * d[:, None] + cum[None, :, 1:] * perp[:, None]
        p = np.vstack([pts.reshape(-1, 2), p[-1:]])
    c, s = math.cos(angle), math.sin(angle)
    return (p - 0.5) @ np.array([[c, -s], [s, c]]).T


def polygon_labels(polygon: np.ndarray, values0, values1) -> np.ndarray:
    """A label map of a closed polygon (x, y vertices): cell [i, j] at y = values0[i],
    x = values1[j] is "in" or "out" (even-odd rule, one scan line per row)."""
    x0, y0 = polygon[:-1, 0], polygon[:-1, 1]
    x1, y1 = polygon[1:, 0], polygon[1:, 1]
    xs = np.asarray(values1, float)
    inside = np.zeros((len(values0), len(xs)), dtype=bool)
    for i, yc in enumerate(np.asarray(values0, float)):
        m = ((y0 <= yc) & (y1 > yc)) | ((y1 <= yc) & (y0 > yc))
        cross = np.sort(x0[m] + (yc - y0[m]) * (x1[m] - x0[m]) / (y1[m] - y0[m]))
        inside[i] = np.searchsorted(cross, xs) % 2 == 1
    return np.where(inside, "in", "out")


# ---------------------------------------------------------------------- zooms
def zoom_point(labels: np.ndarray) -> tuple[int, int] | None:
    """The boundary cell whose 3 x 3 neighbourhood holds the most distinct labels (nearest the
    map's middle among equals); None for a map without a boundary."""
    mask = boundary_mask(labels)
    if not mask.any():
        return None
    n0, n1 = labels.shape
    best, where = None, None
    for i, j in zip(*np.nonzero(mask)):
        distinct = len(set(labels[max(0, i - 1):i + 2, max(0, j - 1):j + 2].ravel()))
        key = (-distinct, (i - (n0 - 1) / 2) ** 2 + (j - (n1 - 1) / 2) ** 2)
        if best is None or key < best:
            best, where = key, (int(i), int(j))
    return where


def zoom_window(labels: np.ndarray, values0, values1, factor: float = ZOOM_FACTOR) -> dict:
    """The window a zoom sweeps: ``factor`` times narrower than the map, centred on
    :func:`zoom_point` (the map's middle if it has no boundary), moved inside the map."""
    v0, v1 = np.asarray(values0, float), np.asarray(values1, float)
    point = zoom_point(labels)
    i, j = point if point is not None else ((len(v0) - 1) // 2, (len(v1) - 1) // 2)
    out = {"point": [float(v0[i]), float(v1[j])], "point_cell": [i, j],
           "on_boundary": point is not None}
    for axis, (v, c) in enumerate(((v0, v0[i]), (v1, v1[j]))):
        half = (v[-1] - v[0]) / factor / 2
        c = min(max(c, v[0] + half), v[-1] - half)
        out[f"range{axis}"] = [float(c - half), float(c + half)]
    return out


def measure(label_maps, span: tuple[float, float] = (-10.0, 10.0), seed: int = 0) -> dict:
    """The numbers of :func:`boundary_dimension` for label maps already made (no simulation):
    ``label_maps`` sample one square range ``span`` at increasing cell counts (map [i, j] at
    values[i], values[j], ``values = linspace(*span, n)``). The baselines are made at the same
    cells; ``seed`` shuffles."""
    maps = [np.asarray(m).astype(str) for m in label_maps]
    grids = [m.shape[0] for m in maps]
    if any(m.shape != (n, n) for m, n in zip(maps, grids)) or \
            any(b <= a for a, b in zip(grids, grids[1:])):
        raise ValueError("label maps must be square, at increasing sizes")
    values = [np.linspace(span[0], span[1], n) for n in grids]
    spacings = [(span[1] - span[0]) / (n - 1) for n in grids]
    labels = maps[-1]
    present = sorted(set(labels.ravel()))
    rng = np.random.default_rng(seed)
    k = max(2, len(present))
    centre = (span[0] + 0.56 * (span[1] - span[0]), span[0] + 0.43 * (span[1] - span[0]))
    smooth = [smooth_labels(v, v, k, centre) for v in values]
    shuffled = [shuffled_labels(m, rng) for m in maps]
    result = {
        "span": [float(span[0]), float(span[1])], "grids": grids, "seed": seed,
        "dimension": box_dimension(labels, spacing=spacings[-1]),
        "dimension_grids": grid_dimension(maps, spacings),
        "baselines": {
            "smooth": {"labels": k, "centre": [float(c) for c in centre],
                       "dimension": box_dimension(smooth[-1], spacing=spacings[-1]),
                       "dimension_grids": grid_dimension(smooth, spacings)},
            "shuffled": {"dimension": box_dimension(shuffled[-1], spacing=spacings[-1]),
                         "dimension_grids": grid_dimension(shuffled, spacings)}},
        "by_turns": {},
        "maps": [{"grid": n, "values": v.tolist(), "labels": m.tolist(),
                  "boundary_cells": int(boundary_mask(m).sum()), "counts": label_counts(m)}
                 for n, v, m in zip(grids, values, maps)],
        "zooms": []}
    sequences = [s for s in present if s and set(s) <= {"L", "R"}]
    depth = max(map(len, sequences), default=0)
    for t in range(1, depth + 1) if depth > 1 else ():  # the boundaries of the first t turns
        result["by_turns"][str(t)] = {
            "dimension": box_dimension(prefixes(labels, t), spacing=spacings[-1]),
            "dimension_grids": grid_dimension([prefixes(m, t) for m in maps], spacings)}
    return result


def measure_zoom(labels, window: dict, magnification: float) -> dict:
    """A zoomed map's entry in :func:`boundary_dimension`'s ``zooms``: the window
    (:func:`zoom_window`), its map and the dimension inside it."""
    lab = np.asarray(labels).astype(str)
    v0 = np.linspace(*window["range0"], lab.shape[0])
    v1 = np.linspace(*window["range1"], lab.shape[1])
    spacing = (window["range0"][1] - window["range0"][0]) / (lab.shape[0] - 1)
    return {**window, "magnification": magnification, "grid": int(lab.shape[0]),
            "values0": v0.tolist(), "values1": v1.tolist(), "labels": lab.tolist(),
            "counts": label_counts(lab), "boundary_cells": int(boundary_mask(lab).sum()),
            "dimension": box_dimension(lab, spacing=spacing)}


def boundary_dimension(pool, cfg: Config, controller: Controller, lower,
                       grids=DEFAULT_GRIDS, span: tuple[float, float] = (-10.0, 10.0),
                       zooms: int = 0, seed: int = 0, noise: bool = True,
                       zoom_factor: float = ZOOM_FACTOR, progress: str | None = None) -> dict:
    """The sequence map over gamma_task(0) in ``span``^2 at each grid size (cells a side,
    increasing) in the run's own maze, the box-counting dimension of its boundaries (within
    the finest map, and across the grids), the same for the smooth and shuffled baselines and
    for the first t turns alone (:func:`measure`), and ``zooms`` nested zoomed maps at the
    finest grid's cell count, each with its own dimension (:func:`zoom_window`,
    :func:`measure_zoom`). ``noise=False`` turns the sensor and motor noise off (a
    deterministic map); by default the run's own settings, as for Figure 5."""
    grids = sorted(set(int(n) for n in grids))
    if not noise:
        cfg = cfg.replace(sim={"sensor_noise": False, "motor_noise": False})
    maps = []
    for n in grids:
        values = np.linspace(span[0], span[1], n)
        maps.append(sequence_grid(pool, cfg, controller, lower, values, values, seed,
                                  progress and f"{progress} {n}x{n}")[0][..., 0])
    result = measure(maps, span, seed)
    result.update(noise=noise, zoom_factor=zoom_factor)
    parent = maps[-1]
    v0 = v1 = np.linspace(span[0], span[1], grids[-1])
    for z in range(zooms):
        window = zoom_window(parent, v0, v1, zoom_factor)
        v0 = np.linspace(*window["range0"], grids[-1])
        v1 = np.linspace(*window["range1"], grids[-1])
        parent = sequence_grid(pool, cfg, controller, lower, v0, v1, seed,
                               progress and f"{progress} zoom {z + 1}")[0][..., 0]
        result["zooms"].append(measure_zoom(parent, window, zoom_factor ** (z + 1)))
    return result


# ---------------------------------------------------------------------- on run folders
def parse_grids(text: str) -> list[int]:
    """``21,41,81,161``: increasing grid sizes, each at least 3 cells a side."""
    try:
        grids = [int(v) for v in str(text).split(",")]
    except ValueError:
        raise RunError(f"--grids {text!r}: expected sizes like 21,41,81,161") from None
    if not grids or min(grids) < 3 or any(b <= a for a, b in zip(grids, grids[1:])):
        raise RunError(f"--grids {text!r}: expected increasing sizes, each at least 3")
    return grids


def output_paths(base: Path, out=None, json_path=None, tag: str = "") -> list[Path]:
    """The figure (default ``BASE/boundary_dimension.png``) and the numbers (default
    ``BASE/boundary_dimension.json``); ``tag`` before each default's extension."""
    return [Path(out) if out else base / f"boundary_dimension{tag}.png",
            Path(json_path) if json_path else base / f"boundary_dimension{tag}.json"]


def analyze(run_dir: str | Path, pool, *, grids=DEFAULT_GRIDS,
            span: tuple[float, float] = (-10.0, 10.0), zoom: int = 0, seed: int = 0,
            out: str | Path | None = None, json_path: str | Path | None = None,
            progress: str | None = None, generation: int | None = None,
            individual: int | None = None, force: bool = False, noise: bool = True
            ) -> tuple[dict, str, list[Path]]:
    """``khepera analyze boundary-dimension``: :func:`boundary_dimension` on a run folder (or
    a controller JSON with its config beside it) of an eight-goal-kind run of any depth, its
    figure and its numbers (:func:`output_paths`; files that exist are refused before the
    sweeps unless ``force``). Returns (result, a one-line summary, the files written)."""
    grids = parse_grids(grids if isinstance(grids, str) else ",".join(map(str, grids)))
    controller, cfg, folder = load_run(run_dir, generation, individual)
    base = folder or Path(run_dir).parent
    lower_path = base / "lower.json"
    lower = load_controller(lower_path) if lower_path.exists() else None
    if "gamma_task0_sets" not in controller.parameters or \
            controller.architecture.size("task") != 2:
        raise RunError(f"{run_dir}: boundary-dimension needs an eight-goal run (a controller "
                       f"with two task neurons and gamma_task0_sets); this one carries "
                       f"{', '.join(controller.sets) or 'no parameter sets'}")
    tag = "" if generation is None else \
        f"-gen{generation}-ind{controller.provenance['individual']}"
    paths = output_paths(base, out, json_path, tag)
    refuse_existing(paths, force)
    result = boundary_dimension(pool, cfg, controller, lower, grids=grids, span=span,
                                zooms=zoom, seed=seed, noise=noise, progress=progress)
    result["maze"] = cfg.maze.params().to_dict()  # the run's own maze, as swept
    result["controller"] = controller.provenance
    from replay import boundary_plots  # lazy (replay/plots.py)
    boundary_plots.plot_boundary_dimension(result, paths[0])
    atomic_write_text(paths[1], dumps(result) + "\n")
    return result, summary_line(result), paths


def _fmt(fit: dict) -> str:
    if fit["dimension"] is None:
        return "n/a (no boundary)" if not any(fit["counts"]) else "n/a (one scale)"
    if fit["ci95"] is None:
        return f"{fit['dimension']:.2f} (no interval: {fit['points']} scales)"
    lo, hi = fit["ci95"]
    return f"{fit['dimension']:.2f} [{lo:.2f}, {hi:.2f}]"


def summary_line(result: dict) -> str:
    d, g, b = result["dimension"], result["dimension_grids"], result["baselines"]
    n = result["grids"][-1]
    sizes = d["box_sizes"]
    line = (f"boundary dimension {_fmt(d)} (95% fit interval; box counting in the {n}x{n} map, "
            f"boxes {sizes[0]}-{sizes[-1]} cells), smooth baseline "
            f"{_fmt(b['smooth']['dimension'])}, shuffled {_fmt(b['shuffled']['dimension'])}; "
            f"across grids {','.join(map(str, result['grids']))}: {_fmt(g)} (smooth "
            f"{_fmt(b['smooth']['dimension_grids'])}, shuffled "
            f"{_fmt(b['shuffled']['dimension_grids'])})")
    if result["by_turns"]:
        line += "; by turn " + ", ".join(f"{t}: {_fmt(v['dimension'])}"
                                         for t, v in result["by_turns"].items())
    for k, z in enumerate(result["zooms"], 1):
        line += (f"; zoom {k} (x{z['magnification']:g} at {z['point'][0]:.3g},"
                 f"{z['point'][1]:.3g}): {_fmt(z['dimension'])}, {len(z['counts'])} labels")
    return line


def dumps(obj, indent: int = 1, level: int = 0) -> str:
    """JSON with every list of plain values (a map's row, a fit's points) on one line."""
    pad, inner = " " * (indent * level), " " * (indent * (level + 1))
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(str(k))}: {dumps(v, indent, level + 1)}"
                 for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, (list, tuple)):
        if all(not isinstance(v, (dict, list, tuple)) for v in obj):
            return json.dumps(list(obj))
        return "[\n" + ",\n".join(inner + dumps(v, indent, level + 1) for v in obj) + \
            "\n" + pad + "]"
    if isinstance(obj, np.ndarray):
        return dumps(obj.tolist(), indent, level)
    if isinstance(obj, np.generic):
        return json.dumps(obj.item())
    return json.dumps(obj)
