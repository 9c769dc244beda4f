"""`khepera reproduce` and `khepera beyond` on a tiny budget: every stage, figure and record of
the two studies, and second calls that resume instead of redoing."""
import json
import re
import shutil

import pytest

from tests.cli_helper import khepera

# two seeds of every stage, 60-step trials, in this process (the pools have tests of their own)
STUDY = ("reproduce", "--seeds", "2", "--exp1-generations", "1", "--exp2-generations", "2",
         "--population", "4", "--trial-steps", "60", "--grid", "3", "--workers", "1", "--silent")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("studies") / "study"
    khepera(*STUDY, "--out", out, timeout=900)
    return out


def test_reproduce_runs_every_stage_and_a_second_call_resumes(study):
    out = study
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [1, 2]
    assert summary["lower"]["experiment"] == "tmaze" and summary["lower"]["seed"] in {1, 2}
    assert set(summary["exp1"]["seeds"]) == {"1", "2"}
    for stage in ("exp2", "exp2-noise"):
        for s in (1, 2):
            for g in (1, 2):  # --exp2-generations 2: half-way and the end
                post = json.loads((out / stage / f"seed{s}" / f"post_eval_gen{g}.json")
                                  .read_text())
                assert post["generation"] == g - 1 and len(post["sets"]) == 12
            best = json.loads((out / stage / f"seed{s}" / "best_gen2.json").read_text())
            assert best["provenance"]["generation"] == 1
    for name in ("no_motor_noise", "motor_noise"):
        assert summary["exp2"][name]["2"]["goals_found"]["of"] == 2
    # experiment 3 on every experiment-2 seed: a result, or the reason there is none
    assert set(summary["exp3"]) == {"1", "2"}
    for s in ("1", "2"):
        r = summary["exp3"][s]
        assert ("error" in r and "stable" in r["error"]) or set(r["scales"]) == {"1.5", "2", "3"}
    # the stability of every experiment-2 seed's count at the last mark, and their combination
    st = summary["stability"]
    assert set(st["runs"]) == {"1", "2"} and all(r["generation"] == 2 for r in st["runs"].values())
    p = [r["chance_at_least_6"] for r in st["runs"].values()]
    assert abs(st["expected_runs_with_6"] - sum(p)) < 1e-12
    assert 0 <= st["chance_3_or_more_runs_with_6"] <= 1e-12  # two seeds cannot make three
    for s in (1, 2):
        assert (out / "stability" / f"seed{s}.png").exists()
    # what motor noise costs: the noisy runs with their noise, the noiseless ones with it on
    for key, name, noise in (("stability", "seed{}", False),
                             ("stability_motor_noise", "noise-seed{}", True),
                             ("stability_noise_on", "seed{}-motor-noise-on", True)):
        assert set(summary[key]["runs"]) == {"1", "2"}
        for s in (1, 2):
            r = json.loads((out / "stability" / (name.format(s) + ".json")).read_text())
            assert r["motor_noise"] is noise and r["controller"]["generation"] == 1
    for fig in ("fig3.png", "fig5.png", "compare_flat.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    arms = summary["compare_flat"]
    assert "compare_flat_under_way" not in summary  # whole: no partial rows beside it
    assert arms["arms"] == ["hierarchical", "flat", "flat-pretrained"]
    assert [r["seed"] for r in arms["runs"]] == [1, 2]
    for s in (1, 2):
        for arm in ("flat", "flat-pretrained"):
            assert (out / "exp2" / f"seed{s}-{arm}" / "post_eval.json").exists()
    # the second call finds everything done and changes no record
    before = {p: p.read_bytes() for p in out.rglob("*.json")}
    khepera(*STUDY, "--out", out, timeout=300)
    assert {p: p.read_bytes() for p in out.rglob("*.json")} == before
    # --summary runs nothing and tells where the study stands, one line a row
    lines = khepera("reproduce", "--summary", "--seeds", "2", "--out", out).stdout.splitlines()
    assert lines[0].startswith("experiment 1: 2 seeds")
    assert any(x.startswith("experiment 2, motor noise, generation 2: found") for x in lines)
    assert any(x.startswith("three arms, stable goals (median): hierarchical") for x in lines)
    assert any(x.startswith("stability at generation 2: ") for x in lines)
    assert any(x.startswith("stability at generation 2, evolved with motor noise: ")
               for x in lines)
    assert {p: p.read_bytes() for p in out.rglob("*.json")} == before


def test_summary_tells_where_the_three_arms_stand_before_they_are_whole(study, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(study, out)
    (out / "compare_flat.json").unlink()  # as if the comparison were still running:
    (out / "exp2" / "seed2-flat-pretrained" / "post_eval.json").unlink()  # one arm unfinished
    lines = khepera("reproduce", "--summary", "--seeds", "2", "--out", out).stdout.splitlines()
    flat = json.loads((out / "exp2" / "seed1-flat" / "post_eval.json").read_text())
    assert ("three arms, under way (stable goals, found): seed 1 flat "
            f"{flat['stable_goals']} ({flat['goals_found']}), flat-pretrained ") in "\n".join(lines)
    assert any(x.endswith("flat-pretrained at generation 2") for x in lines)
    summary = json.loads((out / "summary.json").read_text())
    assert "compare_flat" not in summary
    assert summary["compare_flat_under_way"]["2"]["flat-pretrained"] == {"generations": 2}


def test_summary_tells_where_each_seed_stands_at_a_mark_not_all_have_reached(study, tmp_path):
    out = tmp_path / "study"
    shutil.copytree(study, out)
    (out / "exp2" / "seed2" / "post_eval_gen2.json").unlink()  # as if seed 2 had not got there
    lines = khepera("reproduce", "--summary", "--seeds", "2", "--out", out).stdout.splitlines()
    post = json.loads((out / "exp2" / "seed1" / "post_eval_gen2.json").read_text())
    rows = [x for x in lines if x.startswith("experiment 2, no motor noise")]
    assert rows[0].startswith("experiment 2, no motor noise, generation 1: found ")
    assert rows[1] == ("experiment 2, no motor noise, generation 2, under way (stable goals, "
                       f"found): seed 1 {post['stable_goals']} ({post['goals_found']}), seed 2 "
                       "at generation 2")
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["exp2"]["no_motor_noise"]) == {"1"}  # only whole rows
    assert summary["exp2_under_way"] == {"no_motor_noise": {"2": {
        "1": {"goals_found": post["goals_found"], "stable_goals": post["stable_goals"]},
        "2": {"generations": 2}}}}


def test_how_much_of_its_curriculum_the_pretrained_arm_keeps(study, tmp_path):
    import numpy as np
    from khepera_mj.controller import load_controller, save_controller
    from evolve.analysis import seeded_kept
    from evolve.evaluate import Evaluator
    from evolve.run import read_run_config
    line = next(x for x in khepera("reproduce", "--summary", "--seeds", "2", "--out",
                                   study).stdout.splitlines() if "took from experiment 1" in x)
    assert line.startswith("three arms, flat-pretrained: of the 120 parameters it took")
    assert seeded_kept(study / "exp2" / "seed1-flat") is None  # no curriculum, nothing to keep
    run = tmp_path / "arm"
    shutil.copytree(study / "exp2" / "seed1-flat-pretrained", run)
    cfg, lower = read_run_config(run), load_controller(run / "lower.json")
    layout = Evaluator(cfg).layout
    genome = layout.seed(np.random.default_rng(0).integers(0, 2, (1, layout.n_bits)), lower,
                         cfg.genome.seed)[0]
    save_controller(run / "best.json", layout.controller(genome))
    r = seeded_kept(run)  # the seeded genome itself: every parameter as it started
    assert r["parameters"] == 120 and r["parameters_unchanged"] == 120
    assert r["bits_unchanged_fraction"] == 1 and r["median_shift_of_range"] == 0
    blk = next(b for b in layout.blocks if b.name == "V_lower")
    genome[blk.offset] ^= 1  # the first parameter's most significant bit: half its range
    save_controller(run / "best.json", layout.controller(genome))
    r = seeded_kept(run)
    assert r["parameters_unchanged"] == 119 and r["bits_unchanged_fraction"] == 1 - 1 / 960
    other = next(b for b in layout.blocks if b.name not in cfg.genome.seed)
    genome[other.offset:other.offset + other.n_bits] ^= 1  # a block of its own: not counted
    save_controller(run / "best.json", layout.controller(genome))
    assert seeded_kept(run)["parameters_unchanged"] == 119
    for b in layout.blocks:  # every seeded parameter's most significant bit flipped (the first
        if b.name in cfg.genome.seed:  # one back to where it started)
            genome[b.offset:b.offset + b.n_bits:layout.bits_per_param] ^= 1
    save_controller(run / "best.json", layout.controller(genome))
    r = seeded_kept(run)
    assert r["parameters_unchanged"] == 1 and r["median_shift_of_range"] == 128 / 255


def test_reproduce_summary_of_a_study_just_begun_and_of_none(tmp_path):
    r = khepera("reproduce", "--summary", "--out", tmp_path)
    assert r.stdout.startswith("nothing of the study is done yet")
    r = khepera("reproduce", "--summary", "--out", tmp_path / "none", check=False)
    assert r.returncode != 0 and "no study there" in r.stderr and len(r.stderr.splitlines()) == 1


def test_beyond_builds_on_the_study_runs_every_stage_and_resumes(study):
    out = study.parent / "beyond"
    cmd = ("beyond", "--study", study, "--out", out, "--seeds", "1", "--population", "4",
           "--trial-steps", "40", "--shrink", "100", "--grids", "5,9", "--grid", "3",
           "--workers", "1")
    r = khepera(*cmd, timeout=900)  # the whole pipeline: 300 s was too few on a busy machine
    # the baseline's generation-200 analysis waits: this study stopped at generation 2
    assert "best_gen2.json is not there yet" not in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["retention"]) == {"baseline", "bottom-up-lower", "bottom-up-lowpass",
                                         "bottom-up-ir", "multiscale", "multiscale-lowpass",
                                         "multiscale-tiebreak", "multiscale-from-baseline",
                                         "multiscale-credit", "multiscale-band",
                                         "multiscale-counter", "multiscale-unlatched",
                                         "multiscale-held", "multiscale-held-from-multiscale",
                                         "multiscale-held-frozen", "multiscale-held-trials4",
                                         "multiscale-held-frozen-trials4",
                                         "multiscale-held-control-frozen",
                                         "multiscale-held-control-frozen-trials4"}
    # the runs of the variants in STARTS start from multiscale's, the others' from the study's
    for v in ("multiscale-band", "multiscale-counter", "multiscale-held-from-multiscale",
              "multiscale-held-frozen", "multiscale-held-trials4",
              "multiscale-held-frozen-trials4", "multiscale-held-control-frozen",
              "multiscale-held-control-frozen-trials4"):
        assert (out / v / "seed1" / "lower.json").read_bytes() == \
            (out / "multiscale" / "seed1" / "best_gen1.json").read_bytes()
    # a variant trained on two scales is measured in its maze alone too, the target's measure
    assert set(summary["retention_original_maze"]) == {
        v for v in summary["retention"] if v.startswith("multiscale")}
    r = json.loads((out / "retention" / "multiscale-seed1-gen50-original-maze.json").read_text())
    assert r.get("original_maze") or "no stable task set" in r["error"]
    assert set(summary["boundary_dimension"]) == {"depth3", "depth4", "depth3-noiseless",
                                                  "depth4-noiseless"}
    # beside each retention analysis its task-phase and scale maps, 3 x 3 cells here
    assert set(summary["scale_maps"]) == set(summary["retention"])
    for kind in ("task-phase", "scale-map"):
        r = json.loads((out / "diagnosis" / f"multiscale-band-seed1-gen50-{kind}.json")
                       .read_text())
        assert len(r["labels"]) == 3 and {len(row) for row in r["labels"]} == {3}
    # multiscale-held's sets hold a bias, which picks their sequence: a scale map over it too
    assert set(summary["scale_maps_task_bias"]) == {"multiscale-held",
                                                     "multiscale-held-from-multiscale",
                                                     "multiscale-held-frozen",
                                                     "multiscale-held-trials4",
                                                     "multiscale-held-frozen-trials4",
                                                     "multiscale-held-control-frozen",
                                                     "multiscale-held-control-frozen-trials4"}
    r = json.loads((out / "diagnosis" / "multiscale-held-seed1-gen50-scale-map-task-bias.json")
                   .read_text())
    assert r["plane"] == "task_bias_sets" and r["values"][0] == -5.0  # the genome's bias range
    assert {"sixteen-goals", "third-level", "two-level-same-neurons"} <= set(summary["goals"])
    assert "top_level_split" in summary["goals"]["third-level"]["50"]
    assert "top_level_split" not in summary["goals"]["two-level-same-neurons"]["50"]
    # stage 5's stability of each arm's kept controllers (2 trials a set at --shrink 100)
    for arm in ("third-level", "two-level-same-neurons"):
        r = json.loads((out / "diagnosis" / f"{arm}-seed1-gen100-stability.json").read_text())
        assert r["trials"] == 2 and len(r["sets"]) == 16
        assert summary["goals"][arm]["100"]["held"]["n"] == 1
    assert (out / "third-level-gen50.png").read_bytes()[:4] == b"\x89PNG"  # the two, by seed
    # the retention target's figure: the measure, a multiscale variant in its maze alone
    assert (out / "retention-target.png").read_bytes()[:4] == b"\x89PNG"
    from evolve.beyond import Study, retention_rows
    rows = {r["label"]: r["seeds"] for r in retention_rows(Study(out, study, seeds=1), summary)}
    assert list(rows)[0] == "baseline, generation 50"
    alone = summary["retention_original_maze"]["multiscale"]["50"]["seeds"]["1"]
    assert rows["multiscale, generation 50"] == {"1": (alone["stable_goals"], alone["kept_x2"])}
    one = summary["retention"]["bottom-up-ir"]["50"]["seeds"]["1"]
    assert rows["bottom-up-ir, generation 50"] == {"1": (one["stable_goals"], one["kept_x2"])}
    assert {"50", "200", "500"} <= set(summary["goals"]["sixteen-goals"])  # 1, 2 and 5 here
    best = [f for f in summary["goals"] if f.startswith("sixteen-goals-")]
    assert len(best) == 1 and best[0].removeprefix("sixteen-goals-") in summary["retention"]
    assert {"50", "200", "500"} <= set(summary["goals"][best[0]])  # its best seed to 500 too
    # stage 6's kept controllers at 200 (here 2) chosen again by re-evaluation, then measured
    v = best[0].removeprefix("sixteen-goals-")
    pick = json.loads((out / "diagnosis" / f"{v}-seed1-gen200-picked-pick.json").read_text())
    assert pick["generation"] == 1 and (out / v / "seed1" / "picked_gen2.json").exists()
    assert set(summary["retention_picked"]) == {v}
    assert f"{v}, generation 200, re-picked" in rows
    assert set(summary.get("retention_picked_original_maze", {})) == (
        {v} if v.startswith("multiscale") else set())
    r = json.loads((out / "diagnosis" / f"{v}-seed1-gen200-picked-stability.json").read_text())
    assert r["trials"] == 2 and r["controller"]["individual"] == pick["picked"]["individual"]
    merged = (out / f"{best[0]}.toml").read_text()
    assert 'name = "depth4"' in merged and "task_sets = 24" in merged
    for depth, tag in ((3, ""), (4, ""), (3, "-noiseless"), (4, "-noiseless")):
        assert (out / "boundary" / f"depth{depth}-seed1{tag}.png").read_bytes()[:4] == b"\x89PNG"
        r = json.loads((out / "boundary" / f"depth{depth}-seed1{tag}.json").read_text())
        assert r["noise"] is (tag == "")
    before = {p: p.read_bytes() for p in out.rglob("*.json")}
    khepera(*cmd, "--silent", timeout=900)
    assert {p: p.read_bytes() for p in out.rglob("*.json")} == before
    # a map made by hand of a controller kept at 200 has a summary row of its own
    made = out / "boundary" / "depth3-seed1-noiseless.json"
    (out / "boundary" / "depth3-seed1-gen200-noiseless.json").write_bytes(made.read_bytes())
    r = khepera("beyond", "--summary", "--study", study, "--out", out, "--seeds", "1",
                "--shrink", "100")
    assert "boundary dimension, depth3-gen200-noiseless: " in r.stdout
    assert r.stdout.startswith("retention, baseline, generation 50: stable goals")
    assert re.search(r"stable sets kept at scale 1\.5 \d+% \(\d+%-\d+%\), 2 \d+%", r.stdout)
    assert re.search(r"scale map, multiscale, generation 50: sequences in the map \d", r.stdout)
    assert "(1 seed)" in r.stdout and "seeds)" not in r.stdout
    assert re.search(r"third-level, generation 50: found .*; by its stability trials, held \d",
                     r.stdout)
    # where every run stands, by its checkpoint: the best sixteen-goal seed went on to 500 / 100
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["runs"]) == (set(summary["retention"]) - {"baseline"}) | {
        "sixteen-goals", best[0], "third-level", "two-level-same-neurons"}
    assert summary["runs"]["sixteen-goals"] == {"1": 5} and summary["runs"]["third-level"] == {
        "1": 1}
    assert "runs, sixteen-goals, generations evolved: 5 (seed 1)\n" in r.stdout
    # unshrunk, a generation a run was post-evaluated at is its own mark (here 1)
    r = khepera("beyond", "--summary", "--study", study, "--out", out, "--seeds", "1")
    assert "sixteen-goals, generation 1: found" in r.stdout


def test_a_summary_row_counts_a_seed_without_a_stability_analysis_as_missing():
    from evolve.beyond import _with_stats
    r = _with_stats({1: {"stable_goals": 8, "held": 7}, 2: {"stable_goals": 1}})
    assert r["stable_goals"] == {"median": 4.5, "min": 1, "max": 8, "n": 2, "of": 2}
    assert r["held"] == {"median": 7, "min": 7, "max": 7, "n": 1, "of": 2}


def test_a_runs_line_names_its_seeds_in_spans():
    from evolve.beyond import _seed_list
    assert [_seed_list(s) for s in (["3"], ["2", "1"], ["1", "2", "3", "4", "5"],
                                    ["5", "1", "3", "4"], ["1", "3", "4"])] == [
        "seed 3", "seeds 1, 2", "seeds 1-5", "seeds 1, 3-5", "seeds 1, 3, 4"]


def test_the_third_level_split_by_hand():
    from evolve.beyond import top_level_split

    def post(labels):  # 2 top sets x 3 task sets; None: not stable
        return {"sets": [{"set": i, "most_frequent": lab or "LLLL", "stable": lab is not None}
                         for i, lab in enumerate(labels)]}
    # top set 0 keeps LR for its stable sets, top set 1 mixes RL and RR
    assert top_level_split(post(["LRLL", "LRRR", None, "RLLL", "RRLL", "RLRR"]), 3) == 0.5
    # a top set with one stable combination tells nothing
    assert top_level_split(post(["LRLL", None, None, "RLLL", "RLRL", None]), 3) == 1.0
    assert top_level_split(post([None] * 6), 3) is None
    # one goal held under two task sets divides nothing (third-level seed 4 at 50)
    assert top_level_split(post(["RLLL", "RLLL", None, "LRLL", None, None]), 3) is None
    assert top_level_split(post(["RLLL", "RLLL", None, "LRLL", "LRRR", None]), 3) == 1.0
    # the summary counts a seed with nothing to split as no measure, not as 0%
    from evolve.beyond import _with_stats, format_summary
    rows = {1: {"goals_found": 9, "stable_goals": 2, "top_level_split": None},
            2: {"goals_found": 12, "stable_goals": 5, "top_level_split": 0.5}}
    line = format_summary({"goals": {"third-level": {"50": _with_stats(rows)}}})
    assert line.endswith("top level choosing the first two turns 50% (50%-50%) in the 1 of 2 "
                         "seeds with a top set of two stable goals (2 seeds)")


def test_beyond_summary_gives_the_boundary_dimension_to_two_decimals():
    from evolve.beyond import format_summary

    def st(median, lo, hi):
        return {"median": median, "min": lo, "max": hi}
    summary = {"boundary_dimension": {"depth3-noiseless": {
        "dimension": st(1.5912345, 1.4567, 1.6891), "smooth": st(1.05, 1.0498, 1.0912),
        "shuffled": st(2.0107, 2.0101, 2.0113), "seeds": [1, 2, 3, 4, 5]}}}
    assert format_summary(summary) == (
        "boundary dimension, depth3-noiseless: 1.59 (1.46-1.69) (smooth 1.05 (1.05-1.09), "
        "shuffled 2.01 (2.01-2.01); 5 seeds)")


def test_beyond_without_its_study_says_what_to_run(tmp_path):
    r = khepera("beyond", "--study", tmp_path / "none", "--out", tmp_path / "b", check=False)
    assert r.returncode != 0 and len(r.stderr.splitlines()) == 1
    assert "khepera reproduce --long" in r.stderr
    r = khepera("beyond", "--summary", "--out", tmp_path / "nothing", check=False)
    assert r.returncode == 2 and "no beyond study there" in r.stderr
    assert len(r.stderr.splitlines()) == 1 and not (tmp_path / "nothing").exists()


def test_a_study_evolves_on_the_executor_asked_for(tmp_path):
    from evolve.pool import PoolError, pool_factory
    from evolve.reproduce import evolve_marks, reproduce
    # the CLI: a scheduler that does not answer is refused in one line, before anything is written
    for cmd in (("reproduce",), ("beyond", "--study", tmp_path / "none")):
        r = khepera(*cmd, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5",
                    "--out", tmp_path / "s", check=False)
        assert r.returncode == 2 and len(r.stderr.splitlines()) == 1, r.stderr
        assert "no Dask scheduler answered" in r.stderr and not (tmp_path / "s").exists()
    # the API: every run goes through the pools given, Dask's as the serial one, bit for bit
    with pytest.raises(PoolError):
        reproduce(tmp_path / "r", 1, pool_factory(2, "tcp://127.0.0.1:9", 0.5), quiet=True)
    runs = {"serial": pool_factory(1), "dask": pool_factory(2, "local")}
    for name, pools in runs.items():
        evolve_marks("tmaze", tmp_path / name, 2, 7, pools, True, checkpoints=(1,),
                     population=8, steps=60)
    for f in ("history.csv", "best_gen1.json", "post_eval_gen1.json", "best_gen2.json"):
        assert (tmp_path / "serial" / f).read_bytes() == (tmp_path / "dask" / f).read_bytes()


def test_first_stray_turns_count_where_unstable_sets_leave_their_sequence():
    from evolve.reproduce import _first_stray_turns
    sets = [{"stable": False, "most_frequent": "LRL", "goals": ["LRL", "RRL", "LLL", "LRR", None]},
            {"stable": True, "most_frequent": "RRR", "goals": ["RRR", "LRR"]},  # stable: out
            {"stable": False, "most_frequent": None, "goals": [None, None]}]  # no goal: out
    assert _first_stray_turns([{"sets": sets}, {"sets": sets[:1]}]) == \
        {"1": 2, "2": 2, "3": 2, "none": 2}


def test_sets_holding_turns_apply_the_stable_rule_to_the_start_of_each_sequence():
    from evolve.reproduce import sets_holding_turns
    sets = [{"goals": ["LRL"] * 7 + ["LLR", "RRR", None]},  # L 8 of 10, LR 7, LRL 7: stable
            {"goals": ["RLL", "RLR", "RRL", "RLL", "RLR", "RLL", "RRR", "RLL", "RLR", "RLR"]},
            {"goals": ["LRR"] * 6 + [None] * 4}]  # no goal counts against: L 6 of 10
    # set 2: R 10 of 10, RL 7 of 10, RLL 4 and RLR 4 of 10
    assert sets_holding_turns({"sets": sets}, 0.7) == {"1": 2, "2": 2, "3": 1}
    assert sets_holding_turns({"sets": sets}, 0.6) == {"1": 3, "2": 3, "3": 2}
    assert sets_holding_turns({"sets": [{"goals": [None, None]}]}, 0.7) == {}
