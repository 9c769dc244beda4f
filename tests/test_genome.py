"""Genome layout, decoding, encoding and the experiment-2 freeze."""

import math

import numpy as np
import pytest

from khepera_mj.controller import Architecture, Controller, load_controller, save_controller
from khepera_mj.genome import DEFAULT_RANGES, GenomeLayout, ParamRange

from cli_helper import EIGHT_GOAL_SETS, FROZEN_BLOCKS, TMAZE_SETS  # noqa: E402

EXP1_ARCH = Architecture.from_preset("hierarchical", n_task=0, n_higher_hidden=0)
ARCH = Architecture.from_preset("hierarchical")


def layouts():
    return {"tmaze": GenomeLayout(EXP1_ARCH, TMAZE_SETS),
            "eight-goal": GenomeLayout(ARCH, EIGHT_GOAL_SETS),
            "flat": GenomeLayout(Architecture.from_preset("flat"), EIGHT_GOAL_SETS)}


def random_in_range(rng, r, shape):
    if r.scale == "log":
        return np.exp(rng.uniform(math.log(r.lo), math.log(r.hi), shape))
    return rng.uniform(r.lo, r.hi, shape)


def random_exp1_controller(rng):
    """An experiment-1 controller whose values are off the 8-bit grid."""
    a = EXP1_ARCH
    n = a.n
    p = {"tau": np.exp(rng.uniform(0, math.log(100), n)), "theta": rng.uniform(-5, 5, n),
         "W": np.where(a.w_mask(), rng.uniform(-5, 5, (n, n)), 0.0),
         "V": np.where(a.v_mask(), rng.uniform(-5, 5, (n, 8)), 0.0),
         "control_bias_sets": rng.uniform(-5, 5, (2, 2))}
    p["theta"][a.groups["control"]] = 0.0
    return Controller(a, "tmaze", p, provenance={"run": "exp1-test", "generation": 189})


@pytest.mark.parametrize("name", ["tmaze", "eight-goal", "flat"])
def test_encode_decode_within_half_a_step(name):
    layout = layouts()[name]
    rng = np.random.default_rng(0)
    params = layout.decode(np.zeros(layout.n_bits, np.uint8))
    for blk in layout.blocks:                    # random values inside every block's range
        params[blk.target][blk.index] = random_in_range(rng, layout.ranges[blk.kind], blk.shape)
    back = layout.decode(layout.encode(params))
    top = 2 ** layout.bits_per_param - 1
    for blk in layout.blocks:
        r = layout.ranges[blk.kind]
        x, y = params[blk.target][blk.index], back[blk.target][blk.index]
        if r.scale == "log":
            err, half = np.abs(np.log(y) - np.log(x)), (math.log(r.hi) - math.log(r.lo)) / top / 2
        else:
            err, half = np.abs(y - x), (r.hi - r.lo) / top / 2
        assert err.max() <= half * (1 + 1e-9), blk.name


@pytest.mark.parametrize("name", ["tmaze", "eight-goal", "flat"])
def test_bits_decode_encode_is_identity(name):
    layout = layouts()[name]
    bits = np.random.default_rng(1).integers(0, 2, layout.n_bits, dtype=np.uint8)
    assert np.array_equal(layout.encode(layout.decode(bits)), bits)


@pytest.mark.parametrize("name", ["tmaze", "eight-goal", "flat"])
def test_all_zeros_and_all_ones_hit_range_ends(name):
    layout = layouts()[name]
    lo = layout.decode(np.zeros(layout.n_bits, np.uint8))
    hi = layout.decode(np.ones(layout.n_bits, np.uint8))
    for blk in layout.blocks:
        r = layout.ranges[blk.kind]
        assert np.all(lo[blk.target][blk.index] == r.lo), blk.name
        assert np.all(hi[blk.target][blk.index] == r.hi), blk.name


def test_plain_binary_msb_first():
    layout = GenomeLayout(EXP1_ARCH, TMAZE_SETS)
    assert layout.blocks[0].name == "W_lower_from_lower" and layout.blocks[0].offset == 0
    bits = np.zeros(layout.n_bits, np.uint8)
    bits[0] = 1                                   # first parameter = 0b10000000 = 128
    bits[8 + 7] = 1                               # second parameter = 0b00000001 = 1
    W = layout.decode(bits)["W"]
    assert W[0, 0] == pytest.approx(-5 + 10 * 128 / 255, abs=1e-14)
    assert W[0, 1] == pytest.approx(-5 + 10 * 1 / 255, abs=1e-14)


def test_tau_levels_are_log_spaced():
    levels = DEFAULT_RANGES["tau"].levels(8)
    assert levels[0] == 1.0 and levels[-1] == 100.0
    np.testing.assert_allclose(np.diff(np.log(levels)), math.log(100) / 255, rtol=1e-9)


def test_genome_sizes_from_connectivity_counts():
    L, C, T, Hh, n_in, b = 6, 2, 2, 2, 8, 8
    H, n = T + Hh, 6 + 2 + 4
    # experiment 1: lower and control only; control biases are 2 sets.
    exp1 = L * L + L * C + C * L + C * C + L * n_in + L + (L + C) + 2 * C
    # experiment 2 from scratch, hierarchical vs flat, 12 gamma_task(0) sets of 2.
    hier = L * L + 2 * L * C + C * C + 2 * C * H + H * H + L * n_in + n + n + 12 * T
    flat = n * n + n * n_in + n + n + 12 * T
    # experiment 2 with lower level and Wc frozen: higher level, control's own, sets.
    frozen = C * C + 2 * C * H + H * H + (C + H) + (C + H) + 12 * T
    assert (exp1, hier, flat, frozen) == (130, 192, 288, 72)
    assert GenomeLayout(EXP1_ARCH, TMAZE_SETS).n_bits == exp1 * b
    assert GenomeLayout(ARCH, EIGHT_GOAL_SETS).n_bits == hier * b
    assert GenomeLayout(Architecture.from_preset("flat"), EIGHT_GOAL_SETS).n_bits == flat * b
    fl = GenomeLayout(ARCH, EIGHT_GOAL_SETS, frozen=random_exp1_controller(np.random.default_rng(2)),
                      frozen_blocks=FROZEN_BLOCKS)
    assert fl.n_bits == frozen * b
    assert GenomeLayout(EXP1_ARCH, TMAZE_SETS, bits_per_param=5).n_bits == exp1 * 5
    # the connectivity masks agree with the counts
    assert ARCH.w_mask().sum() + ARCH.v_mask().sum() == hier - n - n - 12 * T


def test_population_decode_equals_single_decode():
    layout = GenomeLayout(ARCH, EIGHT_GOAL_SETS)
    bits = np.random.default_rng(3).integers(0, 2, (80, layout.n_bits), dtype=np.uint8)
    pop = layout.decode_population(bits)
    for i in (0, 41, 79):
        one = layout.decode(bits[i])
        assert all(np.array_equal(pop[k][i], one[k]) for k in one)


def test_configurable_ranges():
    layout = GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"weight": (-2, 2), "tau": {"lo": 1, "hi": 50, "scale": "log"},
                                                       "gamma_task0": ParamRange(-3, 3)})
    hi = layout.decode(np.ones(layout.n_bits, np.uint8))
    assert hi["W"].max() == 2 and hi["tau"].max() == 50 and hi["gamma_task0_sets"].max() == 3
    assert hi["theta"].max() == 5
    with pytest.raises(ValueError, match="unknown key 'weights'"):
        GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"weights": (-1, 1)})
    with pytest.raises(ValueError, match="tau"):
        GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"tau": (0.5, 10, "log")})


def test_a_block_s_own_range_replaces_its_kind_s():
    layout = GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"tau_higher": (20, 80, "log"),
                                                       "W_control_from_higher": (-1, 1)})
    lv = ARCH.levels
    for bits, (tau_hi, w_hi) in ((np.zeros(layout.n_bits, np.uint8), (20, -1)),
                                 (np.ones(layout.n_bits, np.uint8), (80, 1))):
        p = layout.decode(bits)
        assert np.all(p["tau"][lv["higher"]] == tau_hi)
        assert np.all(p["W"][lv["control"], lv["higher"]] == w_hi)
        assert np.all(np.abs(p["tau"][lv["control"]]) == (1 if tau_hi == 20 else 100))
        assert np.all(np.abs(p["W"][lv["higher"], lv["control"]]) == 5)
    assert layout.encode(layout.decode(np.ones(layout.n_bits, np.uint8))).all()
    with pytest.raises(ValueError, match="unknown key 'tau_top'.*genome block.*tau_higher"):
        GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"tau_top": (20, 80, "log")})
    with pytest.raises(ValueError, match="'tau_higher' starts at 0.5"):
        GenomeLayout(ARCH, EIGHT_GOAL_SETS, ranges={"tau_higher": (0.5, 10, "log")})


def test_bad_genomes_refused():
    layout = GenomeLayout(EXP1_ARCH, TMAZE_SETS)
    with pytest.raises(ValueError, match=r"expected \(1040,\)"):
        layout.decode(np.zeros(1000, np.uint8))
    with pytest.raises(ValueError, match="0 or 1"):
        layout.decode(np.full(1040, 2, np.uint8))


def test_experiment2_freezes_the_lower_level(tmp_path):
    rng = np.random.default_rng(4)
    save_controller(tmp_path / "exp1.json", random_exp1_controller(rng))
    exp1 = load_controller(tmp_path / "exp1.json")
    layout = GenomeLayout(ARCH, EIGHT_GOAL_SETS, frozen=exp1, frozen_blocks=FROZEN_BLOCKS)
    names = {b.name for b in layout.blocks}
    assert names.isdisjoint(FROZEN_BLOCKS)
    assert {"W_higher_from_higher", "W_control_from_higher", "W_higher_from_control", "theta_control",
            "tau_control", "W_control_from_control", "gamma_task0_sets"} <= names
    bits = rng.integers(0, 2, (20, layout.n_bits), dtype=np.uint8)
    bits = np.concatenate([bits, np.zeros((1, layout.n_bits), np.uint8), np.ones((1, layout.n_bits), np.uint8)])
    pop = layout.decode_population(bits)
    lower, ctrl = slice(0, 6), slice(6, 8)
    p1 = exp1.parameters
    for i in range(len(bits)):
        assert np.array_equal(pop["W"][i][lower, lower], p1["W"][lower, lower])
        assert np.array_equal(pop["W"][i][lower, ctrl], p1["W"][lower, ctrl])
        assert np.array_equal(pop["W"][i][ctrl, lower], p1["W"][ctrl, lower])
        assert np.array_equal(pop["V"][i][lower], p1["V"][lower])
        assert np.array_equal(pop["theta"][i][lower], p1["theta"][lower])
        assert np.array_equal(pop["tau"][i][lower], p1["tau"][lower])
        assert np.all(pop["V"][i][6:] == 0) and np.all(pop["W"][i][8:, lower] == 0)
    # the free part does vary; the decoded controller records its provenance
    assert np.ptp(pop["W"][:, 8:, 8:], axis=0).min() > 0
    c2 = layout.controller(bits[0], {"run": "exp2-test"})
    assert c2.frozen["source_provenance"]["run"] == "exp1-test"
    # encode refuses parameters whose frozen part was changed
    p = layout.decode(bits[0])
    assert np.array_equal(layout.decode(layout.encode(p))["W"], p["W"])
    p["W"][0, 0] += 1.0
    with pytest.raises(ValueError, match="W_lower_from_lower"):
        layout.encode(p)
