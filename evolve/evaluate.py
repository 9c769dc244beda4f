"""Running trials: a generation's trial table, its chunks, and batches of trials through the
core's closed loop (:mod:`khepera_mj.rollout`).

Every trial's randomness comes from its seed, ``(run seed, purpose, generation, individual,
epoch, trial)``, handed to ``numpy.random.default_rng``; a trial's result therefore depends on
nothing but its genome and that tuple, whichever worker, executor or chunk runs it.

``run_chunk(context, genomes, trials)`` is what a worker process runs. The context (the run's
config as plain data and the frozen controller, if any) is the same for a whole run; each
worker builds an :class:`Evaluator` for it once and keeps it.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from khepera_mj import rollout
from khepera_mj.controller import BatchController, Controller, dumps_controller, loads_controller
from khepera_mj.genome import GenomeLayout
from khepera_mj.maze import MazeParams, maze_from_dict
from khepera_mj.sim import Simulator, make_scene
from evolve.config import Config, validate

EVOLVE, POST_EVAL, SINGLE, PICK = 0, 1, 2, 3  # seed purposes (PICK: evolve.pick)


def make_context(cfg: Config, lower: Controller | None = None) -> dict:
    ctx = {"config": cfg.to_dict(), "lower": None if lower is None else dumps_controller(lower)}
    ctx["key"] = hashlib.sha256(json.dumps(ctx, sort_keys=True).encode()).hexdigest()[:16]
    return ctx


def genome_layout(cfg: Config, task, lower: Controller | None = None) -> GenomeLayout:
    """The genome of a run: the architecture, the task's parameter sets, the frozen blocks."""
    g = cfg.genome
    frozen = lower if g.freeze else None
    return GenomeLayout(cfg.network.architecture(), task.parameter_sets(), frozen=frozen,
                        frozen_blocks=g.freeze if frozen is not None else (),
                        bits_per_param=g.bits_per_param, ranges=g.ranges())


@dataclass
class Trials:
    """A table of trials, one entry per trial, in a fixed order."""

    individual: np.ndarray  # index into the population (or 0 for a single controller)
    epoch: np.ndarray  # the task's epoch (exp. 1: 0 left / 1 right; exp. 2: task set)
    trial: np.ndarray
    seeds: np.ndarray  # (n, 6) int64 seed tuples

    def __len__(self):
        return len(self.individual)

    def take(self, sel) -> "Trials":
        return Trials(self.individual[sel], self.epoch[sel], self.trial[sel], self.seeds[sel])


def _take(value, sel: np.ndarray, n: int):
    """``value`` (an array of n per-trial rows, a dict of such, or anything else) at ``sel``."""
    if isinstance(value, dict):
        return {k: _take(v, sel, n) for k, v in value.items()}
    if isinstance(value, np.ndarray) and value.ndim and len(value) == n:
        return value[sel]
    if isinstance(value, (list, tuple)) and len(value) == n:
        return np.asarray(value)[sel]
    return value


def trial_table(run_seed: int, purpose: int, generation: int, n_individuals: int,
                n_epochs: int, n_trials: int) -> Trials:
    ind, ep, tr = (a.ravel() for a in np.meshgrid(np.arange(n_individuals), np.arange(n_epochs),
                                                  np.arange(n_trials), indexing="ij"))
    seeds = np.stack([np.full_like(ind, run_seed), np.full_like(ind, purpose),
                      np.full_like(ind, generation), ind, ep, tr], axis=1).astype(np.int64)
    return Trials(ind, ep, tr, seeds)


def chunks(n: int, batch_size: int, workers: int = 1) -> list[slice]:
    """Split n trials into near-equal consecutive chunks of at most batch_size, as many as a
    multiple of ``workers`` so that every worker gets the same share. (Results never depend
    on the chunking: each trial's randomness is its own.)"""
    k = max(1, -(-n // batch_size))
    k = -(-k // workers) * workers
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]


def chunk_calls(context: dict, genomes: np.ndarray, trials: Trials, batch_size: int,
                workers: int = 1) -> list[tuple]:
    """``run_chunk`` calls for a population's trials: each chunk carries only the genome rows
    its trials use, with ``individual`` re-indexed into them."""
    calls = []
    for sl in chunks(len(trials), batch_size, workers):
        part = trials.take(sl)
        rows, local = np.unique(part.individual, return_inverse=True)
        part.individual = local
        calls.append((context, genomes[rows], part))
    return calls


class Evaluator:
    """Scene, genome layout and task of one run; runs batches of trials closed-loop.
    ``maze`` and ``steps`` replace the run's (the analyses' other mazes)."""

    def __init__(self, cfg: Config, lower: Controller | None = None,
                 maze: MazeParams | None = None, steps: int | None = None):
        self.cfg = cfg
        self.sim_config = cfg.sim.sim_config()
        self.maze = cfg.maze.params() if maze is None else maze
        self.scene = make_scene(self.maze, cfg.sim.drive, self.sim_config.timestep)
        self.task = cfg.task_class(cfg, self.scene.layout)
        self.steps = steps or self.task.steps
        self.layout = genome_layout(cfg, self.task, lower)
        self.arch = self.layout.architecture
        self._sims: dict[tuple[int, int], Simulator] = {}
        # a task whose trials run in several mazes (e.g. corridor scales): a scene for each,
        # unless the caller chose the maze
        variants = getattr(self.task, "mazes", None) if maze is None and steps is None else None
        self.variants = None if not variants or len(variants) < 2 else [
            (make_scene(m, cfg.sim.drive, self.sim_config.timestep), k) for m, k in variants]

    def simulator(self, n: int, scene=None) -> Simulator:
        scene = scene or self.scene
        key = (id(scene), n)
        if key not in self._sims:
            self._sims[key] = Simulator(scene, n, self.sim_config)
        return self._sims[key]

    def run(self, params: dict, trials: Trials, *, controller_args: dict | None = None,
            headings: np.ndarray | None = None, observers: Sequence = ()) -> dict:
        """Run trials whose per-trial parameters are ``params`` (stacked on axis 0); returns the
        task's per-trial results. ``controller_args`` replaces what the task tells the
        controller (e.g. ``initial`` or ``clamp``); ``headings`` (rad) the task's start
        headings; ``observers`` watch the closed loop beside the task's own. A task with
        several mazes has each trial run in its own (``task.maze_index``); the results then
        carry ``maze_index``."""
        args = self.task.controller_args(trials.epoch) if controller_args is None \
            else controller_args
        headings = self.task.heading(trials.trial) if headings is None else headings
        if self.variants is None:
            return self._run(self.scene, self.steps, params, trials, args, headings, observers)
        which = np.asarray(self.task.maze_index(trials.epoch, trials.trial))
        out: dict = {}
        for k, (scene, steps) in enumerate(self.variants):
            sel = np.flatnonzero(which == k)
            if not len(sel):
                continue
            part = self._run(scene, steps, _take(params, sel, len(trials)), trials.take(sel),
                             _take(args, sel, len(trials)), np.asarray(headings)[sel], observers)
            for key, v in part.items():
                if key not in out:
                    out[key] = np.empty(len(trials), dtype=v.dtype) if v.dtype != object \
                        else np.empty(len(trials), dtype=object)
                if v.dtype.kind == "U" and out[key].dtype.itemsize < v.dtype.itemsize:
                    out[key] = out[key].astype(v.dtype)
                out[key][sel] = v
        out["maze_index"] = which
        return out

    def _run(self, scene, steps, params, trials, args, headings, observers) -> dict:
        n = len(trials)
        sim = self.simulator(n, scene)
        policy = BatchController(self.arch, params, **args)
        starts = np.tile(scene.layout.start, (n, 1))
        starts[:, 2] = headings
        score = self.task.observer(trials.epoch)
        rollout.run(sim, policy, seeds=[list(map(int, s)) for s in trials.seeds],
                    steps=steps, starts=starts, observers=[score, *observers])
        return score.results(sim)

    def run_genomes(self, genomes: np.ndarray, trials: Trials, observers: Sequence = ()) -> dict:
        """Trials for genomes (k, n_bits); ``trials.individual`` indexes rows of ``genomes``."""
        decoded = self.layout.decode_population(genomes)
        params = {k: v[trials.individual] for k, v in decoded.items()}
        return self.run(params, trials, observers=observers)


_EVALUATORS: dict[tuple, Evaluator] = {}


def evaluator_for(context: dict, maze: dict | None = None, steps: int | None = None
                  ) -> Evaluator:
    """This process's Evaluator for a run context, optionally in another maze (a maze
    description) and with another trial length; built once, kept while the run lasts."""
    key = (context["key"], json.dumps(maze, sort_keys=True), steps)
    if key not in _EVALUATORS:
        if not any(k[0] == context["key"] for k in _EVALUATORS):
            _EVALUATORS.clear()
        lower = None if context["lower"] is None else loads_controller(context["lower"], "lower")
        _EVALUATORS[key] = Evaluator(validate(context["config"], "run config"), lower,
                                     None if maze is None else maze_from_dict(maze), steps)
    return _EVALUATORS[key]


def run_chunk(context: dict, genomes: np.ndarray, trials: Trials) -> dict:
    """Worker entry point: evaluate one chunk of trials (genomes: the rows it refers to)."""
    return evaluator_for(context).run_genomes(genomes, trials)


def run_params(context: dict, params: dict, trials: Trials, controller_args: dict,
               headings: np.ndarray | None = None, maze: dict | None = None,
               steps: int | None = None) -> dict:
    """Worker entry point for analyses: trials of given parameters (stacked per trial) with
    explicit controller arguments (clamps, initial states), optionally in another maze
    (``MazeParams.to_dict()``) and of another length."""
    return evaluator_for(context, maze, steps).run(params, trials, controller_args=controller_args,
                                                   headings=headings)


def concat_results(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
