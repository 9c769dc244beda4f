"""Both drive models: speed, turning rate, agreement with each other, walls."""
import numpy as np
import pytest

from khepera_mj import maze, robot
from khepera_mj.sim import SimConfig, Simulator, make_scene

QUIET = SimConfig(motor_noise=False, sensor_noise=False)
OPEN = maze.MazeParams(depth=1, lengths=(3.0, 3.0), width=3.0, name="open")  # a wide T: a floor


def run(drive, commands, scene=None, start=None):
    """Drive one robot with a (T, 2) command sequence; returns (T + 1, 3) poses."""
    sim = Simulator(scene or make_scene(OPEN, drive), 1, QUIET)
    sim.reset(seeds=[0], steps=len(commands),
              starts=None if start is None else np.array([start]))
    poses = [sim.pose[0].copy()]
    for c in commands:
        sim.step(np.array([c]))
        poses.append(sim.pose[0].copy())
    return np.array(poses), sim


@pytest.mark.parametrize("drive", robot.DRIVES)
def test_straight_at_10_units_is_80_mm_per_s(drive):
    poses, _ = run(drive, [(10, 10)] * 100)
    speed = np.linalg.norm(poses[100, :2] - poses[25, :2]) / (75 * 0.032)
    assert speed == pytest.approx(0.080, rel=0.03)
    assert abs(poses[-1, 0]) < 1e-3, "drives straight"


@pytest.mark.parametrize("drive", robot.DRIVES)
@pytest.mark.parametrize("sign", [1, -1])
def test_spin_in_place_matches_kinematics(drive, sign):
    poses, _ = run(drive, [(-5 * sign, 5 * sign)] * 60)
    yaw = np.unwrap(poses[:, 2])
    rate = (yaw[60] - yaw[20]) / (40 * 0.032)
    assert rate == pytest.approx(robot.kinematic_yaw_rate(-5 * sign, 5 * sign), rel=0.05)
    assert np.linalg.norm(poses[-1, :2] - poses[0, :2]) < 2e-3, "spins in place"


def test_the_two_drives_agree():
    rng = np.random.default_rng(3)
    # 5 s of commands, changed every 0.32 s, mostly forward
    blocks = np.stack([rng.integers(0, 11, 16), rng.integers(0, 11, 16)], axis=1)
    commands = np.repeat(blocks, 10, axis=0)[: round(5 / 0.032)]
    end = [run(d, commands)[0][-1] for d in robot.DRIVES]
    assert np.linalg.norm(end[0][:2] - end[1][:2]) < 0.01
    assert np.linalg.norm(end[0][:2]) > 0.1, "it went somewhere"


def distance_to_walls(layout, xy):
    """Euclidean distance from each point (N, 2) to the nearest wall box."""
    b = np.array(maze.wall_boxes(layout))
    dx = np.maximum(np.maximum(b[:, 0] - xy[:, None, 0], xy[:, None, 0] - b[:, 2]), 0)
    dy = np.maximum(np.maximum(b[:, 1] - xy[:, None, 1], xy[:, None, 1] - b[:, 3]), 0)
    return np.hypot(dx, dy).min(axis=1)


@pytest.mark.parametrize("drive", robot.DRIVES)
@pytest.mark.parametrize("heading_deg", [90, 60, 20])
def test_driving_into_a_wall_stops_at_the_wall(drive, heading_deg):
    scene = make_scene("tmaze", drive)
    poses, sim = run(drive, [(10, 10)] * 300, scene=scene,
                     start=(0.0, 0.3, np.radians(heading_deg)))
    gap = distance_to_walls(scene.layout, poses[:, :2])
    # the chassis never more than 2 mm inside a wall, and it did reach one
    assert gap.min() >= robot.BODY_RADIUS_M - 0.002
    assert gap[-1] < robot.BODY_RADIUS_M + 0.002
    assert sim.collided[0] and sim.collisions[0] >= 1
    assert any(e.kind == "collision" for e in sim.all_events)
