"""The paper's analyses of evolved controllers, run as batched sweeps on the evaluation pool.

* :func:`control_phase` — Figure 3: T-maze trials with the two control neurons' activities
  clamped to constants on a grid over [0, 1]^2; each cell Left / Right / Collision.
* :func:`task_phase` — Figure 5: eight-goal trials over a grid of gamma_task(0); each cell the
  turn sequence, with a measure of topological order against shuffled labels.
* :func:`scale_map` — Figure 5's map in the run's maze and at another corridor scale, cell
  by cell: the initial states whose sequence survives the change.
* :func:`retention` — Experiment 3: the stable gamma_task(0) sets in the run's own maze and in
  that maze with every corridor length doubled.
* :func:`stability` — how much of the post-evaluation's stable-goal count is chance: each task
  set's goal estimated from many trials, and the post-evaluation's rule re-drawn from it.

Every sweep runs in the run's own maze (its full parameters, whatever its depth, scale or
width) unless said otherwise.

Cells are classified from the simulator's events: "C" when the robot touched a wall (and, in the
eight-goal maze, reached no goal), else the turn sequence ("L", "RLR"; "-" for none).
"""
from __future__ import annotations

import dataclasses
import json
import statistics
from pathlib import Path

import numpy as np
from tqdm import tqdm

from khepera_mj.controller import Controller, load_controller, set_target
from khepera_mj.files import atomic_write_text
from khepera_mj.maze import enlarged
from replay.log import read_log
from evolve.config import Config
from evolve.episodes import default_seed, trial_spec, write_episode
from evolve.evaluate import (SINGLE, Evaluator, Trials, chunks, concat_results, make_context,
                             run_params)
from evolve.run import Run, RunError, load_run, post_evaluate, read_run_config
from evolve.tasks import epoch_label

COLLISION = "C"


def _stacked(controller: Controller, n: int) -> dict:
    return {k: np.repeat(np.asarray(v)[None], n, axis=0) for k, v in controller.parameters.items()}


def _sweep(pool, cfg: Config, controller: Controller, lower, n: int, controller_args: dict,
           seed: int, batch_size: int, progress: str | None = None, maze: dict | None = None,
           steps: int | None = None) -> dict:
    """n single trials of one controller, split into chunks across the pool (in ``maze``, a
    maze description, for ``steps`` steps, when given)."""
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
                      heading[sl], maze, steps))
    return concat_results(_mapped(pool, calls, progress))


def cell_labels(res: dict) -> np.ndarray:
    """Each trial's label in a sweep: the goal's sequence when it reached one, else "C" after
    a wall contact, else the turns it took ("-" for none)."""
    return np.where(res["goal_index"] >= 0, res["turns"],
                    np.where(res["collisions"] > 0, COLLISION, res["turns"]))


def _mapped(pool, calls, progress):
    with tqdm(total=len(calls), unit="batch", desc=progress or "sweep", disable=progress is None,
              leave=False) as bar:
        return pool.map(run_params, calls, progress=bar.update)


def control_phase(pool, cfg: Config, controller: Controller, grid: int = 21, seed: int = 0,
                  epoch: int = 0, progress: str | None = None) -> dict:
    """Figure 3. Cell [i, j]: control neuron 0 = values[i], control neuron 1 = values[j];
    the controller's other parameter sets take row ``epoch``."""
    values = np.linspace(0.0, 1.0, grid)
    c0, c1 = np.meshgrid(values, values, indexing="ij")
    clamp = np.stack([c0.ravel(), c1.ravel()], axis=1)
    cfg = cfg.replace(sim={"stop_on_collision": False})
    select = {name: np.full(len(clamp), epoch) for name in controller.sets}
    res = _sweep(pool, cfg, controller, None, len(clamp),
                 {"select": select, "clamp": {"control": clamp}}, seed,
                 cfg.eval.batch_size, progress)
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


GAMMA_PLANE = "gamma_task0_sets"  # Figure 5's plane: the task neurons' initial states


def plane_tag(plane: str) -> str:
    """What a map over ``plane`` adds to its file names: nothing for Figure 5's, else the
    set's name ("-task-bias" for task_bias_sets)."""
    return "" if plane == GAMMA_PLANE else "-" + plane.removesuffix("_sets").replace("_", "-")


def check_plane(controller: Controller, plane: str) -> None:
    """A map's plane is one of the controller's parameter sets with two columns."""
    sets = {k: v for k, v in controller.sets.items() if np.shape(v)[-1] == 2}
    if plane not in sets:
        raise ValueError(f"--plane {plane}: this controller carries no two-column parameter "
                         f"set of that name; choose one of {', '.join(sets) or 'none'}")


def plane_span(cfg: Config, plane: str) -> tuple[float, float]:
    """A map's default range: Figure 5's [-10, 10] over gamma_task(0); over another set, the
    range its genome block decodes to."""
    if plane == GAMMA_PLANE:
        return -10.0, 10.0
    ranges = cfg.genome.ranges()
    kind = "bias" if set_target(plane)[0] == "theta" else "gamma_task0"
    return tuple(float(v) for v in ranges.get(plane, ranges[kind])[:2])


def sequence_grid(pool, cfg: Config, controller: Controller, lower, values0, values1,
                  seed: int = 0, progress: str | None = None, scale: float = 1.0,
                  trials: int = 1, epoch: int = 0,
                  plane: str = GAMMA_PLANE) -> tuple[np.ndarray, np.ndarray]:
    """Figure 5's sweep: (labels, goal reached) over a grid of gamma_task(0), each
    (len(values0), len(values1), trials), each trial its own noise; cell [i, j] is
    gamma_task0(0) = values0[i], gamma_task1(0) = values1[j], its label a goal's sequence, else
    "C" after a wall contact, else the turns taken ("-" for none). With ``scale``, in the run's
    maze with every corridor length times ``scale`` and trials as many times longer (as
    :func:`retention`'s). The controller's other parameter sets (a held bias) take row
    ``epoch``. With ``plane`` another of its two-column sets (``task_bias_sets``, a held bias
    on the task neurons), cell [i, j] gives that set the row (values0[i], values1[j]) and
    every other set, gamma_task(0)'s too, row ``epoch``."""
    g0, g1 = np.meshgrid(np.asarray(values0, float), np.asarray(values1, float), indexing="ij")
    grid = np.repeat(np.stack([g0.ravel(), g1.ravel()], axis=1), trials, axis=0)
    maze, steps = (None, None) if scale == 1.0 else _scaled(cfg, scale)
    check_plane(controller, plane)
    if plane == GAMMA_PLANE:
        select = {name: np.full(len(grid), epoch) for name in controller.sets
                  if set_target(name)[0] == "theta"}
        args = {"initial": {"task": grid}} | ({"select": select} if select else {})
    else:  # the plane's set holds the grid's rows, one a trial
        controller = dataclasses.replace(controller,
                                         parameters={**controller.parameters, plane: grid})
        args = {"select": {name: np.arange(len(grid)) if name == plane
                           else np.full(len(grid), epoch) for name in controller.sets}}
    res = _sweep(pool, cfg, controller, lower, len(grid), args, seed,
                 cfg.eval.batch_size, progress, maze=maze and maze.to_dict(), steps=steps)
    shape = (*g0.shape, trials)
    reached = (np.where(res["goal_index"] >= 0, res["turns"], "") != "").reshape(shape)
    return np.asarray(cell_labels(res)).astype(str).reshape(shape), reached


def _scaled(cfg: Config, scale: float):
    """The run's maze with every corridor length times ``scale``, and its trial length: as
    many times the run's steps."""
    return enlarged(cfg.maze.params(), scale), int(round(cfg.fitness.steps * scale))


def _cell_modes(labels: np.ndarray, reached: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each cell's most frequent label over its trials (the last axis) and the fraction of
    its trials that reached a goal with it."""
    modes = np.array([[_mode(cell) for cell in row] for row in labels])
    share = ((labels == modes[..., None]) & reached).mean(axis=-1)
    return modes, share


def _evolved_sets(controller: Controller, plane: str = GAMMA_PLANE) -> list[dict]:
    """The controller's own evolved sets, each its row of the map's plane: [gamma_task0(0),
    gamma_task1(0)] ("gamma_task0"), or of another plane's set ("point")."""
    evolved = np.asarray(controller.parameters.get(plane, np.zeros((0, 2))))
    key = "gamma_task0" if plane == GAMMA_PLANE else "point"
    return [{"set": k, key: [float(v) for v in row]}
            for k, row in enumerate(evolved.reshape(len(evolved), -1))]


def label_counts(labels: np.ndarray) -> dict:
    """How many cells hold each label."""
    return {str(k): int(v) for k, v in zip(*np.unique(labels, return_counts=True))}


def task_phase(pool, cfg: Config, controller: Controller, lower, grid: int = 21,
               span: tuple[float, float] = (-10.0, 10.0), seed: int = 0,
               shuffles: int = 200, progress: str | None = None,
               plane: str = GAMMA_PLANE, epoch: int = 0) -> dict:
    """Figure 5. Cell [i, j]: gamma_task0(0) = values[i], gamma_task1(0) = values[j] (or the
    row of ``plane``'s set, the other sets at row ``epoch``: :func:`sequence_grid`)."""
    values = np.linspace(span[0], span[1], grid)
    labels, reached = sequence_grid(pool, cfg, controller, lower, values, values, seed,
                                    progress, plane=plane, epoch=epoch)
    labels, reached = labels[..., 0], reached[..., 0]
    return {"values": values.tolist(), "labels": labels.tolist(), "goal_reached":
            reached.tolist(), "order": topological_order(labels, np.random.default_rng(seed),
                                                          shuffles),
            "counts": label_counts(labels), "plane": plane, "task_set": epoch,
            "evolved_sets": _evolved_sets(controller, plane)}


EXPERIMENT3_SCALE = 2.0  # the corridor scale of experiment 3's enlarged maze


def scale_map(pool, cfg: Config, controller: Controller, lower, grid: int = 21,
              span: tuple[float, float] = (-10.0, 10.0), seed: int = 0,
              scale: float = EXPERIMENT3_SCALE,
              trials: int = 1, progress: str | None = None, plane: str = GAMMA_PLANE,
              epoch: int = 0) -> dict:
    """Figure 5's map in the run's maze and at corridor scale ``scale``, cell by cell: where
    over gamma_task(0) (or ``plane``: :func:`sequence_grid`) a set takes the same sequence in
    both mazes. Retention measures the evolved sets; this is what selection at both scales
    has to choose from: the sequences some initial state keeps (``counts_same``), and how
    much of the map keeps its sequence (``fraction_same``). With ``trials`` a cell, its label
    in each maze is its most frequent sequence (``share``: the fraction of its trials that
    reached that goal), and it keeps its sequence when the two are the same and each is
    reached in ``post_eval.stable_fraction`` of its trials, the post-evaluation's rule for a
    stable set; with one trial, when the trial in each maze reaches the same goal."""
    rule = cfg.post_eval.stable_fraction
    values, maps = np.linspace(span[0], span[1], grid), []
    for f in (1.0, scale):
        labels, reached = sequence_grid(pool, cfg, controller, lower, values, values, seed,
                                        progress and f"{progress} x{f:g}", f, trials,
                                        epoch, plane)
        maps.append(_cell_modes(labels, reached))
    (own, share), (big, share_big) = maps
    same = (own == big) & (share >= rule) & (share_big >= rule)
    return {"values": values.tolist(), "scale": scale, "trials": trials,
            "stable_fraction": rule,
            "labels": own.tolist(), "labels_scaled": big.tolist(),
            "goal_reached": (share > 0).tolist(), "goal_reached_scaled": (share_big > 0).tolist(),
            "share": share.tolist(), "share_scaled": share_big.tolist(),
            "same": same.tolist(), "cells_same": int(same.sum()),
            "fraction_same": float(same.mean()),
            "counts": label_counts(own), "counts_scaled": label_counts(big),
            "counts_same": label_counts(own[same]), "plane": plane, "task_set": epoch,
            "evolved_sets": _evolved_sets(controller, plane)}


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


RETENTION_SCALES = (1.5, 2.0, 3.0)


def retention(pool, cfg: Config, controller: Controller, lower, sets: list[int], trials: int = 5,
              seed: int = 0, scales: tuple[float, ...] = RETENTION_SCALES,
              progress: str | None = None) -> dict:
    """Experiment 3 and beyond: each stable set's sequence in the run's maze and in the same
    maze with every corridor length times each of ``scales`` (trials as many times longer: the
    paper's enlarged maze is scale 2 with 2000 steps). ``retained``/``of``/``sets`` are scale
    2's, as experiment 3 reports; ``scales`` has every scale's count and fraction."""
    own = cfg.maze.params()
    mazes = {"original": (own, cfg.fitness.steps)}
    for f in scales:
        mazes[f"x{f:g}"] = _scaled(cfg, f)
    out = {}
    # a set is one of the task's epochs, selected as the task's evaluation selects it
    epochs = np.repeat(np.array(sets, dtype=int), trials)
    args = Evaluator(cfg).task.controller_args(epochs)
    for key, (maze, steps) in mazes.items():
        res = _sweep(pool, cfg, controller, lower, len(epochs), args, seed, cfg.eval.batch_size,
                     progress and f"{progress} {key}", maze=maze.to_dict(), steps=steps)
        out[key] = cell_labels(res).reshape(len(sets), trials)
    by_scale = {}
    for f in scales:
        key = f"x{f:g}"
        rows = []
        for k, s in enumerate(sets):
            orig, big = _mode(out["original"][k]), _mode(out[key][k])
            rows.append({"set": s, "original": orig, "enlarged": big,
                         "original_trials": out["original"][k].tolist(),
                         "enlarged_trials": out[key][k].tolist(), "retained": orig == big})
        kept = sum(r["retained"] for r in rows)
        by_scale[f"{f:g}"] = {"retained": kept, "of": len(rows),
                              "fraction": kept / len(rows) if rows else 0.0, "sets": rows,
                              "maze": mazes[key][0].to_dict(), "steps": mazes[key][1]}
    main = by_scale.get("2", next(iter(by_scale.values())))
    return {"sets": main["sets"], "retained": main["retained"], "of": main["of"],
            "scales": by_scale,
            "mazes": {"original": own.to_dict(), "enlarged": main["maze"]}}


def stability(pool, cfg: Config, controller: Controller, lower, trials: int = 100,
              seed: int = 0, draws: int = 20000, progress: str | None = None) -> dict:
    """How far the post-evaluation's stable-goal count is the controller's and how far the
    luck of its few trials. Every task set runs ``trials`` trials (fresh noise, the run's maze),
    which estimate its chance of reaching each goal (with a 95% Wilson interval for its most
    frequent one); then the post-evaluation's rule, ``post_eval.trials`` trials a set and
    stable at ``post_eval.stable_fraction`` of them, is drawn ``draws`` times from those chances
    (seeded, so the answer is reproducible): the distribution of the stable-goal count the rule
    gives this controller, and the chance of at least k stable goals for every k. The chances
    are the estimates themselves (a plug-in), so their own uncertainty is in the intervals, not
    in the distribution."""
    evaluator = Evaluator(cfg)
    task = evaluator.task
    labels, n_sets = list(task.labels), task.n_epochs  # a set: one of the task's epochs
    epochs = np.repeat(np.arange(n_sets), trials)
    res = _sweep(pool, cfg, controller, lower, len(epochs), task.controller_args(epochs), seed,
                 cfg.eval.batch_size, progress)
    goal = np.asarray(res["goal_index"]).reshape(n_sets, trials)
    # outcome k < len(labels): goal k; the last column: no goal
    counts = np.stack([np.bincount(np.where(g >= 0, g, len(labels)), minlength=len(labels) + 1)
                       for g in goal])
    chances = counts / trials
    n_rule, rule = cfg.post_eval.trials, cfg.post_eval.stable_fraction
    rng = np.random.default_rng(seed)
    n_stable, n_found = rule_draws(chances, n_rule, rule, draws, rng)
    # the evaluation's own fitness, drawn the same way (one maze only: the sweep runs there)
    fitness = fitness_draws(task, goal, task.trials, draws, rng) \
        if evaluator.variants is None else None
    dist = np.bincount(n_stable, minlength=len(labels) + 1) / draws
    sets = []
    for i in range(n_sets):
        k = int(np.argmax(counts[i, :len(labels)]))
        p = float(chances[i, k]) if counts[i, k] else 0.0
        sets.append({"set": i, "label": epoch_label(task, i),
                     "most_frequent": labels[k] if counts[i, k] else None,
                     "chance": p, "interval": _wilson(int(counts[i, k]), trials),
                     "stable_by_estimate": bool(counts[i, k] and p >= rule),
                     "counts": {**{lab: int(c) for lab, c in zip(labels, counts[i]) if c},
                                **({"none": int(counts[i, -1])} if counts[i, -1] else {})}})
    goals_estimate = {r["most_frequent"] for r in sets if r["stable_by_estimate"]}
    return {"trials": trials, "draws": draws, "rule": {"trials": n_rule, "stable_fraction": rule},
            "labels": labels, "sets": sets,
            "stable_goals_by_estimate": len(goals_estimate),
            "stable_target": stable_target(len(labels)),
            "goals_found": len({lab for lab, c in zip(labels, counts.sum(axis=0)) if c}),
            "stable_goals_distribution": dist.tolist(),
            "stable_goals_mean": float(n_stable.mean()),
            "stable_goals_at_least": {str(k): float(dist[k:].sum())
                                      for k in range(len(labels) + 1)},
            "goals_found_mean": float(n_found.mean()), "fitness": fitness}


def stable_target(n_goals: int) -> int:
    """The stable-goal count a controller of ``n_goals`` goals is measured against: three
    quarters of them, the 6 of 8 of the run the paper analyses (SPEC section 8) and the 12 of
    16 BEYOND.md's sixteen-goal runs aim at."""
    return -(-3 * n_goals // 4)


def fitness_draws(task, goal: np.ndarray, n_trials: int, draws: int,
                  rng: np.random.Generator) -> dict:
    """What evolution sees of this controller: the task's own fitness of ``draws``
    evaluations, each of ``n_trials`` trials a set drawn (with replacement) from ``goal``
    (sets, trials: the goal index each trial reached, -1 for none); its mean and spread from
    one evaluation to the next."""
    n_sets, n = goal.shape
    picked = goal[np.arange(n_sets)[None, :, None], rng.integers(n, size=(draws, n_sets, n_trials))]
    individual = np.repeat(np.arange(draws), n_sets * n_trials)
    epoch = np.tile(np.repeat(np.arange(n_sets), n_trials), draws)
    res = {"goal_index": picked.ravel(), "unstable": np.zeros(picked.size, dtype=bool)}
    fit, _ = task.fitness(individual, epoch, res, draws)
    return {"trials_per_set": n_trials, "mean": float(fit.mean()), "sd": float(fit.std()),
            "quantiles": {q: float(np.quantile(fit, float(q))) for q in ("0.05", "0.5", "0.95")}}


def stability_summary(results: dict, stable: int | None = None, seeds: int = 3) -> dict:
    """Per run (``results``: key -> ``analyze stability``'s result), the stable goals held by a
    set at the rule's fraction by the estimate, and the chance that the post-evaluation's rule
    counts at least ``stable`` (default the runs' :func:`stable_target`: 6 in the eight-goal
    maze, 12 in the sixteen-goal one); and the chance that at least ``seeds`` of the runs do
    so (independent runs: the Poisson-binomial tail)."""
    if stable is None:
        # a record made before it stored its target gets it as the analysis makes it
        targets = {r.get("stable_target", stable_target(len(r["labels"])))
                   for r in results.values()}
        if len(targets) > 1:
            both = " and ".join(map(str, sorted(targets)))
            raise RunError(f"these runs are measured against {both} stable goals (mazes of "
                           f"different sizes): their own files are written; for the chance "
                           f"over runs, give runs of one maze")
        stable = targets.pop()
    per = {str(k): {"stable_goals_by_estimate": r["stable_goals_by_estimate"],
                    "stable_goals_mean": r["stable_goals_mean"],
                    f"chance_at_least_{stable}": r["stable_goals_at_least"].get(str(stable), 0.0),
                    "post_eval_stable_goals": (r.get("post_eval") or {}).get("stable_goals"),
                    "fitness_mean": (r.get("fitness") or {}).get("mean"),
                    "generation": r["controller"]["generation"] + 1}
           for k, r in results.items()}
    est = [r["stable_goals_by_estimate"] for r in per.values()]
    dist = np.array([1.0])  # the number of runs reaching ``stable``, by convolution
    for r in per.values():
        p = r[f"chance_at_least_{stable}"]
        dist = np.convolve(dist, [1 - p, p])
    return {"runs": per, "stable_target": stable, "runs_target": seeds,
            f"expected_runs_with_{stable}": float(sum(
                r[f"chance_at_least_{stable}"] for r in per.values())),
            f"chance_{seeds}_or_more_runs_with_{stable}": float(dist[seeds:].sum()),
            "stable_goals_by_estimate": {"median": statistics.median(est), "min": min(est),
                                         "max": max(est), "n": len(est), "of": len(est)}}


def rule_draws(chances: np.ndarray, n_rule: int, rule: float, draws: int,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The post-evaluation's rule drawn ``draws`` times: ``chances`` (sets, goals + 1) each
    set's chance of each goal (the last column: none); each draw gives every set ``n_rule``
    trials, takes its most frequent goal (the first of a tie, as the post-evaluation does) as
    stable if it has at least ``rule`` of them, and counts the distinct stable goals and the
    goals found. Returns the two counts, (draws,) each."""
    n_goals = chances.shape[1] - 1
    stable = np.zeros((draws, n_goals), dtype=bool)
    found = np.zeros((draws, n_goals), dtype=bool)
    rows = np.arange(draws)
    for p in chances:
        c = rng.multinomial(n_rule, p, size=draws)[:, :n_goals]
        top = np.argmax(c, axis=1)
        ok = c[rows, top] / n_rule >= rule
        stable[rows[ok], top[ok]] = True
        found |= c > 0
    return stable.sum(axis=1), found.sum(axis=1)


def _wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """The 95% Wilson score interval of a binomial proportion k / n."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [float(max(0.0, centre - half)), float(min(1.0, centre + half))]


def _mode(labels) -> str:
    vals, counts = np.unique(labels, return_counts=True)
    return str(vals[np.argmax(counts)])


# ---------------------------------------------------------------------- on run folders
ANALYSES = ("control-phase", "task-phase", "scale-map", "retention", "stability")
FIGURE = {"control-phase": "fig3", "task-phase": "fig5", "scale-map": "scale_map",
          "retention": "fig6", "stability": "stability"}
NEEDS = {"control-phase": ("control_bias_sets", "a tmaze run"),
         "task-phase": ("gamma_task0_sets", "an eight-goal run"),
         "scale-map": ("gamma_task0_sets", "an eight-goal run"),
         "retention": ("gamma_task0_sets", "an eight-goal run"),
         "stability": ("gamma_task0_sets", "an eight-goal run")}
TRIALS = {"retention": 5, "stability": 100, "scale-map": 1}  # the default trials per set


def output_paths(name: str, base: Path, out: str | Path | None = None,
                 json_path: str | Path | None = None, tag: str = "") -> list[Path]:
    """The files an analysis writes: its figure (``out``, default ``BASE/fig3.png``,
    ``fig5.png``, ``fig6.png`` or ``stability.png``), its numbers (``json_path``, default
    ``BASE/control_phase.json``, ``task_phase.json``, ``retention.json`` or
    ``stability.json``) and, for
    retention, the two logs of Figure 6 (``BASE/fig6_original.mcap``, ``fig6_enlarged.mcap``).
    ``tag`` goes before each default name's extension (``-gen3-ind0``: a past individual)."""
    paths = [Path(out) if out else base / f"{FIGURE[name]}{tag}.png",
             Path(json_path) if json_path else base / f"{name.replace('-', '_')}{tag}.json"]
    if name == "retention":
        paths += [base / f"fig6_{key}{tag}.mcap" for key in ("original", "enlarged")]
    return paths


def refuse_existing(paths: list[Path], force: bool) -> None:
    """An analysis overwrites nothing unless told to (``--force``)."""
    existing = [p for p in paths if p.exists()]
    if existing and not force:
        raise RunError(f"{existing[0]} exists; give --force to overwrite it (or --out / --json "
                       f"for other files)")


def analyze(name: str, run_dir: str | Path, pool, *, grid: int = 21,
            span: tuple[float, float] | None = None, trials: int | None = None, seed: int = 0,
            out: str | Path | None = None, json_path: str | Path | None = None,
            progress: str | None = None, generation: int | None = None,
            individual: int | None = None, force: bool = False,
            motor_noise: bool | None = None, scale: float | None = None,
            plane: str | None = None, task_set: int | None = None,
            original_maze: bool = False) -> tuple[dict, str, list[Path]]:
    """One of the paper's analyses on a run folder (or a controller JSON with its config
    beside it): the sweep, its figure and its numbers. ``generation`` (and ``individual``,
    default its fittest): a past individual of the run, from its ``run.sqlite``.
    ``motor_noise`` (stability only): the motor noise on or off whatever the run had, its
    files named ``-motor-noise-on`` / ``-off`` (and compared with no post-evaluation). Returns
    (result, a one-line summary, the files written: :func:`output_paths`). Files that exist
    are refused before the sweep, unless ``force``. ``trials``: per set and maze (retention,
    default 5), per set (stability, default 100) or per cell and maze (scale-map, default 1).
    ``scale``: scale-map's corridor scale (default experiment 3's, 2). ``plane`` (task-phase
    and scale-map): the parameter set the map sweeps (default gamma_task0_sets, Figure 5's),
    its files named ``-PLANE`` (``-task-bias`` for task_bias_sets); ``span`` defaults to
    [-10, 10] over gamma_task(0), Figure 5's, and to the genome's range over another set.
    ``task_set`` (the same maps): the row the controller's other sets take (default 0), its
    files named ``-setK``. ``original_maze`` (retention of a run trained on several corridor
    scales): its stable sets and stable goals from a post-evaluation in the run's maze alone,
    as a run of one maze has them, not from its own post-evaluation, whose trials alternate the
    scales (a set stable there already reaches its goal at scale 2, and a goal held at scale 1
    only is not counted); files named ``-original-maze``."""
    trials = trials or TRIALS.get(name, 5)
    controller, cfg, folder = load_run(run_dir, generation, individual)
    base = folder or Path(run_dir).parent
    lower_path = base / "lower.json"
    lower = load_controller(lower_path) if lower_path.exists() else None
    need, what = NEEDS[name]
    if need not in controller.parameters:
        raise RunError(f"{run_dir}: {name} needs {what} (a controller with {need}); this one "
                       f"carries {', '.join(controller.sets) or 'no parameter sets'}")
    tag = "" if generation is None else \
        f"-gen{generation}-ind{controller.provenance['individual']}"
    maps = name in ("task-phase", "scale-map")
    if (plane is not None or task_set is not None) and not maps:
        raise ValueError(f"plane and task_set are for task-phase and scale-map, not {name}")
    plane, task_set = plane or GAMMA_PLANE, task_set or 0
    if maps:
        try:
            check_plane(controller, plane)
        except ValueError as e:
            raise RunError(f"{run_dir}: {e}") from None
        n_sets = min(len(v) for v in controller.sets.values())
        if not 0 <= task_set < n_sets:
            raise RunError(f"{run_dir}: --task-set {task_set}: this controller carries sets "
                           f"0-{n_sets - 1}")
        tag += plane_tag(plane) + (f"-set{task_set}" if task_set else "")
        span = span or plane_span(cfg, plane)
    if original_maze:
        if name != "retention":
            raise ValueError(f"original_maze is for retention, not {name}")
        if len(getattr(cfg.fitness, "scales", ())) < 2:
            raise RunError(f"{run_dir}: --original-maze is for a run trained on several "
                           f"corridor scales (fitness.scales); this one has one maze: leave it "
                           f"out")
        cfg = cfg.replace(fitness={"scales": [1.0], "partial_credit": 0.0})
        tag += "-original-maze"
    evolved_noise = cfg.sim.motor_noise
    if motor_noise is not None:
        if name != "stability":
            raise ValueError(f"motor_noise is for stability, not {name}")
        cfg = cfg.replace(sim={"motor_noise": motor_noise})
        tag += f"-motor-noise-{'on' if motor_noise else 'off'}"
    paths = output_paths(name, base, out, json_path, tag)
    refuse_existing(paths, force)
    figure, js = paths[:2]
    from replay import plots  # lazy (replay/plots.py)
    if name == "control-phase":
        result = control_phase(pool, cfg, controller, grid=grid, seed=seed, progress=progress)
        plots.plot_control_phase(result, figure)
        t0, t1 = result["threshold_c0"], result["threshold_c1"]
        summary = (f"left {result['counts']['L']}, right {result['counts']['R']}, collision "
                   f"{result['counts']['C']}; left/right threshold on control neuron 0: "
                   f"{_fmt(t0)}; on control neuron 1: {_fmt(t1)}")
    elif name == "task-phase":
        result = task_phase(pool, cfg, controller, lower, grid=grid, span=span, seed=seed,
                            progress=progress, plane=plane, epoch=task_set)
        plots.plot_task_phase(result, figure)
        summary = "; ".join(f"{k.replace('_', ' ')} {v['observed']:.3f} (shuffled "
                            f"{v['shuffled_mean']:.3f} ± {v['shuffled_std']:.3f})"
                            for k, v in result["order"].items())
    elif name == "scale-map":
        result = scale_map(pool, cfg, controller, lower, grid=grid, span=span, seed=seed,
                           scale=scale or EXPERIMENT3_SCALE, trials=trials, plane=plane,
                           epoch=task_set,
                           progress=progress)
        result["controller"] = controller.provenance  # the figure's title names it
        plots.plot_scale_map(result, figure)
        summary = (f"{result['cells_same']} of {len(result['same']) ** 2} cells "
                   f"({result['fraction_same']:.0%}) take the same sequence at corridor scale "
                   f"{result['scale']:g}: " + (", ".join(f"{k} {v}" for k, v in sorted(
                       result["counts_same"].items(), key=lambda kv: -kv[1])) or "none"))
    elif name == "stability":
        result = stability(pool, cfg, controller, lower, trials=trials, seed=seed,
                           progress=progress)
        result["motor_noise"] = cfg.sim.motor_noise
        result["evolved_with_motor_noise"] = evolved_noise
        result["controller"] = controller.provenance  # the figure's title names it
        own = _own_post_eval(base, controller) \
            if generation is None and motor_noise is None else None
        if own is not None:  # what the run's own post-evaluation counted, for comparison
            result["post_eval"] = {"path": str(own[0]), "stable_goals": len(
                {r["most_frequent"] for r in own[1] if r["stable"]})}
        plots.plot_stability(result, figure)
        at_least, target = result["stable_goals_at_least"], result["stable_target"]
        held = sum(r["stable_by_estimate"] for r in result["sets"])
        summary = (f"{result['stable_goals_by_estimate']} distinct goals held at "
                   f"{result['rule']['stable_fraction']:.0%} or more of {trials} trials a set "
                   f"({held} sets); the post-evaluation's rule "
                   f"({result['rule']['trials']} trials) counts {result['stable_goals_mean']:.2f}"
                   f" stable goals on average, at least {target} with chance "
                   f"{at_least[str(target)]:.2f}"
                   + ("" if result["fitness"] is None else
                      f"; fitness of an evaluation ({result['fitness']['trials_per_set']} trials "
                      f"a set) {result['fitness']['mean']:.2f} ± {result['fitness']['sd']:.2f}"))
    else:
        # the run's post-evaluation of this controller, else one made here with the same
        # seeds (a past or another individual, or the maze alone: in cfg's maze)
        own = None if generation is not None or original_maze else \
            _own_post_eval(base, controller)
        post_sets = own[1] if own else post_evaluate(cfg, controller, lower)["sets"]
        sets = [s["set"] for s in post_sets if s["stable"]]
        if not sets:
            raise RunError(f"{own[0] if own else run_dir}: the controller has no stable task "
                           f"set to test")
        result = retention(pool, cfg, controller, lower, sets, trials=trials, seed=seed,
                           progress=progress)
        result["figure6"] = _figure6(cfg, controller, result, base, figure, seed, paths[2:])
        result["stable_goals_original"] = len({s["most_frequent"] for s in post_sets
                                               if s["stable"]})
        if original_maze:  # what the stable sets were chosen from
            result["original_maze"] = True
        summary = (f"{result['stable_goals_original']} stable goals in the run's maze; stable "
                   f"sets keeping their goal at corridor scale " + ", ".join(
                       f"{f}: {v['retained']} of {v['of']} ({v['fraction']:.0%})"
                       for f, v in result["scales"].items())
                   + "; at scale 2: " + ", ".join(
                       f"{r['original']}->{r['enlarged']}" for r in result["sets"]))
    result.setdefault("maze", cfg.maze.params().to_dict())  # the run's own maze, as swept
    result.setdefault("controller", controller.provenance)
    atomic_write_text(js, json.dumps(result, indent=1) + "\n")
    return result, summary, paths


def _own_post_eval(base: Path, controller: Controller) -> tuple[Path, list] | None:
    """The post-evaluation of this controller, as (path, its sets): the one ``khepera
    reproduce`` kept for a mark (``post_eval_genG.json``, generation G - 1 counted from 0),
    which a run carried on past the mark keeps, else the run's ``post_eval.json``; each is of
    the controller beside it (``best_genG.json``, ``best.json``), so another individual of the
    same generation (``analyze pick``'s, a ranked one) has none."""
    g = controller.provenance.get("generation")
    i = controller.provenance.get("individual")
    for tag in (f"_gen{(g or 0) + 1}", ""):
        path, tested = base / f"post_eval{tag}.json", base / f"best{tag}.json"
        if path.exists() and tested.exists():
            post = json.loads(path.read_text())
            of = json.loads(tested.read_text()).get("provenance", {})
            if post.get("generation") == g and (of.get("generation"), of.get("individual")) \
                    == (g, i):
                return path, post["sets"]
    return None


def _fmt(t: dict) -> str:
    if t["threshold"] is None:
        return "no switch"
    return (f"{t['threshold']:.2f} ({t['below']} below it, {t['lines_with_switch']} of "
            f"{t['lines']} lines switch)")


def _figure6(cfg: Config, controller: Controller, result: dict, base: Path, figure: Path,
             seed: int, log_paths: list[Path] | None = None, tries: int = 10) -> dict:
    """Figure 6: one set whose sequence changed (else the first), one trial of it logged in
    the run's maze and, with the same seed, in the enlarged one, drawn side by side. The trial
    is the first of seeds ``seed``, ``seed + 1``, ... (``tries`` of them) whose sequence in the
    run's maze is the set's most frequent one there, so that the figure shows what the set
    does, not one of its rarer trials (else the first seed)."""
    changed = [r for r in result["sets"] if not r["retained"]] or result["sets"]
    row = changed[0]
    task = Evaluator(cfg).task
    own = cfg.maze.params()
    out = {"set": row["set"], "original": row["original"]}
    logs = {"original": log_paths[0] if log_paths else base / "fig6_original.mcap",
            "enlarged": log_paths[1] if log_paths else base / "fig6_enlarged.mcap"}
    for k in range(tries):
        spec = trial_spec(cfg, controller, task, epoch=row["set"],
                          seed=default_seed(seed + k), steps=cfg.fitness.steps, maze=own)
        rec, _ = write_episode(logs["original"], cfg, controller, spec)
        if rec.result["turns"] == row["original"]:
            break
    else:
        k = 0
        spec = trial_spec(cfg, controller, task, epoch=row["set"], seed=default_seed(seed),
                          steps=cfg.fitness.steps, maze=own)
        rec, _ = write_episode(logs["original"], cfg, controller, spec)
    out["original_trial"], out["trial_seed"] = rec.result["turns"], seed + k
    spec = trial_spec(cfg, controller, task, epoch=row["set"], seed=default_seed(seed + k),
                      steps=2 * cfg.fitness.steps, maze=enlarged(own))
    rec, _ = write_episode(logs["enlarged"], cfg, controller, spec)
    out["enlarged_trial"] = out["enlarged"] = rec.result["turns"]
    from replay import plots  # lazy (replay/plots.py)
    plots.plot_figure6(read_log(logs["original"]), read_log(logs["enlarged"]), figure,
                       task_set=row["set"])
    out.update({"log": str(logs["enlarged"]), "logs": {k: str(v) for k, v in logs.items()}})
    return out


ARMS = ("hierarchical", "flat", "flat-pretrained")


def flat_configs(cfg: Config, lower: Controller | None) -> dict[str, Config]:
    """The two flat counterparts of a hierarchical run: the same neurons, population,
    generations and seed, every neuron connected to every neuron and to the IR inputs, every
    parameter free, and the per-bit mutation rate scaled so that a child gets the same expected
    number of flips as the hierarchical genome's. ``flat`` starts from random genomes;
    ``flat-pretrained`` gets the same curriculum, its initial genomes taking the blocks the
    hierarchical run froze from ``lower`` (the experiment-1 controller), then evolving them."""
    hier_bits = Evaluator(cfg, lower).layout.n_bits
    out = {}
    for arm, seed in (("flat", []), ("flat-pretrained", list(cfg.genome.freeze))):
        flat = cfg.replace(network={"connectivity": "flat"}, genome={"freeze": [], "seed": seed},
                           experiment={"name": f"{cfg.experiment.name}-{arm}"})
        rate = cfg.ga.mutation_rate * hier_bits / Evaluator(flat).layout.n_bits
        out[arm] = flat.replace(ga={"mutation_rate": rate})
    return out


def compare_flat(run_dirs: list[Path], make_pool, *, out_dir: Path | None = None,
                 progress: bool = True, notice=None) -> tuple[dict, list[Path]]:
    """Evolve the flat counterparts of each hierarchical goal-reaching run (resumable, in
    ``OUT/RUN-flat`` and ``OUT/RUN-flat-pretrained``, OUT the run's parent folder unless
    ``out_dir``; see :func:`flat_configs`) and compare goals found and stable goals after
    post-evaluation. ``make_pool()`` gives a fresh pool per run; ``notice(line)``, if given,
    hears where each flat run goes before it starts."""
    rows, folders = [], []
    for run_dir in map(Path, run_dirs):
        cfg = read_run_config(run_dir)
        if "gamma_task0_sets" not in Evaluator(cfg).task.parameter_sets() or \
                cfg.network.connectivity != "hierarchical":
            raise RunError(f"{run_dir}: compare-flat needs hierarchical eight-goal runs")
        hier = Run.open(run_dir)
        if not hier.finished:
            raise RunError(f"{run_dir}: unfinished; resume it first (khepera evolve --out "
                           f"{run_dir} --resume)")
        row = {"run": str(run_dir), "seed": cfg.ga.seed, "generations": cfg.ga.generations}
        h = hier.post_evaluate()
        row["hierarchical"] = {"goals_found": h["goals_found"], "stable_goals": h["stable_goals"],
                               "best_fitness": hier.history[-1]["best"],
                               "mutation_rate": cfg.ga.mutation_rate,
                               "genome_bits": hier.evaluator.layout.n_bits}
        for arm, arm_cfg in flat_configs(cfg, hier.lower).items():
            folder = (Path(out_dir) if out_dir else run_dir.parent) / f"{run_dir.name}-{arm}"
            if notice is not None:
                verb = "resumes" if folder.exists() else "is evolved"
                notice(f"{run_dir}: its {arm} counterpart {verb} in {folder}")
            flat = Run(arm_cfg, folder, resume=True,
                       lower=hier.lower if arm_cfg.genome.seed else None)
            if not flat.finished:
                with make_pool() as pool, tqdm(total=flat.generations,
                                               initial=flat.state.generation, unit="gen",
                                               desc=f"{arm} {run_dir.name}",
                                               disable=not progress) as bar:
                    flat.evolve(pool, lambda r: bar.update(1))
            f = flat.post_evaluate()
            row[arm] = {"goals_found": f["goals_found"], "stable_goals": f["stable_goals"],
                        "best_fitness": flat.history[-1]["best"], "run": str(folder),
                        "mutation_rate": arm_cfg.ga.mutation_rate,
                        "genome_bits": flat.evaluator.layout.n_bits}
            folders.append(folder)
        rows.append(row)
    summary = {"arms": list(ARMS), "runs": rows}
    for arm in ARMS:
        for k in ("goals_found", "stable_goals"):
            summary[f"{arm}_{k}_median"] = statistics.median(r[arm][k] for r in rows)
    return summary, folders


def seeded_kept(run_dir: Path) -> dict | None:
    """How much of its curriculum a run's best controller still carries: of the parameters
    its initial genomes took from the run's ``lower.json`` (the config's ``genome.seed``
    blocks), how many are at the level they started at, and the fraction of their bits; None
    for a run without a curriculum."""
    cfg = read_run_config(run_dir)
    if not cfg.genome.seed:
        return None
    layout, best = Evaluator(cfg).layout, load_controller(run_dir / "best.json")
    start = layout.seed(np.zeros((1, layout.n_bits), np.uint8), load_controller(
        run_dir / "lower.json"), cfg.genome.seed)[0]
    now = layout.encode(best.parameters)
    b = layout.bits_per_param
    blocks = [blk for blk in layout.blocks if blk.name in cfg.genome.seed]
    bits = np.concatenate([np.arange(blk.offset, blk.offset + blk.n_bits) for blk in blocks])
    same = (start[bits] == now[bits]).reshape(-1, b)
    powers = 1 << np.arange(b - 1, -1, -1)  # MSB first, as the genome is read
    shift = np.abs(now[bits].reshape(-1, b) @ powers - start[bits].reshape(-1, b) @ powers)
    return {"blocks": [blk.name for blk in blocks], "parameters": len(same),
            "parameters_unchanged": int(same.all(axis=1).sum()),
            "bits_unchanged_fraction": float(same.mean()),
            # how far a parameter moved, as a fraction of its range (on its own scale)
            "median_shift_of_range": float(np.median(shift) / (2 ** b - 1)),
            "generation": best.provenance.get("generation")}
