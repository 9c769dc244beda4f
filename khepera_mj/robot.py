"""The Khepera II model files and the numbers the code needs from them (SPEC §1).

The MJCF lives in ``models/khepera2/``: ``khepera2_wheels.xml`` and ``khepera2_planar.xml`` share
``defaults.xml``, ``chassis.xml`` (body and IR sites) and ``sensors.xml``. Both take the same
controls: ``ctrl[0:2]`` = left, right wheel speed in Khepera units (1 unit = 8 mm/s).
"""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
ROBOT_DIR = MODELS_DIR / "khepera2"
DRIVES = ("planar", "wheels")

WHEEL_RADIUS_M = 0.0075
AXLE_M = 0.052  # wheel separation
UNIT_SPEED_M_S = 0.008  # one Khepera speed unit
BODY_RADIUS_M = 0.035
N_IR = 8
IR_SENSORS = tuple(f"ir{i}" for i in range(N_IR))


def check_drive(drive: str) -> str:
    if drive not in DRIVES:
        raise ValueError(f"unknown drive {drive!r}: choose one of {', '.join(DRIVES)}")
    return drive


def robot_xml(drive: str) -> Path:
    path = ROBOT_DIR / f"khepera2_{check_drive(drive)}.xml"
    if not path.exists():
        raise FileNotFoundError(f"{path} is missing: khepera-mj must be installed from its source "
                                f"tree (pip install -e .) so that models/ is found")
    return path


def load_spec(drive: str) -> mujoco.MjSpec:
    """The robot alone, as an MjSpec (includes resolved)."""
    return mujoco.MjSpec.from_file(str(robot_xml(drive)))


def start_qpos(drive: str, pose: tuple[float, float, float]) -> np.ndarray:
    """qpos that puts the robot at world pose (x m, y m, yaw rad)."""
    x, y, yaw = pose
    if check_drive(drive) == "planar":
        return np.array([x, y, yaw])
    return np.array([x, y, WHEEL_RADIUS_M, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2), 0.0, 0.0])


def pose_from_qpos(drive: str, qpos: np.ndarray) -> np.ndarray:
    """(N, nq) qpos -> (N, 3) world pose x, y (m), yaw (rad, wrapped to (-pi, pi])."""
    qpos = np.atleast_2d(qpos)
    if drive == "planar":
        yaw = qpos[:, 2]
    else:
        w, qx, qy, qz = qpos[:, 3], qpos[:, 4], qpos[:, 5], qpos[:, 6]
        yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
    return np.stack([qpos[:, 0], qpos[:, 1], yaw], axis=1)


def kinematic_yaw_rate(left_units: float, right_units: float) -> float:
    """Differential-drive yaw rate (rad/s) for wheel commands in Khepera units."""
    return (right_units - left_units) * UNIT_SPEED_M_S / AXLE_M
