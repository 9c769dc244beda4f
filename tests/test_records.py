"""A run's records and outputs, through the real command on real runs: run.sqlite (every
individual, parent and trial, consistent with the checkpoint and history.csv), any past
individual rendered, `khepera runs`, file modes under the umask, synced renames, videos
larger than the scene's own buffer, epochs named as the paper names them."""
import csv
import json
import os
import shutil
import sqlite3
import stat
from pathlib import Path

import av
import numpy as np
import pytest

from evolve.ga import GA
from khepera_mj import files
from cli_helper import khepera

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("records") / "run"
    khepera("evolve", "smoke", "--generations", 3, "--workers", 2, "--quiet", "--out", out)
    return out


def test_the_database_holds_every_individual_parent_and_trial(run):
    db = sqlite3.connect(run / "run.sqlite")
    q = lambda sql, *a: db.execute(sql, a).fetchall()  # noqa: E731
    (n_bits, config, kind, population, parents), = q(
        "SELECT n_bits, config, kind, population, parents FROM run")
    assert config == (run / "config.toml").read_text() and kind == "tmaze"
    assert q("SELECT name FROM epoch ORDER BY epoch") == [("left",), ("right",)]
    assert q("SELECT count(*) FROM individual") == [(3 * population,)]
    assert q("SELECT count(*) FROM trial") == [(3 * population * 2 * 3,)]  # 2 epochs x 3
    history = list(csv.DictReader(open(run / "history.csv")))
    ga = GA(population, parents, 0.02, 0)
    previous = None
    for g, row in enumerate(history):
        inds = q("SELECT individual, fitness, rank, parent, elite, genome FROM individual "
                 "WHERE generation = ? ORDER BY individual", g)
        fit = np.array([r[1] for r in inds])
        genomes = np.array([np.unpackbits(np.frombuffer(r[5], np.uint8), count=n_bits)
                            for r in inds])
        # the generation row, history.csv and the individuals agree
        (best, mean, q1, median, q3, best_i), = q(
            "SELECT best, mean, q1, median, q3, best_individual FROM generation "
            "WHERE generation = ?", g)
        assert [repr(v) for v in (best, mean, q1, median, q3)] == \
            [row[k] for k in ("best", "mean", "q1", "median", "q3")]
        assert (q1, median, q3) == tuple(np.percentile(fit, [25, 50, 75]))
        assert best == fit.max() and fit[best_i] == best and mean == fit.mean()
        assert [r[2] for r in inds] == list(np.argsort(np.argsort(-fit, kind="stable")))
        # tmaze fitness is the mean trial score: the trials are the individual's own
        scores = q("SELECT individual, avg(score) FROM trial WHERE generation = ? "
                   "GROUP BY individual ORDER BY individual", g)
        assert np.allclose([s for _, s in scores], fit, rtol=0, atol=1e-12)
        seeds = q("SELECT individual, epoch, trial, seed FROM trial WHERE generation = ?", g)
        assert all(json.loads(s) == [0, 0, g, i, e, t] for i, e, t, s in seeds)
        if previous is None:
            assert {(r[3], r[4]) for r in inds} == {(None, 0)}
        else:  # each offspring's parent is the (k mod parents)-th fittest of the last generation
            prev_fit, prev_genomes = previous
            expected = ga.ranking(prev_fit)[np.arange(population) % parents]
            assert [r[3] for r in inds] == list(expected)
            assert [r[4] for r in inds] == [1] + [0] * (population - 1)
            assert (genomes[0] == prev_genomes[expected[0]]).all(), "the elite is unmutated"
            assert (genomes[1:] != prev_genomes[expected[1:]]).mean() < 0.06
        previous = fit, genomes
    with np.load(run / "checkpoint.npz") as z:  # the checkpoint's last evaluated generation
        assert (z["evaluated_population"] == previous[1]).all()
        assert (z["evaluated_fitness"] == previous[0]).all()
    post = json.loads((run / "post_eval.json").read_text())
    (gen, ind, summary), = q("SELECT generation, individual, summary FROM post_eval")
    assert json.loads(summary) == post and gen == 2
    assert ind == json.loads((run / "best.json").read_text())["provenance"]["individual"]
    assert q("SELECT count(*) FROM post_trial") == [(2 * 3,)]


def test_history_csv_gains_the_quartiles(run):
    header = (run / "history.csv").read_text().splitlines()[0]
    assert header.startswith("generation,best,mean,q1,median,q3,")
    for row in csv.DictReader(open(run / "history.csv")):
        assert float(row["q1"]) <= float(row["median"]) <= float(row["q3"]) <= float(row["best"])


def test_render_any_past_individual(run, tmp_path):
    video = tmp_path / "v.mp4"
    r = khepera("render", run, "--generation", 0, "--video", video, "--steps", 10, "--quiet")
    assert video.exists() and "generation 0 individual" in r.stdout
    fit = sqlite3.connect(run / "run.sqlite").execute(
        "SELECT fitness FROM individual WHERE generation = 1 AND individual = 3").fetchone()[0]
    log = tmp_path / "g1i3.mcap"
    khepera("render", run, "--generation", 1, "--individual", 3, "--epoch", "right",
            "--steps", 10, "--log", log)
    info = khepera("replay", log, "--info").stdout
    assert "generation 1, individual 3" in info and f"fitness {fit!r}" in info
    r = khepera("render", run, "--generation", 3, "--log", tmp_path / "x.mcap", check=False)
    assert r.returncode == 2 and "generations 0-2" in r.stderr and len(r.stderr.splitlines()) == 1
    assert not (tmp_path / "x.mcap").exists()


def test_runs_lists_the_run_folders(tmp_path):
    root = tmp_path / "runs"
    khepera("evolve", "smoke", "--generations", 1, "--workers", 1, "--quiet", "--out",
            root / "done")
    r = khepera("evolve", "smoke", "--generations", 3, "--workers", 1, "--quiet", "--out",
                root / "more" / "cut", check=False, env={"KHEPERA_FAULT": "die-after-checkpoint@0"})
    assert r.returncode != 0
    (root / "not-a-run").mkdir()
    lines = khepera("runs", root).stdout.splitlines()
    assert lines[0].split() == ["RUN", "EXPERIMENT", "SEED", "GENERATIONS", "BEST",
                                "POST-EVALUATION", "STATE"]
    assert len(lines) == 3
    done, cut = (line.split() for line in lines[1:])
    assert done[:4] == ["done", "smoke", "0", "1/1"] and done[-1] == "finished"
    assert "turns left" in lines[1]
    assert cut[:4] == ["more/cut", "smoke", "0", "1/3"] and cut[-1] == "resumable"
    # killed after generation 1's rows were committed, before its checkpoint was renamed:
    # the checkpoint holds 1 generation, and so does the listing (the database has 2)
    r = khepera("evolve", "smoke", "--generations", 3, "--workers", 1, "--quiet", "--out",
                root / "torn", check=False, env={"KHEPERA_FAULT": "die-in-checkpoint@1"})
    assert r.returncode != 0
    torn = next(line for line in khepera("runs", root).stdout.splitlines()
                if line.startswith("torn"))
    assert torn.split()[3] == "1/3" and torn.split()[-1] == "resumable"
    assert "finished" in khepera("runs", root / "done").stdout  # a run folder itself
    assert "no run folders" in khepera("runs", root / "not-a-run").stdout
    # a run's small records as git keeps them (results/), without run.sqlite: listed the same
    kept = tmp_path / "kept" / "done"
    shutil.copytree(root / "done", kept, ignore=shutil.ignore_patterns("run.sqlite", "episodes"))
    assert khepera("runs", kept.parent).stdout.split()[7:] == done


def test_every_output_respects_the_umask(tmp_path):
    out = tmp_path / "run"
    khepera("evolve", "smoke", "--generations", 1, "--workers", 1, "--quiet", "--out", out,
            umask=0o002)
    khepera("render", out, "--steps", 5, "--video", tmp_path / "v.mp4", "--log",
            tmp_path / "l.mcap", "--quiet", umask=0o002)
    paths = [p for p in tmp_path.rglob("*")]
    assert {p.name for p in paths} >= {"run.sqlite", "checkpoint.npz", "v.mp4", "l.mcap",
                                       "best.json", "history.csv", "fitness.png", "episodes"}
    modes = {str(p.relative_to(tmp_path)): oct(stat.S_IMODE(p.stat().st_mode)) for p in paths}
    want = {k: oct(0o775 if (tmp_path / k).is_dir() else 0o664) for k in modes}
    assert modes == want


def test_atomic_writes_sync_the_folder_after_the_rename(tmp_path, monkeypatch):
    """A spy on the real os.replace and os.fsync: the folder is synced after the rename."""
    events = []
    real_replace, real_fsync = os.replace, os.fsync

    def replace(a, b):
        events.append(("replace", os.path.basename(b)))
        real_replace(a, b)

    def fsync(fd):
        events.append(("fsync", "folder" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file"))
        real_fsync(fd)

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "fsync", fsync)
    files.atomic_write_text(tmp_path / "a.txt", "x")
    assert events == [("fsync", "file"), ("replace", "a.txt"), ("fsync", "folder")]
    events.clear()
    from replay.video import write_video
    write_video(tmp_path / "v.mp4", [np.zeros((16, 16, 3), np.uint8)] * 2)
    assert events[-2:] == [("replace", "v.mp4"), ("fsync", "folder")]
    assert ("fsync", "file") in events[:-2]


def test_a_video_larger_than_the_scene_buffer(tmp_path):
    """The scene is built in code, so --size sets the off-screen buffer (1280x960 in the
    generated MJCF); no model XML to edit."""
    video = tmp_path / "big.mp4"
    khepera("render", EXAMPLES / "tmaze", "--steps", 3, "--video", video, "--size", "1600x1200",
            "--quiet")
    with av.open(str(video)) as c:
        s = c.streams.video[0]
        assert (s.codec_context.width, s.codec_context.height) == (1600, 1200)


def test_epochs_are_named_left_and_right(tmp_path):
    log = tmp_path / "right.mcap"
    r = khepera("render", EXAMPLES / "tmaze", "--epoch", "right", "--steps", 5, "--log", log)
    assert "epoch right" in r.stdout
    info = khepera("replay", log, "--info").stdout
    assert "  epoch right (control_bias_sets row 1)" in info.splitlines() and "{'" not in info
