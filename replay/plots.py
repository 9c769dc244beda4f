"""Figures drawn with matplotlib (Agg, no screen), each written atomically as PNG."""
from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from khepera_mj.files import atomic_write_bytes  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_fitness(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Best and mean fitness per generation."""
    gens = [r["generation"] for r in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(gens, [r["best"] for r in history], label="best", color="tab:red")
    ax.plot(gens, [r["mean"] for r in history], label="mean", color="tab:blue")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)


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


def plot_episode(log, path: str | Path) -> Path:
    """The paper's Figure 2 (the trajectory in the maze) and Figure 4 (control and task neuron
    activities on top, motor outputs below) for one logged trial."""
    from matplotlib.patches import Rectangle
    import numpy as np

    spec, result = log.spec, log.result
    scene = log.messages["/scene"][0][1]
    walls, goals = _maze_rects(scene)
    pose = np.array([m["pose"] for _, m in log.messages["/state"]])
    neurons = [m for _, m in log.messages["/neurons"]]
    dt = float(log.metadata["control_dt"])
    fig = plt.figure(figsize=(12, 5.2))
    grid = fig.add_gridspec(2, 2, width_ratios=[1, 1.35], height_ratios=[1.6, 1])
    ax = fig.add_subplot(grid[:, 0])
    for x, y, w, h in walls:
        ax.add_patch(Rectangle((x, y), w, h, color="0.35"))
    for x, y, w, h in goals:
        ax.add_patch(Rectangle((x, y), w, h, color="gold", alpha=0.5))
    ax.plot(pose[:, 0], pose[:, 1], color="tab:red", lw=1.5)
    ax.plot(pose[0, 0], pose[0, 1], "o", color="tab:green", label="start")
    ax.plot(pose[-1, 0], pose[-1, 1], "s", color="tab:red", label="end")
    for _, ev in log.messages.get("/events", []):
        if ev["kind"] == "junction":
            k = ev["step"]
            ax.annotate(f"{ev['branch']} @{k}", pose[k, :2], fontsize=8, color="tab:blue")
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_title(f"{spec['maze']}: turns {result.get('turns') or '-'}, goal "
                 f"{result.get('goal') or 'none'}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2, fontsize=8)
    steps = np.arange(len(neurons))
    top = fig.add_subplot(grid[0, 1])
    control = np.array([n["control"] for n in neurons])
    for i in range(control.shape[1]):
        top.plot(steps, control[:, i], label=f"control {i}")
    task = np.array([n["higher"]["task"] for n in neurons])
    for i in range(task.shape[1] if task.ndim == 2 else 0):
        top.plot(steps, task[:, i], "--", label=f"task {i}")
    for _, ev in log.messages.get("/events", []):
        if ev["kind"] == "junction":
            top.axvline(ev["step"], color="0.6", lw=0.8)
    top.set_ylabel("activity")
    top.set_ylim(-0.02, 1.02)
    top.set_title("control and task neurons (Fig. 4 top)")
    top.legend(fontsize=8, ncol=2, loc="upper right")
    bottom = fig.add_subplot(grid[1, 1], sharex=top)
    motor = np.array([n["lower"]["motor"] for n in neurons])
    bottom.plot(steps, motor[:, 0], label="motor left")
    bottom.plot(steps, motor[:, 1], label="motor right")
    bottom.set_ylim(-0.02, 1.02)
    bottom.set_xlabel(f"control step ({dt * 1000:.0f} ms)")
    bottom.set_ylabel("activity")
    bottom.set_title("motor output neurons (Fig. 4 bottom)")
    bottom.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)


TURN_COLOURS = {"L": "black", "R": "white", "C": "0.55", "-": "lightsteelblue"}


def plot_control_phase(result: dict, path: str | Path) -> Path:
    """Figure 3: turn direction over the clamped activities of control neurons 1 (x) and 0 (y);
    black = left, white = right, grey = collision, blue = no turn."""
    import numpy as np
    from matplotlib.colors import ListedColormap
    values = np.array(result["values"])
    labels = np.array(result["labels"])
    keys = list(TURN_COLOURS)
    idx = np.vectorize(keys.index)(labels)
    step = values[1] - values[0] if len(values) > 1 else 1.0
    ext = (values[0] - step / 2, values[-1] + step / 2)
    fig, ax = plt.subplots(figsize=(5.2, 5))
    ax.imshow(idx, origin="lower", cmap=ListedColormap([TURN_COLOURS[k] for k in keys]),
              vmin=-0.5, vmax=len(keys) - 0.5, extent=(*ext, *ext), interpolation="nearest")
    ax.set_xlabel("control neuron 1 activity")
    ax.set_ylabel("control neuron 0 activity")
    # the left/right boundary along the neuron whose activity switches the turn in more lines
    key, line = max((("threshold_c0", ax.axhline), ("threshold_c1", ax.axvline)),
                    key=lambda kl: result[kl[0]]["lines_with_switch"])
    if result[key]["threshold"] is not None:
        line(result[key]["threshold"], color="tab:red", ls="--", lw=1)
    c = result["counts"]
    ax.set_title(f"Fig. 3: left {c['L']}, right {c['R']}, collision {c['C']}, none {c['-']}",
                 fontsize=10)
    from matplotlib.patches import Patch
    ax.legend(handles=[Patch(facecolor=TURN_COLOURS[k], edgecolor="k", label=n) for k, n in
                       (("L", "left"), ("R", "right"), ("C", "collision"), ("-", "no turn"))],
              loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4, fontsize=8)
    return save_figure(fig, path)


def plot_task_phase(result: dict, path: str | Path) -> Path:
    """Figure 5: the turn sequence over gamma_task(0) (x: task neuron 1, y: task neuron 0),
    with boundaries between cells of different first (thick), second (solid) and third
    (dashed) turns."""
    import numpy as np
    values = np.array(result["values"])
    labels = np.array(result["labels"])
    n = len(values)
    seqs = sorted({s for s in labels.ravel() if s not in ("C", "-")})
    palette = [plt.get_cmap("tab10")(i) for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)]  # no grey
    palette += [plt.get_cmap("Set3")(i) for i in range(12)]
    colours = {s: palette[i % len(palette)] for i, s in enumerate(seqs)}
    colours.update({"C": (0.55, 0.55, 0.55, 1.0), "-": (0.85, 0.88, 0.95, 1.0)})
    img = np.array([[colours.get(s, (1, 1, 1, 1)) for s in row] for row in labels])
    fig, ax = plt.subplots(figsize=(7.5, 7))
    ax.imshow(img, origin="lower", extent=(-0.5, n - 0.5, -0.5, n - 0.5), interpolation="nearest")
    if n <= 25:
        for i in range(n):
            for j in range(n):
                ax.text(j, i, labels[i, j], ha="center", va="center", fontsize=5.5)

    def prefix(s, k):
        return s[:k] if len(s) >= k and s != "C" else s

    styles = {1: dict(lw=2.6, ls="-"), 2: dict(lw=1.2, ls="-"), 3: dict(lw=0.8, ls="--")}
    for k in (3, 2, 1):  # thick lines last, on top
        for i in range(n):
            for j in range(n):
                if i + 1 < n and prefix(labels[i, j], k) != prefix(labels[i + 1, j], k):
                    ax.plot([j - 0.5, j + 0.5], [i + 0.5, i + 0.5], color="k", **styles[k])
                if j + 1 < n and prefix(labels[i, j], k) != prefix(labels[i, j + 1], k):
                    ax.plot([j + 0.5, j + 0.5], [i - 0.5, i + 0.5], color="k", **styles[k])
    ticks = np.linspace(0, n - 1, 5)
    ax.set_xticks(ticks, [f"{values[int(round(t))]:.0f}" for t in ticks])
    ax.set_yticks(ticks, [f"{values[int(round(t))]:.0f}" for t in ticks])
    ax.set_xlabel("initial state of task neuron 1, γ_task1(0)")
    ax.set_ylabel("initial state of task neuron 0, γ_task0(0)")
    o = result["order"]
    ax.set_title("Fig. 5: neighbours sharing first / two / three turns: "
                 + " / ".join(f"{o[k]['observed']:.2f}" for k in o)
                 + "\n(shuffled: " + " / ".join(f"{o[k]['shuffled_mean']:.2f}" for k in o) + ")",
                 fontsize=9)
    return save_figure(fig, path)


def plot_compare_flat(summary: dict, path: str | Path) -> Path:
    """Goals found and stable goals per seed, hierarchical vs flat network."""
    import numpy as np
    rows = summary["runs"]
    seeds = [str(r["seed"]) for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, key, title in zip(axes, ("goals_found", "stable_goals"),
                              ("goals found", "stable goals (>= 70%)")):
        ax.bar(x - 0.2, [r["hierarchical"][key] for r in rows], 0.4, label="hierarchical")
        ax.bar(x + 0.2, [r["flat"][key] for r in rows], 0.4, label="flat")
        ax.set_xticks(x, seeds)
        ax.set_xlabel("seed")
        ax.set_title(title)
        ax.set_ylim(0, 8.5)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend()
    return save_figure(fig, path)
