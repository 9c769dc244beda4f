"""Fuzzing the loaders with hypothesis: configs, controller files, MCAP logs. Each may refuse
its input, with its own one-line error, but nothing else may escape."""
import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evolve.config import ConfigError, load_config
from evolve.cli.trials import info_lines
from evolve.evaluate import Evaluator
from khepera_mj.controller import ControllerFileError, dumps_controller, loads_controller
from replay.log import LogError, read_log

FUZZ = settings(max_examples=300, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TMP = Path(tempfile.mkdtemp(prefix="khepera-fuzz-"))

toml_value = st.recursive(
    st.one_of(st.integers(-10**6, 10**6), st.floats(allow_nan=True), st.booleans(),
              st.text(max_size=12)),
    lambda children: st.lists(children, max_size=3), max_leaves=6)
KEYS = ["kind", "name", "population", "parents", "mutation_rate", "steps", "drive", "seed",
        "headings_deg", "tau", "weight", "bits_per_param", "batch_size", "nonsense"]
SECTIONS = ["experiment", "ga", "sim", "fitness", "genome", "eval", "maze", "network", "zzz"]


def toml_literal(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else
                                     "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, list):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


@st.composite
def toml_docs(draw):
    lines = []
    for section in draw(st.lists(st.sampled_from(SECTIONS), max_size=4, unique=True)):
        lines.append(f"[{section}]")
        for key in draw(st.lists(st.sampled_from(KEYS), max_size=4, unique=True)):
            lines.append(f"{key} = {toml_literal(draw(toml_value))}")
    return "\n".join(lines) + "\n"


@FUZZ
@given(st.one_of(toml_docs(), st.text(max_size=200), st.binary(max_size=200)))
def test_config_loader_only_refuses(doc):
    path = TMP / "fuzz.toml"
    path.write_bytes(doc if isinstance(doc, bytes) else doc.encode("utf-8", "surrogatepass"))
    try:
        cfg = load_config(path)
    except ConfigError as e:
        assert "\n" not in str(e)
    else:
        assert cfg.experiment.kind in ("tmaze", "eight-goal")


def _valid_controller_doc():
    cfg = load_config("tmaze")
    layout = Evaluator(cfg).layout
    bits = np.random.default_rng(0).integers(0, 2, layout.n_bits, dtype=np.uint8)
    return json.loads(dumps_controller(layout.controller(bits, experiment="tmaze")))


VALID = _valid_controller_doc()
json_value = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(), st.floats(),
                                    st.text(max_size=8)),
                          lambda c: st.lists(c, max_size=4) | st.dictionaries(
                              st.text(max_size=6), c, max_size=3), max_leaves=10)


@st.composite
def mutated_controllers(draw):
    doc = json.loads(json.dumps(VALID))
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(["top", "parameters", "architecture", "row"]))
        if where == "top":
            key = draw(st.sampled_from(list(doc) + ["extra"]))
            if draw(st.booleans()):
                doc.pop(key, None)
            else:
                doc[key] = draw(json_value)
        elif where == "parameters" and isinstance(doc.get("parameters"), dict):
            key = draw(st.sampled_from(sorted(doc["parameters"]) + ["bogus"]))
            doc["parameters"][key] = draw(json_value)
        elif where == "architecture" and isinstance(doc.get("architecture"), dict):
            key = draw(st.sampled_from(sorted(doc["architecture"]) + ["bogus"]))
            doc["architecture"][key] = draw(json_value)
        elif isinstance(doc.get("parameters"), dict) and isinstance(
                doc["parameters"].get("W"), list) and doc["parameters"]["W"]:
            doc["parameters"]["W"][0] = draw(json_value)
    return json.dumps(doc)


@FUZZ
@given(st.one_of(mutated_controllers(), st.text(max_size=100)))
def test_controller_loader_only_refuses(text):
    try:
        loads_controller(text, "fuzz.json")
    except ControllerFileError as e:
        assert "\n" not in str(e)


@pytest.fixture(scope="module")
def log_bytes(tmp_path_factory):
    import subprocess
    import sys
    from khepera_mj.controller import save_controller
    cfg = load_config("tmaze")
    layout = Evaluator(cfg).layout
    ctrl = layout.controller(np.zeros(layout.n_bits, dtype=np.uint8), experiment="tmaze")
    folder = tmp_path_factory.mktemp("fuzzlog")
    save_controller(folder / "c.json", ctrl)
    subprocess.run([sys.executable, "-m", "evolve.cli", "render", str(folder / "c.json"),
                    "--steps", "40", "--log", str(folder / "t.mcap")], check=True,
                   capture_output=True)
    return (folder / "t.mcap").read_bytes()


def test_mcap_reader_only_refuses(log_bytes):
    @FUZZ
    @given(st.data())
    def fuzz(data):
        raw = bytearray(log_bytes)
        how = data.draw(st.sampled_from(["cut", "flip", "random", "splice"]))
        if how == "cut":
            raw = raw[: data.draw(st.integers(0, len(raw)))]
        elif how == "flip":
            for _ in range(data.draw(st.integers(1, 8))):
                i = data.draw(st.integers(0, len(raw) - 1))
                raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif how == "random":
            raw = bytearray(b"\x89MCAP0\r\n" * data.draw(st.booleans())) + \
                data.draw(st.binary(max_size=300))
        else:
            i = data.draw(st.integers(0, len(raw)))
            raw = raw[:i] + data.draw(st.binary(max_size=64)) + raw[i:]
        path = TMP / "fuzz.mcap"
        path.write_bytes(bytes(raw))
        for complete in (True, False):
            try:
                log = read_log(path, require_complete=complete)
            except LogError as e:
                assert "\n" not in str(e)
            else:
                assert 0 <= log.steps <= 40  # never more steps than the trial had
                assert complete is False or log.complete
                info_lines(log)  # the summary of whatever was readable never fails

    fuzz()
