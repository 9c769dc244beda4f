"""Figures drawn with matplotlib (Agg, no screen), each written atomically as PNG.

Turn sequences have one colour everywhere (:func:`sequence_colour`): its hue is the sequence
read as a binary fraction (L = 0, R = 1; left sequences warm, right ones cool), its lightness its
depth (one turn light, four dark); a collision is always dark grey and no turn always light grey.

Importing this module imports matplotlib's pyplot: half a second to a second. ``evolve``
imports it (and :mod:`replay.boundary_plots`) only where a figure is drawn, marked "lazy":
every ``khepera`` command and every spawned worker process would pay it otherwise.
"""
from __future__ import annotations

import colorsys
import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import transforms  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from khepera_mj.controller import set_target  # noqa: E402
from khepera_mj.files import atomic_write_bytes  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------- sequence colours
COLLISION_COLOUR = (0.33, 0.33, 0.33, 1.0)
NO_TURN_COLOUR = (0.86, 0.86, 0.86, 1.0)
# hues of the eight three-turn sequences LLL..RRR at their binary fractions 1/16, 3/16, ..15/16
# (spaced by eye: HLS hue is not perceptually even, its greens are wide); others interpolate
_HUE_X = [(2 * k + 1) / 16 for k in range(8)]
_HUE = [-0.03, 0.075, 0.14, 0.30, 0.46, 0.57, 0.67, 0.79]
_LIGHTNESS = {1: 0.70, 2: 0.60, 3: 0.48, 4: 0.38}


def sequence_fraction(label: str) -> float:
    """A turn sequence read as a binary fraction (L = 0, R = 1), at the middle of its interval:
    L 0.25, R 0.75, LLL 1/16, RRR 15/16; a sequence's prefixes lie among its own hues."""
    return sum((c == "R") / 2 ** (k + 1) for k, c in enumerate(label)) + 0.5 / 2 ** len(label)


def sequence_colour(label: str) -> tuple[float, float, float, float]:
    """The fixed RGBA colour of a cell label: a turn sequence ("L", "RLR", depth 1 to 4 and
    beyond), "C" (collision) or "-" / "" (no turn)."""
    if label == "C":
        return COLLISION_COLOUR
    if not label or set(label) - {"L", "R"}:
        return NO_TURN_COLOUR
    x = sequence_fraction(label)
    h = float(np.interp(x, _HUE_X, _HUE))
    if x < _HUE_X[0]:
        h = _HUE[0] - (_HUE_X[0] - x) * (_HUE[1] - _HUE[0]) / (_HUE_X[1] - _HUE_X[0])
    elif x > _HUE_X[-1]:
        h = _HUE[-1] + (x - _HUE_X[-1]) * (_HUE[-1] - _HUE[-2]) / (_HUE_X[-1] - _HUE_X[-2])
    r, g, b = colorsys.hls_to_rgb(h % 1.0, _LIGHTNESS.get(len(label), 0.32), 0.78)
    return (r, g, b, 1.0)


def _text_colour(rgba) -> str:
    r, g, b = rgba[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.45 else "white"


def _label_order(label: str) -> tuple:
    """Legend order: sequences by depth (deepest first) then left to right, then C, then -."""
    if label == "C":
        return (2, 0, 0.0)
    if not label or set(label) - {"L", "R"}:
        return (3, 0, 0.0)
    return (0 if len(label) >= 3 else 1, -len(label), sequence_fraction(label))


# ---------------------------------------------------------------------- fitness.png
def _column(history: list[dict], key: str) -> np.ndarray | None:
    """The values of one history column as floats (rows may come from history.csv as
    strings; NaN in rows without it, e.g. rows written before the column existed), or None
    when no row has it."""
    vals = [r.get(key) for r in history]
    if all(v is None or v == "" for v in vals):
        return None
    return np.array([np.nan if v is None or v == "" else float(v) for v in vals])


def plot_fitness(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Best and mean fitness per generation, the population's quartiles as a band (columns
    q1 / median / q3 of history.csv, when the history has them) and, for goal-finding
    runs, the best individual's goals found on a second axis (column best_goals_found)."""
    gens = [int(float(r["generation"])) for r in history]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    handles = []
    q25, med, q75 = (_column(history, k) for k in ("q1", "median",
                                                    "q3"))
    if q25 is not None and q75 is not None:
        handles.append(ax.fill_between(gens, q25, q75, color="tab:blue", alpha=0.18, lw=0,
                                       label="population 25-75 %"))
        if med is not None:
            handles += ax.plot(gens, med, color="tab:blue", lw=1, ls=":", label="median")
    handles += ax.plot(gens, _column(history, "mean"), color="tab:blue", lw=1.5, label="mean")
    handles += ax.plot(gens, _column(history, "best"), color="tab:red", lw=1.8, label="best")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    if len(gens) == 1:
        ax.set_xlim(gens[0] - 1, gens[0] + 1)
    ax.grid(alpha=0.3)
    goals = _column(history, "best_goals_found")
    if goals is not None:
        ax2 = ax.twinx()
        handles += ax2.step(gens, goals, where="mid", color="tab:green", lw=1.2, ls="--",
                            label="goals found by the best")
        ax2.set_ylabel("goals found by the best", color="tab:green")
        ax2.tick_params(axis="y", colors="tab:green")
        ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax2.set_ylim(0, max(8, np.nanmax(goals)) + 0.5)
    ax.set_title(title)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.16),
              ncol=len(handles), fontsize=8, frameon=False)
    return save_figure(fig, path)


# ---------------------------------------------------------------------- Figures 2, 4 and 6
def _maze_rects(scene_update) -> tuple[list, list]:
    """Wall and goal rectangles (x0, y0, w, h) from a logged foxglove SceneUpdate."""
    walls, goals = [], []
    for ent in scene_update.entities:
        target = walls if ent.id == "maze/walls" else goals if ent.id == "maze/goals" else None
        if target is None:
            continue
        for c in ent.cubes:
            p, s = c.pose.position, c.size
            target.append((p.x - s.x / 2, p.y - s.y / 2, s.x, s.y))
    return walls, goals


def _maze_name(spec: dict) -> str:
    maze = spec.get("maze")
    if isinstance(maze, dict):
        return str(maze.get("name") or "maze")
    return str(maze or "maze")


def _episode(log) -> dict:
    """What the episode panels draw, from a read log."""
    walls, goals = _maze_rects(log.messages["/scene"][0][1])
    neurons = [m for _, m in log.messages["/neurons"]]
    dt = float(log.metadata["control_dt"])
    events = [ev for _, ev in log.messages.get("/events", [])]
    task = [n.get("higher", {}).get("task", []) if isinstance(n.get("higher"), dict) else []
            for n in neurons]
    return {"spec": log.spec, "result": log.result, "walls": walls, "goals": goals,
            "pose": np.array([m["pose"] for _, m in log.messages["/state"]], dtype=float),
            "dt": dt, "t": np.arange(len(neurons)) * dt,
            "control": np.array([n["control"] for n in neurons], dtype=float),
            "task": np.array(task, dtype=float) if task and len(task[0]) else None,
            "motor": np.array([n["lower"]["motor"] for n in neurons], dtype=float),
            "junctions": [ev for ev in events if ev["kind"] == "junction"],
            "goal_steps": [ev["step"] for ev in events if ev["kind"] == "goal"]}


def _draw_maze(ax, ep: dict, title: str | None = None, legend: str | None = "below") -> None:
    """Figure 2: walls, goal areas, the trajectory; junctions passed numbered on it; the
    legend ``below`` the axes, to their ``right`` or none."""
    for x, y, w, h in ep["walls"]:
        ax.add_patch(Rectangle((x, y), w, h, color="0.3", lw=0))
    for x, y, w, h in ep["goals"]:
        ax.add_patch(Rectangle((x, y), w, h, color="gold", alpha=0.45, lw=0))
    pose = ep["pose"]
    ax.plot(pose[:, 0], pose[:, 1], color="tab:red", lw=1.4, zorder=3)
    ax.plot(*pose[0, :2], "o", color="tab:green", ms=7, zorder=4)
    ax.plot(*pose[-1, :2], "s", color="tab:red", ms=6, zorder=4)
    for k, ev in enumerate(ep["junctions"], 1):
        x, y = pose[min(ev["step"], len(pose) - 1), :2]  # on the path: inside a corridor
        ax.text(x, y, str(k), ha="center", va="center", fontsize=7, color="tab:blue",
                zorder=5, bbox=dict(boxstyle="circle,pad=0.12", fc="white", ec="tab:blue",
                                    lw=0.8))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    res = ep["result"]
    ax.set_title(title if title is not None else
                 f"{_maze_name(ep['spec'])} maze: turns {res.get('turns') or '-'}, goal "
                 f"{res.get('goal') or 'none'}", fontsize=10)
    if legend:
        handles = [Line2D([], [], color="tab:red", lw=1.4, label="path"),
                   Line2D([], [], marker="o", ls="", color="tab:green", label="start"),
                   Line2D([], [], marker="s", ls="", color="tab:red", label="end"),
                   Line2D([], [], marker="o", ls="", mfc="white", mec="tab:blue",
                          label="junction 1, 2, ..."),
                   Patch(color="gold", alpha=0.45, label="goal area")]
        if legend == "right":
            ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                      fontsize=8, frameon=False)
        else:  # below the x label, whatever height the maze's aspect leaves the axes
            below = transforms.offset_copy(ax.transAxes, ax.figure, y=-30, units="points")
            ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                      bbox_transform=below, ncol=3, fontsize=8, frameon=False)


def _mark_events(ax, ep: dict, numbers: bool) -> None:
    """The junctions passed (dotted, numbered with the branch taken above the axes) and the
    goal reached (gold) on a time axis."""
    dt = ep["dt"]
    for k, ev in enumerate(ep["junctions"], 1):
        ax.axvline(ev["step"] * dt, color="0.45", lw=0.9, ls=":")
        if numbers:
            ax.annotate(f"{k}: {ev.get('branch', '')}", (ev["step"] * dt, 1.0),
                        xycoords=("data", "axes fraction"), xytext=(0, 2),
                        textcoords="offset points", ha="center", va="bottom", fontsize=7.5,
                        color="tab:blue")
    for s in ep["goal_steps"]:
        ax.axvline(s * dt, color="goldenrod", lw=1.6)
        if numbers:
            ax.annotate("goal", (s * dt, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2 + 9 * any(abs(ev["step"] - s) * dt < 0.07 * ep["t"][-1]
                                               for ev in ep["junctions"])),
                        textcoords="offset points", ha="center", va="bottom", fontsize=7.5,
                        color="goldenrod")


def _event_handles(ep: dict) -> list:
    out = []
    if ep["junctions"]:
        out.append(Line2D([], [], color="0.45", lw=0.9, ls=":",
                          label="junction passed\n(number: branch)"))
    if ep["goal_steps"]:
        out.append(Line2D([], [], color="goldenrod", lw=1.4, label="goal reached"))
    return out


def _draw_neurons(ax, ep: dict, legend: bool = True) -> None:
    """Figure 4 top: control neurons (and task neurons, when the network has them)."""
    t = ep["t"]
    colours = ("tab:blue", "tab:orange", "tab:purple", "tab:brown")
    for i in range(ep["control"].shape[1]):
        ax.plot(t, ep["control"][:, i], color=colours[i % 4], lw=1.3, label=f"control {i}")
    if ep["task"] is not None:
        for i in range(ep["task"].shape[1]):
            ax.plot(t, ep["task"][:, i], "--", color=("tab:green", "tab:red")[i % 2], lw=1.2,
                    label=f"task {i}")
    _mark_events(ax, ep, numbers=True)
    ax.set_ylim(-0.03, 1.03)
    end = t[-1] if len(t) > 1 else t[0] + ep["dt"]
    ax.set_xlim(t[0], end + 0.015 * (end - t[0]))  # a goal at the last step stays visible
    ax.set_ylabel("activity (0-1)")
    # the paper's Fig. 4 is an eight-goal trial; a T-maze trial has no figure of its own there
    ax.set_title("control and task neurons (Fig. 4 top)" if ep["task"] is not None
                 else "control neurons", fontsize=10, pad=22)
    if legend:
        handles = ax.get_legend_handles_labels()[0] + _event_handles(ep)
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8,
                  frameon=False)


def _draw_motors(ax, ep: dict, legend: bool = True) -> None:
    """Figure 4 bottom: the two motor output neurons."""
    t = ep["t"]
    ax.plot(t, ep["motor"][:, 0], color="tab:cyan", lw=1.2, label="motor left")
    ax.plot(t, ep["motor"][:, 1], color="tab:pink", lw=1.2, label="motor right")
    _mark_events(ax, ep, numbers=False)
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("activity (0-1)")
    ax.set_xlabel(f"time (s); one control step = {ep['dt'] * 1000:.0f} ms")
    ax.set_title("motor output neurons" + (" (Fig. 4 bottom)" if ep["task"] is not None
                                           else ""), fontsize=10)
    if legend:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)


def plot_episode(log, path: str | Path) -> Path:
    """The paper's Figure 2 (the trajectory in the maze) and Figure 4 (control and task neuron
    activities on top, motor outputs below) for one logged trial."""
    ep = _episode(log)
    fig = plt.figure(figsize=(13, 5.6))
    grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.45], height_ratios=[1.5, 1], wspace=0.18,
                            hspace=0.5)
    _draw_maze(fig.add_subplot(grid[:, 0]), ep)
    top = fig.add_subplot(grid[0, 1])
    _draw_neurons(top, ep)
    _draw_motors(fig.add_subplot(grid[1, 1], sharex=top), ep)
    label = (ep["spec"] or {}).get("label")
    if label:
        fig.suptitle(f"one trial, {label}", fontsize=11)
    return save_figure(fig, path)


def plot_figure6(original, enlarged, path: str | Path, task_set: int | None = None) -> Path:
    """Figure 6: one gamma_task(0) set's trial in the run's maze (left) and in the same maze
    with every corridor doubled (right): path, neuron traces, motor outputs; the title says
    whether the turn sequence was retained."""
    eps = [_episode(original), _episode(enlarged)]
    turns = [e["result"].get("turns") or "-" for e in eps]
    goals = [e["result"].get("goal") for e in eps]
    retained = turns[0] == turns[1] and goals[0] is not None and goals[0] == goals[1]
    fig = plt.figure(figsize=(15, 10))
    grid = fig.add_gridspec(3, 2, height_ratios=[2.1, 1, 0.8], hspace=0.45, wspace=0.22)
    for col, (ep, what) in enumerate(zip(eps, ("original maze",
                                               "enlarged maze (every corridor doubled)"))):
        res = ep["result"]
        _draw_maze(fig.add_subplot(grid[0, col]), ep, legend="right" if col == 1 else None,
                   title=f"{what}: turns {res.get('turns') or '-'}, goal "
                         f"{res.get('goal') or 'none'} ({len(ep['t'])} steps)")
        top = fig.add_subplot(grid[1, col])
        _draw_neurons(top, ep, legend=col == 1)
        _draw_motors(fig.add_subplot(grid[2, col], sharex=top), ep, legend=col == 1)
    which = f"task set {task_set}" if task_set is not None else "one γ_task(0) set"
    verdict = "sequence retained" if retained else "sequence NOT retained"
    fig.suptitle(f"Fig. 6: {which}: {turns[0]} in the original maze, {turns[1]} in the "
                 f"enlarged maze: {verdict}", fontsize=13, y=0.96)
    return save_figure(fig, path)


# ---------------------------------------------------------------------- Figure 3
def _cell_edges(values: np.ndarray) -> np.ndarray:
    step = values[1] - values[0] if len(values) > 1 else 1.0
    return np.concatenate([values - step / 2, [values[-1] + step / 2]])


def plot_control_phase(result: dict, path: str | Path) -> Path:
    """Figure 3: the turn at the T-junction over the clamped activities of control neurons 1
    (x) and 0 (y), each cell one trial, with the left/right thresholds along both neurons."""
    values = np.array(result["values"], dtype=float)
    labels = np.array(result["labels"])
    img = np.array([[sequence_colour(s if s in ("L", "R", "C") else "-") for s in row]
                    for row in labels])
    edges = _cell_edges(values)
    fig, ax = plt.subplots(figsize=(6, 6.4))
    ax.imshow(img, origin="lower", extent=(edges[0], edges[-1], edges[0], edges[-1]),
              interpolation="nearest")
    ax.vlines(edges, edges[0], edges[-1], color="white", lw=0.7)
    ax.hlines(edges, edges[0], edges[-1], color="white", lw=0.7)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_ylim(edges[0], edges[-1])
    ax.set_xlabel("control neuron 1 activity (clamped)")
    ax.set_ylabel("control neuron 0 activity (clamped)")
    handles = [Patch(facecolor=sequence_colour(k), edgecolor="0.3", label=n) for k, n in
               (("L", "turned left"), ("R", "turned right"), ("C", "collision"),
                ("-", "no turn"))]
    for key, draw, name, style in (("threshold_c0", ax.axhline, "control neuron 0", "--"),
                                   ("threshold_c1", ax.axvline, "control neuron 1", "-.")):
        t = result.get(key)
        if not t:
            continue
        if t["threshold"] is None:
            handles.append(Line2D([], [], ls="", label=f"{name}: no left/right switch"))
            continue
        draw(t["threshold"], color="black", ls=style, lw=1.8)
        handles.append(Line2D([], [], color="black", ls=style, lw=1.8,
                              label=f"L/R threshold on {name}: {t['threshold']:.2f} "
                                    f"({t['below']} below; {t['lines_with_switch']} of "
                                    f"{t['lines']} lines switch)"))
    c = result["counts"]
    ax.set_title(f"Fig. 3: turn at the T-junction, control neurons clamped\n"
                 f"left {c['L']}, right {c['R']}, collision {c['C']}, no turn {c['-']} "
                 f"(of {labels.size} trials)", fontsize=10)
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2,
              fontsize=8, frameon=False)
    return save_figure(fig, path)


# ---------------------------------------------------------------------- Figure 5
_BORDERS = {1: dict(lw=3.0, ls="-"), 2: dict(lw=1.5, ls="-"), 3: dict(lw=1.0, ls="--"),
            4: dict(lw=0.8, ls=":")}
_ORDINAL = {1: "first", 2: "second", 3: "third", 4: "fourth"}


def _evolved_points(result: dict) -> list[tuple[int, float, float]]:
    """(set, gamma_task0(0), gamma_task1(0)) of the controller's evolved sets, if recorded."""
    out = []
    for k, s in enumerate(result.get("evolved_sets") or []):
        if isinstance(s, dict):
            out.append((int(s.get("set", k)), *map(float, s.get("point", s.get("gamma_task0")))))
        else:
            out.append((k, float(s[0]), float(s[1])))
    return out


def _plane_names(result: dict) -> tuple[str, str, str]:
    """What a map's axes are (y: column 0, x: column 1) and the plane in short: gamma_task(0)
    for Figure 5's map, else the set's symbol ("θ_task" for task_bias_sets, a held bias)."""
    kind, group = set_target(result.get("plane", "gamma_task0_sets"))
    if kind == "theta":
        return f"θ_{group}0", f"θ_{group}1", f"θ_{group} (held bias)"
    return f"γ_{group}0(0)", f"γ_{group}1(0)", f"γ_{group}(0)"


def _other_rows(result: dict) -> str:
    """Where a map holds the controller's other sets, when not at task set 0's row."""
    k = result.get("task_set", 0)
    return f", the rest at task set {k}'s row" if k else ""


def _mark_evolved(ax, points, fontsize: float = 7, lw: float = 1.0) -> None:
    """The evolved sets, each a numbered circle at its gamma_task(0) (x: task neuron 1)."""
    for k, g0, g1 in points:
        ax.text(g1, g0, str(k), ha="center", va="center", fontsize=fontsize, fontweight="bold",
                zorder=6, clip_on=True,
                bbox=dict(boxstyle="circle,pad=0.2", fc="white", ec="black", lw=lw))


def plot_task_phase(result: dict, path: str | Path) -> Path:
    """Figure 5: the turn sequence over gamma_task(0) (x: task neuron 1, y: task neuron 0),
    each cell one trial in its sequence's colour; hatched cells reached no goal; lines between
    cells whose first (thick), second (solid), third (dashed) or fourth (dotted) turns differ;
    numbered circles the controller's own evolved sets."""
    values = np.array(result["values"], dtype=float)
    labels = np.array(result["labels"])
    n = len(values)
    edges = _cell_edges(values)
    step = edges[1] - edges[0]
    img = np.array([[sequence_colour(s) for s in row] for row in labels])
    fig, ax = plt.subplots(figsize=(11.5, 8.6))
    ax.imshow(img, origin="lower", extent=(edges[0], edges[-1], edges[0], edges[-1]),
              interpolation="nearest")
    reached = result.get("goal_reached")
    reached = np.array(reached, dtype=bool) if reached is not None else None
    if reached is not None:
        for i, j in zip(*np.nonzero(~reached)):
            ax.add_patch(Rectangle((edges[j], edges[i]), step, step, fill=False, lw=0,
                                   hatch="////", edgecolor=(1, 1, 1, 0.8)))
    depth = max((len(s) for s in labels.ravel() if s != "C" and s != "-"), default=0)
    points = _evolved_points(result)
    marked = {(int(np.floor((g0 - edges[0]) / step)), int(np.floor((g1 - edges[0]) / step)))
              for _, g0, g1 in points}  # cells under an evolved set's circle: no text
    if n <= 31:
        size = max(4.5, min(8.0, 170 / n))
        for i in range(n):
            for j in range(n):
                s = labels[i, j]
                if (i, j) in marked:
                    continue
                ax.text(values[j], values[i], s, ha="center", va="center",
                        fontsize=size * (3 / max(3, len(s))), color=_text_colour(img[i, j]))

    def prefix(s, k):
        return s[:k] if len(s) >= k and s != "C" else s

    for k in range(min(depth, 4), 0, -1):  # thick lines last, on top
        for i in range(n):
            for j in range(n):
                if i + 1 < n and prefix(labels[i, j], k) != prefix(labels[i + 1, j], k):
                    ax.plot([edges[j], edges[j + 1]], [edges[i + 1]] * 2, color="k",
                            **_BORDERS[k])
                if j + 1 < n and prefix(labels[i, j], k) != prefix(labels[i, j + 1], k):
                    ax.plot([edges[j + 1]] * 2, [edges[i], edges[i + 1]], color="k",
                            **_BORDERS[k])
    _mark_evolved(ax, points)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_ylim(edges[0], edges[-1])
    y_name, x_name, plane = _plane_names(result)
    if result.get("plane", "gamma_task0_sets") == "gamma_task0_sets":  # Figure 5's own words
        ax.set_xlabel("initial state of task neuron 1, γ_task1(0)")
        ax.set_ylabel("initial state of task neuron 0, γ_task0(0)")
    else:
        ax.set_xlabel(x_name)
        ax.set_ylabel(y_name)
    # legend: every label drawn, then what the hatching, borders and circles mean
    present = sorted(set(labels.ravel()), key=_label_order)
    names = {"C": "C: collision, no goal", "-": "-: no turn, no goal"}
    handles = [Patch(facecolor=sequence_colour(s), edgecolor="0.3", label=names.get(s, s))
               for s in present]
    if reached is not None and (~reached).any():
        handles.append(Patch(facecolor="0.6", edgecolor="white", hatch="////",
                             label="reached no goal"))
    for k in range(1, min(depth, 4) + 1):
        handles.append(Line2D([], [], color="k", **_BORDERS[k],
                              label=f"{_ORDINAL[k]} turn differs"))
    if points:
        handles.append(Line2D([], [], marker="o", ls="", mfc="white", mec="black", ms=10,
                              label=f"evolved set k\n(its {plane})"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5,
              title="cell: turns taken", title_fontsize=9, frameon=False)
    o = result["order"]
    parts = [f"{k.replace('_', ' ')} {v['observed']:.2f} (shuffled {v['shuffled_mean']:.2f})"
             for k, v in o.items()]
    ax.set_title(f"Fig. 5: turn sequence over {plane}{_other_rows(result)}, {labels.size} "
                 "trials\n"
                 "neighbouring cells sharing their " + ", ".join(parts), fontsize=10)
    return save_figure(fig, path)


def plot_scale_map(result: dict, path: str | Path) -> Path:
    """Figure 5 in the run's maze, at corridor scale F, and the cells that take the same
    sequence in both (the others white): three panels over gamma_task(0), lines between
    cells of different sequences, numbered circles the controller's own evolved sets. With
    several trials a cell, each map shows each cell's most frequent sequence."""
    values = np.array(result["values"], dtype=float)
    own, big = np.array(result["labels"]), np.array(result["labels_scaled"])
    same = np.array(result["same"], dtype=bool)
    kept = np.where(same, own, "")
    edges = _cell_edges(values)
    n, f = len(values), result["scale"]
    points = _evolved_points(result)
    y_name, x_name, plane = _plane_names(result)
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.0), sharey=True)
    panels = (("the run's maze", own), (f"every corridor × {f:g}", big),
              (f"the same in both: {result['cells_same']} of {same.size} cells", kept))
    for ax, (name, labels) in zip(axes, panels):
        img = np.array([[sequence_colour(x) if x else (1.0, 1.0, 1.0, 1.0) for x in row]
                        for row in labels])
        ax.imshow(img, origin="lower", extent=(edges[0], edges[-1], edges[0], edges[-1]),
                  interpolation="nearest")
        for i in range(n):
            for j in range(n):
                if i + 1 < n and labels[i, j] != labels[i + 1, j]:
                    ax.plot([edges[j], edges[j + 1]], [edges[i + 1]] * 2, color="k", lw=0.6)
                if j + 1 < n and labels[i, j] != labels[i, j + 1]:
                    ax.plot([edges[j + 1]] * 2, [edges[i], edges[i + 1]], color="k", lw=0.6)
        _mark_evolved(ax, points, fontsize=6.5, lw=0.8)
        ax.set_xlim(edges[0], edges[-1])
        ax.set_ylim(edges[0], edges[-1])
        ax.set_title(name, fontsize=10)
        ax.set_xlabel(x_name)
    axes[0].set_ylabel(y_name)
    present = sorted({x for x in np.concatenate([own.ravel(), big.ravel()])}, key=_label_order)
    names = {"C": "C: collision, no goal", "-": "-: no turn, no goal"}
    handles = [Patch(facecolor=sequence_colour(x), edgecolor="0.3",
                     label=f"{names.get(x, x)}: {result['counts_same'].get(x, 0)} kept")
               for x in present]
    n_trials = result.get("trials", 1)
    handles.append(Patch(facecolor="white", edgecolor="0.3", label="differs (or no goal)"
                         if n_trials == 1 else f"differs, or reached in under\n"
                         f"{result['stable_fraction']:.0%} of {n_trials} trials"))
    if points:
        handles.append(Line2D([], [], marker="o", ls="", mfc="white", mec="black", ms=9,
                              label="evolved set k"))
    axes[2].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8.5,
                   title="sequence: cells the same\nin both", title_fontsize=9, frameon=False)
    who = result.get("controller") or {}
    run = who.get("run")
    rows = _other_rows(result)
    fig.suptitle(f"Sequence map over {plane}{rows}{',' if rows else ''} at corridor scales 1 "
                 f"and {f:g}"
                 + (f", {run} generation {who['generation'] + 1}" if run else "")
                 + f": {result['fraction_same']:.0%} of the cells keep their sequence"
                 + ("" if n_trials == 1 else f"\n(each cell's most frequent sequence of "
                                             f"{n_trials} trials in each maze)"), fontsize=12)
    return save_figure(fig, path)


# ---------------------------------------------------------------------- hierarchical vs flat
ARM_LABELS = {"hierarchical": "hierarchical network",
              "flat": "flat network, as many mutations per child",
              "flat-pretrained": "flat network, its lower part from experiment 1"}


def plot_compare_flat(summary: dict, path: str | Path) -> Path:
    """Goals found and stable goals per seed, hierarchical vs flat network; every bar labelled
    with its value (a zero bar is a stub at 0)."""
    rows = summary["runs"]
    arms = summary.get("arms", ["hierarchical", "flat"])  # older summaries: two arms
    seeds = [str(r["seed"]) for r in rows]
    x = np.arange(len(rows))
    top = max([8] + [r[net][k] for r in rows for net in arms
                     for k in ("goals_found", "stable_goals")])
    width = 0.8 / len(arms)
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red")
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9), sharey=True)
    for ax, key, title in zip(axes, ("goals_found", "stable_goals"),
                              ("goals found", "stable goals (reached in >= 70 % of trials)")):
        meds = []
        for k, (net, colour) in enumerate(zip(arms, colours)):
            dx = (k - (len(arms) - 1) / 2) * width
            vals = np.array([r[net][key] for r in rows], dtype=float)
            bars = ax.bar(x + dx, vals, width, color=colour, label=ARM_LABELS.get(net, net))
            zero = vals == 0
            if zero.any():  # a zero bar stays visible: a stub at 0
                half = width / 2 - 0.01
                ax.plot(np.array([x[zero] + dx - half, x[zero] + dx + half]),
                        np.zeros((2, int(zero.sum()))), color=colour, lw=3,
                        solid_capstyle="butt")
            ax.bar_label(bars, fontsize=8, padding=2)
            med = summary.get(f"{net}_{key}_median")
            if med is not None:
                meds.append(f"{net} {med:g}")
        if meds:
            title += "\nmedian over seeds: " + ", ".join(meds)
        ax.set_xticks(x, seeds)
        ax.set_xlabel("GA seed")
        ax.set_title(title, fontsize=10)
        ax.set_ylim(-0.15, top + 1)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("number of goals")
    fig.legend(handles=axes[0].get_legend_handles_labels()[0], loc="upper center",
               bbox_to_anchor=(0.5, 0.0), ncol=len(arms),
               fontsize=8.5, frameon=False)
    return save_figure(fig, path)


# ---------------------------------------------------------------------- stability
def plot_pick(record: dict, path: str | Path) -> Path:
    """``analyze pick``: each of the fittest of a generation by its rank, its fitness on the
    one evaluation evolution ranked it by (open) and its mean over the pick's own evaluations,
    with their spread (filled, whiskers one standard deviation); the one picked in red."""
    cands = record["candidates"]
    x = np.arange(len(cands))
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(x, [c["fitness"] for c in cands], "o", mfc="none", color="tab:blue",
            label="the evaluation evolution ranked by")
    ax.errorbar(x, [c["mean"] for c in cands], yerr=[c["sd"] for c in cands], fmt="o",
                color="black", capsize=3,
                label=f"mean of {record['evaluations']} evaluations of its own (± sd)")
    r = record["picked"]["rank"]
    ax.plot([r], [cands[r]["mean"]], "o", color="tab:red", ms=9, zorder=3, label="picked")
    ax.set_xticks(x)
    ax.set_xlabel(f"rank in generation {record['generation']}, by evolution's fitness")
    ax.set_ylabel("fitness")
    ax.set_title(f"{record['name']}: the kept controller re-picked, rank {r} of the "
                 f"{record['top']} fittest", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, fontsize=8,
              frameon=False)
    return save_figure(fig, path)


def plot_stability(result: dict, path: str | Path) -> Path:
    """Left: each set's chances of reaching each goal (a bar of stacked outcomes, in the
    sequences' fixed colours; the 95% interval of its most frequent goal as a whisker), with the
    post-evaluation's stable fraction as a line. Right: the stable-goal count the
    post-evaluation's rule gives, drawn again and again from those chances, with the count the
    run's own post-evaluation made."""
    sets, rule = result["sets"], result["rule"]
    height = max(4.4, 1.9 + 0.21 * len(sets))  # 12 sets in 4.4 inches, more sets taller
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, height),
                                 gridspec_kw={"width_ratios": [3, 2]})
    n = result["trials"]
    y = np.arange(len(sets))
    for r, yy in zip(sets, y):
        left = 0.0
        order = sorted(r["counts"], key=lambda lab: (lab != r["most_frequent"], lab == "none",
                                                     lab))
        for lab in order:
            w = r["counts"][lab] / n
            colour = NO_TURN_COLOUR if lab == "none" else sequence_colour(lab)
            ax.barh(yy, w, left=left, color=colour, edgecolor="white", lw=0.5)
            if w >= 0.09:
                ax.text(left + w / 2, yy, "no goal" if lab == "none" else lab, ha="center",
                        va="center", fontsize=7, color=_text_colour(colour))
            left += w
        if r["most_frequent"] is not None:
            lo, hi = r["interval"]
            ax.plot([lo, hi], [yy + 0.3, yy + 0.3], color="black", lw=1)
            ax.plot([r["chance"]], [yy + 0.3], "k|", ms=5)
    ax.axvline(rule["stable_fraction"], color="black", ls="--", lw=1)
    ax.set_yticks(y, [r.get("label", f"set {r['set']}") for r in sets],  # no label: older record
                  fontsize=7 if len(sets) > 16 else 8)
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel(f"share of {n} trials reaching each goal (whisker: 95% interval of the "
                  f"most frequent)", fontsize=8.5)
    held = sum(r["stable_by_estimate"] for r in sets)
    ax.set_title(f"each set's goals: {result['stable_goals_by_estimate']} distinct goals "
                 f"held at {rule['stable_fraction']:.0%} or more ({held} sets)", fontsize=10)
    seen = sorted({lab for r in sets for lab in r["counts"] if lab != "none"})
    handles = [Patch(color=sequence_colour(lab), label=lab) for lab in seen]
    if any("none" in r["counts"] for r in sets):
        handles.append(Patch(color=NO_TURN_COLOUR, label="no goal"))
    handles.append(Line2D([], [], color="black", ls="--", lw=1,
                          label=f"stable: at least {rule['stable_fraction']:.0%} of trials"))
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize=7.5,
              frameon=False, ncol=min(len(handles), 5))
    dist = np.asarray(result["stable_goals_distribution"])
    k = np.arange(len(dist))
    bars = bx.bar(k, dist, color="tab:blue", width=0.7)
    bx.bar_label(bars, labels=[f"{v:.2f}" if v >= 0.005 else "" for v in dist], fontsize=7,
                 padding=1)
    evolved = result.get("evolved_with_motor_noise")  # None: a record from before it
    other_noise = evolved is not None and evolved != result.get("motor_noise")
    own = result.get("post_eval")
    if own is not None:
        bx.axvline(own["stable_goals"], color="tab:red", lw=1.5,
                   label=f"the run's post-evaluation: {own['stable_goals']}")
        bx.legend(loc="upper left", fontsize=8, frameon=False)
    elif other_noise:
        bx.text(0.02, 0.97, "no post-evaluation to compare:\nit ran with the run's own noise",
                transform=bx.transAxes, va="top", fontsize=7.5, color="0.35")
    bx.set_xticks(k)
    bx.set_xlim(-0.6, len(dist) - 0.4)
    bx.set_ylim(0, max(0.1, dist.max() * 1.2))
    bx.set_xlabel(f"stable goals the post-evaluation's rule counts ({rule['trials']} trials a "
                  f"set)", fontsize=8.5)
    bx.set_ylabel("chance")
    target = result["stable_target"]
    chance = result["stable_goals_at_least"][str(target)]
    bx.set_title(f"mean {result['stable_goals_mean']:.2f}; at least {target} with chance "
                 f"{chance:.2f}\n"
                 f"({result['draws']:,} draws from the estimated chances)", fontsize=10)
    bx.grid(axis="y", alpha=0.3)
    c = result.get("controller", {})
    who = f"{c.get('run', 'controller')}, generation {c.get('generation', -1) + 1}"
    if "motor_noise" in result:
        noise = f"motor noise {'on' if result['motor_noise'] else 'off'}"
        if other_noise:
            noise += f" (evolved with it {'on' if evolved else 'off'})"
        who += f"; {noise}"
    fig.suptitle(f"{who}: {n} trials a set", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


# ---------------------------------------------------------------------- the retention target
def plot_retention_target(rows: list[dict], target_kept: float, target_stable: int,
                          path: str | Path, seeds: int = 5) -> Path:
    """Each row (a variant at a mark: ``label`` and ``seeds``, {seed: (stable goals, fraction
    kept at scale 2)}) on two panels sharing the rows: the fraction of stable sets kept at
    corridor scale 2 and the stable goals in the original maze, each seed a dot (green where
    that seed meets both halves of the target) and the median a black bar, the target dashed.
    A row whose medians over all ``seeds`` seeds meet both is shaded; a row with fewer seeds
    says how many."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 1.4 + 0.27 * len(rows)), sharey=True,
                             gridspec_kw={"width_ratios": [1.2, 1]})
    top = max([8] + [g for r in rows for g, _ in r["seeds"].values()])
    labels = []
    for i, row in enumerate(rows):
        vals = [row["seeds"][s] for s in sorted(row["seeds"], key=int)]
        stable = np.array([v[0] for v in vals], dtype=float)
        kept = np.array([v[1] for v in vals], dtype=float)
        meets = (kept >= target_kept) & (stable >= target_stable)
        dy = (np.arange(len(vals)) - (len(vals) - 1) / 2) * 0.13  # seeds side by side
        medians = (np.median(kept), np.median(stable))
        whole = len(vals) >= seeds
        if whole and medians[0] >= target_kept and medians[1] >= target_stable:
            for ax in axes:
                ax.axhspan(i - 0.45, i + 0.45, color="tab:green", alpha=0.15, lw=0)
        for ax, v, m in zip(axes, (kept, stable), medians):
            ax.plot([m, m], [i - 0.38, i + 0.38], color="black", lw=2.2, zorder=2)
            ax.scatter(v, i + dy, s=14, c=np.where(meets, "tab:green", "0.55"), zorder=3)
        labels.append(row["label"] + ("" if whole else
                                      f" ({len(vals)} seed{'s' * (len(vals) > 1)})"))
    axes[0].set_yticks(range(len(rows)), labels, fontsize=8)
    axes[0].set_ylim(len(rows) - 0.5, -0.5)
    for ax, line, xlabel in ((axes[0], target_kept, "stable sets kept at corridor scale 2"),
                             (axes[1], target_stable, "stable goals in the original maze")):
        ax.axvline(line, color="tab:red", ls="--", lw=1.2, zorder=1)
        ax.set_xlabel(xlabel, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
        ax.xaxis.set_label_position("top")
        ax.xaxis.tick_top()
    axes[0].set_xlim(-0.03, 1.03)
    axes[0].xaxis.set_major_formatter(lambda v, _: f"{v:.0%}")
    axes[1].set_xlim(-0.3, top + 0.3)
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    handles = [Line2D([], [], color="black", lw=2.2, label="median over the seeds"),
               Line2D([], [], ls="none", marker="o", ms=4, color="0.55", label="a seed"),
               Line2D([], [], ls="none", marker="o", ms=4, color="tab:green",
                      label="a seed at the target (both halves)"),
               Line2D([], [], color="tab:red", ls="--", lw=1.2,
                      label=f"target: {target_kept:.0%} kept, {target_stable} stable goals"),
               Patch(color="tab:green", alpha=0.15,
                     label=f"medians over {seeds} seeds at the target")]
    height = fig.get_figheight()
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("retention: each row's seeds against the target (a variant trained on "
                 "several corridor scales counted in its maze alone)", fontsize=10)
    fig.tight_layout(rect=(0, 0.5 / height, 1, 1))
    return save_figure(fig, path)
