"""The boundary dimension of the gamma_task(0) sequence map (issue 17): the estimator on maps
of known dimension, and `khepera analyze boundary-dimension` on a run made by `khepera evolve`."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from evolve import boundary as b
from evolve.analysis import sequence_grid, task_phase
from evolve.pool import SerialPool
from evolve.run import load_run
from cli_helper import TINY_EIGHT_GOAL, khepera

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "tmaze"


def _grid(n, lo=-1.0, hi=1.0):
    return np.linspace(lo, hi, n)


# ---------------------------------------------------------------------- the estimator alone
@pytest.mark.parametrize("degrees", [0, 17, 45, 70])
def test_a_straight_boundary_has_dimension_one(degrees):
    v = _grid(512)
    t = math.radians(degrees)
    labels = np.where(v[:, None] * math.cos(t) + v[None, :] * math.sin(t) > 0.013, "L", "R")
    d = b.box_dimension(labels)
    assert d["box_sizes"] == [1, 2, 4, 8, 16, 32, 64]
    assert d["dimension"] == pytest.approx(1.0, abs=0.02)
    assert d["ci95"][0] <= d["dimension"] <= d["ci95"][1]


def test_a_circle_has_dimension_one():
    v = _grid(512)
    d = b.box_dimension(np.where(v[:, None] ** 2 + v[None, :] ** 2 < 0.5, "LL", "RR"))
    assert d["dimension"] == pytest.approx(1.0, abs=0.02)


def test_the_koch_snowflake_has_its_dimension():
    v = _grid(1024, -0.75, 0.75)  # level 7: its edges are a third of a cell
    d = b.box_dimension(b.polygon_labels(b.koch_snowflake(7), v, v))
    assert d["box_sizes"] == [1, 2, 4, 8, 16, 32, 64, 128]
    assert d["dimension"] == pytest.approx(b.KOCH_DIMENSION, abs=0.1)  # measured 1.257
    assert d["dimension"] == pytest.approx(b.KOCH_DIMENSION, abs=0.02)


def test_the_quadratic_koch_island_has_its_dimension():
    v = _grid(512, -0.75, 0.75)
    d = b.box_dimension(b.polygon_labels(b.minkowski_island(4), v, v))
    assert d["dimension"] == pytest.approx(b.MINKOWSKI_DIMENSION, abs=0.1)  # measured 1.520


def test_shuffled_labels_have_dimension_two():
    rng = np.random.default_rng(1)
    d = b.box_dimension(rng.choice(["LLL", "LLR", "RLR", "RRR", "C"], size=(256, 256)))
    assert d["dimension"] == pytest.approx(2.0, abs=0.05)


def test_across_grids_and_the_baselines_on_a_koch_map():
    """measure(): the same range at four resolutions; the run's value, the smooth baseline
    and the shuffled one, each with its interval."""
    span = (-0.75, 0.75)
    poly = b.koch_snowflake(6)
    grids = [65, 129, 257, 513]
    r = b.measure([b.polygon_labels(poly, _grid(n, *span), _grid(n, *span)) for n in grids],
                  span)
    assert r["grids"] == grids and len(r["maps"]) == 4
    assert r["dimension"]["dimension"] == pytest.approx(b.KOCH_DIMENSION, abs=0.1)
    assert r["dimension_grids"]["dimension"] == pytest.approx(b.KOCH_DIMENSION, abs=0.1)
    smooth, shuffled = r["baselines"]["smooth"], r["baselines"]["shuffled"]
    for key in ("dimension", "dimension_grids"):
        assert smooth[key]["dimension"] == pytest.approx(1.0, abs=0.05)
        assert shuffled[key]["dimension"] == pytest.approx(2.0, abs=0.05)
        lo, hi = r[key]["ci95"]
        assert lo < r[key]["dimension"] < hi
    assert r["dimension"]["eps"][0] == pytest.approx(1.5 / 512)  # box side in map units
    assert "t(0.975" in r["dimension"]["method"]


def test_box_counts_and_sizes():
    lab = np.array([["a", "a", "b", "b"]] * 4)
    assert b.boundary_mask(lab).sum() == 4  # one side of each differing pair
    assert b.box_counts(lab, [1]) == [pytest.approx(4 * 16 / 15)]
    assert b.box_sizes(161) == [1, 2, 4, 8, 16]
    assert b.box_sizes(21) == [1, 2, 4] and b.box_sizes(9) == [1, 2]
    one = b.box_dimension(np.full((9, 9), "-"))
    assert one["dimension"] is None and one["boundary_cells"] == 0
    two = b.fit_dimension([1.0, 0.5], [10, 20])
    assert two["dimension"] == pytest.approx(1.0) and two["ci95"] is None


def test_the_zoom_goes_where_most_labels_meet():
    v = _grid(41, -10, 10)
    g0, g1 = np.meshgrid(v, v, indexing="ij")
    lab = np.where(g0 > 2, "L", np.where(g1 > -3, "RL", "RR"))
    w = b.zoom_window(lab, v, v, 4)
    assert w["on_boundary"] and w["range0"][1] - w["range0"][0] == pytest.approx(5.0)
    assert w["point"][0] == pytest.approx(2.0, abs=0.6) and \
        w["point"][1] == pytest.approx(-3.0, abs=0.6)
    edge = b.zoom_window(lab, v, v, 2)  # a window kept inside the map
    assert -10 <= edge["range1"][0] < edge["range1"][1] <= 10


# ---------------------------------------------------------------------- on a run
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("boundary")
    cfg = root / "tiny.toml"
    cfg.write_text(TINY_EIGHT_GOAL)
    khepera("evolve", cfg, "--lower", EXAMPLE, "--generations", 1, "--population", 4,
            "--workers", 1, "--quiet", "--out", root / "e")
    return root / "e"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # task_phase's order of an all-"-" map
def test_the_sweep_is_the_task_phase_sweep(run):
    controller, cfg, _ = load_run(run)
    values = np.linspace(-10, 10, 3)
    with SerialPool() as pool:
        ours, reached = sequence_grid(pool, cfg, controller, None, values, values)
        theirs = task_phase(pool, cfg, controller, None, grid=3, shuffles=1)
        more, _ = sequence_grid(pool, cfg, controller, None, values, values[:2], trials=2)
    assert ours[..., 0].tolist() == theirs["labels"]
    assert reached[..., 0].tolist() == theirs["goal_reached"]
    assert more.shape == (3, 2, 2)  # [gamma_task0(0), gamma_task1(0), trial]


def test_boundary_dimension_on_a_tiny_run(run, tmp_path):
    r = khepera("analyze", "boundary-dimension", run, "--grids", "5,9", "--zoom", 1,
                "--workers", 1, "--quiet")
    assert "boundary dimension" in r.stdout and "smooth baseline" in r.stdout
    js, png = run / "boundary_dimension.json", run / "boundary_dimension.png"
    assert png.stat().st_size > 10_000
    result = json.loads(js.read_text())
    assert result["grids"] == [5, 9] and result["span"] == [-10.0, 10.0]
    assert [np.array(m["labels"]).shape for m in result["maps"]] == [(5, 5), (9, 9)]
    assert result["maps"][0]["values"] == [-10.0, -5.0, 0.0, 5.0, 10.0]
    (zoom,) = result["zooms"]
    assert np.array(zoom["labels"]).shape == (9, 9) and zoom["magnification"] == 4
    assert zoom["range0"][1] - zoom["range0"][0] == pytest.approx(5.0)
    for fit in (result["dimension"], result["dimension_grids"], zoom["dimension"],
                result["baselines"]["smooth"]["dimension"],
                result["baselines"]["shuffled"]["dimension_grids"]):
        assert {"dimension", "ci95", "eps", "counts", "method"} <= set(fit)
    assert result["maze"]["depth"] == 3 and result["noise"] is True
    # files are not overwritten without --force; bad grids and runs of the wrong kind: exit 2
    again = khepera("analyze", "boundary-dimension", run, "--grids", "5,9", check=False)
    assert again.returncode == 2 and "--force" in again.stderr
    bad = khepera("analyze", "boundary-dimension", run, "--grids", "9,5", "--json",
                  tmp_path / "x.json", "--out", tmp_path / "x.png", check=False)
    assert bad.returncode == 2 and "--grids" in bad.stderr
    tmaze = khepera("analyze", "boundary-dimension", EXAMPLE, "--grids", "5,9", "--json",
                    tmp_path / "t.json", "--out", tmp_path / "t.png", check=False)
    assert tmaze.returncode == 2 and "eight-goal" in tmaze.stderr
    assert not (tmp_path / "t.json").exists()
