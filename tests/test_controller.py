"""BatchController behaviour and the controller JSON file."""

import json
import math

import numpy as np
import pytest

from khepera_mj.controller import (Architecture, BatchController, Controller, ControllerFileError,
                                   load_controller, save_controller)
from khepera_mj.genome import GenomeLayout

from cli_helper import EIGHT_GOAL_SETS, FROZEN_BLOCKS, TMAZE_SETS  # noqa: E402

EXP1_ARCH = Architecture.from_preset("hierarchical", n_task=0, n_higher_hidden=0)
ARCH = Architecture.from_preset("hierarchical")


def exp1_controller(seed=0):
    layout = GenomeLayout(EXP1_ARCH, TMAZE_SETS)
    bits = np.random.default_rng(seed).integers(0, 2, layout.n_bits, dtype=np.uint8)
    return layout.controller(bits, {"experiment": 1, "run": "t", "generation": 189, "fitness": 1.5, "seed": seed},
                             experiment="tmaze")


def exp2_controller(seed=1):
    layout = GenomeLayout(ARCH, EIGHT_GOAL_SETS, frozen=exp1_controller(seed), frozen_blocks=FROZEN_BLOCKS)
    bits = np.random.default_rng(seed).integers(0, 2, layout.n_bits, dtype=np.uint8)
    return layout.controller(bits, {"run": "t2"})


def run(controller, ir, **kw):
    bc = BatchController(controller.architecture, [controller.parameters] * ir.shape[1], **kw)
    acts, cmds = [], []
    for x in ir:
        cmds.append(bc.step(x))
        acts.append(bc.activity.copy())
    return np.array(acts), np.array(cmds)


@pytest.mark.parametrize("make, kw", [(exp1_controller, {"select": {"control_bias_sets": [0, 1, 0, 1]}}),
                                      (exp2_controller, {"select": {"gamma_task0_sets": [0, 3, 7, 11]}})])
def test_json_round_trip_is_bit_identical(tmp_path, make, kw):
    c = make()
    save_controller(tmp_path / "best.json", c)
    back = load_controller(tmp_path / "best.json")
    assert back.architecture == c.architecture and back.experiment == c.experiment
    assert back.provenance == c.provenance and back.frozen == c.frozen
    assert all(np.array_equal(back.parameters[k], c.parameters[k]) for k in c.parameters)
    ir = np.random.default_rng(2).uniform(0, 1, (500, 4, 8))
    a1, c1 = run(c, ir, **kw)
    a2, c2 = run(back, ir, **kw)
    assert np.array_equal(a1, a2) and np.array_equal(c1, c2)
    assert [p.name for p in tmp_path.iterdir()] == ["best.json"]      # no temp file left


def test_motor_commands():
    c = exp1_controller()
    ir = np.random.default_rng(3).uniform(0, 1, (200, 6, 8))
    acts, cmds = run(c, ir, select={"control_bias_sets": [0, 1, 0, 1, 0, 1]})
    assert cmds.dtype == np.int64 and cmds.shape == (200, 6, 2)
    assert np.array_equal(cmds, np.rint((2 * acts[:, :, :2] - 1) * 10).astype(np.int64))
    assert cmds.min() >= -10 and cmds.max() <= 10
    five = Controller(Architecture.from_preset("hierarchical", n_task=0, n_higher_hidden=0, v_max=5), "tmaze", c.parameters)
    acts5, cmds5 = run(five, ir, select={"control_bias_sets": 0})
    assert np.array_equal(cmds5, np.rint((2 * acts5[:, :, :2] - 1) * 5).astype(np.int64))


def test_motor_rounding_is_half_to_even():
    c = exp1_controller()
    arch = Architecture.from_preset("hierarchical", n_task=0, n_higher_hidden=0, v_max=4)
    # (2 A - 1) * 4 for A = 9/16, 11/16, 7/16, 1, 0 is exactly 0.5, 1.5, -0.5, 4, -4
    motor = np.array([[9 / 16, 11 / 16], [7 / 16, 1.0], [0.0, 0.5]])
    bc = BatchController(arch, [c.parameters] * 3, select={"control_bias_sets": 0}, clamp={"motor": motor})
    assert bc.step(np.zeros((3, 8))).tolist() == [[0, 2], [0, 4], [-4, 0]]


def test_bias_sets_and_task_sets_select_per_robot():
    c = exp1_controller()
    bc = BatchController(EXP1_ARCH, [c.parameters] * 2, select={"control_bias_sets": [0, 1]})
    ctrl = EXP1_ARCH.groups["control"]
    assert np.array_equal(bc.network.theta[:, ctrl], c.parameters["control_bias_sets"])
    with pytest.raises(ValueError, match="control_bias_sets"):
        BatchController(EXP1_ARCH, [c.parameters])
    c2 = exp2_controller()
    bc = BatchController(ARCH, [c2.parameters] * 3, select={"gamma_task0_sets": [2, 5, 9]})
    assert np.array_equal(bc.gamma[:, ARCH.groups["task"]], c2.parameters["gamma_task0_sets"][[2, 5, 9]])
    others = np.ones(ARCH.n, bool)
    others[ARCH.groups["task"]] = False
    assert np.all(bc.gamma[:, others] == 0)
    bc.step(np.zeros((3, 8)))
    bc.reset()
    assert np.array_equal(bc.gamma[:, ARCH.groups["task"]], c2.parameters["gamma_task0_sets"][[2, 5, 9]])
    grid = np.array([[-10.0, 10.0], [0.5, -3.0]])                     # Figure 5: gamma_task(0) directly
    bc = BatchController(ARCH, [c2.parameters] * 2, initial={"task": grid})
    assert np.array_equal(bc.gamma[:, ARCH.groups["task"]], grid)


def test_a_widened_controller_runs_as_before_until_its_added_neurons_are_set():
    c = exp2_controller()
    wide = Architecture.from_preset("hierarchical", add_groups=[("extra", 2, "extra")],
                                    connections=list(ARCH.connections) + [("control", "extra")])
    w = c.widened(wide)
    assert w.architecture == wide and w.provenance == c.provenance
    assert w.parameters["W"].shape == (14, 14) and not w.parameters["W"][12:].any()
    assert not w.parameters["W"][:, 12:].any() and (w.parameters["tau"][12:] == 1).all()
    ir = np.random.default_rng(4).random((30, 2, 8))
    select = {"select": {"gamma_task0_sets": [1, 6]}}
    ours, theirs = run(w, ir, **select), run(c, ir, **select)
    np.testing.assert_allclose(ours[0][..., :12], theirs[0], rtol=0, atol=1e-12)  # sums of 14
    np.testing.assert_array_equal(ours[1], theirs[1])
    w.parameters["W"][6, 12] = 5.0  # an added neuron's weight to control neuron 0, set
    assert (run(w, ir, **select)[0][1:, :, 6] > theirs[0][1:, :, 6]).all()
    with pytest.raises(ValueError, match="cannot widen"):
        w.widened(ARCH)


def test_clamped_control_neurons_on_a_loaded_controller(tmp_path):
    save_controller(tmp_path / "c.json", exp2_controller())
    c = load_controller(tmp_path / "c.json")
    grid = np.array([[0.0, 0.0], [0.35, 0.05], [1.0, 1.0]])            # Figure 3 style
    bc = BatchController(c.architecture, [c.parameters] * 3, select={"gamma_task0_sets": 0}, clamp={"control": grid})
    for _ in range(50):
        bc.step(np.random.default_rng(0).uniform(0, 1, (3, 8)))
        assert np.array_equal(bc.activity[:, ARCH.groups["control"]], grid)


def write_doc(tmp_path, edit, name="best.json"):
    path = tmp_path / name
    save_controller(path, exp1_controller())
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc, indent=2))                      # json writes NaN/Infinity bare
    return path


def refused(path, *words):
    with pytest.raises(ControllerFileError) as e:
        load_controller(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(path))
    for w in words:
        assert w in msg, msg
    return msg


def test_missing_parameter_refused(tmp_path):
    refused(write_doc(tmp_path, lambda d: d["parameters"].pop("V")), "missing parameter 'V'")


def test_misshaped_parameter_refused(tmp_path):
    def edit(d):
        d["parameters"]["W"] = [[0.0] * 5] * 6
    msg = refused(write_doc(tmp_path, edit), "parameter 'W'")
    assert msg.endswith("parameter 'W' has shape (6, 5), expected (8, 8)")
    refused(write_doc(tmp_path, lambda d: d["parameters"].update(tau=[[1.0, 2.0], [3.0]])), "'tau'")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_refused(tmp_path, bad):
    def edit(d):
        d["parameters"]["theta"][3] = bad
    refused(write_doc(tmp_path, edit), "parameter 'theta'", "non-finite", "[3]")
    c = exp1_controller()
    c.parameters["W"][0, 0] = bad
    with pytest.raises(ControllerFileError, match="non-finite"):
        save_controller(tmp_path / "x.json", c)


def test_other_bad_files_refused(tmp_path):
    refused(tmp_path / "nope.json", "no such file")
    (tmp_path / "junk.json").write_text("{not json")
    refused(tmp_path / "junk.json", "not valid JSON")
    refused(write_doc(tmp_path, lambda d: d.pop("architecture")), "missing key 'architecture'")
    refused(write_doc(tmp_path, lambda d: d["architecture"].update(connectivity="mesh")),
            "architecture", "'mesh'", "hierarchical, flat")
    refused(write_doc(tmp_path, lambda d: d["architecture"].update(n_neurons=3)), "unknown key 'n_neurons'")
    refused(write_doc(tmp_path, lambda d: d.update(format="other")), "'format'")
    refused(write_doc(tmp_path, lambda d: d.update(experiment=3)), "'experiment'")
    refused(write_doc(tmp_path, lambda d: d["parameters"].update(gamma_top0_sets=[[0.0]])),
            "'gamma_top0_sets'", "group 'top'")
    refused(write_doc(tmp_path, lambda d: d["parameters"]["tau"].__setitem__(0, 0.5)), "'tau'", ">= 1")
    refused(write_doc(tmp_path, lambda d: d["parameters"].update(control_bias_sets=[[0.0]])),
            "'control_bias_sets'", "(k >= 1, 2)")

    def masked(d):                                                 # no IR path into control neurons
        d["parameters"]["V"][6][0] = 0.1
    refused(write_doc(tmp_path, masked), "parameter 'V'", "[6, 0]", "no connection")


def test_file_is_readable_json(tmp_path):
    save_controller(tmp_path / "c.json", exp2_controller())
    text = (tmp_path / "c.json").read_text()
    doc = json.loads(text)
    assert doc["format"] == "khepera-mj-controller" and doc["version"] == 2 and doc["control_dt"] == 0.032
    assert doc["frozen"]["blocks"][0] == "W_lower_from_lower"
    assert '\n  "parameters": {\n    "tau": [' in text                # indent 2, one matrix row per line
    assert len(text.splitlines()) < 120                          # ~430 with one number per line
