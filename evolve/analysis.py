"""The paper's analyses of evolved controllers, run as batched sweeps on the evaluation pool.

* :func:`control_phase` — Figure 3: T-maze trials with the two control neurons' activities
  clamped to constants on a grid over [0, 1]^2; each cell Left / Right / Collision.
* :func:`task_phase` — Figure 5: eight-goal trials over a grid of gamma_task(0); each cell the
  turn sequence, with a measure of topological order against shuffled labels.
* :func:`retention` — Experiment 3: the stable gamma_task(0) sets in the original and the
  enlarged maze.

Cells are classified from the simulator's events: "C" when the robot touched a wall (and, in the
eight-goal maze, reached no goal), else the turn sequence ("L", "RLR"; "-" for none).
"""
from __future__ import annotations

import copy

import numpy as np

from khepera_mj.controller import Controller
from evolve.evaluate import SINGLE, Trials, chunks, concat_results, make_context, run_params

COLLISION = "C"


def _stacked(controller: Controller, n: int) -> dict:
    return {k: np.repeat(np.asarray(v)[None], n, axis=0) for k, v in controller.parameters.items()}


def _sweep(pool, cfg: dict, controller: Controller, lower, n: int, controller_args: dict,
           seed: int, batch_size: int, progress: str | None = None) -> dict:
    """n single trials of one controller, split into chunks across the pool."""
    context = make_context(cfg, lower)
    params = _stacked(controller, n)
    seeds = np.tile(np.array([seed, SINGLE, 0, 0, 0, 0], dtype=np.int64), (n, 1))
    seeds[:, 3] = np.arange(n)  # each cell its own noise
    trials = Trials(np.zeros(n, int), np.zeros(n, int), np.zeros(n, int), seeds)
    heading = np.full(n, np.pi / 2)
    calls = []
    for sl in chunks(n, batch_size, getattr(pool, "workers", 1)):
        args = {k: (v[sl] if isinstance(v, np.ndarray) else
                    {g: a[sl] for g, a in v.items()} if isinstance(v, dict) else v)
                for k, v in controller_args.items()}
        calls.append((context, {k: v[sl] for k, v in params.items()}, trials.take(sl), args,
                      heading[sl]))
    return concat_results(_mapped(pool, calls, progress))


def _mapped(pool, calls, progress):
    from tqdm import tqdm
    with tqdm(total=len(calls), unit="batch", desc=progress or "sweep", disable=progress is None,
              leave=False) as bar:
        return pool.map(run_params, calls, progress=bar.update)


def control_phase(pool, cfg: dict, controller: Controller, grid: int = 21, seed: int = 0,
                  epoch: int = 0, progress: str | None = None) -> dict:
    """Figure 3. Cell [i, j]: control neuron 0 = values[i], control neuron 1 = values[j]."""
    values = np.linspace(0.0, 1.0, grid)
    c0, c1 = np.meshgrid(values, values, indexing="ij")
    clamp = np.stack([c0.ravel(), c1.ravel()], axis=1)
    cfg = copy.deepcopy(cfg)
    cfg["sim"]["stop_on_collision"] = False
    res = _sweep(pool, cfg, controller, None, len(clamp),
                 {"bias_set": np.full(len(clamp), epoch), "clamp": {"control": clamp}}, seed,
                 cfg["eval"]["batch_size"], progress)
    labels = np.where(res["collisions"] > 0, COLLISION, res["first_turn"]).reshape(grid, grid)
    return {"values": values.tolist(), "labels": labels.tolist(),
            "threshold_c0": control_threshold(values, labels, axis=0),
            "threshold_c1": control_threshold(values, labels, axis=1),
            "counts": {k: int((labels == k).sum()) for k in ("L", "R", COLLISION, "-")}}


def control_threshold(values: np.ndarray, labels: np.ndarray, axis: int = 0) -> dict:
    """Where turning switches between left and right along control neuron ``axis`` (0: the
    rows, 1: the columns), over the lines of the other neuron's values that show both turns:
    the midpoint between the last cell of one turn and the first of the other. Returns the mean
    threshold, which turn lies below it, and how many lines show a switch."""
    lab = labels if axis == 0 else labels.T
    points, below = [], []
    for j in range(lab.shape[1]):
        line = lab[:, j]
        left, right = np.flatnonzero(line == "L"), np.flatnonzero(line == "R")
        if not (len(left) and len(right)):
            continue
        if left.mean() < right.mean():  # left turns at low activities
            points.append((values[left.max()] + values[right.min()]) / 2)
            below.append("L")
        else:
            points.append((values[right.max()] + values[left.min()]) / 2)
            below.append("R")
    return {"threshold": float(np.mean(points)) if points else None,
            "below": max(set(below), key=below.count) if below else None,
            "lines_with_switch": len(points), "lines": int(lab.shape[1])}


def task_phase(pool, cfg: dict, controller: Controller, lower, grid: int = 21,
               span: tuple[float, float] = (-10.0, 10.0), seed: int = 0,
               shuffles: int = 200, progress: str | None = None) -> dict:
    """Figure 5. Cell [i, j]: gamma_task0(0) = values[i], gamma_task1(0) = values[j]."""
    values = np.linspace(span[0], span[1], grid)
    g0, g1 = np.meshgrid(values, values, indexing="ij")
    gamma = np.stack([g0.ravel(), g1.ravel()], axis=1)
    res = _sweep(pool, cfg, controller, lower, len(gamma), {"gamma_task0": gamma}, seed,
                 cfg["eval"]["batch_size"], progress)
    goal = res["goal_index"]
    labels = np.where(goal >= 0, res["turns"],
                      np.where(res["collisions"] > 0, COLLISION, res["turns"]))
    labels = labels.reshape(grid, grid)
    order = topological_order(labels, np.random.default_rng(seed), shuffles)
    reached = np.where(goal >= 0, res["turns"], "").reshape(grid, grid)
    return {"values": values.tolist(), "labels": labels.tolist(),
            "goal_reached": (reached != "").tolist(), "order": order,
            "counts": {k: int(v) for k, v in zip(*np.unique(labels, return_counts=True))}}


def topological_order(labels: np.ndarray, rng: np.random.Generator, shuffles: int = 200) -> dict:
    """Fraction of 4-neighbour cell pairs that share their first turn, first two turns and all
    three, against the same fractions after shuffling the labels over the grid."""
    def shared(lab):
        pairs = [(lab[:-1, :], lab[1:, :]), (lab[:, :-1], lab[:, 1:])]
        out = {}
        for k in (1, 2, 3):
            same, total = 0, 0
            for a, b in pairs:
                pa = np.vectorize(lambda s: s[:k] if len(s) >= k and s != COLLISION else "")(a)
                pb = np.vectorize(lambda s: s[:k] if len(s) >= k and s != COLLISION else "")(b)
                valid = (pa != "") & (pb != "")
                same += int((valid & (pa == pb)).sum())
                total += int(valid.sum())
            out[k] = same / total if total else float("nan")
        return out

    observed = shared(labels)
    flat = labels.ravel()
    base = {1: [], 2: [], 3: []}
    for _ in range(shuffles):
        s = shared(rng.permutation(flat).reshape(labels.shape))
        for k in base:
            base[k].append(s[k])
    names = {1: "first_turn", 2: "first_two_turns", 3: "all_three_turns"}
    return {names[k]: {"observed": observed[k], "shuffled_mean": float(np.nanmean(base[k])),
                       "shuffled_std": float(np.nanstd(base[k]))} for k in names}


def retention(pool, cfg: dict, controller: Controller, lower, sets: list[int], trials: int = 5,
              seed: int = 0, enlarged_steps: int = 2000, progress: str | None = None) -> dict:
    """Experiment 3: each stable set's sequence in the original and the enlarged maze."""
    out = {}
    for maze, steps in (("eight-goal", cfg["fitness"]["steps"]), ("enlarged", enlarged_steps)):
        c = copy.deepcopy(cfg)
        c["maze"]["name"], c["fitness"]["steps"] = maze, steps
        n = len(sets) * trials
        task_sets = np.repeat(np.array(sets, dtype=int), trials)
        res = _sweep(pool, c, controller, lower, n, {"task_set": task_sets}, seed,
                     c["eval"]["batch_size"], progress and f"{progress} {maze}")
        goal = res["goal_index"]
        labels = np.where(goal >= 0, res["turns"], np.where(res["collisions"] > 0,
                                                            COLLISION, res["turns"]))
        out[maze] = labels.reshape(len(sets), trials)
    rows = []
    for k, s in enumerate(sets):
        orig = _mode(out["eight-goal"][k])
        big = _mode(out["enlarged"][k])
        rows.append({"set": s, "original": orig, "enlarged": big,
                     "original_trials": out["eight-goal"][k].tolist(),
                     "enlarged_trials": out["enlarged"][k].tolist(), "retained": orig == big})
    return {"sets": rows, "retained": sum(r["retained"] for r in rows), "of": len(rows)}


def _mode(labels) -> str:
    vals, counts = np.unique(labels, return_counts=True)
    return str(vals[np.argmax(counts)])
