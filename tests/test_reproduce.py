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
    assert summary["lower"] in {str(out / "exp1" / "seed1"), str(out / "exp1" / "seed2")}
    for stage in ("exp2", "exp2-noise"):
        for s in (1, 2):
            post = json.loads((out / stage / f"seed{s}" / "post_eval_gen2.json").read_text())
            assert post["generation"] == 1 and len(post["sets"]) == 12
    for name in ("no_motor_noise", "motor_noise"):
        assert summary["exp2"][name]["2"]["goals_found"]["of"] == 2
    # experiment 3 on every experiment-2 seed: a result, or the reason there is none
    assert set(summary["retention"]) == {"seed1", "seed2"}
    for s in ("seed1", "seed2"):
        r = summary["retention"][s]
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
