"""One trial of one controller, recorded step by step: what a log holds and a replay re-runs.

A :class:`TrialSpec` names everything that decides a trial besides the controller and the
resolved config: maze, drive, length, seed tuple, start heading, and what the controller is
told (experiment 1: the control-bias set, ``epoch`` 0 = left, 1 = right; experiment 2: a task
set, or gamma_task(0) given directly; optionally clamped control activities).
:func:`run_trial` runs it and returns a :class:`Recording` of every control step.
"""
from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from khepera_mj.controller import Controller
from evolve.evaluate import SINGLE, Evaluator, Trials


@dataclass
class TrialSpec:
    experiment: str  # "tmaze" | "eight-goal"
    maze: str
    drive: str
    steps: int
    seed: list[int]
    heading_deg: float = 90.0
    epoch: int | None = None  # control-bias set (experiment 1)
    task_set: int | None = None  # gamma_task(0) set (experiment 2)
    gamma: list[float] | None = None  # gamma_task(0) given directly
    clamp: list[float] | None = None  # control-neuron activities held constant

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrialSpec":
        names = set(cls.__dataclass_fields__)
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"trial spec has unknown keys {sorted(unknown)}")
        return cls(**d)


@dataclass
class Recording:
    """Per control step k = 0..T-1: the IR the controller read, its activities and commands,
    the commands after motor noise, and the state after the step; ``qpos0``/``pose0`` before
    the first step. Events as (step, kind, value)."""

    control_dt: float
    groups: dict[str, tuple[int, int]]
    qpos0: np.ndarray
    pose0: np.ndarray
    ir: list = field(default_factory=list)
    activity: list = field(default_factory=list)
    command: list = field(default_factory=list)
    applied: list = field(default_factory=list)
    qpos: list = field(default_factory=list)
    pose: list = field(default_factory=list)
    events: list = field(default_factory=list)
    result: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.array(getattr(self, k)) for k in
                ("ir", "activity", "command", "applied", "qpos", "pose")}

    @property
    def steps(self) -> int:
        return len(self.qpos)


class _Recorder:
    def __init__(self):
        self.rec: Recording | None = None

    def start(self, sim, ctrl) -> None:
        groups = {k: (s.start, s.stop) for k, s in ctrl.groups.items()}
        self.rec = Recording(sim.config.control_dt, groups, sim.qpos[0].copy(),
                             sim.pose[0].copy())

    def step(self, sim, ctrl, ir_in) -> None:
        r = self.rec
        r.ir.append(ir_in[0].copy())
        r.activity.append(ctrl.activity[0].copy())
        r.command.append(sim.command[0].copy())
        r.applied.append(sim.applied[0].copy())
        r.qpos.append(sim.qpos[0].copy())
        r.pose.append(sim.pose[0].copy())
        r.events.extend((e.step, e.kind, e.value) for e in sim.events)


def trial_config(cfg: dict, spec: TrialSpec) -> dict:
    """The config a trial runs under: the run's, with the spec's drive and length."""
    cfg = copy.deepcopy(cfg)
    cfg["sim"]["drive"] = spec.drive
    cfg["fitness"]["steps"] = spec.steps
    return cfg


def trial_scene(cfg: dict, spec: TrialSpec):
    """The (cached) scene a trial runs in."""
    from khepera_mj.sim import make_scene
    from evolve.evaluate import sim_config
    return make_scene(spec.maze, spec.drive, sim_config(trial_config(cfg, spec)).timestep)


def run_trial(cfg: dict, controller: Controller, spec: TrialSpec) -> Recording:
    """Run one trial and record it; ``cfg`` is the resolved config of the controller's run."""
    cfg = trial_config(cfg, spec)
    ev = Evaluator(cfg, maze=spec.maze, steps=spec.steps)
    p = controller.parameters
    params = {k: np.asarray(v)[None] for k, v in p.items()}
    args: dict = {}
    if "control_bias_sets" in p:
        args["bias_set"] = [spec.epoch or 0]
    if spec.gamma is not None:
        args["gamma_task0"] = np.array([spec.gamma])
    elif "gamma_task0_sets" in p:
        args["task_set"] = [spec.task_set or 0]
    if spec.clamp is not None:
        args["clamp"] = {"control": np.array([spec.clamp])}
    trials = Trials(np.zeros(1, int), np.array([spec.epoch or spec.task_set or 0]),
                    np.zeros(1, int), np.array([spec.seed], dtype=np.int64))
    recorder = _Recorder()
    result = ev.run(params, trials, controller_args=args,
                    headings=np.array([math.radians(spec.heading_deg)]), recorder=recorder)
    rec = recorder.rec
    sim = ev.simulator(1)
    rec.result = {"turns": sim.turns[0], "goal": sim.goal[0], "goal_step": int(sim.goal_step[0]),
                  "collisions": int(sim.collisions[0]), "unstable": bool(sim.unstable[0]),
                  "steps": rec.steps,
                  **{k: (v[0].item() if hasattr(v[0], "item") else v[0])
                     for k, v in result.items() if k in ("score",)}}
    return rec


def default_seed(seed: int) -> list[int]:
    """The seed tuple of a single rendered or replayed trial."""
    return [int(seed), SINGLE, 0, 0, 0, 0]
