"""Every maze x drive compiles and steps cleanly; the committed scenes match the generator."""
import itertools

import mujoco
import numpy as np
import pytest

from khepera_mj import maze, robot
from khepera_mj.sim import make_scene

MAZES = ["tmaze", "eight-goal", "enlarged", "depth4"]


@pytest.mark.parametrize("name,drive", list(itertools.product(MAZES, robot.DRIVES)))
def test_every_scene_steps_10s_without_warnings(name, drive):
    model = make_scene(name, drive).model
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("start").id)
    rng = np.random.default_rng(0)
    steps_per_cmd = round(0.032 / model.opt.timestep)
    for _ in range(round(10.0 / 0.032)):
        data.ctrl[:2] = rng.integers(-10, 11, size=2)
        mujoco.mj_step(model, data, steps_per_cmd)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.isfinite(data.qpos).all() and np.isfinite(data.sensordata).all()
    names = [model.body(i).name for i in range(1, model.nbody)] + \
        [model.geom(i).name for i in range(model.ngeom)]
    assert all(names), "every body and geom is named"


@pytest.mark.parametrize("drive", robot.DRIVES)
def test_robot_scene_files_open_as_they_are(drive):
    model = mujoco.MjModel.from_xml_path(str(robot.ROBOT_DIR / f"scene_{drive}.xml"))
    assert model.nu >= 2 and [model.sensor(i).name for i in range(8)] == list(robot.IR_SENSORS)


@pytest.mark.parametrize("name,drive", list(itertools.product(
    ["tmaze", "eight-goal", "enlarged"], robot.DRIVES)))
def test_committed_maze_scenes_are_up_to_date(name, drive):
    path = robot.MODELS_DIR / "mazes" / f"{name}_{drive}.xml"
    assert path.exists(), f"{path} missing: run `khepera maze --standard`"
    generated = maze.build_scene(maze.build_layout(maze.named_maze(name)), drive)
    generated.compile()
    assert path.read_text() == generated.to_xml(), \
        f"{path} is out of date with the generator: run `khepera maze --standard`"
    mujoco.MjModel.from_xml_path(str(path))
