"""Single trials of a run's controller as the run's task describes them: trial specs, episode
logs and videos (``khepera render``, the episodes a run logs, Figure 6).

The spec carries the run's own maze (its full parameters), simulator settings and drive, so a
log replays without the config; the config is attached to the log for provenance.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from khepera_mj.controller import Controller, dumps_controller, set_target
from khepera_mj.maze import MazeParams, enlarged
from replay.episode import Recording, TrialSpec, run_trial, trial_scene
from replay.log import write_log
from evolve.config import Config, dumps_config
from evolve.evaluate import SINGLE, Evaluator
from evolve.tasks import epoch_label


def default_seed(seed: int) -> list[int]:
    """The seed tuple of a single rendered trial."""
    return [int(seed), SINGLE, 0, 0, 0, 0]


def trial_spec(cfg: Config, controller: Controller, task, *, epoch: int = 0,
               seed: list[int] | None = None, heading_deg: float = 90.0,
               steps: int | None = None, maze: MazeParams | None = None,
               drive: str | None = None, initial: dict | None = None,
               clamp: dict | None = None) -> TrialSpec:
    """One trial of ``controller`` in epoch ``epoch`` of the run's task: the rows of its
    parameter sets that epoch uses, unless ``initial`` gives a group's initial states."""
    select = {}
    for name, rows in task.controller_args(np.array([epoch])).get("select", {}).items():
        target = set_target(name)
        if initial and target and target[0] == "gamma0" and target[1] in initial:
            continue
        if name in controller.parameters:
            select[name] = int(np.asarray(rows).ravel()[0])
    label = epoch_label(task, epoch) if not initial else \
        "initial " + ", ".join(f"{g} {v}" for g, v in initial.items())
    return TrialSpec(maze=(maze or cfg.maze.params()).to_dict(), drive=drive or cfg.sim.drive,
                     steps=steps or task.steps, seed=list(seed or default_seed(0)),
                     sim=cfg.sim.sim_config().to_dict(), heading_deg=float(heading_deg),
                     select=select, initial=initial, clamp=clamp, label=label)


def set_trials(cfg: Config, controller: Controller, *, mazes=("maze",), seeds=(0,),
               sets=None):
    """Each task set's trials, as ``khepera render --task-set K [--enlarged] --seed S`` runs
    them: ``(set, maze, seed, recording)`` for each set (default all the controller's), each of
    ``mazes`` ("maze", the run's own; "doubled", every corridor twice as long, in twice the
    steps) and each trial seed, in that order."""
    task = Evaluator(cfg).task
    own = cfg.maze.params()
    where = {"maze": (None, None), "doubled": (enlarged(own), 2 * task.steps)}
    for k in range(len(controller.parameters["gamma_task0_sets"])) if sets is None else sets:
        for name in mazes:
            maze, steps = where[name]
            for s in seeds:
                spec = trial_spec(cfg, controller, task, epoch=k, maze=maze, steps=steps,
                                  seed=default_seed(s))
                yield k, name, s, run_trial(controller, spec)


class _Scoring:
    """The task's own observer of one trial, kept with the simulator for its results."""

    def __init__(self, task, epoch: int):
        self.observer = task.observer(np.array([epoch]))

    def start(self, sim, policy) -> None:
        self.sim = sim
        self.observer.start(sim, policy)

    def step(self, sim, policy, ir_in) -> None:
        self.observer.step(sim, policy, ir_in)

    def results(self) -> dict:
        return {k: v[0].item() for k, v in self.observer.results(self.sim).items()}


def run_scored(controller: Controller, spec: TrialSpec, task, epoch: int) -> Recording:
    """Run one trial and record it with the task's per-trial results (its score...) added to
    ``rec.result``, as the evolution scored it."""
    scoring = _Scoring(task, epoch)
    rec = run_trial(controller, spec, observers=[scoring])
    rec.result = {**scoring.results(), **rec.result}
    return rec


def write_episode(path: str | Path, cfg: Config | None, controller: Controller, spec: TrialSpec,
                  rec: Recording | None = None) -> tuple[Recording, Path]:
    """Run (unless ``rec`` is given) and log one trial; returns the recording and the path."""
    rec = rec if rec is not None else run_trial(controller, spec)
    scene = trial_scene(spec)
    path = write_log(path, spec=spec.to_dict(), recording=rec, layout=scene.layout,
                     scene_xml=scene.xml, controller_json=dumps_controller(controller),
                     config_toml=None if cfg is None else dumps_config(cfg))
    return rec, path
