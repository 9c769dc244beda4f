"""The simulator end to end: junctions, turns and goals; batching and seeds."""
import itertools

import numpy as np
import pytest

from khepera_mj import robot
from khepera_mj.scripted import ScriptedController
from khepera_mj.sim import SimConfig, Simulator, make_scene, substeps

LABELS = ["".join(p) for p in itertools.product("LR", repeat=3)]


@pytest.mark.parametrize("drive", robot.DRIVES)
def test_scripted_controller_reaches_every_goal(drive):
    scene = make_scene("eight-goal", drive)
    sim = Simulator(scene, 8, SimConfig(stop_on_goal=True))
    ctrl = ScriptedController(LABELS)
    ir = sim.reset(seeds=range(8), steps=1200)
    while not sim.done:
        ir = sim.step(ctrl.step(ir))
    assert sim.goal == LABELS
    assert sim.turns == LABELS
    for i, label in enumerate(LABELS):
        junctions = [e.value[0] for e in sim.all_events if e.robot == i and e.kind == "junction"]
        assert "".join(junctions) == label
        goals = [e.value for e in sim.all_events if e.robot == i and e.kind == "goal"]
        assert goals == [label]
    assert not sim.collided.any()


def rollout(scene, seeds, steps=150, n=None, config=SimConfig()):
    """Random-walk commands that depend only on each robot's seed; returns (n, T, nq) qpos."""
    n = len(seeds)
    sim = Simulator(scene, n, config)
    sim.reset(seeds=seeds, steps=steps)
    rngs = [np.random.default_rng([s, 99]) for s in seeds]
    out = []
    for _ in range(steps):
        cmd = np.array([r.integers(0, 11, 2) for r in rngs])
        sim.step(cmd)
        out.append(sim.qpos.copy())
    return np.stack(out, axis=1), sim


@pytest.mark.parametrize("drive", robot.DRIVES)
def test_batched_equals_alone_bit_for_bit(drive):
    scene = make_scene("tmaze", drive)
    seeds = [11, 12, 13, 14, 15]
    together, _ = rollout(scene, seeds)
    for i, s in enumerate(seeds):
        alone, _ = rollout(scene, [s])
        assert np.array_equal(together[i], alone[0])


def test_same_seed_same_run_different_seed_different_run():
    scene = make_scene("tmaze", "planar")
    a, sa = rollout(scene, [1, 2])
    b, sb = rollout(scene, [1, 2])
    assert np.array_equal(a, b) and np.array_equal(sa.ir, sb.ir)
    c, _ = rollout(scene, [1, 3])
    assert np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])
    # the same command sequence with another seed differs through motor noise alone
    runs = []
    for seed in (5, 6):
        sim = Simulator(scene, 1, SimConfig())
        sim.reset(seeds=[seed], steps=100)
        for _ in range(100):
            sim.step(np.array([[8, 8]]))
        runs.append(sim.qpos.copy())
    assert not np.array_equal(runs[0], runs[1])


def test_control_step_must_be_whole_physics_steps():
    scene = make_scene("tmaze", "planar")
    assert substeps(scene.model, 0.032) == 4
    with pytest.raises(ValueError, match="whole number"):
        Simulator(scene, 1, SimConfig(control_dt=0.030))


def test_early_stop_on_collision():
    scene = make_scene("tmaze", "planar")
    sim = Simulator(scene, 2, SimConfig(stop_on_collision=True, motor_noise=False))
    sim.reset(seeds=[0, 1], steps=300, starts=np.array([[0, 0.3, np.pi / 2], [0, 0, np.pi / 2]]))
    for _ in range(300):
        sim.step(np.array([[10, 10], [0, 0]]))
    assert not sim.active[0] and sim.collided[0] and sim.end_step[0] < 300
    assert sim.end_step[1] == 300 and not sim.collided[1]
    ends = [e for e in sim.all_events if e.kind == "end"]
    assert sorted(e.robot for e in ends) == [0, 1]
