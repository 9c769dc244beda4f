"""``khepera bench``'s limit is the same work as the pipeline: the very commands, from the very
starts, on the same model, so MuJoCo in C ends where the pipeline's robots end, bit for bit."""
import numpy as np
from mujoco import rollout

from evolve import bench
from evolve.evaluate import Evaluator, trial_table
from evolve.pool import SerialPool


def test_the_limit_replays_the_pipelines_physics_exactly():
    ev = Evaluator(bench._bench_config("planar", 40))
    bits = bench._genomes(ev, 6)
    trials = trial_table(0, 0, 0, 6, 1, 1)
    params = {k: v[trials.individual] for k, v in ev.layout.decode_population(bits).items()}
    rec = bench._Controls()
    ev.run(params, trials, observers=[rec])
    sim = ev.simulator(6)
    limit = bench.Limit("planar", np.stack(rec.steps, axis=1), rec.qpos0)
    assert limit.nsub == 4 and limit.work == 6 * 40 * 4
    for model in (limit.off, limit.all):
        state, _ = rollout.rollout(model, limit.data, limit.init, limit.ctrl)
        qpos = state[:, -1, 1:1 + model.nq]  # mjSTATE_FULLPHYSICS: time, qpos, ...
        assert np.array_equal(qpos, sim.qpos)
    f = limit.once()
    # a limit step: physics alone plus a quarter of the sensors' evaluation
    off, every = 1 / f["no_sensors"], 1 / f["all_sensors"]
    assert np.isclose(1 / f["limit"], off + (every - off) / 4)


def test_pipeline_and_limit_figures():
    all_cores, peaks = bench.pipeline_all("planar", 4, 10, SerialPool())
    out = bench.pipeline_and_limit("planar", 4, 10, reps=2, all_cores=all_cores)
    assert set(out) == {"pipeline", "limit", "no_sensors", "all_sensors", "ratio",
                        "ratio_no_sensors", "ratio_all_sensors", "all_cores", "scaling"}
    assert all(len(v) == 2 and min(v) > 0 for v in out.values())
    assert np.allclose(out["ratio"], np.array(out["pipeline"]) / np.array(out["limit"]))
    # the scaling is taken within each repetition, not from two medians of different moments
    assert np.allclose(out["scaling"], np.array(out["all_cores"]) / np.array(out["pipeline"]))
    assert len(peaks) == 3 * 2 and min(peaks) > 0  # warm-up and 2 repetitions, 2 calls each
    assert bench.spread([3, 1, 2]) == [1, 2, 3]
    assert bench.generation_physics_steps("eight-goal") == 80 * 12 * 2 * 1000 * 4
