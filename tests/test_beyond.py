"""The beyond-the-paper experiments are config files (examples/beyond/): each loads, builds
the network and the maze it names, and evolves on a tiny budget; their new mechanisms
(several corridor scales, a third level) do what their configs say."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from cli_helper import khepera
from evolve.beyond import VARIANTS, Study, format_summary, summarize
from evolve.config import load_config
from evolve.evaluate import EVOLVE, Evaluator, trial_table
from evolve.pool import SerialPool
from evolve.run import Run, RunError, resolve_lower
from evolve.tasks import epoch_label
from khepera_mj.maze import build_layout

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "examples" / "beyond").glob("*.toml"))
LOWER = resolve_lower(ROOT / "examples" / "tmaze")


def tiny(path):
    cfg = load_config(path)
    sets = {"task_sets": 2} if cfg.experiment.kind != "nested-goals" else {"task_sets": 2,
                                                                          "top_sets": 2}
    return cfg.replace(ga={"population": 4, "parents": 1, "generations": 1},
                       fitness={"steps": 40, **sets}, post_eval={"trials": 1})


def tiny_run(cfg, out, lower=LOWER):
    run = Run(cfg, out, lower=lower)
    run.evolve(SerialPool())
    return run


@pytest.fixture(scope="module")
def top_down(tmp_path_factory):
    """The best controller of a tiny top-down eight-goal run: where a seeded config starts."""
    cfg = tiny(ROOT / "evolve" / "experiments" / "eight-goal.toml")
    return tiny_run(cfg, tmp_path_factory.mktemp("top-down") / "run").best_controller()


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_each_config_evolves_on_a_tiny_budget(path, tmp_path, request):
    cfg = tiny(path)
    lower = request.getfixturevalue("top_down") if cfg.genome.seed else LOWER
    run = tiny_run(cfg, tmp_path / "run", lower)
    post = run.post_evaluate()
    assert len(run.history) == 1 and "stable_goals" in post
    best = run.best_controller()
    assert best.architecture == cfg.network.architecture()
    assert set(best.sets) == set(run.task.parameter_sets())


def test_multiscale_from_baseline_starts_every_genome_as_the_top_down_best(tmp_path, top_down):
    run = Run(tiny(ROOT / "examples" / "beyond" / "multiscale-from-baseline.toml"),
              tmp_path / "run", lower=top_down)
    population = run.state.population
    assert (population == population[0]).all()
    start = run.evaluator.layout.decode(population[0])
    assert start.keys() == top_down.parameters.keys()
    for k, v in top_down.parameters.items():
        np.testing.assert_array_equal(start[k], v, err_msg=k)


def test_multiscale_held_from_multiscale_starts_each_held_bias_at_the_start_s_own(tmp_path,
                                                                                 top_down):
    from evolve.episodes import set_trials
    cfg = tiny(ROOT / "examples" / "beyond" / "multiscale-held-from-multiscale.toml")
    run = Run(cfg, tmp_path / "run", lower=top_down)
    start = run.evaluator.layout.controller(run.state.population[0], experiment="eight-goal")
    task = top_down.architecture.groups["task"]
    assert (start.parameters["task_bias_sets"] == top_down.parameters["theta"][task]).all()
    # so the start runs exactly as the controller it starts from, set by set
    own = tiny(ROOT / "evolve" / "experiments" / "eight-goal.toml")
    for (*_, a), (*_, b) in zip(set_trials(cfg, start), set_trials(own, top_down)):
        np.testing.assert_array_equal(a.activity, b.activity)


def test_multiscale_held_frozen_evolves_only_the_sets_of_the_network_it_starts_from(tmp_path,
                                                                                  top_down):
    cfg = tiny(ROOT / "examples" / "beyond" / "multiscale-held-frozen.toml")
    run = Run(cfg, tmp_path / "run", lower=top_down)
    assert {blk.name for blk in run.evaluator.layout.blocks} == {"gamma_task0_sets",
                                                                 "task_bias_sets"}
    run.evolve(SerialPool())
    best = run.best_controller()
    for k in ("W", "V", "theta", "tau"):  # every weight, bias and time constant is the start's
        np.testing.assert_array_equal(best.parameters[k], top_down.parameters[k], err_msg=k)


def test_multiscale_held_control_frozen_keeps_the_control_neurons_and_frees_the_higher_level(
        tmp_path, top_down):
    cfg = tiny(ROOT / "examples" / "beyond" / "multiscale-held-control-frozen.toml")
    run = Run(cfg, tmp_path / "run", lower=top_down)
    assert {blk.name for blk in run.evaluator.layout.blocks} == {
        "W_higher_from_control", "W_higher_from_higher", "theta_higher", "tau_higher",
        "gamma_task0_sets", "task_bias_sets"}
    run.evolve(SerialPool())
    best, start = run.best_controller().parameters, top_down.parameters
    g = top_down.architecture.groups
    for k in ("W", "theta", "tau"):  # everything into the control neurons is the start's
        np.testing.assert_array_equal(best[k][g["control"]], start[k][g["control"]], err_msg=k)


def test_the_named_mechanisms():
    cfgs = {p.stem: load_config(p) for p in CONFIGS}
    goals = {k: len(build_layout(c.maze.params()).goals) for k, c in cfgs.items()}
    assert goals["sixteen-goals"] == goals["third-level"] == goals["two-level-same-neurons"] == 16
    arch = {k: c.network.architecture() for k, c in cfgs.items()}
    assert arch["bottom-up-ir"].inputs == ("lower", "higher")
    assert ("higher", "lower") in arch["bottom-up-lower"].connections
    assert arch["third-level"].n == arch["two-level-same-neurons"].n == 16
    assert "top" in arch["third-level"].levels
    assert arch["multiscale-lowpass"] == arch["bottom-up-lowpass"]
    fitness = {k: c.fitness for k, c in cfgs.items()}
    assert fitness["multiscale-lowpass"] == fitness["multiscale"]
    assert fitness["multiscale"].partial_credit == 0 < fitness["multiscale-tiebreak"].partial_credit
    cf = "multiscale-held-control-frozen"  # and its twin with twice the trials at each scale
    assert fitness[f"{cf}-trials4"].trials == 2 * fitness[cf].trials
    assert cfgs[f"{cf}-trials4"].genome == cfgs[cf].genome


def test_the_low_pass_relay_is_slow_and_the_only_path_up():
    cfg = tiny(ROOT / "examples" / "beyond" / "bottom-up-lowpass.toml")
    layout = Evaluator(cfg, LOWER).layout
    arch = layout.architecture
    assert [(t, s) for t, s in arch.connections if "relay" in (t, s)] == [
        ("relay", "lower"), ("higher", "relay")]
    assert ("higher", "lower") not in arch.connections and arch.inputs == ("lower",)
    genomes = np.random.default_rng(0).integers(0, 2, (200, layout.n_bits), dtype=np.uint8)
    tau = layout.decode_population(genomes)["tau"]
    relay, higher = tau[:, arch.levels["relay"]], tau[:, arch.levels["higher"]]
    assert relay.min() >= 30 and relay.max() <= 100 and relay.min() < 35 and relay.max() > 95
    assert higher.min() < 2 and higher.max() > 95  # the rest keep the kind's range, [1, 100]


def bare_study(tmp_path, **options):
    """A Study over a study folder that has only its lower level (no runs)."""
    lower = tmp_path / "study" / "exp2" / "seed1" / "lower.json"
    lower.parent.mkdir(parents=True)
    shutil.copy(ROOT / "examples" / "tmaze" / "best.json", lower)
    (tmp_path / "beyond").mkdir()
    return Study(tmp_path / "beyond", tmp_path / "study", **options)


def test_a_seeded_variant_without_its_top_down_run_says_what_to_run(tmp_path):
    st = bare_study(tmp_path)
    with pytest.raises(RunError, match=r"exp2/seed1/best_gen50\.json: missing; "
                                       r"multiscale-from-baseline starts from"):
        st.evolve(st.config("multiscale-from-baseline"), "multiscale-from-baseline", [1], 50)
    assert not (st.out / "multiscale-from-baseline").exists()


def test_multiscale_band_starts_from_multiscale_s_run_not_the_baseline_s(tmp_path):
    st = bare_study(tmp_path)
    with pytest.raises(RunError, match=r"beyond/multiscale/seed1/best_gen50\.json: missing; "
                                       r"multiscale-band starts from"):
        st.evolve(st.config("multiscale-band"), "multiscale-band", [1], 50,
                  top_down=st.start_run("multiscale-band"))
    assert st.start_run("multiscale-from-baseline") is None  # the study's experiment 2


def test_the_band_neurons_hear_the_count_and_feed_only_the_control_neurons():
    cfg = load_config(ROOT / "examples" / "beyond" / "multiscale-band.toml")
    arch = cfg.network.architecture()
    assert [(g.name, g.size, g.level) for g in arch.neurons][-1] == ("band", 2, "band")
    assert {c for c in arch.connections if "band" in c} == {
        ("band", "control"), ("band", "higher"), ("control", "band")}


def test_the_counter_hears_only_the_ir_itself_and_the_higher_level():
    # nothing the turns drive (the control neurons, the lower level) reaches it but through
    # the sensors, so reading it does not move it
    arch = load_config(ROOT / "examples" / "beyond" / "multiscale-counter.toml") \
        .network.architecture()
    assert [(g.name, g.size, g.level) for g in arch.neurons][-1] == ("counter", 2, "counter")
    assert {c for c in arch.connections if "counter" in c} == {
        ("counter", "counter"), ("counter", "higher"), ("control", "counter")}
    assert "counter" in arch.inputs


def test_sixteen_goals_with_a_variant_s_changes_takes_its_network_genome_and_fitness(tmp_path):
    path = bare_study(tmp_path).merged("sixteen-goals", "bottom-up-lowpass")
    cfg = load_config(path)
    assert cfg.experiment.name == "sixteen-goals-bottom-up-lowpass"
    assert cfg.maze.name == "depth4" and cfg.fitness.task_sets == 24
    assert ("higher", "relay") in cfg.network.architecture().connections
    assert cfg.genome.block_ranges == {"tau_relay": [30.0, 100.0]}
    assert cfg.genome.freeze == load_config(ROOT / "examples" / "beyond" /
                                            "sixteen-goals.toml").genome.freeze


def test_multiscale_trials_run_at_each_scale_and_count_a_goal_only_at_both():
    cfg = tiny(ROOT / "examples" / "beyond" / "multiscale.toml")
    ev = Evaluator(cfg, LOWER)
    assert [round(m.scale * m.lengths[0] / 0.5, 6) for m, _ in ev.task.mazes] == [1.0, 2.0]
    assert [steps for _, steps in ev.task.mazes] == [40, 80]
    genomes = np.random.default_rng(0).integers(0, 2, (2, ev.layout.n_bits), dtype=np.uint8)
    trials = trial_table(0, EVOLVE, 0, 2, ev.task.n_epochs, ev.task.trials)
    res = ev.run_genomes(genomes, trials)
    assert res["maze_index"].tolist() == (trials.trial % 2).tolist()
    # by hand: set 0 reaches goal 3 at scale 1 only, set 1 reaches goal 5 at both scales
    fake = {"goal_index": np.array([3, -1, 5, 5]), "maze_index": np.array([0, 1, 0, 1]),
            "unstable": np.zeros(4, bool)}
    fit, _ = ev.task.fitness(np.zeros(4, int), np.array([0, 0, 1, 1]), fake, 1)
    assert fit.tolist() == [2.0]


def test_multiscale_tiebreak_pays_a_goal_reached_at_one_scale_less_than_any_goal_at_both():
    task = Evaluator(tiny(ROOT / "examples" / "beyond" / "multiscale-tiebreak.toml"),
                     LOWER).task
    # individual 0 as above; individual 1: set 0 reaches goal 3 at both scales
    fake = {"goal_index": np.array([3, -1, 5, 5, 3, 3, -1, -1]),
            "maze_index": np.array([0, 1, 0, 1, 0, 1, 0, 1]), "unstable": np.zeros(8, bool)}
    individual, epoch = np.repeat([0, 1], 4), np.tile([0, 0, 1, 1], 2)
    fit, measures = task.fitness(individual, epoch, fake, 2)
    assert fit.tolist() == pytest.approx([2.05, 2.0])  # goal 3 at one scale: a tie-break
    assert measures["best_goals_found"] == 1  # counted only where every scale reaches it
    # a goal reached at both scales outweighs every goal at one scale: 8 x 0.05 < 2
    assert task.partial_credit * len(task.labels) * (task.trials - 1) < 2 * task.reward
    # the goal a set reaches at both scales takes no partial credit from another set
    fake["goal_index"] = np.array([5, -1, 5, 5, 3, 3, -1, -1])
    assert task.fitness(individual, epoch, fake, 2)[0].tolist() == [2.0, 2.0]


def test_the_third_level_selects_both_sets_per_epoch():
    cfg = tiny(ROOT / "examples" / "beyond" / "third-level.toml")
    task = Evaluator(cfg, LOWER).task
    assert task.n_epochs == 4
    select = task.controller_args(np.arange(4))["select"]
    assert select["gamma_top0_sets"].tolist() == [0, 0, 1, 1]
    assert select["gamma_task0_sets"].tolist() == [0, 1, 0, 1]
    assert epoch_label(task, 2) == "top set 1, task set 0"  # as the records and figures say


def test_the_best_variant_meets_the_retention_target_before_it_keeps_the_most(tmp_path):
    st = bare_study(tmp_path, seeds=3)
    (st.out / "retention").mkdir()
    # kept at scale 2 and stable goals of seeds 1-3 at generation 100, as the stage writes them:
    # a variant trained on two scales is measured in its maze alone (NAME-...-original-maze)
    rows = {"multiscale": ([1.0, 1.0, 1.0], [4, 4, 5]),  # keeps all, too few goals
            "multiscale-tiebreak": ([0.9, 0.8, 0.5], [6, 7, 3]),  # median 0.8 and 6: the target
            "bottom-up-lowpass": ([0.1, 0.0, 0.0], [8, 8, 8])}
    def record(v, s, kept, stable):
        tag = "-original-maze" if st.multiscale(v) else ""
        (st.out / "retention" / f"{v}-seed{s}-gen100{tag}.json").write_text(json.dumps(
            {"scales": {"2": {"fraction": kept}}, "stable_goals_original": stable}))
    for v in VARIANTS:
        kept, stable = rows.get(v, ([0.0] * 3, [0] * 3))
        for s, (k, n) in enumerate(zip(kept, stable), 1):
            run = st.out / v / f"seed{s}"
            run.mkdir(parents=True)
            (run / "best_gen100.json").write_text("{}")
            # the count over both scales in turn, which the target does not read
            (st.out / "retention" / f"{v}-seed{s}-gen100.json").write_text(json.dumps(
                {"scales": {"2": {"fraction": 1.0}}, "stable_goals_original": 8}))
            record(v, s, k, n)
    assert st.multiscale("multiscale-tiebreak") and not st.multiscale("bottom-up-lowpass")
    assert st.best_variant() == "multiscale-tiebreak"
    record("multiscale-tiebreak", 2, 0.7, 7)  # median 0.7: none meets it; the most kept
    assert st.best_variant() == "multiscale"
    for s in (1, 2):  # no stable set in the maze alone: none kept, no stable goal
        (st.out / "retention" / f"multiscale-seed{s}-gen100-original-maze.json").write_text(
            json.dumps({"error": "the controller has no stable task set to test"}))
    assert st.best_variant() == "multiscale-tiebreak"  # 0.9, 0.7, 0.5 against 0, 0, 1


def _probe(name):
    """A probe script of examples/beyond/probes, imported as a module."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "examples" / "beyond" / "probes" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_band_by_hand_probe_adds_a_band_that_changes_nothing_until_it_is_set():
    probe = _probe("band_by_hand")
    from evolve.analysis import sequence_grid
    from evolve.run import load_run
    src, own, lower = load_run(probe.RUN)  # multiscale seed 1's best, committed
    cfg = probe.band_config(own)
    arch = cfg.network.architecture()
    off = probe.with_band(src, arch, "control", 0, 0.3, 0, 0)
    on = probe.with_band(src, arch, "lower", 20, 0.3, 1, 0)
    n = len(src.parameters["tau"])
    np.testing.assert_array_equal(off.parameters["W"][:n, :n], src.parameters["W"])
    assert not off.parameters["W"][:, n:].any()
    assert on.parameters["W"][probe.B0, probe.C1] == -20
    assert (on.parameters["W"][probe.LOWER, probe.B0] ==
            np.asarray(src.parameters["W"])[probe.LOWER, probe.C0]).all()
    gated = probe.with_band(src, arch, "junction", 20, 0.3, 10, -2)
    assert gated.parameters["V"][probe.B0, probe.SIDE] == -probe.GATE
    assert gated.parameters["W"][probe.C0, probe.B0] == 10 and not on.parameters["V"][n:].any()
    values = np.array([-6.0, 4.0])  # the band unset, the same trials as the run's own network
    with SerialPool() as pool:
        theirs = sequence_grid(pool, own, src, lower, values, values[:1])
        ours = sequence_grid(pool, cfg, off, lower, values, values[:1])
    assert ours[0].tolist() == theirs[0].tolist() and ours[1].tolist() == theirs[1].tolist()


def test_the_added_neurons_probe_cuts_only_the_added_group_s_weights_to_the_control_neurons():
    probe = _probe("added_neurons")
    from evolve.run import load_run
    # multiscale-counter seed 1's best, committed: its set 2 takes RLL, and RRR without the
    # counter's drive (BEYOND.md)
    src, own, _ = load_run(ROOT / "results" / "beyond" / "multiscale-counter" / "seed1" /
                           "best_gen50.json")
    block = (slice(6, 8), slice(12, 14))  # control <- counter
    cut = probe.cut(src, block)
    diff = np.asarray(cut.parameters["W"]) != np.asarray(src.parameters["W"])
    assert diff[block].all() and diff.sum() == 4
    record = probe.probe(src, own, seeds=(0,), sets=[2])
    assert record["group"] == "counter" and record["trials"] == 2
    maze = record["sets"][0]
    assert maze["maze"] == "maze" and maze["goals"] != maze["goals_cut"]
    assert len(maze["max"]) == 2 and len(maze["drive_swing"]) == 2
    again = probe.probe(cut, own, seeds=(0,), sets=[2])  # nothing left to cut
    assert again["same_goal_cut"] == again["trials"]


def test_the_counter_by_hand_probe_steps_its_counter_as_the_network_does():
    from khepera_mj.ctrnn import CTRNN
    probe = _probe("counter_by_hand")
    rng = np.random.default_rng(0)
    tau, theta, W, V = probe.decode(rng.random((3, probe.N_PAR)))
    ir, at = rng.random((2, 60, 8)), np.array([[5, 30, 59], [0, 1, 2]])
    lv = probe.levels(tau, theta, W, V, ir, at)  # (3 counters, 2 trials, 3 steps, 2 neurons)
    for b in range(2):
        net = CTRNN(tau, theta, W, V)
        net.reset(np.zeros((3, 2)))
        acts = np.stack([net.step(np.repeat(ir[b, t][None], 3, 0)).copy() for t in range(60)])
        np.testing.assert_allclose(lv[:, b], acts[at[b]].transpose(1, 0, 2), atol=1e-12)
    sep, gap, which = probe.scores(lv)
    assert sep.shape == gap.shape == (3,) and set(which[:, 1]) <= {-1, 1}


def test_multiscale_counter_fitted_starts_every_genome_with_the_fitted_counter(tmp_path):
    from khepera_mj.controller import load_controller
    start = load_controller(ROOT / "results" / "beyond" / "diagnosis" /
                            "counter-by-hand-start.json")
    cfg = tiny(ROOT / "examples" / "beyond" / "probes" / "multiscale-counter-fitted.toml") \
        .replace(fitness={"task_sets": 12})  # the start's sets, seeded
    run = Run(cfg, tmp_path / "run", lower=start)
    c, control = slice(12, 14), slice(6, 8)
    for genome in run.state.population:
        p = run.evaluator.layout.decode(genome)
        for key in ("tau", "theta", "V"):
            np.testing.assert_array_equal(p[key][c], start.parameters[key][c], err_msg=key)
        np.testing.assert_array_equal(p["W"][c], start.parameters["W"][c])  # its inputs
        np.testing.assert_array_equal(p["W"][control], start.parameters["W"][control])
    assert 0 < np.abs(start.parameters["W"][control, c]).max() < 0.02  # the reading: near 0
    run.evolve(SerialPool())
    assert len(run.history) == 1


def test_the_latch_probe_finds_that_multiscale_forgets_its_set_after_a_left_turn():
    probe = _probe("latch")
    assert [probe.switches(g) for g in ("LLL", "RLL", "LRL", "RLR")] == [0, 1, 2, 2]
    # multiscale seed 1's best, committed: its two sets that turn left first reach one state,
    # and every set that has turned left turns left ever after (BEYOND.md, "Why four")
    row, rows = probe.probe(ROOT / "results" / "beyond" / "multiscale" / "seed1" /
                            "best_gen50.json")
    after = {g["after"]: g for g in row["groups"]}
    assert after["L"]["sets"] == 2 and after["L"]["spread"] < probe.SAME
    assert after["L"]["futures"] == ["LL"] and "L" in row["forgotten_after"]
    assert after["R"]["spread"] > 0.3 and len(after["R"]["futures"]) > 1  # the count, kept
    assert row["two_switch_goals"] == 0 and len(rows) == 12
    stable = probe.stable_goals()
    assert stable["multiscale-seed1"] == ["LLL", "RLL", "RRL", "RRR"]


def test_the_latch_probe_finds_where_a_count_of_junctions_was_lost():
    probe = _probe("latch")
    beyond = ROOT / "results" / "beyond"
    moved = {}
    for run in ("multiscale/seed4", "multiscale-held-from-multiscale/seed4",
                "multiscale-held-from-multiscale/seed1"):
        row, _ = probe.probe(beyond / run / "best_gen50.json")
        assert row["reach_third_junction"] == 12
        moved[run] = row["moves_after_second_junction"]
    # multiscale seed 4 counts junctions in a task neuron; held-from-multiscale seed 4, which
    # started from it with a bias held on the task neurons, no longer counts after its first
    # turn; seed 1 (a count in the control neurons) still does (BEYOND.md, "Why four")
    assert len(moved["multiscale/seed4"]) >= 6
    assert moved["multiscale-held-from-multiscale/seed4"] == []
    assert len(moved["multiscale-held-from-multiscale/seed1"]) >= 3


def test_multiscale_held_gives_each_task_set_a_bias_of_its_own_held_the_whole_trial():
    from evolve.analysis import sequence_grid
    from evolve.config import ConfigError
    from evolve.episodes import set_trials
    from khepera_mj.controller import Controller
    cfg = tiny(ROOT / "examples" / "beyond" / "multiscale-held.toml")
    ev = Evaluator(cfg, LOWER)
    assert ev.task.parameter_sets() == {"gamma_task0_sets": 2, "task_bias_sets": 2}
    assert ev.task.controller_args(np.array([1, 0]))["select"]["task_bias_sets"].tolist() == \
        [1, 0]
    p = ev.layout.decode(np.random.default_rng(2).integers(0, 2, ev.layout.n_bits, np.uint8))
    p["gamma_task0_sets"] = np.zeros((2, 2))  # the same start; each set its own bias
    p["task_bias_sets"] = np.array([[-5.0, -5.0], [5.0, 5.0]])
    c = Controller(cfg.network.architecture(), "eight-goal", p)
    task = c.architecture.groups["task"]
    (*_, low), (*_, high) = set_trials(cfg, c)
    assert (high.activity[:, task] > low.activity[:, task]).all()  # every step of the trial
    values = np.array([0.0])
    with SerialPool() as pool:  # a map over gamma_task(0) holds set 0's bias, or set 1's
        grids = [sequence_grid(pool, cfg, c, LOWER, values, values, epoch=k)[0] for k in (0, 1)]
    assert [g.shape for g in grids] == [(1, 1, 1)] * 2
    with pytest.raises(ConfigError, match="held_biases names 'nope'"):
        Evaluator(cfg.replace(fitness={"held_biases": ["nope"]}))


def test_a_map_over_the_held_bias_moves_a_set_to_the_goal_of_the_bias_it_is_given():
    from evolve.analysis import sequence_grid
    from evolve.run import load_run
    from khepera_mj.controller import load_controller
    # multiscale-held seed 1's best, committed: set 0 holds the bias of LLL, set 5 of RRR
    run = ROOT / "results" / "beyond" / "multiscale-held" / "seed1"
    c, cfg, _ = load_run(run / "best_gen50.json")
    lower = load_controller(run / "lower.json")
    b = c.parameters["task_bias_sets"]
    with SerialPool() as pool:  # set 0's start, each cell a bias
        over = sequence_grid(pool, cfg, c, lower, b[[0, 5], 0], b[[0, 5], 1],
                             plane="task_bias_sets")[0][..., 0]
        own = sequence_grid(pool, cfg, c, lower, *c.parameters["gamma_task0_sets"][0, :, None])[0]
    assert own[0, 0, 0] == over[0, 0] == "LLL" and over[1, 1] == "RRR"
    with pytest.raises(ValueError, match="--plane tau_task: .* choose one of gamma_task0_sets, "
                                         "task_bias_sets"):
        sequence_grid(None, cfg, c, lower, [0.0], [0.0], plane="tau_task")


def test_retention_in_the_original_maze_takes_a_multiscale_run_s_sets_from_that_maze(tmp_path):
    """A run trained on two scales post-evaluates at both in turn, so a set that takes RLR in
    the maze and LLR in the doubled one is not stable there. --original-maze takes the stable
    sets from the maze alone, as for a run of one maze: that set is tested, and lost at 2."""
    run = ROOT / "results" / "beyond" / "multiscale-held-from-multiscale" / "seed1"
    for name in ("config.toml", "lower.json", "gen199_rank1.json"):
        shutil.copy(run / name, tmp_path / name)
    out = tmp_path / "ret.json"
    khepera("analyze", "retention", tmp_path / "gen199_rank1.json", "--original-maze",
            "--trials", 1, "--json", out, "--out", tmp_path / "ret.png", "--workers", 1,
            "--quiet")
    ret = json.loads(out.read_text())
    assert ret["original_maze"] and (tmp_path / "fig6_original-original-maze.mcap").exists()
    set3 = next(r for r in ret["scales"]["2"]["sets"] if r["set"] == 3)
    assert set3["original"] == "RLR" and not set3["retained"]
    assert ret["stable_goals_original"] >= 6  # 5 by the run's own post-evaluation
    st = bare_study(tmp_path / "study", seeds=1)  # the summary reads it as its own row
    (st.out / "retention").mkdir()
    shutil.copy(out, st.out / "retention" /
                "multiscale-held-from-multiscale-seed1-gen200-original-maze.json")
    summary = summarize(st)
    row = summary["retention_original_maze"]["multiscale-held-from-multiscale"]["200"]
    assert row["seeds"][1]["stable_goals"] == ret["stable_goals_original"]
    assert "retention in the original maze, multiscale-held-from-multiscale, generation 200" \
        in format_summary(summary)
    r = khepera("analyze", "task-phase", tmp_path / "gen199_rank1.json", "--original-maze",
                check=False)
    assert r.returncode == 2 and "--original-maze is for retention" in r.stderr
