"""Experiment configuration: TOML files validated against one schema.

Every setting has a name, a type, allowed values and a default; ``evolve/experiments/*.toml``
hold the defaults of each experiment (SPEC §2-§6, "(ours)" where the paper is silent). A user
file names its kind in ``[experiment] kind`` and overrides any subset of that experiment's
file. Unknown sections or keys, wrong types and out-of-range values are refused with one line
naming the key and what is allowed (:class:`ConfigError`).
"""
from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import tomli_w

from khepera_mj.files import atomic_write_text

EXPERIMENTS_DIR = Path(__file__).resolve().parent / "experiments"
NAMED = ("tmaze", "eight-goal", "smoke")
KINDS = ("tmaze", "eight-goal")


class ConfigError(ValueError):
    """An invalid configuration; the message is one line naming the key."""


@dataclass(frozen=True)
class Key:
    kind: type | tuple[type, ...]
    check: Callable[[Any], bool] | None = None
    allowed: str = ""


def _num(lo=None, hi=None, lo_open=False):
    def ok(v):
        if lo is not None and (v <= lo if lo_open else v < lo):
            return False
        return hi is None or v <= hi
    return ok


def _range_pair(v):
    return (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float))
            and not isinstance(x, bool) for x in v) and v[0] < v[1])


def _headings(v):
    return isinstance(v, list) and len(v) >= 1 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and -360 <= x <= 360 for x in v)


INT, FLOAT, BOOL, STR = int, (int, float), bool, str
SCHEMA: dict[str, dict[str, Key]] = {
    "experiment": {
        "kind": Key(STR, lambda v: v in KINDS, "one of tmaze, eight-goal"),
        "name": Key(STR, lambda v: len(v) > 0, "a non-empty name"),
    },
    "maze": {
        "name": Key(STR, lambda v: v in ("tmaze", "eight-goal", "enlarged", "depth4"),
                    "one of tmaze, eight-goal, enlarged, depth4"),
        "scale": Key(FLOAT, _num(0, 10, lo_open=True), "a number in (0, 10]"),
        "width": Key(FLOAT, _num(0.08, 1.0), "a width in m in [0.08, 1]"),
    },
    "sim": {
        "drive": Key(STR, lambda v: v in ("planar", "wheels"), "planar or wheels"),
        "control_dt": Key(FLOAT, _num(0.001, 1.0), "seconds in [0.001, 1]"),
        "timestep": Key(FLOAT, _num(0.0005, 0.1), "seconds in [0.0005, 0.1]"),
        "motor_noise": Key(BOOL),
        "motor_noise_prob": Key(FLOAT, _num(0.0, 1.0), "a probability in [0, 1]"),
        "sensor_noise": Key(BOOL),
        "ir_table": Key(STR, lambda v: v in ("webots", "khepera2"), "webots or khepera2"),
        "ir_noise": Key(FLOAT, _num(0.0, 0.99), "a fraction in [0, 0.99]"),
        "stop_on_collision": Key(BOOL),
        "stop_on_goal": Key(BOOL),
    },
    "network": {
        "connectivity": Key(STR, lambda v: v in ("hierarchical", "flat"), "hierarchical or flat"),
        "n_lower_hidden": Key(INT, _num(0, 64), "an integer in [0, 64]"),
        "n_control": Key(INT, _num(1, 16), "an integer in [1, 16]"),
        "n_task": Key(INT, _num(0, 16), "an integer in [0, 16]"),
        "n_higher_hidden": Key(INT, _num(0, 64), "an integer in [0, 64]"),
        "v_max": Key(INT, _num(1, 127), "Khepera units in [1, 127]"),
    },
    "genome": {
        "bits_per_param": Key(INT, _num(1, 16), "an integer in [1, 16]"),
        "weight": Key(list, _range_pair, "[lo, hi] with lo < hi"),
        "bias": Key(list, _range_pair, "[lo, hi] with lo < hi"),
        "tau": Key(list, lambda v: _range_pair(v) and v[0] >= 1, "[lo, hi] with 1 <= lo < hi"),
        "gamma_task0": Key(list, _range_pair, "[lo, hi] with lo < hi"),
    },
    "ga": {
        "population": Key(INT, _num(2, 100000), "an integer >= 2"),
        "parents": Key(INT, _num(1, 100000), "an integer >= 1 and <= population"),
        "mutation_rate": Key(FLOAT, _num(0.0, 1.0), "a per-bit probability in [0, 1]"),
        "generations": Key(INT, _num(1, 1000000), "an integer >= 1"),
        "seed": Key(INT, _num(0, 2**63 - 1), "an integer >= 0"),
    },
    "fitness": {
        "steps": Key(INT, _num(1, 100000), "control steps >= 1"),
        "headings_deg": Key(list, _headings, "a list of start headings in degrees"),
        "avoid_weight": Key(FLOAT, _num(0.0), "a weight >= 0"),
        "goal_weight": Key(FLOAT, _num(0.0), "a weight >= 0"),
        "task_sets": Key(INT, _num(1, 1000), "an integer >= 1"),
        "trials": Key(INT, _num(1, 1000), "trials per epoch, an integer >= 1"),
        "goal_reward": Key(FLOAT, _num(0.0, lo_open=True), "a reward > 0"),
    },
    "eval": {
        "batch_size": Key(INT, _num(1, 100000), "robots per simulator batch, >= 1"),
    },
    "post_eval": {
        "trials": Key(INT, _num(1, 100000), "trials per epoch or task set, >= 1"),
        "stable_fraction": Key(FLOAT, _num(0.0, 1.0), "a fraction in [0, 1]"),
    },
    "episodes": {
        "every": Key(INT, _num(0), "generations between logged episodes (0: final only)"),
    },
}


def _validate(cfg: dict, where: str) -> dict:
    if not isinstance(cfg, dict):
        raise ConfigError(f"{where}: not a table of sections")
    for section, table in cfg.items():
        if section not in SCHEMA:
            raise ConfigError(f"{where}: unknown section [{section}]; allowed: "
                              f"{', '.join(SCHEMA)}")
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [{section}] must be a table of keys")
        for key, value in table.items():
            spec = SCHEMA[section].get(key)
            if spec is None:
                raise ConfigError(f"{where}: unknown key {section}.{key}; allowed in [{section}]: "
                                  f"{', '.join(SCHEMA[section])}")
            kind = spec.kind
            ok_type = isinstance(value, kind) and not (isinstance(value, bool) and kind != BOOL)
            if not ok_type or (spec.check is not None and not spec.check(value)):
                allowed = spec.allowed or getattr(kind, "__name__", "a number")
                raise ConfigError(f"{where}: {section}.{key} = {value!r} is invalid; "
                                  f"expected {allowed}")
    return cfg


def _read(path: Path) -> dict:
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file; give tmaze, eight-goal, smoke or a TOML file")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read as UTF-8 text ({type(e).__name__})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})")
    if not data:
        raise ConfigError(f"{path}: empty config; it needs at least [experiment] kind")
    return data


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for section, table in over.items():
        out.setdefault(section, {}).update(table)
    return out


def load_config(name_or_path: str | Path) -> dict:
    """A named experiment (tmaze, eight-goal, smoke) or a TOML file, resolved and validated."""
    if str(name_or_path) in NAMED:
        path = EXPERIMENTS_DIR / f"{name_or_path}.toml"
        return _validate(_read(path), str(path))
    path = Path(name_or_path)
    user = _validate(_read(path), str(path))
    kind = user.get("experiment", {}).get("kind")
    if kind is None:
        raise ConfigError(f"{path}: missing experiment.kind; expected one of {', '.join(KINDS)}")
    base = _validate(_read(EXPERIMENTS_DIR / f"{kind}.toml"), kind)
    cfg = _merge(base, user)
    if "name" not in user["experiment"]:
        cfg["experiment"]["name"] = path.stem
    return check_consistent(cfg, str(path))


def check_consistent(cfg: dict, where: str = "config") -> dict:
    """Cross-key checks after overrides."""
    _validate(cfg, where)
    ga = cfg["ga"]
    if ga["parents"] > ga["population"]:
        raise ConfigError(f"{where}: ga.parents = {ga['parents']} exceeds ga.population = "
                          f"{ga['population']}; expected parents <= population")
    if cfg["experiment"]["kind"] == "eight-goal" and cfg["network"]["n_task"] < 1:
        raise ConfigError(f"{where}: network.n_task = 0; eight-goal needs task neurons (>= 1)")
    for section, table in SCHEMA.items():
        for key in table:
            if key not in cfg.get(section, {}) and key not in OPTIONAL.get(section, ()):
                raise ConfigError(f"{where}: missing key {section}.{key}")
    return cfg


# keys a resolved config may leave out
OPTIONAL = {"maze": ("scale", "width"), "sim": ("timestep",),
            "fitness": ("headings_deg", "avoid_weight", "goal_weight", "task_sets", "goal_reward")}


def loads_config(text: str, where: str) -> dict:
    """A resolved config written by :func:`save_config`."""
    try:
        return check_consistent(tomllib.loads(text), where)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: not valid TOML ({e})")


def dumps_config(cfg: dict) -> str:
    return tomli_w.dumps(cfg)


def save_config(cfg: dict, path: str | Path) -> None:
    atomic_write_text(path, dumps_config(cfg))
