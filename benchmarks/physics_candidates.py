"""Candidates for a cheaper physics step, each measured for speed and checked for fidelity.

Run: ``.venv/bin/python benchmarks/physics_candidates.py [--speed] [--fidelity] [--only NAME,...]``

Speed: ``mujoco.rollout`` on one thread (64 robots x 2000 physics steps in the eight-goal maze,
random wheel commands held for 25 steps, sensors off: the physics alone), every candidate
interleaved with the others in each repetition so that a noisy machine slows all alike; per
candidate min / median / max microseconds per physics step and the speed-up of the medians
against ``before`` (the physics of commit f13857a).

Fidelity, against ``before`` (issue 21):

* wall contacts: 24 robots pressed into the walls around the dead end for 1500 physics steps
  (``mujoco.rollout``), every state compared bit for bit;
* trajectories of ``examples/tmaze`` (both epochs x 3 headings, 500 control steps, the
  post-evaluation's noise seeds): the largest distance (mm) of the robot from where the
  physics puts it, over every control step;
* the Figure 3 map (441 trials, control neurons clamped on a 21 x 21 grid): the share of cells
  whose label (L / R / C / -) is unchanged;
* wall penetration: a robot driving into the dead end behind the start at full controller speed
  (10 units), head on and at 45 degrees, every physics step: the deepest contact (mm), against
  the 1.5 mm of models/khepera2/README.md.

A candidate is a function of the scene's MjSpec (and of the drive), plus a physics timestep;
``before`` undoes the contact pairs; ``pairs`` is the scene as built now. Prints one table row
per candidate (markdown).
"""
from __future__ import annotations

import argparse
import contextlib
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from khepera_mj import maze, robot, rollout, sim as sim_module  # noqa: E402
from khepera_mj.controller import load_controller  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "tmaze"
SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)


# ---------------------------------------------------------------------------- the candidates
def _walls(spec):
    return [g for g in spec.geoms if g.name.startswith("wall")]


def dynamic_walls(spec, drive):
    """The scene as it was at f13857a: walls in the dynamic collision (contype = conaffinity =
    2, the chassis's bit), no explicit pairs."""
    for p in list(spec.pairs):
        spec.delete(p)
    for g in _walls(spec):
        g.contype = g.conaffinity = maze.WALL_BIT
    return spec


def option(**kw):
    def apply(spec, drive):
        for k, v in kw.items():
            setattr(spec.option, k, v)
        return spec
    return apply


def flags(*bits):
    def apply(spec, drive):
        for b in bits:
            spec.option.disableflags |= int(b)
        return spec
    return apply


def chain(*fs):
    def apply(spec, drive):
        for f in fs:
            spec = f(spec, drive)
        return spec
    return apply


def contact_solref(solref):
    """Every wall contact with this solref (the chassis and walls; explicit pairs too)."""
    def apply(spec, drive):
        for g in spec.geoms:
            if g.name.startswith("wall") or g.name == f"{maze.ROBOT_PREFIX}chassis":
                g.solref = solref
        for p in spec.pairs:
            p.solref = solref
        return spec
    return apply


def no_goal_geoms(spec, drive):
    for g in [g for g in spec.geoms if g.name.startswith("goal_")]:
        spec.delete(g)
    return spec


def _no_walls(spec):
    for p in list(spec.pairs):
        spec.delete(p)
    for g in _walls(spec):
        spec.delete(g)
    return spec


@dataclass(frozen=True)
class Candidate:
    name: str
    what: str
    spec: Callable = lambda spec, drive: spec
    timestep: float | None = None


D = mujoco.mjtDisableBit
CANDIDATES = [
    Candidate("before", "the physics of f13857a: walls in the dynamic collision", dynamic_walls),
    Candidate("pairs", "explicit contact pairs chassis x wall, walls out of the broadphase "
              "(the scene as built now)"),
    Candidate("no_midphase", "midphase off", flags(D.mjDSBL_MIDPHASE)),
    Candidate("no_warmstart", "warm start off", flags(D.mjDSBL_WARMSTART)),
    Candidate("pgs", "PGS solver", option(solver=mujoco.mjtSolver.mjSOL_PGS)),
    Candidate("cg", "CG solver", option(solver=mujoco.mjtSolver.mjSOL_CG)),
    Candidate("iter10", "Newton, 10 iterations at most (100)", option(iterations=10)),
    Candidate("euler", "Euler integrator (unstable: the stiff servos need implicitfast)",
              option(integrator=mujoco.mjtIntegrator.mjINT_EULER)),
    Candidate("no_goals", "no goal-marker geoms (8 of 47 geoms)", no_goal_geoms),
    # a bound, not a candidate: what the walls cost at all (kinematics, pairs, rays)
    Candidate("no_walls", "(bound) no walls at all", lambda spec, drive: _no_walls(spec)),
    Candidate("dt16", "16 ms physics step (2 per control step), contact as before "
              "(refsafe: time constant 32 ms)", timestep=0.016),
    Candidate("dt16_stiff", "16 ms physics step, refsafe off, contact time constant 16 ms",
              chain(flags(D.mjDSBL_REFSAFE), contact_solref([0.016, 1])), timestep=0.016),
]
BY_NAME = {c.name: c for c in CANDIDATES}


def candidate_spec(c: Candidate, layout, drive):
    spec = maze.build_scene(layout, drive, timestep=c.timestep)
    return c.spec(spec, drive)


@contextlib.contextmanager
def using(c: Candidate):
    """Every scene the simulator builds inside the block is the candidate's."""
    original = sim_module.build_scene

    def build(layout, drive="planar", *, timestep=None):
        return c.spec(original(layout, drive, timestep=timestep), drive)

    from evolve import evaluate  # its workers' evaluators hold their scenes: built anew
    sim_module.build_scene = build
    sim_module._scene_cached.cache_clear()
    evaluate._EVALUATORS.clear()
    try:
        yield
    finally:
        sim_module.build_scene = original
        sim_module._scene_cached.cache_clear()
        evaluate._EVALUATORS.clear()


# ---------------------------------------------------------------------------- speed
def speed(cands, drive="planar", reps=7, n=64, steps=2000, sensors=False) -> dict:
    layout = maze.build_layout(maze.named_maze("eight-goal"))
    rng = np.random.default_rng(0)
    cmd = rng.integers(-10, 11, (n, steps // 25, 2)).repeat(25, axis=1).astype(float)
    jobs = {}
    for c in cands:
        m = candidate_spec(c, layout, drive).compile()
        if not sensors:
            m.opt.disableflags |= SENSOR_OFF
        # a coarser step does the same simulated time in fewer steps: time per 8 ms of physics
        k = round(m.opt.timestep / 0.008)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        s0 = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, s0, spec)
        ctrl = np.zeros((n, steps // k, m.nu))
        ctrl[:, :, :2] = cmd[:, ::k]
        jobs[c.name] = (m, d, np.tile(s0, (n, 1)), ctrl)
    times = {name: [] for name in jobs}
    from mujoco import rollout as mj_rollout
    for rep in range(reps + 1):
        for name, (m, d, init, ctrl) in jobs.items():
            t = time.perf_counter()
            mj_rollout.rollout(m, d, init, ctrl)
            if rep:  # the first round warms up
                times[name].append((time.perf_counter() - t) / (n * steps) * 1e6)
    return times


# ---------------------------------------------------------------------------- fidelity
def _example():
    from evolve.config import load_config
    cfg = load_config(str(EXAMPLE / "config.toml"))
    return cfg, load_controller(EXAMPLE / "best.json")


def trajectories(c: Candidate) -> np.ndarray:
    """(6, 501, 2) x, y of examples/tmaze in both epochs x 3 headings."""
    from evolve.evaluate import POST_EVAL, Evaluator, trial_table
    cfg, ctrl = _example()
    cfg = cfg.replace(sim={"timestep": c.timestep or 0.008})
    with using(c):
        ev = Evaluator(cfg)
        trials = trial_table(cfg.ga.seed, POST_EVAL, 0, 1, ev.task.n_epochs, ev.task.trials)
        params = {k: np.repeat(np.asarray(v)[None], len(trials), axis=0)
                  for k, v in ctrl.parameters.items()}
        trace = rollout.Trace()
        ev.run(params, trials, observers=[trace])
    return trace.arrays()["pose"][:, :, :2]


def fig3_labels(c: Candidate) -> np.ndarray:
    from evolve.analysis import control_phase
    from evolve.pool import SerialPool
    cfg, ctrl = _example()
    cfg = cfg.replace(sim={"timestep": c.timestep or 0.008})
    with using(c):
        pool = SerialPool()
        try:
            return np.array(control_phase(pool, cfg, ctrl)["labels"])
        finally:
            pool.close()


def penetration_mm(c: Candidate, drive="planar") -> tuple[float, float]:
    """Deepest wall contact (mm) of a robot driving at 10 units into the dead end behind the
    start for 3 s, checked at every physics step: head on, and at 45 degrees (it slides into
    the corner)."""
    layout = maze.build_layout(maze.named_maze("tmaze"))
    m = candidate_spec(c, layout, drive).compile()
    d = mujoco.MjData(m)
    nsub = round(0.032 / m.opt.timestep)
    wall_y = -layout.params.start_margin
    out = []
    for heading in (-np.pi / 2, -np.pi / 4):
        deepest = 0.0
        mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
        d.qpos[:] = robot.start_qpos(drive, (0.0, wall_y + robot.BODY_RADIUS_M + 0.02, heading))
        mujoco.mj_forward(m, d)
        for _ in range(round(3.0 / 0.032)):
            d.ctrl[:2] = 10
            for _ in range(nsub):
                mujoco.mj_step(m, d)
                if d.ncon:
                    deepest = max(deepest, -float(d.contact.dist[: d.ncon].min()))
        out.append(deepest * 1000)
    return tuple(out)


def wall_states(c: Candidate, drive="planar") -> np.ndarray:
    """States of 24 robots driven by random, mostly forward commands near the dead end behind
    the start for 1500 physics steps (70% of the steps in wall contact, 9% with two walls):
    a candidate that keeps these bit for bit changes no contact."""
    from mujoco import rollout as mj_rollout
    layout = maze.build_layout(maze.named_maze("tmaze"))
    m = candidate_spec(c, layout, drive).compile()
    k = round(m.opt.timestep / 0.008)
    n, steps = 24, 1500 // k
    rng = np.random.default_rng(0)
    u = rng.integers(-2, 11, (n, 1500 // 25, 2)).repeat(25, axis=1).astype(float)[:, ::k]
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    init = np.empty((n, mujoco.mj_stateSize(m, spec)))
    for i in range(n):
        mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
        d.qpos[:] = robot.start_qpos(drive, (-0.03 + 0.06 * i / (n - 1), -0.02,
                                             -np.pi / 2 + 0.3 * (i % 5 - 2)))
        mujoco.mj_getState(m, d, init[i], spec)
    ctrl = np.zeros((n, steps, m.nu))
    ctrl[:, :, :2] = u
    return mj_rollout.rollout(m, d, init, ctrl)[0]


def fidelity(cands) -> dict:
    ref = BY_NAME["before"]
    base_xy, base_map = trajectories(ref), fig3_labels(ref)
    base_walls = wall_states(ref)
    out = {}
    for c in cands:
        walls = wall_states(c)
        same = walls.shape == base_walls.shape and np.array_equal(walls, base_walls)
        xy = base_xy if c.name == "before" else trajectories(c)
        labels = base_map if c.name == "before" else fig3_labels(c)
        dev = np.linalg.norm(xy - base_xy, axis=2).max() * 1000 \
            if xy.shape == base_xy.shape else float("inf")  # a trial that went unstable ended
        out[c.name] = {"wall_contacts_identical": bool(same), "trajectory_mm": float(dev),
                       "fig3_same": float((labels == base_map).mean()),
                       "penetration_mm": penetration_mm(c)}
        print(c.name, out[c.name], flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--fidelity", action="store_true")
    ap.add_argument("--only", default="")
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--drive", default="planar")
    args = ap.parse_args()
    cands = [BY_NAME[n] for n in args.only.split(",")] if args.only else CANDIDATES
    if BY_NAME["before"] not in cands:
        cands = [BY_NAME["before"], *cands]
    # Euler blows up at once: nothing to time; no walls is no maze to check fidelity in
    skip = {"speed": set() if args.only else {"euler"},
            "fidelity": set() if args.only else {"no_walls"}}
    if args.speed:
        times = speed([c for c in cands if c.name not in skip["speed"]], args.drive, args.reps)
        base = statistics.median(times["before"])
        print("| candidate | µs per 8 ms of physics, min / median / max | speed-up (median) |")
        print("|---|---:|---:|")
        for name, t in times.items():
            print(f"| {name} | {min(t):.2f} / {statistics.median(t):.2f} / {max(t):.2f} | "
                  f"{base / statistics.median(t):.2f} |")
    if args.fidelity:
        res = fidelity([c for c in cands if c.name not in skip["fidelity"]])
        print("| candidate | wall contacts bit for bit | trajectories: max deviation (mm) | "
              "Figure 3 cells unchanged | penetration head on / 45° (mm) |")
        print("|---|---|---:|---:|---:|")
        for name, r in res.items():
            a, b = r["penetration_mm"]
            print(f"| {name} | {'yes' if r['wall_contacts_identical'] else 'no'} | "
                  f"{r['trajectory_mm']:.3f} | {r['fig3_same']:.1%} | {a:.2f} / {b:.2f} |")


if __name__ == "__main__":
    main()
