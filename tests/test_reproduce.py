"""`khepera reproduce` on a tiny budget: every stage, figure and record of the study, in whole
rows, and a second call that resumes instead of redoing."""
import json

from tests.cli_helper import khepera

# two seeds of every stage, 60-step trials, in this process (the pools have tests of their own)
STUDY = ("reproduce", "--seeds", "2", "--exp1-generations", "1", "--exp2-generations", "2",
         "--population", "4", "--trial-steps", "60", "--grid", "3", "--workers", "1", "--silent")


def test_reproduce_runs_every_stage_and_a_second_call_resumes(tmp_path):
    out = tmp_path / "study"
    khepera(*STUDY, "--out", out, timeout=900)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [1, 2]
    assert summary["lower"]["experiment"] == "tmaze" and summary["lower"]["seed"] in {1, 2}
    assert set(summary["exp1"]["seeds"]) == {"1", "2"}
    for stage in ("exp2", "exp2-noise"):
        for s in (1, 2):
            post = json.loads((out / stage / f"seed{s}" / "post_eval_gen2.json").read_text())
            assert post["generation"] == 1 and len(post["sets"]) == 12
            best = json.loads((out / stage / f"seed{s}" / "best_gen2.json").read_text())
            assert best["provenance"]["generation"] == 1
    for name in ("no_motor_noise", "motor_noise"):
        assert summary["exp2"][name]["2"]["goals_found"]["of"] == 2
    # experiment 3 on every experiment-2 seed: a result, or the reason there is none
    assert set(summary["exp3"]) == {"1", "2"}
    for s in ("1", "2"):
        r = summary["exp3"][s]
        assert ("error" in r and "stable" in r["error"]) or set(r["scales"]) == {"1.5", "2", "3"}
    for fig in ("fig3.png", "fig5.png", "compare_flat.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    arms = summary["compare_flat"]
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
    assert {p: p.read_bytes() for p in out.rglob("*.json")} == before


def test_reproduce_summary_of_a_study_just_begun_and_of_none(tmp_path):
    r = khepera("reproduce", "--summary", "--out", tmp_path)
    assert r.stdout.startswith("nothing of the study is done yet")
    r = khepera("reproduce", "--summary", "--out", tmp_path / "none", check=False)
    assert r.returncode != 0 and "no study there" in r.stderr and len(r.stderr.splitlines()) == 1
