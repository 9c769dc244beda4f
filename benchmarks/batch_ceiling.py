"""The ceiling of any closed loop built on ``mujoco.batch``: the pipeline's own physics, replayed
through a ``Batch`` with Python doing nothing but write ``ctrl``, against the limit.

Run, from a checkout::

    .venv/bin/python benchmarks/batch_ceiling.py [--robots 240] [--steps 500] [--reps 8]

One worker evaluates a batch of ``--robots`` random genomes for ``--steps`` control steps
(experiment 1's task in the eight-goal maze, planar drive: what ``khepera bench`` measures) and
records the wheel commands its robots applied. Then, alternated repetition by repetition, so
that a load that comes and goes slows all alike:

* **pipeline**: the same evaluation again (``Evaluator.run_genomes``);
* **replay, 2 calls**: a ``Batch`` of as many simulations, from the same starts, stepped the
  way the pipeline steps it: per control step, the commands written into ``ctrl``, one
  ``Batch.step`` of 3 substeps with the sensors off and one of 1 substep with them on;
* **replay, 1 call**: the same with one ``Batch.step`` of 4 substeps and the sensors off
  throughout (what one call a control step would cost, less the sensors);
* **limit**: ``mujoco.rollout`` of the same commands, as ``khepera bench`` computes it (sensors
  off, plus a quarter of the sensors' cost).

The replays must end where the pipeline's robots end, bit for bit (checked). Prints every
figure's min / median / max in physics steps/s and the ratios of the medians of the
repetitions' ratios: replay / limit is what a Python loop that does no work at all would reach,
the pipeline / replay is what the pipeline's own Python costs.
"""
from __future__ import annotations

import argparse
import statistics
import time

import mujoco
import numpy as np

from evolve.bench import SENSOR_OFF, CONTROL_DT, Limit, _bench_config, _Controls, _genomes
from evolve.evaluate import Evaluator, trial_table
from khepera_mj.sim import substeps
from mujoco.batch import Batch


class Replay:
    """The recorded commands stepped through a ``Batch`` from the recorded starts."""

    def __init__(self, model, controls: np.ndarray, starts: np.ndarray):
        self.controls, self.starts = controls, starts
        self.n, self.steps, _ = controls.shape
        self.nsub = substeps(model, CONTROL_DT)
        self.batch = Batch(model, nsim=self.n, nthread=1)
        self.qpos, self.ctrl = self.batch.bind("qpos"), self.batch.bind("ctrl")
        self.flags = self.batch.expand("opt.disableflags")
        self.key = model.key("start").id

    def _reset(self) -> None:
        self.batch.reset(keyframe=np.full(self.n, self.key), stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[:] = self.starts
        self.batch.forward()

    def run(self, calls: int) -> float:
        """Physics steps/s of one replay with ``calls`` (1 or 2) ``Batch.step`` calls a control
        step."""
        self._reset()
        ctrl, flags, step, nsub = self.ctrl, self.flags, self.batch.step, self.nsub
        t0 = time.perf_counter()
        if calls == 2:
            for t in range(self.steps):
                ctrl[:, :2] = self.controls[:, t]
                flags |= SENSOR_OFF
                step(nstep=nsub - 1)
                flags &= ~SENSOR_OFF
                step(nstep=1)
        else:
            flags |= SENSOR_OFF
            for t in range(self.steps):
                ctrl[:, :2] = self.controls[:, t]
                step(nstep=nsub)
            flags &= ~SENSOR_OFF
        return self.n * self.steps * nsub / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=240)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--reps", type=int, default=8)
    args = ap.parse_args()
    ev = Evaluator(_bench_config("planar", args.steps))
    bits = _genomes(ev, args.robots)
    trials = trial_table(0, 0, 0, args.robots, 1, 1)
    nsub = substeps(ev.scene.model, CONTROL_DT)
    params = {k: v[trials.individual] for k, v in ev.layout.decode_population(bits).items()}
    rec = _Controls()

    class _End:  # the robots' last positions
        def start(self, sim, ctrl):
            pass

        def step(self, sim, ctrl, ir_in):
            self.qpos = sim.qpos.copy()

    end = _End()
    ev.run(params, trials, observers=[rec, end])
    controls = np.stack(rec.steps, axis=1)
    replay = Replay(ev.scene.model, controls, rec.qpos0)
    replay.run(2)
    if not np.array_equal(replay.qpos, end.qpos):
        raise SystemExit("the replay does not end where the pipeline's robots end")
    limit = Limit("planar", controls, rec.qpos0, model=ev.scene.model)
    limit.once()
    fig = {k: [] for k in ("pipeline", "replay, 2 calls", "replay, 1 call", "limit")}
    ratios = {k: [] for k in ("replay / limit", "replay 1 call / limit", "pipeline / limit",
                              "pipeline / replay")}
    work = args.robots * args.steps * nsub
    for r in range(args.reps):
        t = time.perf_counter()
        ev.run_genomes(bits, trials)
        p = work / (time.perf_counter() - t)
        two, one, lim = replay.run(2), replay.run(1), limit.once()["limit"]
        for k, v in zip(fig, (p, two, one, lim)):
            fig[k].append(v)
        for k, v in zip(ratios, (two / lim, one / lim, p / lim, p / two)):
            ratios[k].append(v)
        print(f"rep {r + 1}: " + ", ".join(f"{k} {v[-1]:,.0f}" for k, v in fig.items()),
              flush=True)
    print(f"\n{args.robots} robots x {args.steps} control steps, planar, one core, "
          f"{args.reps} alternated repetitions (min / median / max):\n")
    print("| figure | physics steps/s or ratio |\n|---|---:|")
    for k, v in fig.items():
        print(f"| {k} | {min(v):,.0f} / **{statistics.median(v):,.0f}** / {max(v):,.0f} |")
    for k, v in ratios.items():
        print(f"| {k} | {min(v):.2f} / **{statistics.median(v):.2f}** / {max(v):.2f} |")


if __name__ == "__main__":
    main()
