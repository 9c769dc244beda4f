"""The figures on small synthetic inputs: each plot writes a PNG, and what a reader needs is
there (fixed sequence colours, visible right cells and zero bars, both thresholds, legends off
the curves, no task neurons in a T-maze title)."""
import itertools
from types import SimpleNamespace

import matplotlib.image
import numpy as np
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.text import Text

from replay import plots


def _renderer(fig):
    """A renderer to measure a saved (closed) figure's boxes with."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()  # lays the labels out at the figure's own dpi
    return canvas.get_renderer()


def _png(path):
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and min(img.shape[:2]) > 50 and img[..., :3].std() > 0.05
    return img


def _texts(fig) -> list[str]:
    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def _inside(a, b) -> bool:
    """Bounding box a overlaps b."""
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


# ---------------------------------------------------------------------- sequence colours
ALL = ["".join(p) for d in range(1, 5) for p in itertools.product("LR", repeat=d)] + ["C", "-"]


def test_sequence_colours_are_fixed_and_distinct():
    cols = {s: plots.sequence_colour(s) for s in ALL}
    assert all(plots.sequence_colour(s) == cols[s] for s in ALL)  # a function of the label
    rgb = np.array([c[:3] for c in cols.values()])
    dist = np.linalg.norm(rgb[:, None] - rgb[None], axis=-1) + np.eye(len(rgb))
    assert dist.min() > 0.04  # 32 labels, no two alike
    three = np.array([cols["".join(p)][:3] for p in itertools.product("LR", repeat=3)])
    d3 = np.linalg.norm(three[:, None] - three[None], axis=-1) + np.eye(8)
    assert d3.min() > 0.2  # the eight goals' sequences clearly apart
    assert cols["C"] == plots.COLLISION_COLOUR and cols["-"] == plots.NO_TURN_COLOUR
    assert plots.sequence_colour("") == plots.NO_TURN_COLOUR
    light = [np.mean(cols[s][:3]) for s in ("R", "RR", "RRR", "RRRR")]
    assert light == sorted(light, reverse=True)  # deeper sequences darker
    for s in ALL:
        assert all(v < 0.95 for v in cols[s][:3]) or s == "-"  # nothing white


# ---------------------------------------------------------------------- Figure 3
def _control_result(n=5, c1=None):
    values = np.linspace(0, 1, n)
    labels = np.where(values[:, None] < 0.5, "L", "R").repeat(n, axis=1)
    labels[n - 1, 0], labels[n - 2, 0] = "C", "-"
    t = {"threshold": 0.5, "below": "L", "lines_with_switch": n, "lines": n}
    return {"values": values.tolist(), "labels": labels.tolist(), "threshold_c0": t,
            "threshold_c1": c1 or {"threshold": 0.62, "below": "R", "lines_with_switch": 2,
                                   "lines": n},
            "counts": {k: int((labels == k).sum()) for k in ("L", "R", "C", "-")}}


def test_control_phase_right_cells_visible_and_both_thresholds(figures, tmp_path):
    result = _control_result()
    _png(plots.plot_control_phase(result, tmp_path / "f3.png"))
    ax = figures[-1].axes[0]
    img = ax.images[0].get_array()
    labels = np.array(result["labels"])
    right = img[labels == "R"][:, :3]
    assert (right < 0.95).any(axis=1).all()  # right cells are not white
    assert not np.allclose(img[labels == "L"][0][:3], right[0])
    lines = [(tuple(l.get_xdata()), tuple(l.get_ydata())) for l in ax.lines]
    assert ((0, 1), (0.5, 0.5)) in lines and ((0.62, 0.62), (0, 1)) in lines
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("control neuron 0: 0.50" in t for t in legend)
    assert any("control neuron 1: 0.62" in t for t in legend)
    assert {"turned left", "turned right", "collision", "no turn"} <= set(legend)
    assert len(ax.collections) >= 2  # the cell edges
    none = {"threshold": None, "below": None, "lines_with_switch": 0, "lines": 5}
    plots.plot_control_phase(_control_result(c1=none), tmp_path / "f3b.png")
    legend = [t.get_text() for t in figures[-1].axes[0].get_legend().get_texts()]
    assert any("control neuron 1: no left/right switch" in t for t in legend)


# ---------------------------------------------------------------------- Figure 5
def _task_result(labels, reached=None, evolved=True):
    labels = np.array(labels)
    n = len(labels)
    out = {"values": np.linspace(-10, 10, n).tolist(), "labels": labels.tolist(),
           "order": {k: {"observed": 0.5, "shuffled_mean": 0.25, "shuffled_std": 0.01}
                     for k in ("first_turn", "first_two_turns", "all_three_turns")},
           "counts": {}}
    if reached is not None:
        out["goal_reached"] = np.array(reached).tolist()
    if evolved:
        out["evolved_sets"] = [{"set": 0, "gamma_task0": [-9.0, 9.5]},
                               {"set": 1, "gamma_task0": [3.0, -2.0]}]
    return out


def _cell_colour(fig, labels, label):
    img = fig.axes[0].images[0].get_array()
    return tuple(np.round(img[np.array(labels) == label][0], 6))


def test_task_phase_fixed_colours_no_goal_marks_and_evolved_sets(figures, tmp_path):
    a = [["LLL", "LLR", "RRR", "RRRL"],
         ["LLL", "LR", "RRL", "RRRR"],
         ["C", "-", "RLL", "RLLR"],
         ["LRL", "LRR", "RLR", "L"]]
    reached = [[True, True, True, True], [True, False, True, True],
               [False, False, True, True], [True, True, True, False]]
    _png(plots.plot_task_phase(_task_result(a, reached), tmp_path / "a.png"))
    fa = figures[-1]
    b = [["RRR", "RRR", "LLL", "LLL"], ["C", "RLL", "LLL", "LLR"],
         ["RRR", "RLR", "RLR", "LLR"], ["RRR", "RRR", "LLL", "-"]]
    _png(plots.plot_task_phase(_task_result(b, evolved=False), tmp_path / "b.png"))
    fb = figures[-1]
    for s in ("LLL", "RRR", "LLR", "C", "-", "RLL", "RLR"):
        assert _cell_colour(fa, a, s) == _cell_colour(fb, b, s) == \
            tuple(np.round(plots.sequence_colour(s), 6))
    assert len({_cell_colour(fa, a, s) for s in set(np.ravel(a))}) == len(set(np.ravel(a)))
    ax = fa.axes[0]
    hatched = [p for p in ax.patches if p.get_hatch()]
    assert len(hatched) == 4  # the cells that reached no goal
    assert {"0", "1"} <= {t.get_text() for t in ax.texts}  # the evolved sets, numbered
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"LLL", "RRRR", "RRRL", "reached no goal", "first turn differs",
            "fourth turn differs"} <= set(legend)
    assert any(t.startswith("C:") for t in legend) and any("evolved" in t for t in legend)
    legend_box = ax.get_legend().get_window_extent(_renderer(fa))
    assert not _inside(legend_box, ax.get_window_extent(_renderer(fa)))
    cell_texts = [t for t in ax.texts if t.get_text() in np.ravel(a)]
    assert min(t.get_fontsize() for t in cell_texts) >= 4.5
    assert "evolved" not in " ".join(t.get_text() for t in fb.axes[0].get_legend().get_texts())


# ---------------------------------------------------------------------- Figures 2, 4, 6
def _scene():
    walls = SceneEntity(frame_id="world", id="maze/walls")
    goals = SceneEntity(frame_id="world", id="maze/goals")
    for x, y, w, h in ((-0.08, 0.0, 0.01, 0.5), (0.08, 0.0, 0.01, 0.5), (0.0, 0.6, 1.0, 0.01)):
        walls.cubes.append(CubePrimitive(pose=Pose(position=Vector3(x=x, y=y)),
                                         size=Vector3(x=w, y=h, z=0.05)))
    goals.cubes.append(CubePrimitive(pose=Pose(position=Vector3(x=0.4, y=0.53)),
                                     size=Vector3(x=0.15, y=0.12, z=0.01)))
    return SceneUpdate(entities=[walls, goals])


def _log(task: int = 0, steps: int = 60, turns: str = "R", goal: str | None = "R",
         maze: str = "tmaze"):
    t = np.linspace(0, 1, steps + 1)
    pose = np.stack([np.where(t < 0.5, 0, t - 0.5), np.minimum(t, 0.5), np.zeros_like(t)], 1)
    neurons = [{"step": k, "lower": {"motor": [0.9, 0.5 + 0.4 * np.sin(k / 5)], "hidden": []},
                "control": [0.5 + 0.4 * np.cos(k / 7), 0.9],
                "higher": {"task": [0.1 * (i + 1) for i in range(task)], "hidden": []}}
               for k in range(steps)]
    events = [{"step": steps // 2, "kind": "junction", "value": f"{turns[0]}:",
               "branch": turns[0], "junction": ""}]
    if goal:
        events.append({"step": steps - 5, "kind": "goal", "value": goal})
    events.append({"step": steps, "kind": "end", "value": turns})
    return SimpleNamespace(
        spec={"maze": {"name": maze}, "label": "task set 0" if task else "epoch right"},
        result={"turns": turns, "goal": goal}, metadata={"control_dt": "0.032"},
        messages={"/scene": [(0, _scene())],
                  "/state": [(k, {"pose": p.tolist()}) for k, p in enumerate(pose)],
                  "/neurons": [(k, n) for k, n in enumerate(neurons)],
                  "/events": [(e["step"], e) for e in events]})


def test_tmaze_episode_titles_units_and_legends(figures, tmp_path):
    _png(plots.plot_episode(_log(task=0), tmp_path / "t.png"))
    fig = figures[-1]
    titles = [ax.get_title() for ax in fig.axes] + [fig._suptitle.get_text()]
    assert not any("task" in t.lower() for t in titles)  # a T-maze network has none
    assert any("control neurons" in t for t in titles)
    maze, top, bottom = fig.axes
    assert maze.get_xlabel() == "x (m)" and maze.get_ylabel() == "y (m)"
    assert "(s)" in bottom.get_xlabel() and "activity" in top.get_ylabel()
    assert "tmaze maze" in maze.get_title() and "{" not in maze.get_title()
    r = _renderer(fig)
    for ax in (maze, top, bottom):  # legends beside or below, never over the curves
        assert not _inside(ax.get_legend().get_window_extent(r), ax.get_window_extent(r))
        assert not _inside(ax.get_legend().get_window_extent(r),
                           ax.xaxis.label.get_window_extent(r))
    legend = [t.get_text() for t in top.get_legend().get_texts()]
    assert any("junction passed" in t for t in legend) and "goal reached" in legend
    assert "1: R" in _texts(fig)  # the junction line, numbered with its branch
    assert "1" in [t.get_text() for t in maze.texts]  # the same number on the path


def test_eight_goal_episode_shows_task_neurons(figures, tmp_path):
    plots.plot_episode(_log(task=2, turns="LRL", goal="LRL", maze="eight-goal"),
                       tmp_path / "e.png")
    top = figures[-1].axes[1]
    assert "task" in top.get_title()
    assert {"task 0", "task 1"} <= {t.get_text() for t in top.get_legend().get_texts()}


def test_figure6_says_whether_the_sequence_was_retained(figures, tmp_path):
    orig = _log(task=2, turns="RRL", goal="RRL", maze="eight-goal")
    same = _log(task=2, steps=120, turns="RRL", goal="RRL", maze="enlarged")
    other = _log(task=2, steps=120, turns="RLL", goal="RLL", maze="enlarged")
    _png(plots.plot_figure6(orig, same, tmp_path / "kept.png", task_set=3))
    title = figures[-1]._suptitle.get_text()
    assert "task set 3" in title and "sequence retained" in title
    plots.plot_figure6(orig, other, tmp_path / "lost.png", task_set=3)
    fig = figures[-1]
    assert "NOT retained" in fig._suptitle.get_text()
    mazes = [ax for ax in fig.axes if ax.get_xlabel() == "x (m)"]
    assert len(mazes) == 2 and "original" in mazes[0].get_title() \
        and "enlarged" in mazes[1].get_title()


# ---------------------------------------------------------------------- fitness.png
def _history(n=7, quartiles=True, goals=True, as_text=False):
    rows = []
    for g in range(n):
        r = {"generation": g, "best": 2.0 + g, "mean": 1.0 + g / 2}
        if quartiles:
            r.update(q1=0.5 + g / 3, median=1.0 + g / 2, q3=1.5 + g)
        if goals:
            r["best_goals_found"] = min(8, g)
        rows.append({k: str(v) for k, v in r.items()} if as_text else r)
    return rows


def test_fitness_band_goals_axis_and_integer_generations(figures, tmp_path):
    _png(plots.plot_fitness(_history(), tmp_path / "f.png", title="eight-goal-seed0"))
    fig = figures[-1]
    ax = fig.axes[0]
    assert any(isinstance(c, PolyCollection) for c in ax.collections)  # the 25-75 % band
    assert len(fig.axes) == 2 and "goals" in fig.axes[1].get_ylabel()
    ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    legend = {t.get_text() for t in ax.get_legend().get_texts()}
    assert {"best", "mean", "median", "population 25-75 %", "goals found by the best"} <= legend
    # experiment 1, an older history without the quartile columns, rows read from CSV text
    _png(plots.plot_fitness(_history(3, quartiles=False, goals=False, as_text=True),
                            tmp_path / "g.png"))
    fig = figures[-1]
    assert len(fig.axes) == 1 and not fig.axes[0].collections
    assert {t.get_text() for t in fig.axes[0].get_legend().get_texts()} == {"best", "mean"}
    plots.plot_fitness(_history(1), tmp_path / "one.png")  # a single generation draws too
    resumed = _history(3, quartiles=False) + _history(6)[3:]  # columns added mid-run
    plots.plot_fitness(resumed, tmp_path / "r.png")
    assert any(isinstance(c, PolyCollection) for c in figures[-1].axes[0].collections)


# ---------------------------------------------------------------------- compare_flat.png
def test_compare_flat_zero_bars_visible_and_labelled(figures, tmp_path):
    runs = [{"seed": s, "hierarchical": {"goals_found": h, "stable_goals": hs},
             "flat": {"goals_found": f, "stable_goals": fs}}
            for s, h, hs, f, fs in ((1, 8, 8, 0, 0), (2, 6, 3, 4, 2))]
    summary = {"runs": runs, "hierarchical_goals_found_median": 7,
               "flat_goals_found_median": 2}
    _png(plots.plot_compare_flat(summary, tmp_path / "c.png"))
    fig = figures[-1]
    left = fig.axes[0]
    assert left.get_ylabel()
    stubs = [l for l in left.lines if np.allclose(l.get_ydata(), 0)]
    assert stubs and stubs[0].get_linewidth() >= 2  # the flat net's zero, drawn
    assert "0" in [t.get_text() for t in left.texts]  # every bar labelled with its value
    assert "median" in left.get_title()
