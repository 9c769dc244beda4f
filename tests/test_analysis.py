"""The analyses on tiny grids, through the real command, on runs made by `khepera evolve`."""
import json
import shutil

import matplotlib.pyplot as plt
import numpy as np
import pytest

from evolve.analysis import (_own_post_eval, fitness_draws, rule_draws, stable_target,
                             topological_order)
from evolve.config import load_config
from evolve.evaluate import Evaluator
from evolve.run import Run
from khepera_mj.controller import load_controller
from cli_helper import ROOT, TINY_EIGHT_GOAL, khepera


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    t, e = root / "t", root / "e"
    khepera("evolve", "smoke", "--generations", 1, "--workers", 1, "--quiet", "--out", t)
    khepera("evolve", "eight-goal", "--lower", t, "--generations", 1, "--population", 4,
            "--workers", 2, "--quiet", "--out", e)
    return t, e


def test_control_phase_on_a_tiny_grid(runs, tmp_path):
    t, _ = runs
    out, js = tmp_path / "f3.png", tmp_path / "f3.json"
    r = khepera("analyze", "control-phase", t, "--grid", 3, "--out", out, "--json", js,
                "--workers", 2, "--quiet")
    assert "threshold on control neuron 0" in r.stdout and out.exists()
    result = json.loads(js.read_text())
    labels = np.array(result["labels"])
    assert labels.shape == (3, 3) and set(labels.ravel()) <= {"L", "R", "C", "-"}
    assert sum(result["counts"].values()) == 9


def test_task_phase_on_a_tiny_grid(runs, tmp_path):
    _, e = runs
    js = tmp_path / "f5.json"
    khepera("analyze", "task-phase", e, "--grid", 3, "--range", "-5,5", "--json", js,
            "--workers", 1, "--quiet")
    result = json.loads(js.read_text())
    assert result["values"] == [-5.0, 0.0, 5.0]
    assert set(result["order"]) == {"first_turn", "first_two_turns", "all_three_turns"}
    assert (e / "fig5.png").exists()


def test_scale_map_compares_the_run_maze_map_with_the_scaled_one(runs, tmp_path):
    _, e = runs
    tp, sm, png = tmp_path / "f5.json", tmp_path / "sm.json", tmp_path / "sm.png"
    khepera("analyze", "task-phase", e, "--grid", 3, "--range", "-5,5", "--json", tp,
            "--out", tmp_path / "f5.png", "--workers", 1, "--quiet")
    r = khepera("analyze", "scale-map", e, "--grid", 3, "--range", "-5,5",
                "--json", sm, "--out", png, "--workers", 2, "--quiet")
    assert "take the same sequence at corridor scale 2:" in r.stdout  # experiment 3's
    fig5, result = json.loads(tp.read_text()), json.loads(sm.read_text())
    assert result["scale"] == 2
    assert result["labels"] == fig5["labels"]  # its first map is Figure 5's, cell for cell
    own, big = np.array(result["labels"]), np.array(result["labels_scaled"])
    reached = np.array(result["goal_reached"]) & np.array(result["goal_reached_scaled"])
    same = np.array(result["same"])
    assert big.shape == (3, 3) and (same == ((own == big) & reached)).all()
    assert result["cells_same"] == same.sum() and result["fraction_same"] == same.mean()
    assert sum(result["counts_same"].values()) == same.sum()
    assert plt.imread(png).shape[2] in (3, 4)
    # at the run's own scale the two sweeps are one: the same noise, the same trials
    khepera("analyze", "scale-map", e, "--grid", 3, "--range", "-5,5", "--scale", 1,
            "--json", sm, "--out", png, "--force", "--workers", 1, "--quiet")
    result = json.loads(sm.read_text())
    assert result["labels_scaled"] == result["labels"]
    assert result["same"] == result["goal_reached"]
    # several trials a cell: each maze's most frequent sequence, kept when stable in both
    khepera("analyze", "scale-map", e, "--grid", 2, "--range", "-5,5", "--scale", 1,
            "--trials", 3, "--json", sm, "--out", png, "--force", "--workers", 2, "--quiet")
    result = json.loads(sm.read_text())
    share = np.array(result["share"])
    assert result["trials"] == 3 and result["share_scaled"] == result["share"]
    assert set(share.ravel()) <= {0.0, 1 / 3, 2 / 3, 1.0}
    assert result["same"] == (share >= result["stable_fraction"]).tolist()
    r = khepera("analyze", "scale-map", e, "--scale", 0, check=False)
    assert r.returncode == 2 and "--scale" in r.stderr and "0.1" in r.stderr
    r = khepera("analyze", "task-phase", e, "--scale", 2, check=False)
    assert r.returncode == 2 and "--scale is for scale-map" in r.stderr
    r = khepera("analyze", "retention", e, "--plane", "task_bias_sets", check=False)
    assert r.returncode == 2 and "--plane is for task-phase and scale-map" in r.stderr
    r = khepera("analyze", "scale-map", e, "--plane", "task_bias_sets", check=False)
    assert r.returncode != 0 and len(r.stderr.splitlines()) == 1
    assert "no two-column parameter set of that name; choose one of gamma_task0_sets" in r.stderr
    r = khepera("analyze", "scale-map", e, "--task-set", 99, check=False)
    assert r.returncode != 0 and "--task-set 99: this controller carries sets 0-" in r.stderr
    r = khepera("analyze", "stability", e, "--task-set", 1, check=False)
    assert r.returncode == 2 and "--task-set is for task-phase and scale-map" in r.stderr


def test_wrong_run_kind_is_refused(runs):
    t, e = runs
    r = khepera("analyze", "task-phase", t, "--grid", 3, check=False)
    assert r.returncode == 2 and "eight-goal" in r.stderr


def test_topological_order_sees_clusters():
    lab = np.array([["LLL", "LLR", "RLL", "RRR"]] * 4).T.repeat(2, axis=0).repeat(2, axis=1)
    o = topological_order(lab, np.random.default_rng(0), shuffles=50)
    assert o["first_turn"]["observed"] > o["first_turn"]["shuffled_mean"] + 0.2
    assert o["all_three_turns"]["observed"] > o["all_three_turns"]["shuffled_mean"]




def test_rule_draws_follow_the_binomial():
    # one set at 70% on goal 0 (else no goal): the rule's 10 trials find it stable with
    # P(Binomial(10, 0.7) >= 7) = 0.6496; a set sure of goal 1 always counts; a set split
    # 50/50 between goals 2 and 3 still counts, on one or the other, with 2 x P(Binomial(10,
    # 0.5) >= 7) = 0.34375
    chances = np.array([[0.7, 0, 0, 0, 0.3], [0, 1, 0, 0, 0], [0, 0, 0.5, 0.5, 0]])
    stable, found = rule_draws(chances, 10, 0.7, 40000, np.random.default_rng(1))
    p0, p2 = 0.6496, 0.34375
    assert stable.min() >= 1 and stable.max() <= 3
    assert abs(np.mean(stable == 3) - p0 * p2) < 0.01
    assert abs(np.mean(stable == 1) - (1 - p0) * (1 - p2)) < 0.01
    assert np.all(found >= 3) and np.mean(found == 4) > 0.99  # goal 0 seen unless 0 of 10
    # ties go to the first goal, as the post-evaluation's rule takes them
    s, _ = rule_draws(np.array([[0.5, 0.5, 0.0]]), 2, 0.5, 1000, np.random.default_rng(0))
    assert np.all(s == 1)


def test_fitness_draws_are_equation_1_of_resampled_evaluations():
    task = Evaluator(load_config("eight-goal")).task  # 12 sets, 2 trials each, R = 1
    goal = np.full((12, 4), -1)
    goal[0], goal[1] = 0, 1  # sure of goals 0 and 1: 2 trials x R each, every evaluation
    f = fitness_draws(task, goal, 2, 4000, np.random.default_rng(0))
    assert f["trials_per_set"] == 2 and f["mean"] == 4.0 and f["sd"] == 0.0
    # a set that reaches goal 2 in half its trials adds Binomial(2, 0.5): mean 1, sd 0.707;
    # a second set on the same goal counts only where it does better (the max over sets)
    goal[2] = [2, 2, -1, -1]
    f = fitness_draws(task, goal, 2, 40000, np.random.default_rng(0))
    assert abs(f["mean"] - 5.0) < 0.02 and abs(f["sd"] - 0.5 ** 0.5) < 0.02
    goal[3] = [2, 2, -1, -1]  # E[max of two Binomial(2, 0.5)] = 1.375
    f = fitness_draws(task, goal, 2, 40000, np.random.default_rng(0))
    assert abs(f["mean"] - 5.375) < 0.02 and f["quantiles"]["0.95"] == 6.0


def test_the_stability_figure_names_the_controller_it_tried(runs, tmp_path, figures):
    from evolve.analysis import analyze
    from evolve.pool import SerialPool
    _, e = runs
    analyze("stability", e, SerialPool(), trials=2, out=tmp_path / "s.png",
            json_path=tmp_path / "s.json")
    c = json.loads((tmp_path / "s.json").read_text())["controller"]
    titles = [fig._suptitle.get_text() for fig in figures]
    assert c["run"] != "controller" and len(titles) == 1
    assert titles[0].startswith(f"{c['run']}, generation {c['generation'] + 1}; motor noise off")


def test_stability_on_a_real_run(runs, tmp_path):
    _, e = runs
    js, png = tmp_path / "st.json", tmp_path / "st.png"
    r = khepera("analyze", "stability", e, "--trials", 3, "--json", js, "--out", png,
                "--workers", 1, "--quiet")
    assert r.stdout.startswith("stability: ") and png.read_bytes()[:4] == b"\x89PNG"
    res = json.loads(js.read_text())
    # measured against three quarters of the goals: 6 of 8 here, 12 of a 16-goal maze's
    assert res["stable_target"] == 6 and "at least 6 with chance" in r.stdout
    held = sum(s["stable_by_estimate"] for s in res["sets"])  # distinct goals, and their sets
    assert (f"{res['stable_goals_by_estimate']} distinct goals held at 70% or more of 3 trials "
            f"a set ({held} sets)") in r.stdout
    assert [stable_target(n) for n in (4, 8, 16)] == [3, 6, 12]
    assert len(res["sets"]) == 12 and res["trials"] == 3
    assert [s["label"] for s in res["sets"][:2]] == ["task set 0", "task set 1"]  # the task's
    assert all(sum(s["counts"].values()) == 3 for s in res["sets"])
    assert res["rule"] == {"trials": 10, "stable_fraction": 0.7}
    assert res["fitness"]["trials_per_set"] == 2 and res["fitness"]["sd"] >= 0
    assert abs(sum(res["stable_goals_distribution"]) - 1) < 1e-9
    at_least = [res["stable_goals_at_least"][str(k)] for k in range(9)]
    assert at_least[0] == 1.0 and all(a >= b for a, b in zip(at_least, at_least[1:]))
    post = json.loads((e / "post_eval.json").read_text())
    assert res["post_eval"]["stable_goals"] == post["stable_goals"]
    for s in res["sets"]:  # the chance and interval of each set's most frequent goal
        lo, hi = s["interval"]
        assert 0 <= lo <= s["chance"] <= hi <= 1
    # several runs: each its own files, and the chance that 3 of them count 6 (one here: none)
    r = khepera("analyze", "stability", e, e, "--trials", 2, "--workers", 1, "--quiet", "--force")
    assert (e / "stability.json").exists() and (e / "stability.png").exists()
    # (the same run twice is one run)
    assert r.stdout.splitlines()[-1].startswith("1 run: >= 6 stable goals expected in ")
    assert r.stdout.splitlines()[-1].endswith("in at least 3 with chance 0.00")
    r = khepera("analyze", "stability", e, e, "--json", js, check=False)
    assert r.returncode == 2 and "leave out --out, --json" in r.stderr
    # motor noise on for a run evolved without it: files of their own, no post-evaluation
    # to compare with (it counted noiseless trials)
    khepera("analyze", "stability", e, "--trials", 2, "--motor-noise", "on", "--workers", 1,
            "--quiet")
    noisy = json.loads((e / "stability-motor-noise-on.json").read_text())
    assert noisy["motor_noise"] is True and noisy["evolved_with_motor_noise"] is False
    assert "post_eval" not in noisy
    assert json.loads((e / "stability.json").read_text())["motor_noise"] is False
    assert (e / "stability-motor-noise-on.png").exists()
    r = khepera("analyze", "task-phase", e, "--motor-noise", "on", check=False)
    assert r.returncode == 2 and "--motor-noise is for stability" in r.stderr


def test_the_chance_over_runs_is_of_their_own_target():
    """Real records: the committed stability analyses of the sixteen-goal runs at generation
    50 (which store their target) and of the study's eight-goal runs (made before they did)."""
    from pathlib import Path
    from evolve.analysis import stability_summary
    from evolve.run import RunError
    root = Path(__file__).resolve().parent.parent / "results"
    sixteen = {s: json.loads((root / "beyond" / "diagnosis" /
                              f"sixteen-goals-seed{s}-gen50-stability.json").read_text())
               for s in range(1, 6)}
    eight = {s: json.loads((root / "study" / "stability" / f"seed{s}.json").read_text())
             for s in range(1, 6)}
    assert all("stable_target" not in r for r in eight.values())
    for runs, target in ((sixteen, 12), (eight, 6)):
        st = stability_summary(runs)
        assert st["stable_target"] == target and st["runs_target"] == 3
        p = [runs[s]["stable_goals_at_least"][str(target)] for s in runs]
        assert abs(st[f"expected_runs_with_{target}"] - sum(p)) < 1e-12
        assert 0 <= st[f"chance_3_or_more_runs_with_{target}"] <= 1
    with pytest.raises(RunError, match="against 6 and 12 stable goals.*give runs of one maze"):
        stability_summary({1: eight[1], 2: sixteen[1]})


def test_compare_flat_evolves_the_flat_counterparts(runs, tmp_path):
    t, _ = runs
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_EIGHT_GOAL)
    hier = tmp_path / "h"
    khepera("evolve", cfg, "--lower", t, "--out", hier, "--workers", 1, "--quiet")
    r = khepera("analyze", "compare-flat", hier, "--workers", 1, "--quiet")
    assert "stable goals hierarchical" in r.stdout
    assert f"its flat counterpart is evolved in {tmp_path / 'h-flat'}" in r.stderr and "flat-pretrained" in r.stdout
    summary = json.loads((tmp_path / "compare_flat.json").read_text())
    assert summary["arms"] == ["hierarchical", "flat", "flat-pretrained"]
    row = summary["runs"][0]
    for arm in ("flat", "flat-pretrained"):
        post = json.loads((tmp_path / f"h-{arm}" / "post_eval.json").read_text())
        assert row[arm]["goals_found"] == post["goals_found"] == len(post["found"])
        assert row[arm]["stable_goals"] == post["stable_goals"] <= row[arm]["goals_found"] <= 8
        assert 'connectivity = "flat"' in (tmp_path / f"h-{arm}" / "config.toml").read_text()
        # the same expected number of mutations per child as the hierarchical genome
        h = row["hierarchical"]
        assert row[arm]["mutation_rate"] * row[arm]["genome_bits"] == \
            pytest.approx(h["mutation_rate"] * h["genome_bits"])
        assert row[arm]["genome_bits"] > 3 * h["genome_bits"]
    # the pretrained arm starts from the experiment-1 lower level (generation 0's best is an
    # initial genome): its lower level is the lower controller's, exactly
    lower = load_controller(t / "best.json")
    pre = load_controller(tmp_path / "h-flat-pretrained" / "best.json")
    lo = lower.architecture.levels["lower"]
    assert np.array_equal(pre.parameters["W"][lo, lo], lower.parameters["W"][lo, lo])
    assert np.array_equal(pre.parameters["V"][lo], lower.parameters["V"][lo])
    scratch = load_controller(tmp_path / "h-flat" / "best.json")
    assert not np.array_equal(scratch.parameters["W"][lo, lo], lower.parameters["W"][lo, lo])
    assert (tmp_path / "compare_flat.png").exists()
    # --out DIR: the flat run and the comparison go there; an existing comparison is refused
    other = tmp_path / "elsewhere"
    r = khepera("analyze", "compare-flat", hier, "--out", other, "--workers", 1, "--quiet")
    assert (other / "h-flat" / "run.sqlite").exists() and (other / "compare_flat.json").exists()
    assert f"in {other / 'h-flat'}" in r.stderr
    r = khepera("analyze", "compare-flat", hier, "--out", other, "--workers", 1, check=False)
    assert r.returncode == 2 and "--force" in r.stderr and len(r.stderr.splitlines()) == 1


def test_outputs_go_where_help_says_and_are_not_overwritten(runs):
    t, _ = runs
    helptext = " ".join(khepera("analyze", "--help").stdout.split())
    assert "RUN_DIR/fig3.png" in helptext and "RUN_DIR/control_phase.json" in helptext
    args = ["analyze", "control-phase", t, "--grid", 2, "--workers", 1, "--quiet"]
    r = khepera(*args)
    fig, js = t / "fig3.png", t / "control_phase.json"
    assert f"wrote {fig} and {js}" in r.stdout
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (fig, js)}
    r = khepera(*args, check=False)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1
    assert f"{fig} exists" in r.stderr and "--force" in r.stderr
    assert before == {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in (fig, js)}
    khepera(*args, "--force")
    assert fig.stat().st_mtime_ns > before[fig][1]


def test_task_phase_of_a_past_individual(runs):
    _, e = runs
    khepera("analyze", "task-phase", e, "--generation", 0, "--individual", 1, "--grid", 2,
            "--workers", 1, "--quiet")
    result = json.loads((e / "task_phase-gen0-ind1.json").read_text())
    assert (e / "fig5-gen0-ind1.png").exists()
    assert (result["controller"]["generation"], result["controller"]["individual"]) == (0, 1)
    r = khepera("analyze", "task-phase", e, "--generation", 5, check=False)
    assert r.returncode == 2 and "generations 0-0" in r.stderr


def test_pick_rescores_the_fittest_on_trials_of_their_own_and_leaves_the_run(runs, tmp_path):
    run = tmp_path / "e"
    shutil.copytree(runs[1], run)
    kept = {p.name: p.read_bytes() for p in run.iterdir() if p.suffix in (".npz", ".csv",
                                                                          ".json")}
    args = ["analyze", "pick", run, "--top", 3, "--evaluations", 2, "--quiet"]
    r = khepera(*args, "--workers", 2)
    assert "rank " in r.stdout and f"wrote {run / 'pick_gen1.png'}" in r.stdout
    record = json.loads((run / "pick_gen1.json").read_text())
    with np.load(run / "checkpoint.npz") as z:
        fitness = z["evaluated_fitness"]
    fittest = np.argsort(-fitness, kind="stable")[:3]  # the candidates: the three fittest
    assert [c["individual"] for c in record["candidates"]] == fittest.tolist()
    assert [c["fitness"] for c in record["candidates"]] == fitness[fittest].tolist()
    means = [c["mean"] for c in record["candidates"]]
    assert record["picked"]["rank"] == means.index(max(means))  # the first of equal means
    # the picked controller is that individual of the last generation, as the run makes it
    picked = load_controller(run / "picked_gen1.json")
    i = record["picked"]["individual"]
    want = Run.open(run).individual(i)
    assert (picked.provenance["generation"], picked.provenance["individual"]) == (0, i)
    assert all(np.array_equal(picked.parameters[k], want.parameters[k])
               for k in want.parameters)
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.name in kept} == kept
    # on one worker, the same pick
    khepera(*args, "--workers", 1, "--json", tmp_path / "one.json", "--out",
            tmp_path / "one.png", "--force")
    assert json.loads((tmp_path / "one.json").read_text()) == record
    for extra, says in (((), "pick_gen1.png exists; give --force"),
                        (("--generation", 0), "leave out --generation")):
        r = khepera(*args, *extra, check=False)
        assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and says in r.stderr


def test_a_run_s_post_evaluation_is_of_the_controller_beside_it_not_its_generation_s_others():
    run = ROOT / "results" / "beyond" / "multiscale-held-from-multiscale" / "seed1"
    own = _own_post_eval(run, load_controller(run / "best_gen200.json"))
    assert own[0] == run / "post_eval_gen200.json"
    # generation 199's second fittest: analyses post-evaluate it themselves
    assert _own_post_eval(run, load_controller(run / "gen199_rank1.json")) is None
