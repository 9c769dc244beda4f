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
    ax.legend(loc="lower right", fontsize=8)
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
