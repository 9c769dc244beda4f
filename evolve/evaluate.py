"""Running trials: a generation's trial table, its chunks, and the closed loop in one batch.

Every trial's randomness comes from its seed, ``(run seed, purpose, generation, individual,
epoch, trial)``, handed to ``numpy.random.default_rng``; a trial's result therefore depends on
nothing but its genome and that tuple, whichever worker, executor or chunk runs it.

``run_chunk(context, chunk)`` is what a worker process runs. The context (resolved config and,
for experiment 2, the frozen experiment-1 controller) is the same for a whole run; each worker
builds an :class:`Evaluator` for it once and keeps it.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
from dataclasses import dataclass
import numpy as np

from khepera_mj import maze as maze_mod
from khepera_mj.controller import Architecture, BatchController, Controller, loads_controller
from khepera_mj.genome import GenomeLayout
from khepera_mj.sensors import IRModel
from khepera_mj.sim import SimConfig, Simulator, make_scene
from evolve.tasks import make_task

EVOLVE, POST_EVAL, SINGLE = 0, 1, 2  # seed purposes


def make_context(cfg: dict, lower: Controller | None = None) -> dict:
    from khepera_mj.controller import dumps_controller
    ctx = {"config": cfg, "lower": None if lower is None else dumps_controller(lower)}
    ctx["key"] = hashlib.sha256(json.dumps(ctx, sort_keys=True).encode()).hexdigest()[:16]
    return ctx


def architecture(cfg: dict) -> Architecture:
    n = cfg["network"]
    return Architecture(n_lower_hidden=n["n_lower_hidden"], n_control=n["n_control"],
                        n_task=n["n_task"], n_higher_hidden=n["n_higher_hidden"],
                        connectivity=n["connectivity"], v_max=float(n["v_max"]))


def sim_config(cfg: dict) -> SimConfig:
    s = cfg["sim"]
    return SimConfig(control_dt=s["control_dt"], timestep=s.get("timestep"),
                     motor_noise=s["motor_noise"], motor_noise_prob=s["motor_noise_prob"],
                     ir=IRModel(s["ir_table"], s["ir_noise"]), sensor_noise=s["sensor_noise"],
                     stop_on_collision=s["stop_on_collision"], stop_on_goal=s["stop_on_goal"])


def maze_params(cfg: dict) -> maze_mod.MazeParams:
    m = cfg["maze"]
    return maze_mod.named_maze(m["name"], **{k: m[k] for k in ("scale", "width") if k in m})


@dataclass
class Trials:
    """A table of trials, one entry per trial, in a fixed order."""

    individual: np.ndarray  # index into the population (or 0 for a single controller)
    epoch: np.ndarray  # exp. 1: 0 left / 1 right; exp. 2: task set
    trial: np.ndarray
    seeds: np.ndarray  # (n, 6) int64 seed tuples

    def __len__(self):
        return len(self.individual)

    def take(self, sel) -> "Trials":
        return Trials(self.individual[sel], self.epoch[sel], self.trial[sel], self.seeds[sel])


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
    """Scene, genome layout and task of one run; runs batches of trials closed-loop."""

    def __init__(self, cfg: dict, lower: Controller | None = None, maze: str | None = None,
                 steps: int | None = None):
        self.cfg = cfg
        self.arch = architecture(cfg)
        self.sim_config = sim_config(cfg)
        params = maze_params(cfg) if maze is None else maze_mod.named_maze(maze)
        self.scene = make_scene(params, cfg["sim"]["drive"], self.sim_config.timestep)
        self.task = make_task(cfg, self.scene.layout)
        self.steps = steps or self.task.steps
        g = cfg["genome"]
        ranges = {k: tuple(g[k]) + (("log",) if k == "tau" else ()) for k in
                  ("weight", "bias", "tau", "gamma_task0")}
        self.layout = GenomeLayout(self.arch, cfg["experiment"]["kind"], frozen=lower,
                                   bits_per_param=g["bits_per_param"], ranges=ranges,
                                   n_task_sets=cfg["fitness"].get("task_sets", 12))
        self._sims: dict[int, Simulator] = {}
        self.nan_fault: tuple[int, int] | None = None  # see injected_fault

    def simulator(self, n: int) -> Simulator:
        if n not in self._sims:
            self._sims[n] = Simulator(self.scene, n, self.sim_config)
        return self._sims[n]

    def run(self, params: dict, trials: Trials, *, controller_args: dict | None = None,
            headings: np.ndarray | None = None, recorder=None) -> dict:
        """Run trials whose per-trial parameters are ``params`` (stacked on axis 0); returns the
        task's per-trial results. ``controller_args`` overrides what the task tells the
        controller (e.g. gamma_task0 or clamp); ``headings`` (rad) the task's start headings;
        a ``recorder`` gets ``start(sim, controller)`` and ``step(sim, controller, ir_in)``."""
        n = len(trials)
        sim = self.simulator(n)
        args = self.task.controller_args(trials.epoch) if controller_args is None \
            else controller_args
        ctrl = BatchController(self.arch, params, **args)
        starts = np.tile(self.scene.layout.start, (n, 1))
        starts[:, 2] = self.task.heading(trials.trial) if headings is None else headings
        ir = sim.reset(seeds=[list(map(int, s)) for s in trials.seeds], steps=self.steps,
                       starts=starts)
        acc = self.task.begin(trials.epoch)
        if recorder is not None:
            recorder.start(sim, ctrl)
        fault, self.nan_fault = self.nan_fault, None
        for k in range(self.steps):
            ir_in = ir
            if fault is not None and k == fault[1]:
                sim.batch.bind("qpos")[fault[0], 0] = np.nan
            ir = sim.step(ctrl.step(ir))
            self.task.on_step(sim, acc)
            if recorder is not None:
                recorder.step(sim, ctrl, ir_in)
            if sim.done:
                break
        return self.task.results(sim, acc)

    def run_genomes(self, genomes: np.ndarray, trials: Trials) -> dict:
        """Trials for genomes (k, n_bits); ``trials.individual`` indexes rows of ``genomes``."""
        decoded = self.layout.decode_population(genomes)
        params = {k: v[trials.individual] for k, v in decoded.items()}
        return self.run(params, trials)


_EVALUATORS: dict[str, Evaluator] = {}


def evaluator_for(context: dict) -> Evaluator:
    """This process's Evaluator for a run context (built once)."""
    key = context["key"]
    if key not in _EVALUATORS:
        lower = None if context["lower"] is None else loads_controller(context["lower"], "lower")
        _EVALUATORS.clear()
        _EVALUATORS[key] = Evaluator(context["config"], lower)
    return _EVALUATORS[key]


def run_chunk(context: dict, genomes: np.ndarray, trials: Trials) -> dict:
    """Worker entry point: evaluate one chunk of trials (genomes: the rows it refers to)."""
    ev = evaluator_for(context)
    ev.nan_fault = injected_fault(trials)
    return ev.run_genomes(genomes, trials)


def injected_fault(trials: Trials):
    """Faults injected for the reliability tests, named by ``KHEPERA_FAULT`` (unset in normal
    use): ``die@G`` a worker evaluating generation G kills itself (SIGKILL) every time;
    ``die-once@G:FILE`` only the first time (FILE marks that it happened); ``raise@G`` raises;
    ``nan@G:I:E:T:S`` puts NaN into the state of individual I's trial (epoch E, trial T) at step
    S. Returns (position in the chunk, step) of a NaN fault in this chunk, or None."""
    spec = os.environ.get("KHEPERA_FAULT", "")
    if not spec or not len(trials) or trials.seeds[0, 1] != EVOLVE:
        return None
    kind, _, arg = spec.partition("@")
    parts = arg.split(":")
    if int(parts[0]) != int(trials.seeds[0, 2]):
        return None
    if kind == "die" or (kind == "die-once" and not os.path.exists(parts[1])):
        if kind == "die-once":
            open(parts[1], "w").close()
        os.kill(os.getpid(), signal.SIGKILL)
    if kind == "raise":
        raise ValueError(f"fault injected by KHEPERA_FAULT={spec}")
    if kind == "nan":
        want = np.array([int(v) for v in parts[1:4]])
        hit = np.flatnonzero((trials.seeds[:, 3:6] == want).all(axis=1))
        if len(hit):
            return int(hit[0]), int(parts[4])
    return None


def run_params(context: dict, params: dict, trials: Trials, controller_args: dict,
               headings: np.ndarray | None = None) -> dict:
    """Worker entry point for analyses: trials of given parameters (stacked per trial) with
    explicit controller arguments (clamps, gamma_task0)."""
    return evaluator_for(context).run(params, trials, controller_args=controller_args,
                                      headings=headings)


def concat_results(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
