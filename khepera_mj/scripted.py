"""A hand-written (not evolved) controller: corridor following plus a scripted turn at each
junction. It sees only the IR readings, like the evolved networks, and is used to check the
simulator's junction, turn and goal detection end to end, and as a demo.

Behaviour per robot: drive forward, steering away from the nearer side wall; when the front
sensors see a wall ahead, spin in place by 90 degrees towards the next turn of its script (or
stop, once the script is used up); then drive on.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from khepera_mj.robot import AXLE_M, UNIT_SPEED_M_S

CRUISE, SPIN, STOP = 0, 1, 2


class ScriptedController:
    """Vectorised over N robots, each with its own turn script such as ``"LRR"``."""

    def __init__(self, scripts: Sequence[str], control_dt: float = 0.032, cruise: int = 10,
                 spin: int = 5, gain: float = 12.0, front: float = 0.45):
        self.scripts = [s.upper() for s in scripts]
        self.n = len(scripts)
        self.cruise, self.spin, self.gain, self.front = cruise, spin, gain, front
        yaw_rate = 2 * spin * UNIT_SPEED_M_S / AXLE_M  # rad/s when spinning in place
        self.spin_steps = int(round((np.pi / 2) / yaw_rate / control_dt))
        self.mode = np.full(self.n, CRUISE)
        self.turn_index = np.zeros(self.n, dtype=int)
        self.spin_left = np.zeros(self.n, dtype=int)
        self.spin_dir = np.zeros(self.n, dtype=int)

    def step(self, ir: np.ndarray) -> np.ndarray:
        """IR (N, 8) in [0, 1] -> integer wheel commands (N, 2)."""
        cmd = np.zeros((self.n, 2), dtype=np.int64)
        for i in range(self.n):
            if self.mode[i] == CRUISE and max(ir[i, 2], ir[i, 3]) > self.front:
                if self.turn_index[i] < len(self.scripts[i]):
                    self.mode[i], self.spin_left[i] = SPIN, self.spin_steps
                    self.spin_dir[i] = 1 if self.scripts[i][self.turn_index[i]] == "L" else -1
                    self.turn_index[i] += 1
                else:
                    self.mode[i] = STOP
            if self.mode[i] == SPIN:
                cmd[i] = (-self.spin * self.spin_dir[i], self.spin * self.spin_dir[i])
                self.spin_left[i] -= 1
                if self.spin_left[i] == 0:
                    self.mode[i] = CRUISE
            elif self.mode[i] == CRUISE:
                left = ir[i, 0] + ir[i, 1]
                right = ir[i, 4] + ir[i, 5]
                steer = int(np.clip(round(self.gain * (left - right)), -4, 4))
                # nearer wall on the left (steer > 0): slow the right wheel, and vice versa
                cmd[i] = (self.cruise - max(-steer, 0), self.cruise - max(steer, 0))
        return cmd
