"""Tasks: what an experiment asks of a controller (Paine & Tani 2004 §3; SPEC §6).

A task says which trials a controller runs (epochs x trials, start headings), which parameter
sets the network carries and which row each epoch uses, how each control step is scored (an
observer of the closed loop), how trial results become one fitness per individual, and how a
post-evaluation is summarised. The two experiments of the paper are registered here as
``tmaze`` and ``eight-goal``; plug-ins register theirs through the ``khepera_mj.tasks``
entry-point group or a ``package.module:Name`` reference in ``[experiment] kind``.

The protocol (:class:`Task`) is small: a class with a ``Settings`` model for its ``[fitness]``
table, a ``defaults`` TOML file every config of it overrides, and the methods below. Trial
results are plain arrays, one entry per trial, so they can be computed in any worker and
concatenated in trial order.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, ClassVar, Protocol

import numpy as np

from khepera_mj.controller import bias_sets
from khepera_mj.maze import MazeLayout, enlarged
from khepera_mj.registry import Registry
from evolve.schema import Field, FitnessSection

if TYPE_CHECKING:
    from evolve.config import Config

EXPERIMENTS_DIR = Path(__file__).resolve().parent / "experiments"


class Task(Protocol):
    """What the evolution, post-evaluation and episode code need of an experiment."""

    Settings: ClassVar[type[FitnessSection]]  # the [fitness] table
    defaults: ClassVar[Path | None]  # TOML file of every default

    steps: int  # control steps per trial
    trials: int  # trials per epoch
    n_epochs: int

    def __init__(self, cfg: "Config", layout: MazeLayout) -> None: ...

    @classmethod
    def check(cls, cfg: "Config") -> None:
        """Refuse (ConfigError-style ValueError) a config the task cannot run."""

    def parameter_sets(self) -> dict[str, int]:
        """The parameter sets the network carries: name -> rows (see khepera_mj.controller)."""

    def controller_args(self, epochs: np.ndarray) -> dict:
        """``BatchController`` keyword arguments for trials of these epochs (``select``...)."""

    def heading(self, trial: np.ndarray) -> np.ndarray:
        """Start heading (rad) of each trial index."""

    def epoch_name(self, epoch: int) -> str:
        """The epoch in words, for file names and people ("left", "set03")."""

    def observer(self, epochs: np.ndarray):
        """A closed-loop observer for one batch; its ``results(sim)`` gives per-trial arrays."""

    def fitness(self, individual: np.ndarray, epoch: np.ndarray, res: dict, n: int
                ) -> tuple[np.ndarray, dict]:
        """Per-individual fitness (n,) and the measures history.csv records."""

    def summarise_post(self, epoch: np.ndarray, res: dict) -> dict:
        """The post-evaluation summary (post_eval.json)."""


#: Tasks by name.
TASKS: Registry[type] = Registry("task", "khepera_mj.tasks")


def epoch_label(task: Task, epoch: int) -> str:
    """The epoch as people read it: the task's own ``epoch_label`` (optional in the protocol:
    "task set 3", "top set 1, task set 2"), else "epoch NAME"."""
    own = getattr(task, "epoch_label", None)
    return own(epoch) if own is not None else f"epoch {task.epoch_name(epoch)}"


class TreeMazeTask:
    """A base for tasks in the T-junction mazes: trial length, trials per epoch, headings."""

    Settings: ClassVar[type[FitnessSection]] = FitnessSection
    defaults: ClassVar[Path | None] = None

    def __init__(self, cfg: "Config", layout: MazeLayout):
        f = cfg.fitness
        self.layout = layout
        self.steps, self.trials = f.steps, f.trials
        self.headings = np.radians(np.array(f.headings_deg, dtype=float))

    @classmethod
    def check(cls, cfg: "Config") -> None:
        pass

    def heading(self, trial: np.ndarray) -> np.ndarray:
        """Start heading (rad) of each trial: the headings in turn."""
        return self.headings[np.asarray(trial) % len(self.headings)]

    def epoch_name(self, epoch: int) -> str:
        return f"set{int(epoch):02d}"

    def epoch_label(self, epoch: int) -> str:
        """The epoch as people read it: "epoch left", "task set 3"."""
        return f"epoch {self.epoch_name(epoch)}"

    def epoch_index(self, name: str) -> int:
        """The epoch of a name as :meth:`epoch_name` gives it, or of its index."""
        for e in range(self.n_epochs):
            if name in (self.epoch_name(e), str(e)):
                return e
        raise ValueError(f"unknown epoch {name!r}: choose one of "
                         f"{', '.join(self.epoch_name(e) for e in range(self.n_epochs))}")


EPOCH_NAMES = ("left", "right")


class TMazeSettings(FitnessSection):
    avoid_weight: float = Field(default=1.0, ge=0, description="a weight >= 0")
    goal_weight: float = Field(default=1.0, ge=0, description="a weight >= 0")


class _TMazeScore:
    """Per step: the obstacle-avoidance and goal-approach terms (both in [0, 1])."""

    def __init__(self, task: "TMazeTask", epochs: np.ndarray):
        self.task = task
        n = len(epochs)
        arm = task.arm
        self.avoid, self.goal = np.zeros(n), np.zeros(n)
        self.arm_dir = np.array([arm[e].direction for e in epochs])
        self.arm_len = np.array([arm[e].length for e in epochs])
        self.arm_seg = np.array([arm[e].index for e in epochs])
        self.stem_seg = arm[0].parent

    def start(self, sim, policy) -> None:
        pass

    def step(self, sim, policy, ir_in) -> None:
        t = self.task
        act = sim.stepped  # every step of the trial, its last one included
        every = act.all()
        a = sim.wheel_speed / t.v_max  # the speeds it has, not those commanded (SPEC §6)
        speed = np.clip((a[:, 0] + a[:, 1]) / 2, 0.0, 1.0)
        turn = np.clip(np.abs(a[:, 0] - a[:, 1]) / 2, 0.0, 1.0)
        ir = sim.ir.max(axis=1)
        term = speed * (1 - np.sqrt(turn)) * (1 - ir)
        self.avoid += term if every else np.where(act, term, 0.0)
        rel = sim.pose[:, :2] - t.j0
        in_square = (sim.segment == self.stem_seg) & (rel @ t.stem_dir >= -t.half_width)
        on = act & ((sim.segment == self.arm_seg) | in_square)
        if on.any():  # adding 0.0 to the others changes nothing
            along = np.einsum("ij,ij->i", rel, self.arm_dir)
            self.goal += np.where(on, np.clip(along / self.arm_len, 0.0, 1.0), 0.0)

    def results(self, sim) -> dict:
        t = self.task
        ok = ~sim.unstable
        score = (t.w_avoid * self.avoid + t.w_goal * self.goal) / t.steps
        first = np.array([s[:1] or "-" for s in sim.turns])
        return {"score": np.where(ok, score, 0.0), "first_turn": first,
                "goal": np.array([g or "" for g in sim.goal]),
                "collisions": sim.collisions.copy(), "reentries": sim.reentries.copy(),
                "unstable": sim.unstable.copy()}


class TMazeTask(TreeMazeTask):
    """Experiment 1: 2 epochs (left goal, right goal) x ``trials`` start headings; the epochs
    differ only in the control neurons' biases (``control_bias_sets``, row 0 left, 1 right)."""

    Settings = TMazeSettings
    defaults = EXPERIMENTS_DIR / "tmaze.toml"

    def __init__(self, cfg: "Config", layout: MazeLayout):
        super().__init__(cfg, layout)
        f = cfg.fitness
        self.w_avoid, self.w_goal = f.avoid_weight, f.goal_weight
        self.v_max = cfg.network.v_max
        self.n_epochs = len(EPOCH_NAMES)
        j0 = layout.junctions[0]
        self.j0 = np.array(j0.pos)
        stem = layout.segments[j0.segment]
        self.stem_dir = np.array(stem.direction)
        self.half_width = layout.params.width / 2
        self.arm = [layout.segments[j0.children[t]] for t in "LR"]

    def parameter_sets(self) -> dict[str, int]:
        return {"control_bias_sets": self.n_epochs}

    def controller_args(self, epochs: np.ndarray) -> dict:
        return {"select": {"control_bias_sets": epochs}}

    def epoch_name(self, epoch: int) -> str:
        return EPOCH_NAMES[int(epoch)]

    def observer(self, epochs: np.ndarray) -> _TMazeScore:
        return _TMazeScore(self, epochs)

    def fitness(self, individual: np.ndarray, epoch: np.ndarray, res: dict, n: int
                ) -> tuple[np.ndarray, dict]:
        """Mean trial score per individual; measures of the best one."""
        fit = np.bincount(individual, weights=res["score"], minlength=n) / \
            np.bincount(individual, minlength=n)
        best = int(np.argsort(-fit, kind="stable")[0])
        mine = individual == best
        measures = {}
        for e, name in enumerate(EPOCH_NAMES):
            sel = mine & (epoch == e)
            measures[f"best_{name}_turns"] = float(np.mean(res["first_turn"][sel] == name[0].upper()))
        measures["best_collisions"] = int(res["collisions"][mine].sum())
        measures["unstable_trials"] = int(res["unstable"].sum())
        return fit, measures

    def summarise_post(self, epoch: np.ndarray, res: dict) -> dict:
        out = {}
        for e, name in enumerate(EPOCH_NAMES):
            sel = epoch == e
            turns = res["first_turn"][sel]
            out[name] = {"trials": int(sel.sum()),
                         "turn_success": float(np.mean(turns == name[0].upper())),
                         "first_turns": {t: int(np.sum(turns == t)) for t in ("L", "R", "-")},
                         "goal_reached": float(np.mean(res["goal"][sel] == name[0].upper())),
                         "collisions": int(res["collisions"][sel].sum()),
                         "reentries": int(res["reentries"][sel].sum()),
                         "unstable": int(res["unstable"][sel].sum())}
        out["turns_left_and_right"] = bool(out["left"]["turn_success"] > 0.5
                                           and out["right"]["turn_success"] > 0.5)
        return out


class GoalSettings(FitnessSection):
    task_sets: int = Field(default=12, ge=1, le=1000, description="an integer >= 1")
    goal_reward: float = Field(default=1.0, gt=0, description="a reward > 0")
    scales: list[Annotated[float, Field(gt=0, le=10)]] = Field(
        default=[1.0], min_length=1,
        description="corridor-length scales the trials cycle through (trial t in scale "
                    "t mod len); a goal counts only if every scale reaches it")
    partial_credit: float = Field(
        default=0.0, ge=0, le=1,
        description="a fraction in [0, 1]: with several scales, the share of the reward a set "
                    "earns for each trial reaching a goal that no set reaches at every scale "
                    "(0: nothing); below 1 / (trials x goals) it only breaks ties")
    held_biases: list[str] = Field(
        default=[],
        description="neuron groups whose biases each task set also carries, held the whole "
                    "trial (\"task\": task_bias_sets beside gamma_task0_sets)")


class GoalOutcome:
    """Observer of a goal-reaching task: nothing to add per step; the results are the goal
    each trial reached (an index into the maze's goals, -1 for none), its turns, its wall
    contacts and whether it went unstable."""

    def __init__(self, labels: tuple[str, ...]):
        self.labels = labels

    def start(self, sim, policy) -> None:
        pass

    def step(self, sim, policy, ir_in) -> None:
        pass

    def results(self, sim) -> dict:
        index = {g: i for i, g in enumerate(self.labels)}
        goal = np.array([index.get(g, -1) if g else -1 for g in sim.goal])
        goal = np.where(sim.unstable, -1, goal)
        return {"goal_index": goal, "turns": np.array([t or "-" for t in sim.turns]),
                "collisions": sim.collisions.copy(), "reentries": sim.reentries.copy(),
                "unstable": sim.unstable.copy()}


class EightGoalTask(TreeMazeTask):
    """Experiment 2: ``task_sets`` epochs (one gamma_task(0) set each) x ``trials``;
    equation (1) over the goals of the run's maze (8 in the eight-goal maze, 16 at depth 4)."""

    Settings = GoalSettings
    defaults = EXPERIMENTS_DIR / "eight-goal.toml"

    def __init__(self, cfg: "Config", layout: MazeLayout):
        super().__init__(cfg, layout)
        f = cfg.fitness
        self.n_epochs = f.task_sets
        self.reward = f.goal_reward
        self.labels = layout.goal_labels
        self.stable_fraction = cfg.post_eval.stable_fraction
        self.scales = list(f.scales)
        self.partial_credit = f.partial_credit
        self.sets = ["gamma_task0_sets"] + [bias_sets(g) for g in f.held_biases]
        if len(self.scales) > 1:  # the run's maze with its lengths scaled, trials as long
            self.mazes = [(enlarged(layout.params, s) if s != 1.0 else layout.params,
                           int(round(self.steps * s))) for s in self.scales]

    def maze_index(self, epoch: np.ndarray, trial: np.ndarray) -> np.ndarray:
        """Which of ``mazes`` each trial runs in: the scales in turn."""
        return np.asarray(trial) % len(self.scales)

    @classmethod
    def check(cls, cfg: "Config") -> None:
        if cfg.network.n_task < 1:
            raise ValueError("network.n_task = 0; eight-goal needs task neurons (>= 1)")
        if cfg.fitness.partial_credit and len(cfg.fitness.scales) < 2:
            raise ValueError("fitness.partial_credit pays goals reached at some scales only; "
                             "give fitness.scales two or more, or leave partial_credit out")
        arch = cfg.network.architecture()
        for g in cfg.fitness.held_biases:
            if arch.size(g) < 1:
                raise ValueError(f"fitness.held_biases names {g!r}, which the network lacks; "
                                 f"give groups it has ({', '.join(arch.groups)})")

    def parameter_sets(self) -> dict[str, int]:
        return {name: self.n_epochs for name in self.sets}

    def controller_args(self, epochs: np.ndarray) -> dict:
        return {"select": {name: epochs for name in self.sets}}

    def epoch_label(self, epoch: int) -> str:
        return f"task set {int(epoch)}"

    def observer(self, epochs: np.ndarray) -> GoalOutcome:
        return GoalOutcome(self.labels)

    def reward_table(self, individual, epoch, res, n) -> tuple[np.ndarray, np.ndarray]:
        """R[p, g, i]: reward individual p got for goal g from task set i, summed over trials;
        with several scales, 0 unless set i reached g at every scale. Beside it the same sum
        where set i reached g at some scales only (``partial_credit`` of it is paid)."""
        m = np.asarray(res.get("maze_index", np.zeros(len(individual), dtype=int)))
        table = np.zeros((n, len(self.labels), self.n_epochs, len(self.scales)))
        hit = res["goal_index"] >= 0
        np.add.at(table, (individual[hit], res["goal_index"][hit], epoch[hit], m[hit]),
                  self.reward)
        every, total = (table > 0).all(axis=3), table.sum(axis=3)
        return total * every, total * ~every

    def fitness(self, individual, epoch, res, n) -> tuple[np.ndarray, dict]:
        table, partial = self.reward_table(individual, epoch, res, n)
        best_per_goal = table.max(axis=2)  # (P, goals)
        fit = best_per_goal.sum(axis=1)
        if self.partial_credit:  # a goal's best partial set, for the goals no set reaches fully
            fit = fit + self.partial_credit * np.where(
                best_per_goal > 0, 0.0, partial.max(axis=2)).sum(axis=1)
        best = int(np.argsort(-fit, kind="stable")[0])
        measures = {"best_goals_found": int((best_per_goal[best] > 0).sum()),
                    "best_goals_every_trial": int(
                        (best_per_goal[best] >= self.reward * self.trials - 1e-12).sum()),
                    "mean_goals_found": float((best_per_goal > 0).sum(axis=1).mean()),
                    "unstable_trials": int(res["unstable"].sum())}
        return fit, measures

    def summarise_post(self, epoch: np.ndarray, res: dict) -> dict:
        sets = []
        stable, found = set(), set()
        for i in range(self.n_epochs):
            g = res["goal_index"][epoch == i]
            reached = [self.labels[k] if k >= 0 else None for k in g]
            counts = {lab: reached.count(lab) for lab in self.labels if reached.count(lab)}
            found.update(counts)
            top = max(counts, key=counts.get) if counts else None
            frac = counts[top] / len(g) if top else 0.0
            is_stable = top is not None and frac >= self.stable_fraction
            if is_stable:
                stable.add(top)
            sets.append({"set": i, "goals": reached, "most_frequent": top,
                         "fraction": frac, "stable": is_stable,
                         "collisions": int(res["collisions"][epoch == i].sum()),
                         "reentries": int(res["reentries"][epoch == i].sum())})
        return {"sets": sets, "goals_found": len(found), "stable_goals": len(stable),
                "found": sorted(found), "stable": sorted(stable)}


class NestedGoalSettings(GoalSettings):
    top_sets: int = Field(default=4, ge=1, le=100,
                          description="initial-state sets of the top level, an integer >= 1")


class NestedGoalTask(EightGoalTask):
    """Sequences of sequences (with the ``three-level`` architecture): ``top_sets`` initial
    states of the top level times ``task_sets`` of the task neurons; epoch e combines top set
    e // task_sets with task set e % task_sets, and equation (1) takes each combination as a
    set. In the 16-goal maze, say 4 x 4: the top level can choose the first two turns and the
    task level the last two."""

    Settings = NestedGoalSettings

    def __init__(self, cfg: "Config", layout: MazeLayout):
        super().__init__(cfg, layout)
        self.top_sets, self.task_sets = cfg.fitness.top_sets, cfg.fitness.task_sets
        self.n_epochs = self.top_sets * self.task_sets

    @classmethod
    def check(cls, cfg: "Config") -> None:
        super().check(cfg)
        if cfg.network.groups.get("top", 0) < 1:
            raise ValueError("network.groups.top is missing; nested-goals needs a top level "
                             "(connectivity = \"three-level\", groups = {top = 2})")

    def parameter_sets(self) -> dict[str, int]:
        return {"gamma_top0_sets": self.top_sets, "gamma_task0_sets": self.task_sets}

    def controller_args(self, epochs: np.ndarray) -> dict:
        epochs = np.asarray(epochs)
        return {"select": {"gamma_top0_sets": epochs // self.task_sets,
                           "gamma_task0_sets": epochs % self.task_sets}}

    def epoch_label(self, epoch: int) -> str:
        return f"top set {int(epoch) // self.task_sets}, task set {int(epoch) % self.task_sets}"


TASKS.register("tmaze", TMazeTask)
TASKS.register("eight-goal", EightGoalTask)
TASKS.register("nested-goals", NestedGoalTask)
