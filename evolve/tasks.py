"""The two experiments' trials and fitness rules (Paine & Tani 2004 §3; SPEC §6).

A *task* says which trials a controller runs (epochs, start headings), what the controller is
told per trial (experiment 1: which control-bias set; experiment 2: which gamma_task(0) set),
how each control step is scored, and how trial results become one fitness per individual.

Trial results are plain arrays, one entry per trial, so they can be computed in any worker and
concatenated in trial order.
"""
from __future__ import annotations

import numpy as np

from khepera_mj.maze import MazeLayout

EPOCH_NAMES = ("left", "right")


class _Task:
    """What both experiments share: trial length, trials per epoch, start headings."""

    def __init__(self, cfg: dict):
        f = cfg["fitness"]
        self.steps, self.trials = f["steps"], f["trials"]
        self.headings = np.radians(np.array(f["headings_deg"], dtype=float))

    def heading(self, trial: np.ndarray) -> np.ndarray:
        """Start heading (rad) of each trial: the headings in turn."""
        return self.headings[np.asarray(trial) % len(self.headings)]


class TMazeTask(_Task):
    """Experiment 1: 2 epochs (left goal, right goal) x ``trials`` start headings."""

    kind = "tmaze"

    def __init__(self, cfg: dict, layout: MazeLayout):
        super().__init__(cfg)
        f = cfg["fitness"]
        self.w_avoid, self.w_goal = f["avoid_weight"], f["goal_weight"]
        self.v_max = cfg["network"]["v_max"]
        self.n_epochs = len(EPOCH_NAMES)
        j0 = layout.junctions[0]
        self.j0 = np.array(j0.pos)
        stem = layout.segments[j0.segment]
        self.stem_dir = np.array(stem.direction)
        self.half_width = layout.params.width / 2
        self.arm = [layout.segments[j0.children[t]] for t in "LR"]

    def controller_args(self, epochs: np.ndarray) -> dict:
        return {"bias_set": epochs}

    def begin(self, epochs: np.ndarray) -> dict:
        n = len(epochs)
        arm_dir = np.array([self.arm[e].direction for e in epochs])
        arm_len = np.array([self.arm[e].length for e in epochs])
        arm_seg = np.array([self.arm[e].index for e in epochs])
        return {"avoid": np.zeros(n), "goal": np.zeros(n), "arm_dir": arm_dir,
                "arm_len": arm_len, "arm_seg": arm_seg, "stem_seg": self.arm[0].parent}

    def on_step(self, sim, acc: dict) -> None:
        """Add this step's obstacle-avoidance and goal-approach terms (both in [0, 1])."""
        act = sim.active
        a = sim.applied / self.v_max
        speed = np.clip((a[:, 0] + a[:, 1]) / 2, 0.0, 1.0)
        turn = np.clip(np.abs(a[:, 0] - a[:, 1]) / 2, 0.0, 1.0)
        ir = sim.ir.max(axis=1)
        acc["avoid"] += np.where(act, speed * (1 - np.sqrt(turn)) * (1 - ir), 0.0)
        rel = sim.pose[:, :2] - self.j0
        along = np.einsum("ij,ij->i", rel, acc["arm_dir"])
        in_square = (sim.segment == acc["stem_seg"]) & (rel @ self.stem_dir >= -self.half_width)
        on_arm = (sim.segment == acc["arm_seg"]) | in_square
        acc["goal"] += np.where(act & on_arm, np.clip(along / acc["arm_len"], 0.0, 1.0), 0.0)

    def results(self, sim, acc: dict) -> dict:
        ok = ~sim.unstable
        score = (self.w_avoid * acc["avoid"] + self.w_goal * acc["goal"]) / self.steps
        first = np.array([t[:1] or "-" for t in sim.turns])
        return {"score": np.where(ok, score, 0.0), "first_turn": first,
                "goal": np.array([g or "" for g in sim.goal]),
                "collisions": sim.collisions.copy(), "unstable": sim.unstable.copy()}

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
                         "unstable": int(res["unstable"][sel].sum())}
        out["turns_left_and_right"] = bool(out["left"]["turn_success"] > 0.5
                                           and out["right"]["turn_success"] > 0.5)
        return out


class EightGoalTask(_Task):
    """Experiment 2: ``task_sets`` epochs (one gamma_task(0) set each) x ``trials``; equation (1)."""

    kind = "eight-goal"

    def __init__(self, cfg: dict, layout: MazeLayout):
        super().__init__(cfg)
        f = cfg["fitness"]
        self.n_epochs = f["task_sets"]
        self.reward = f["goal_reward"]
        self.labels = layout.goal_labels
        self.stable_fraction = cfg["post_eval"]["stable_fraction"]

    def controller_args(self, epochs: np.ndarray) -> dict:
        return {"task_set": epochs}

    def begin(self, epochs: np.ndarray) -> dict:
        return {}

    def on_step(self, sim, acc: dict) -> None:
        pass

    def results(self, sim, acc: dict) -> dict:
        index = {g: i for i, g in enumerate(self.labels)}
        goal = np.array([index.get(g, -1) if g else -1 for g in sim.goal])
        goal = np.where(sim.unstable, -1, goal)
        return {"goal_index": goal, "turns": np.array([t or "-" for t in sim.turns]),
                "collisions": sim.collisions.copy(), "unstable": sim.unstable.copy()}

    def reward_table(self, individual, epoch, res, n) -> np.ndarray:
        """R[p, g, i]: reward individual p got for goal g from task set i, summed over trials."""
        table = np.zeros((n, len(self.labels), self.n_epochs))
        hit = res["goal_index"] >= 0
        np.add.at(table, (individual[hit], res["goal_index"][hit], epoch[hit]), self.reward)
        return table

    def fitness(self, individual, epoch, res, n) -> tuple[np.ndarray, dict]:
        table = self.reward_table(individual, epoch, res, n)
        best_per_goal = table.max(axis=2)  # (P, goals)
        fit = best_per_goal.sum(axis=1)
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
                         "collisions": int(res["collisions"][epoch == i].sum())})
        return {"sets": sets, "goals_found": len(found), "stable_goals": len(stable),
                "found": sorted(found), "stable": sorted(stable)}


def make_task(cfg: dict, layout: MazeLayout):
    return {"tmaze": TMazeTask, "eight-goal": EightGoalTask}[cfg["experiment"]["kind"]](cfg, layout)
