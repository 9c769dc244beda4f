"""``khepera bench``: evaluation throughput against MuJoCo's own limit and a naive loop.

Measured on the machine it runs on, for each drive model, each figure from several repetitions
taken in one run, reported as min / median / max (so the ratios hold on a noisy machine; the
JSON keys hold the medians, ``spread`` the three):

  limit      the same work in C, one core: MuJoCo stepping the robot-in-eight-goal-maze model
             with the very wheel commands the pipeline's robots applied, from the same starts,
             sensors computed once per control step as the pipeline computes them, no Python
             in the loop. ``mujoco.rollout`` runs the commands twice, sensors off and every
             sensor at every physics step; a physics step of the limit costs the first plus
             1/nsub of the difference (the sensors' evaluation, which mj_step adds to a step
             whole: ``mj_sensorPos/Vel/Acc``), nsub physics steps per control step
  physics alone, all sensors every step: the two rollouts themselves, beside it
  pipeline   our evaluation path (batched simulator + CTRNN + sensor model + fitness
             bookkeeping), one worker and all cores, physics and robot control steps/s
  naive      one robot at a time, a Python loop per control step reading ``sensordata``, a
             numpy CTRNN, writing ``ctrl``, one core
  ratios     pipeline/limit (one core) and pipeline(all cores)/pipeline(one core): the
             medians of the repetitions' ratios, each repetition timing the pipeline on one
             worker, then the limit on the same commands, then the pipeline on every core, so
             that a machine whose speed drifts slows all three alike; pipeline/naive
  generation experiment 1 (80 x 2 x 3 trials x 500 steps) and experiment 2 (80 x 12 x 2 x 1000
             steps) on all cores, with and without early stopping, and experiment 2's own
             physics (the limit replaying 120 of its trials) on all cores with perfect
             scaling: the least a generation could take
  memory     peak resident memory of one worker

The controllers are random genomes (the benchmark needs no evolved run), except that
experiment 2's frozen lower level is the evolved T-maze controller in ``examples/tmaze``; random
robots collide more than evolved ones, which makes their physics dearer, and "early stopping"
(stop on goal and on collision) saves more. A load average that says another job is running
is reported (``warnings``), and the load before and after.
"""
from __future__ import annotations

import copy
import os
import platform
import resource
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np

from khepera_mj import robot
from khepera_mj.controller import load_controller
from khepera_mj.sensors import IRModel
from khepera_mj.sim import make_scene, substeps
from evolve.config import load_config
from evolve.evaluate import (Evaluator, chunk_calls, concat_results, evaluator_for, make_context,
                             run_chunk, trial_table)
from evolve.pool import LocalPool, SerialPool

# an evolved experiment-1 controller (examples/tmaze): experiment 2's realistic workload
EXAMPLE_LOWER = Path(__file__).resolve().parent.parent / "examples" / "tmaze" / "best.json"
CONTROL_DT = 0.032
BUSY_LOAD = 0.7  # load average (1 min) above which another job is taken to be running
SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


def spread(values) -> list[float]:
    """[min, median, max]."""
    v = list(values)
    return [min(v), statistics.median(v), max(v)]


def _rates(fn, reps: int) -> list[float]:
    """``reps`` runs of ``fn() -> (work, seconds)`` as work per second."""
    return [w / s for w, s in (fn() for _ in range(reps))]


class Limit:
    """MuJoCo in C on one thread (``mujoco.rollout``) replaying ``controls`` (robots, steps, 2)
    from ``starts`` ((robots, nq) qpos): the pipeline's physics with no Python in the loop.
    ``once()`` gives physics steps/s with the sensors off, with every sensor at every step,
    and the limit: sensors once per control step."""

    def __init__(self, drive: str, controls: np.ndarray, starts: np.ndarray,
                 model: mujoco.MjModel | None = None):
        model = make_scene("eight-goal", drive).model if model is None else model
        self.all = copy.copy(model)
        self.off = copy.copy(model)
        self.off.opt.disableflags |= SENSOR_OFF
        self.nsub = substeps(self.all, CONTROL_DT)
        n, steps, _ = controls.shape
        self.work = n * steps * self.nsub
        self.data = mujoco.MjData(self.all)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.init = np.empty((n, mujoco.mj_stateSize(self.all, spec)))
        d = self.data
        for i in range(n):
            mujoco.mj_resetDataKeyframe(self.all, d, self.all.key("start").id)
            d.qpos[:] = starts[i]
            mujoco.mj_forward(self.all, d)
            mujoco.mj_getState(self.all, d, self.init[i], spec)
        self.ctrl = np.zeros((n, steps * self.nsub, self.all.nu))
        self.ctrl[:, :, :2] = np.repeat(controls, self.nsub, axis=1)

    def _run(self, m) -> float:
        from mujoco import rollout
        t = time.perf_counter()
        rollout.rollout(m, self.data, self.init, self.ctrl)
        return (time.perf_counter() - t) / self.work  # s per physics step

    def once(self) -> dict:
        off, every = self._run(self.off), self._run(self.all)
        honest = off + (every - off) / self.nsub
        return {"limit": 1 / honest, "no_sensors": 1 / off, "all_sensors": 1 / every}


def _bench_config(drive: str, steps: int):
    return load_config("tmaze").replace(sim={"drive": drive}, maze={"name": "eight-goal"},
                                        fitness={"steps": steps})


def _genomes(ev: Evaluator, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 2, (n, ev.layout.n_bits), dtype=np.uint8)


class _Controls:
    """Records the start poses and the wheel commands applied (after motor noise) at every
    control step."""

    def start(self, sim, ctrl):
        self.qpos0, self.steps = sim.qpos.copy(), []

    def step(self, sim, ctrl, ir_in):
        self.steps.append(sim.applied.copy())


def pipeline_and_limit(drive: str, robots: int, steps: int, reps: int,
                       all_cores=None) -> dict:
    """One worker evaluating a batch of ``robots`` (physics steps/s), each repetition followed
    by the limit replaying the same commands and, with ``all_cores`` (a callable giving the
    pipeline's physics steps/s on every core, ``pipeline_all``), by the pipeline on every core;
    lists of ``reps`` figures under "pipeline", "limit", "no_sensors", "all_sensors",
    "all_cores" and the repetitions' ratios under "ratio", "ratio_no_sensors",
    "ratio_all_sensors", "scaling". Taking every figure of a ratio in the same repetition keeps
    a machine whose speed drifts from distorting it."""
    ev = Evaluator(_bench_config(drive, steps))
    bits = _genomes(ev, robots)
    trials = trial_table(0, 0, 0, robots, 1, 1)
    nsub = substeps(ev.scene.model, CONTROL_DT)
    params = {k: v[trials.individual] for k, v in ev.layout.decode_population(bits).items()}
    recorder = _Controls()
    ev.run(params, trials, observers=[recorder])  # also warms the pipeline up
    limit = Limit(drive, np.stack(recorder.steps, axis=1), recorder.qpos0)
    limit.once()  # warm-up
    out: dict = {k: [] for k in ("pipeline", "limit", "no_sensors", "all_sensors", "ratio",
                                 "ratio_no_sensors", "ratio_all_sensors", "all_cores",
                                 "scaling")}
    for _ in range(reps):
        t = time.perf_counter()
        ev.run_genomes(bits, trials)
        p = robots * steps * nsub / (time.perf_counter() - t)
        lim = limit.once()
        out["pipeline"].append(p)
        for k, v in lim.items():
            out[k].append(v)
        out["ratio"].append(p / lim["limit"])
        out["ratio_no_sensors"].append(p / lim["no_sensors"])
        out["ratio_all_sensors"].append(p / lim["all_sensors"])
        if all_cores is not None:
            a = all_cores()
            out["all_cores"].append(a)
            out["scaling"].append(a / p)
    return out


def _chunk_job(context, genomes, trials):
    run_chunk(context, genomes, trials)
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # MB


def pipeline_all(drive: str, robots: int, steps: int, pool) -> tuple:
    """A callable giving the physics steps/s of all workers, each evaluating batches of
    ``robots`` (2 a worker; warmed up once), and the list its calls append the workers' peak MB
    to."""
    cfg = _bench_config(drive, steps)
    ev = Evaluator(cfg)
    context = make_context(cfg)
    workers = getattr(pool, "workers", 1)
    n = robots * workers * 2
    nsub = substeps(ev.scene.model, CONTROL_DT)
    # every call evaluates the very batch that pipeline_and_limit times on one worker (random
    # robots collide, and contacts make their physics dearer: other genomes, other work)
    calls = [(context, _genomes(ev, robots), trial_table(0, 0, 0, robots, 1, 1))] * (2 * workers)
    peak: list[float] = []

    def once() -> float:
        t = time.perf_counter()
        peak.extend(pool.map(_chunk_job, calls))
        return n * steps * nsub / (time.perf_counter() - t)

    once()
    return once, peak


def naive(drive: str, steps: int, robots: int, reps: int) -> float:
    """What a user would write: one robot at a time, a Python loop per control step, with the
    first ``robots`` of the pipeline's random controllers; ``reps`` figures, physics steps/s."""
    scene = make_scene("eight-goal", drive)
    m = scene.model
    d = mujoco.MjData(m)
    nsub = substeps(m, CONTROL_DT)
    ir_model = IRModel()
    ev = Evaluator(_bench_config(drive, steps))
    decoded = ev.layout.decode_population(_genomes(ev, robots))
    key = m.key("start").id

    def once():
        t = time.perf_counter()
        for r in range(robots):
            W, V = decoded["W"][r], decoded["V"][r]
            tau, theta = decoded["tau"][r], decoded["theta"][r].copy()
            theta[2:4] = decoded["control_bias_sets"][r][0]
            noise = np.random.default_rng(r)
            mujoco.mj_resetDataKeyframe(m, d, key)
            mujoco.mj_forward(m, d)
            gamma = np.zeros(len(tau))
            a = 1 / (1 + np.exp(-(gamma + theta)))
            for _ in range(steps):
                ir = ir_model.normalised(d.sensordata[:8], noise.standard_normal(8))
                gamma = gamma + (-gamma + W @ a + V @ ir) / tau
                a = 1 / (1 + np.exp(-(gamma + theta)))
                cmd = np.rint((2 * a[:2] - 1) * 10)
                flip = (noise.random(2) < 0.2) * noise.choice([-1, 1], 2)
                d.ctrl[:2] = cmd + flip
                mujoco.mj_step(m, d, nsub)
        return robots * steps * nsub, time.perf_counter() - t

    once()
    return _rates(once, reps)


def generation_time(kind: str, pool, drive: str, early_stop: bool, fraction: float,
                    reps: int) -> list[float]:
    """Seconds for one generation's evaluation on ``pool`` (scaled from ``fraction`` of it),
    ``reps`` figures."""
    cfg = load_config(kind).replace(sim={"drive": drive, "stop_on_goal": early_stop,
                                         "stop_on_collision": early_stop})
    lower = load_controller(EXAMPLE_LOWER) if kind == "eight-goal" else None
    ev = Evaluator(cfg, lower)
    context = make_context(cfg, lower)
    pop = max(1, int(round(cfg.ga.population * fraction)))
    bits = _genomes(ev, pop, seed=1)
    trials = trial_table(0, 0, 0, pop, ev.task.n_epochs, ev.task.trials)
    calls = chunk_calls(context, bits, trials, cfg.eval.batch_size,
                        getattr(pool, "workers", 1))

    def once():
        t = time.perf_counter()
        concat_results(pool.map(run_chunk, calls))
        return (time.perf_counter() - t) / fraction

    workers = getattr(pool, "workers", 1)
    pool.map(_warm, [(context,)] * (2 * workers))  # every worker builds its scene first
    return [once() for _ in range(reps)]


def _warm(context) -> None:
    """Build this worker's evaluator (scene, genome layout); long enough that every worker
    gets one of the calls."""
    evaluator_for(context)
    time.sleep(0.3)


def generation_limit(kind: str, n_trials: int, reps: int) -> list[float]:
    """The limit (physics steps/s, one core, ``reps`` figures) for a generation's own physics:
    its first ``n_trials`` trials (random genomes, examples/tmaze's lower level for experiment
    2, no early stopping) replayed in C as ``Limit`` does."""
    cfg = load_config(kind).replace(sim={"drive": "planar", "stop_on_goal": False,
                                         "stop_on_collision": False})
    ev = Evaluator(cfg, load_controller(EXAMPLE_LOWER) if kind == "eight-goal" else None)
    bits = _genomes(ev, cfg.ga.population, seed=1)
    trials = trial_table(0, 0, 0, cfg.ga.population, ev.task.n_epochs, ev.task.trials)
    part = trials.take(slice(0, n_trials))
    params = {k: v[part.individual] for k, v in ev.layout.decode_population(bits).items()}
    rec = _Controls()
    ev.run(params, part, observers=[rec])
    limit = Limit("planar", np.stack(rec.steps, axis=1), rec.qpos0, ev.scene.model)
    return [limit.once()["limit"] for _ in range(reps)]


def generation_physics_steps(kind: str) -> int:
    """Physics steps of one generation with no early stopping (population x epochs x trials
    x control steps x substeps)."""
    cfg = load_config(kind)
    ev = Evaluator(cfg, load_controller(EXAMPLE_LOWER) if kind == "eight-goal" else None)
    nsub = substeps(ev.scene.model, cfg.sim.control_dt)
    return cfg.ga.population * ev.task.n_epochs * ev.task.trials * ev.task.steps * nsub


def _load_check(warnings: list, progress, expected: float, where: str) -> list[float]:
    """The load averages now; a warning when the last minute's says another job is running
    (``expected``: the load this benchmark itself puts on the machine at that point)."""
    load = list(os.getloadavg())
    if load[0] > expected + BUSY_LOAD:
        msg = (f"load average {load[0]:.2f} {where} (this benchmark accounts for "
               f"{expected:.0f}): another job is running, the figures will be noisy")
        warnings.append(msg)
        progress("warning: " + msg)
    return load


def run_bench(quick: bool = False, workers: int | None = None, progress=print) -> dict:
    workers = workers or os.cpu_count() or 1
    reps = 3 if quick else 5
    steps = 100 if quick else 500
    warnings: list[str] = []
    load_start = _load_check(warnings, progress, 0, "at the start")
    out: dict = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                             "processor": platform.processor() or platform.machine(),
                             "python": platform.python_version(), "mujoco": mujoco.__version__,
                             "workers": workers, "load_average_start": load_start},
                 "quick": quick, "repetitions": reps, "drives": {}, "warnings": warnings}
    pool = LocalPool(workers) if workers > 1 else SerialPool()
    t0 = time.perf_counter()
    try:
        for drive in robot.DRIVES:
            progress(f"{drive}: pipeline and limit (1 core), pipeline ({workers} cores), "
                     f"naive ...")
            batch = load_config("tmaze").eval.batch_size  # as the evaluation runs
            all_once, peaks = pipeline_all(drive, batch, steps, pool)
            one = pipeline_and_limit(drive, batch, steps, reps, all_once)
            allc, peak = one["all_cores"], max(peaks)
            nai = naive(drive, steps, 1 if quick else 4, reps)
            nsub = substeps(make_scene("eight-goal", drive).model, CONTROL_DT)
            med = {k: statistics.median(v) for k, v in one.items()}
            allm, naim = statistics.median(allc), statistics.median(nai)
            sp = {"pipeline_steps_per_s": spread(one["pipeline"]),
                  "limit_steps_per_s": spread(one["limit"]),
                  "limit_no_sensors_steps_per_s": spread(one["no_sensors"]),
                  "limit_all_sensors_steps_per_s": spread(one["all_sensors"]),
                  "ratio_to_limit": spread(one["ratio"]),
                  "ratio_to_limit_no_sensors": spread(one["ratio_no_sensors"]),
                  "ratio_to_limit_all_sensors": spread(one["ratio_all_sensors"]),
                  "pipeline_all_cores_steps_per_s": spread(allc),
                  "scaling_all_cores": spread(one["scaling"]),
                  "naive_steps_per_s": spread(nai)}
            out["drives"][drive] = {
                "physics_steps_per_control_step": nsub, "robots_per_batch": batch,
                "limit_steps_per_s": med["limit"],
                "limit_no_sensors_steps_per_s": med["no_sensors"],
                "limit_all_sensors_steps_per_s": med["all_sensors"],
                "ratio_to_limit": med["ratio"],
                "ratio_to_limit_no_sensors": med["ratio_no_sensors"],
                "ratio_to_limit_all_sensors": med["ratio_all_sensors"],
                "pipeline_steps_per_s": med["pipeline"],
                "pipeline_robot_steps_per_s": med["pipeline"] / nsub,
                "pipeline_all_cores_steps_per_s": allm,
                "pipeline_all_cores_robot_steps_per_s": allm / nsub,
                "naive_steps_per_s": naim,
                "scaling_all_cores": med["scaling"],
                "ratio_to_naive": med["pipeline"] / naim,
                "worker_peak_rss_mb": peak, "spread": sp}
        frac = 0.1 if quick else 1.0
        gen_reps = 1 if quick else 3
        g = out["generation"] = {"fraction_measured": frac, "drive": "planar",
                                 "repetitions": gen_reps, "spread": {}}
        # our own workers have just run on every core
        _load_check(warnings, progress, workers, "before the generations")
        for kind, key in (("tmaze", "exp1"), ("eight-goal", "exp2")):
            for early in (False, True):
                progress(f"{kind} generation, early stopping {'on' if early else 'off'} ...")
                name = f"{key}_generation_s" + ("_early_stop" if early else "")
                times = generation_time(kind, pool, "planar", early, frac, gen_reps)
                g[name] = statistics.median(times)
                g["spread"][name] = spread(times)
        # the least a generation could take: its own physics at the limit, on every core
        progress("eight-goal generation's physics at the limit ...")
        lim = generation_limit("eight-goal", 24 if quick else 120, 2 if quick else 3)
        g["exp2_limit_steps_per_s"] = statistics.median(lim)
        g["spread"]["exp2_limit_steps_per_s"] = spread(lim)
        g["exp2_generation_s_at_limit"] = generation_physics_steps("eight-goal") / (
            g["exp2_limit_steps_per_s"] * workers)
        out["exp1_generation_s"] = g["exp1_generation_s"]
        out["exp2_generation_s"] = g["exp2_generation_s"]
        out["exp2_generation_s_early_stop"] = g["exp2_generation_s_early_stop"]
    finally:
        pool.close()
    out["machine"]["load_average_end"] = list(os.getloadavg())
    out["seconds"] = time.perf_counter() - t0
    for drive, d in out["drives"].items():  # the stable top-level keys, per drive
        for k in ("limit_steps_per_s", "pipeline_steps_per_s", "ratio_to_limit",
                  "scaling_all_cores", "ratio_to_naive"):
            out[f"{drive}_{k}"] = d[k]
    return out


def _mmm(values, fmt: str = ",.0f", width: int = 0) -> str:
    lo, med, hi = values
    return f"{med:>{width}{fmt}}  ({lo:{fmt}} .. {hi:{fmt}})"


def format_report(r: dict) -> str:
    lines = [f"machine: {r['machine']['cpus']} CPUs, {r['machine']['processor']}, "
             f"MuJoCo {r['machine']['mujoco']}, {r['machine']['workers']} workers, load "
             f"{r['machine']['load_average_start'][0]:.2f} at the start"
             + (" (quick)" if r["quick"] else "")
             + f"; median (min .. max) of {r['repetitions']} repetitions"]
    for w in r.get("warnings", []):
        lines.append(f"warning: {w}")
    for drive, d in r["drives"].items():
        sp = d["spread"]
        lines += [f"{drive} ({d['physics_steps_per_control_step']} physics steps per control "
                  f"step, {d['robots_per_batch']} robots per batch), physics steps/s:",
                  f"  limit (same work in C, 1 core)  {_mmm(sp['limit_steps_per_s'], width=9)}",
                  f"  ... physics alone (no sensors)  "
                  f"{_mmm(sp['limit_no_sensors_steps_per_s'], width=9)}",
                  f"  ... all sensors every step      "
                  f"{_mmm(sp['limit_all_sensors_steps_per_s'], width=9)}",
                  f"  pipeline, 1 worker              {_mmm(sp['pipeline_steps_per_s'], width=9)}"
                  f"  ({d['pipeline_robot_steps_per_s']:,.0f} robot control steps/s)",
                  f"  pipeline, all cores             "
                  f"{_mmm(sp['pipeline_all_cores_steps_per_s'], width=9)}"
                  f"  ({d['pipeline_all_cores_robot_steps_per_s']:,.0f} robot control steps/s)",
                  f"  naive Python loop, 1 core       {_mmm(sp['naive_steps_per_s'], width=9)}",
                  f"  pipeline/limit {_mmm(sp['ratio_to_limit'], '.2f')}   physics alone "
                  f"{d['ratio_to_limit_no_sensors']:.2f}   all sensors "
                  f"{d['ratio_to_limit_all_sensors']:.2f}",
                  f"  all cores/1 core {_mmm(sp['scaling_all_cores'], '.2f')}   pipeline/naive "
                  f"{d['ratio_to_naive']:.2f}   worker peak memory "
                  f"{d['worker_peak_rss_mb']:.0f} MB"]
    g = r["generation"]
    est = "" if g["fraction_measured"] == 1 else f" (from {g['fraction_measured']:.0%} of it)"
    lines.append(f"generation on all cores, planar{est}, s:")
    for key, label in (("exp1", "experiment 1"), ("exp2", "experiment 2")):
        lines.append(f"  {label}: {_mmm(g['spread'][f'{key}_generation_s'], '.1f')}, early "
                     f"stopping {_mmm(g['spread'][f'{key}_generation_s_early_stop'], '.1f')}")
    lines.append(f"  experiment 2's own physics at the limit on every core (perfect scaling): "
                 f"{g['exp2_generation_s_at_limit']:.1f} "
                 f"({g['exp2_limit_steps_per_s']:,.0f} physics steps/s a core)")
    lines.append(f"took {r['seconds']:.0f} s")
    return "\n".join(lines)
