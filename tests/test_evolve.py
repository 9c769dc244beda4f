"""`khepera evolve` end to end, through the real command, real worker processes and Dask."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from khepera_mj.controller import load_controller
from evolve.records import table_rows
from cli_helper import khepera

SMALL_TMAZE = ["tmaze", "--generations", "2", "--population", "8", "--seed", "7", "--quiet"]


def test_same_result_whatever_the_executor(tmp_path):
    a, b, c = tmp_path / "A", tmp_path / "B", tmp_path / "C"
    khepera("evolve", *SMALL_TMAZE, "--workers", 1, "--out", a)
    khepera("evolve", *SMALL_TMAZE, "--workers", 2, "--out", b)
    khepera("evolve", *SMALL_TMAZE, "--workers", 2, "--scheduler", "local", "--out", c)
    for name in ("history.csv", "best.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes() == (c / name).read_bytes()
    assert table_rows(a / "run.sqlite") == table_rows(b / "run.sqlite") == \
        table_rows(c / "run.sqlite"), "the database too, row for row"
    assert len((a / "history.csv").read_text().splitlines()) == 3
    for name in ("config.toml", "checkpoint.npz", "timings.csv", "fitness.png", "post_eval.json"):
        assert (a / name).exists()
    best = load_controller(a / "best.json")
    assert best.provenance["generation"] == 1 and best.experiment == "tmaze"


def test_resume_gives_the_uninterrupted_history(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    khepera("evolve", "smoke", "--generations", 6, "--workers", 1, "--quiet", "--out", full)
    khepera("evolve", "smoke", "--generations", 3, "--workers", 1, "--quiet", "--out", part)
    r = khepera("evolve", "smoke", "--generations", 3, "--workers", 1, "--quiet", "--out", part,
                check=False)
    assert r.returncode == 2 and "--resume" in r.stderr, "an existing run is not overwritten"
    r = khepera("evolve", "smoke", "--generations", 6, "--workers", 1, "--quiet", "--out", part,
                "--resume")
    assert f"{part}: resuming at generation 3 of 6" in r.stderr
    assert (full / "history.csv").read_bytes() == (part / "history.csv").read_bytes()
    assert (full / "best.json").read_bytes() == (part / "best.json").read_bytes()
    assert table_rows(full / "run.sqlite") == table_rows(part / "run.sqlite")
    r = khepera("evolve", "--out", part, "--resume", "--quiet")
    assert "finished, 6 of 6 generations" in r.stderr


def test_sigkill_mid_generation_resumes_to_the_same_result(tmp_path):
    ref, killed = tmp_path / "ref", tmp_path / "killed"
    args = ["evolve", "smoke", "--generations", 5, "--workers", 2, "--quiet"]
    khepera(*args, "--out", ref)
    proc = subprocess.Popen([sys.executable, "-m", "evolve.cli", *map(str, args), "--out",
                             str(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 120
    history = killed / "history.csv"
    while time.time() < deadline and not (history.exists()
                                          and len(history.read_text().splitlines()) >= 3):
        time.sleep(0.05)
    time.sleep(0.15)  # into the next generation's evaluation
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    rows = len(history.read_text().splitlines()) - 1
    assert 2 <= rows < 5, "killed mid-run"
    khepera(*args, "--out", killed, "--resume")
    assert (ref / "history.csv").read_bytes() == (killed / "history.csv").read_bytes()
    assert table_rows(ref / "run.sqlite") == table_rows(killed / "run.sqlite"), \
        "the database of the killed and resumed run is the uninterrupted one's, row for row"


def test_eight_goal_freezes_the_lower_level(tmp_path):
    lower, c = tmp_path / "lower", tmp_path / "C"
    khepera("evolve", "smoke", "--generations", 1, "--workers", 1, "--quiet", "--out", lower)
    r = khepera("evolve", "eight-goal", "--generations", 1, "--population", 8, "--out", c,
                check=False)
    assert r.returncode == 2 and "--lower" in r.stderr and not c.exists()
    short = tmp_path / "short.toml"  # eight-goal on short trials: what is tested is the freezing
    short.write_text("[experiment]\nkind = 'eight-goal'\n[fitness]\nsteps = 150\n"
                     "[post_eval]\ntrials = 2\n")
    khepera("evolve", short, "--lower", lower, "--generations", 2, "--population", 8,
            "--out", c, "--quiet", "--workers", 2)
    a, b = load_controller(lower / "best.json"), load_controller(c / "best.json")
    sl = a.architecture.levels
    lo, ctl = sl["lower"], sl["control"]
    assert (a.parameters["W"][lo, lo] == b.parameters["W"][lo, lo]).all()
    assert (a.parameters["V"][lo] == b.parameters["V"][lo]).all()
    assert (a.parameters["W"][lo, ctl] == b.parameters["W"][lo, ctl]).all()
    assert (a.parameters["W"][ctl, lo] == b.parameters["W"][ctl, lo]).all()
    assert (a.parameters["tau"][lo] == b.parameters["tau"][lo]).all()
    assert (a.parameters["theta"][lo] == b.parameters["theta"][lo]).all()
    post = json.loads((c / "post_eval.json").read_text())
    assert len(post["sets"]) == 12 and "stable_goals" in post


@pytest.mark.parametrize("content,match", [
    ("[experiment]\nkind = 'tmaze'\n[ga]\nbogus = 1\n", "ga.bogus"),
    ("[experiment]\nkind = 'tmaze'\n[ga]\npopulation = 'x'\n", "ga.population"),
    ("[experiment]\nkind = 'tmaze'\n[sim]\nmotor_noise_prob = 2.0\n", "sim.motor_noise_prob"),
    # the maze's geometry fails its check: refused before config.toml is written (issue 19)
    ("[experiment]\nkind = 'tmaze'\n[maze]\nname = 'tmaze'\nlengths = [0.5, 0.01]\n",
     "[maze] lengths[1]"),
    ("[experiment]\nkind = 'eight-goal'\n[maze]\nname = 'eight-goal'\n"
     "lengths = [0.5, 0.75, 0.5, 1.5]\n", "overlap"),
])
def test_bad_input_fails_at_once_writing_nothing(tmp_path, content, match):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(content)
    out = tmp_path / "out"
    r = khepera("evolve", cfg, "--out", out, check=False)
    assert r.returncode == 2 and match in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_unwritable_out_and_bad_options(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = khepera("evolve", "smoke", "--out", blocker / "run", check=False)
    assert r.returncode == 2 and "cannot write" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = khepera("evolve", "smoke", "--workers", 0, "--out", tmp_path / "w", check=False)
    assert r.returncode == 2 and "--workers" in r.stderr and not (tmp_path / "w").exists()
    r = khepera("evolve", "nine-goal", "--out", tmp_path / "n", check=False)
    assert r.returncode == 2 and "nine-goal" in r.stderr


def test_resume_refuses_other_settings_but_not_other_batches(tmp_path):
    out = tmp_path / "run"
    khepera("evolve", "smoke", "--generations", 1, "--workers", 1, "--quiet", "--out", out)
    r = khepera("evolve", "smoke", "--generations", 2, "--seed", 5, "--workers", 1, "--quiet",
                "--out", out, "--resume", check=False)
    assert r.returncode == 2 and "ga.seed" in r.stderr
    # a run written with another batch size (an older default) resumes under the current one
    text = (out / "config.toml").read_text().replace("batch_size = 8", "batch_size = 5")
    (out / "config.toml").write_text(text)
    khepera("evolve", "smoke", "--generations", 2, "--workers", 1, "--quiet", "--out", out,
            "--resume")
    assert len((out / "history.csv").read_text().splitlines()) == 3


def test_quiet_hides_the_bar_only_and_silent_hides_all_but_errors(tmp_path):
    args = ["evolve", "smoke", "--generations", 1, "--workers", 1]
    r = khepera(*args, "--out", tmp_path / "a")
    assert "gen/s" in r.stderr or "1/1" in r.stderr, "the progress bar"
    r = khepera(*args, "--out", tmp_path / "b", "--quiet")
    assert "1 generations, best" in r.stdout and "post-evaluation written" in r.stdout
    assert "1/1" not in r.stderr and "it/s" not in r.stderr and "gen/s" not in r.stderr
    for flags in (["--quiet", "--quiet"], ["--silent"]):
        r = khepera(*args, "--out", tmp_path / flags[-1].strip("-"), *flags)
        assert r.stdout == "" and r.stderr == "", flags
    r = khepera(*args, "--out", tmp_path / "b", "--silent", check=False)  # errors still show
    assert r.returncode == 2 and "--resume" in r.stderr
