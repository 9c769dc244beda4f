"""The paper's hierarchical CTRNN controller (Paine & Tani 2004), its batch runner and JSON file.

Neurons, in this order in one vector: ``motor`` (left, right), ``lower_hidden``, ``control``,
``task``, ``higher_hidden``.  Levels: ``lower`` = motor + lower_hidden, ``control``,
``higher`` = task + higher_hidden.  Connectivity:

- ``"hierarchical"``: lower level fully connected (self-connections included) and the only
  level with IR inputs; control <-> lower in both directions (the paper's Wc) and control <->
  control; higher fully connected and <-> control only.
- ``"flat"``: every neuron to every neuron, every neuron receives the IR inputs.

Per-robot parameters (one dict, as ``genome.GenomeLayout.decode`` returns and the JSON holds):
``tau`` (n,) in control steps, ``theta`` (n,), ``W`` (n, n) (``W[i, j]`` from j to i, zero
outside the connectivity), ``V`` (n, n_inputs); experiment 1 (``"tmaze"``) adds
``control_bias_sets`` (k, n_control) (set 0 = left, 1 = right; theta's control entries are
unused and stored as 0), experiment 2 (``"eight-goal"``) adds ``gamma_task0_sets``
(k, n_task).

Public API::

    Architecture(n_motor=2, n_lower_hidden=4, n_control=2, n_task=2, n_higher_hidden=2,
                 n_inputs=8, connectivity="hierarchical", v_max=10.0)
    BatchController(architecture, parameters, *, bias_set=None, task_set=None,
                    gamma_task0=None, clamp=None)
        .reset() -> None; .step(ir (B, 8) in [0, 1]) -> commands (B, 2) int64
        .activity (B, n), .gamma (B, n), .groups {name: slice}
    Controller(architecture, experiment, parameters, frozen=None, provenance={})
    save_controller(path, controller) -> None;  load_controller(path) -> Controller
    ControllerFileError(ValueError)

Motor command: ``np.rint((2 * A_motor - 1) * v_max)`` (round half to even), Khepera speed
units (1 unit = 8 mm/s), as int64, columns (left, right).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from khepera_mj.ctrnn import CTRNN
from khepera_mj.files import atomic_write_text

__all__ = ["Architecture", "BatchController", "Controller", "ControllerFileError",
           "save_controller", "load_controller", "dumps_controller", "loads_controller", "GROUPS", "LEVELS", "EXPERIMENTS",
           "CONNECTIVITIES", "FORMAT", "VERSION"]

GROUPS = ("motor", "lower_hidden", "control", "task", "higher_hidden")
LEVELS = ("lower", "control", "higher")
CONNECTIVITIES = ("hierarchical", "flat")
EXPERIMENTS = ("tmaze", "eight-goal")
FORMAT = "khepera-mj-controller"
VERSION = 1
_HIERARCHICAL = (("lower", "lower"), ("lower", "control"), ("control", "lower"),
                 ("control", "control"), ("control", "higher"), ("higher", "control"),
                 ("higher", "higher"))
_SET_KEYS = {"tmaze": "control_bias_sets", "eight-goal": "gamma_task0_sets"}


class ControllerFileError(ValueError):
    """A controller file (or a controller about to be written) is invalid; message is one line."""


@dataclass(frozen=True)
class Architecture:
    """Neuron group sizes, connectivity ("hierarchical" | "flat") and v_max (Khepera units)."""

    n_motor: int = 2
    n_lower_hidden: int = 4
    n_control: int = 2
    n_task: int = 2
    n_higher_hidden: int = 2
    n_inputs: int = 8
    connectivity: str = "hierarchical"
    v_max: float = 10.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name.startswith("n_") and (not isinstance(v, int) or isinstance(v, bool) or v < 0):
                raise ValueError(f"architecture '{f.name}' is {v!r}, expected an integer >= 0")
        if self.n_motor != 2:
            raise ValueError(f"architecture 'n_motor' is {self.n_motor!r}, expected 2 (left, right)")
        if self.connectivity not in CONNECTIVITIES:
            raise ValueError(f"architecture 'connectivity' is {self.connectivity!r}, "
                             f"expected one of {', '.join(map(repr, CONNECTIVITIES))}")
        if (not isinstance(self.v_max, (int, float)) or isinstance(self.v_max, bool)
                or not math.isfinite(self.v_max) or self.v_max <= 0):
            raise ValueError(f"architecture 'v_max' is {self.v_max!r}, expected a finite number > 0")

    @property
    def n(self) -> int:
        """Total number of neurons."""
        return (self.n_motor + self.n_lower_hidden + self.n_control + self.n_task
                + self.n_higher_hidden)

    @property
    def groups(self) -> dict[str, slice]:
        """Group name -> slice of the neuron vector, in GROUPS order."""
        sizes = (self.n_motor, self.n_lower_hidden, self.n_control, self.n_task, self.n_higher_hidden)
        edges = np.cumsum((0,) + sizes).tolist()
        return {g: slice(edges[i], edges[i + 1]) for i, g in enumerate(GROUPS)}

    @property
    def levels(self) -> dict[str, slice]:
        """Level name -> slice: lower (motor + lower_hidden), control, higher (task + hidden)."""
        g = self.groups
        return {"lower": slice(0, g["lower_hidden"].stop), "control": g["control"],
                "higher": slice(g["task"].start, self.n)}

    @property
    def connections(self) -> tuple[tuple[str, str], ...]:
        """Connected (target level, source level) pairs."""
        if self.connectivity == "flat":
            return tuple((t, s) for t in LEVELS for s in LEVELS)
        return _HIERARCHICAL

    @property
    def input_levels(self) -> tuple[str, ...]:
        """Levels whose neurons receive the IR inputs."""
        return LEVELS if self.connectivity == "flat" else ("lower",)

    def w_mask(self) -> np.ndarray:
        """(n, n) bool, True where W[i, j] (j -> i) is a connection."""
        m = np.zeros((self.n, self.n), dtype=bool)
        lv = self.levels
        for t, s in self.connections:
            m[lv[t], lv[s]] = True
        return m

    def v_mask(self) -> np.ndarray:
        """(n, n_inputs) bool, True where V[i, k] (input k -> i) is a connection."""
        m = np.zeros((self.n, self.n_inputs), dtype=bool)
        for lvl in self.input_levels:
            m[self.levels[lvl]] = True
        return m

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Architecture:
        """Build from a dict (e.g. TOML/JSON); unknown keys refused, missing keys default."""
        names = [f.name for f in dataclasses.fields(cls)]
        for k in d:
            if k not in names:
                raise ValueError(f"architecture has unknown key {k!r}, expected some of {', '.join(names)}")
        return cls(**d)


def _one_robot_shapes(arch: Architecture) -> dict[str, tuple[int, ...]]:
    return {"tau": (arch.n,), "theta": (arch.n,), "W": (arch.n, arch.n), "V": (arch.n, arch.n_inputs)}


def _stack(arch: Architecture, parameters: Mapping[str, ArrayLike] | Sequence[Mapping[str, ArrayLike]],
           ) -> dict[str, np.ndarray]:
    """Per-robot dicts (or one dict already stacked on axis 0) -> dict of (B, ...) arrays."""
    if isinstance(parameters, Mapping):
        out = {k: np.asarray(v, dtype=np.float64) for k, v in parameters.items()}
    else:
        if len(parameters) == 0:
            raise ValueError("parameters is empty: need one parameter set per robot")
        keys = set(parameters[0])
        for b, p in enumerate(parameters):
            if set(p) != keys:
                raise ValueError(f"parameter set {b} has keys {sorted(p)}, set 0 has {sorted(keys)}")
        out = {k: np.stack([np.asarray(p[k], dtype=np.float64) for p in parameters]) for k in keys}
    B = None
    for k, shape in _one_robot_shapes(arch).items():
        if k not in out:
            raise ValueError(f"parameters lack {k!r}")
        if out[k].shape[1:] != shape or (B is not None and out[k].shape[0] != B):
            raise ValueError(f"parameter {k!r} has shape {out[k].shape}, expected (B, {', '.join(map(str, shape))})")
        B = out[k].shape[0]
    return out


def _per_robot_index(name: str, value: int | Sequence[int], B: int, k: int) -> np.ndarray:
    idx = np.broadcast_to(np.asarray(value), (B,))
    if not np.issubdtype(idx.dtype, np.integer) or np.any((idx < 0) | (idx >= k)):
        raise ValueError(f"{name} must be integers in [0, {k - 1}], got {value!r}")
    return idx


class BatchController:
    """B robots' controllers stepped together: ``commands = step(ir)``.

    ``parameters``: a list of B per-robot parameter dicts, or one dict of arrays stacked on a
    leading B axis (``GenomeLayout.decode_population``).  Per robot (int or sequence of B):
    ``bias_set`` picks the control biases from ``control_bias_sets`` (required when present;
    0 = left, 1 = right); ``task_set`` picks gamma_task(0) from ``gamma_task0_sets``, or
    ``gamma_task0`` (B, n_task) gives it directly (Figure 5); one of the two is required when
    the sets are present.  gamma(0) of every other neuron is 0.  ``clamp`` maps a group name
    to (B, size) activities in [0, 1] held for the whole trial (Figure 3: ``{"control": ...}``).
    """

    def __init__(
        self,
        architecture: Architecture,
        parameters: Mapping[str, ArrayLike] | Sequence[Mapping[str, ArrayLike]],
        *,
        bias_set: int | Sequence[int] | None = None,
        task_set: int | Sequence[int] | None = None,
        gamma_task0: ArrayLike | None = None,
        clamp: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        arch = self.architecture = architecture
        p = _stack(arch, parameters)
        B, n = p["tau"].shape
        self.groups = arch.groups
        g = self.groups
        theta = p["theta"].copy()
        if "control_bias_sets" in p:
            sets = p["control_bias_sets"]
            if bias_set is None:
                raise ValueError(f"parameters carry {sets.shape[1]} control bias sets: "
                                 "pass bias_set (0 = left, 1 = right) per robot")
            theta[:, g["control"]] = sets[np.arange(B), _per_robot_index("bias_set", bias_set, B, sets.shape[1])]
        elif bias_set is not None:
            raise ValueError("bias_set given but the parameters have no control_bias_sets")
        gamma0 = np.zeros((B, n))
        if gamma_task0 is not None and task_set is not None:
            raise ValueError("give task_set or gamma_task0, not both")
        if gamma_task0 is not None:
            gamma0[:, g["task"]] = np.broadcast_to(np.asarray(gamma_task0, dtype=np.float64), (B, arch.n_task))
        elif "gamma_task0_sets" in p:
            sets = p["gamma_task0_sets"]
            if task_set is None:
                raise ValueError(f"parameters carry {sets.shape[1]} gamma_task0 sets: "
                                 "pass task_set per robot, or gamma_task0")
            gamma0[:, g["task"]] = sets[np.arange(B), _per_robot_index("task_set", task_set, B, sets.shape[1])]
        elif task_set is not None:
            raise ValueError("task_set given but the parameters have no gamma_task0_sets")
        clamp_mask = np.zeros(n, dtype=bool)
        clamp_values = np.zeros((B, n))
        for name, vals in (clamp or {}).items():
            if name not in g:
                raise ValueError(f"clamp group {name!r} unknown, expected one of {', '.join(GROUPS)}")
            sl = g[name]
            clamp_mask[sl] = True
            clamp_values[:, sl] = np.broadcast_to(np.asarray(vals, dtype=np.float64), (B, sl.stop - sl.start))
        self.network = CTRNN(p["tau"], theta, p["W"], p["V"], w_mask=arch.w_mask(), v_mask=arch.v_mask(),
                             clamp_mask=clamp_mask if clamp_mask.any() else None,
                             clamp_values=clamp_values if clamp_mask.any() else None)
        self.network.reset(gamma0)
        self.batch_size = B
        self._motor_slice = self.groups["motor"]
        self._motor = np.empty((B, arch.n_motor))
        self._commands = np.empty((B, arch.n_motor), dtype=np.int64)

    @property
    def activity(self) -> np.ndarray:
        """Every neuron's last activity (B, n), in (0, 1); overwritten by the next step."""
        return self.network.activity

    @property
    def gamma(self) -> np.ndarray:
        """Every neuron's internal state (B, n); overwritten by the next step."""
        return self.network.gamma

    def reset(self) -> None:
        """Return every robot to its initial state gamma(0)."""
        self.network.reset()

    def step(self, ir: np.ndarray) -> np.ndarray:
        """IR readings (B, n_inputs) in [0, 1] -> wheel commands (B, 2) int64 (left, right), Khepera units."""
        a = self.network.step(ir)
        m = self._motor
        np.multiply(a[:, self._motor_slice], 2.0, out=m)   # literally rint((2 A - 1) v_max)
        m -= 1.0
        m *= self.architecture.v_max
        np.rint(m, out=m)
        self._commands[...] = m
        return self._commands.copy()


@dataclass
class Controller:
    """One evolved controller: what a JSON file holds (see module doc for ``parameters``).

    ``frozen``: for experiment 2, which blocks were copied from which experiment-1 controller,
    e.g. ``{"blocks": ["W_lower_from_lower", ...], "source_experiment": "tmaze",
    "source_provenance": {...}}`` (``GenomeLayout.frozen_info``); None otherwise.
    ``provenance``: free-form (experiment run, generation, fitness, seed ...).
    """

    architecture: Architecture
    experiment: str
    parameters: dict[str, np.ndarray]
    frozen: dict[str, Any] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)


def _err(where: str, msg: str) -> ControllerFileError:
    return ControllerFileError(f"{where}: {msg}".replace("\n", " "))


def _check(controller: Controller, where: str) -> dict[str, np.ndarray]:
    """Validate a controller; return its parameters as float64 arrays."""
    arch, exp = controller.architecture, controller.experiment
    if exp not in EXPERIMENTS:
        raise _err(where, f"key 'experiment' is {exp!r}, expected one of {', '.join(map(repr, EXPERIMENTS))}")
    shapes = _one_robot_shapes(arch)
    set_key = _SET_KEYS[exp]
    set_width = arch.n_control if exp == "tmaze" else arch.n_task
    allowed = list(shapes) + [set_key]
    params = controller.parameters
    for k in params:
        if k not in allowed:
            raise _err(where, f"unknown parameter {k!r} for experiment {exp!r}, expected {', '.join(allowed)}")
    out = {}
    for k in allowed:
        if k not in params:
            raise _err(where, f"missing parameter {k!r}")
        try:
            a = np.asarray(params[k], dtype=np.float64)
        except (TypeError, ValueError):
            raise _err(where, f"parameter {k!r} is not a (nested) list of numbers")
        if k == set_key:
            if a.ndim != 2 or a.shape[1] != set_width or a.shape[0] < 1:
                raise _err(where, f"parameter {k!r} has shape {a.shape}, expected (k >= 1, {set_width})")
        elif a.shape != shapes[k]:
            raise _err(where, f"parameter {k!r} has shape {a.shape}, expected {shapes[k]}")
        bad = np.argwhere(~np.isfinite(a))
        if bad.size:
            raise _err(where, f"parameter {k!r} has non-finite value {float(a[tuple(bad[0])])!r} "
                              f"at {bad[0].tolist()}, expected finite numbers")
        out[k] = a
    if np.any(out["tau"] < 1.0):
        i = int(np.argmin(out["tau"]))
        raise _err(where, f"parameter 'tau' has {float(out['tau'][i])!r} at [{i}], expected >= 1 (control steps)")
    for k, mask in (("W", arch.w_mask()), ("V", arch.v_mask())):
        bad = np.argwhere(~mask & (out[k] != 0.0))
        if bad.size:
            raise _err(where, f"parameter {k!r} has {float(out[k][tuple(bad[0])])!r} at {bad[0].tolist()} where the "
                         f"{arch.connectivity} connectivity has no connection, expected 0")
    if controller.frozen is not None and not isinstance(controller.frozen, dict):
        raise _err(where, f"key 'frozen' is {type(controller.frozen).__name__}, expected an object or null")
    if not isinstance(controller.provenance, dict):
        raise _err(where, f"key 'provenance' is {type(controller.provenance).__name__}, expected an object")
    return out


_INNER_LIST = re.compile(r"\[\n\s*([^\[\]{}\"\n]*(?:\n[^\[\]{}\"\n]*)*)\n\s*\]")


def dumps_controller(controller: Controller, where: str = "controller") -> str:
    """The controller as indented JSON text (validated first)."""
    params = _check(controller, where)
    doc = {"format": FORMAT, "version": VERSION, "experiment": controller.experiment,
           "architecture": controller.architecture.to_dict(),
           "parameters": {k: v.tolist() for k, v in params.items()},
           "frozen": controller.frozen, "provenance": controller.provenance}
    try:
        text = json.dumps(doc, indent=2, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise _err(where, f"cannot write as JSON: {e}")
    # Innermost number lists (one matrix row) on one line; floats are repr'd, so they round-trip.
    text = _INNER_LIST.sub(lambda m: "[" + ", ".join(s.strip() for s in m.group(1).split(",")) + "]", text)
    return text + "\n"


def save_controller(path: str | os.PathLike, controller: Controller) -> None:
    """Write ``controller`` as indented JSON, atomically (temp file in the same folder, os.replace)."""
    atomic_write_text(path, dumps_controller(controller, os.fspath(path)))


def load_controller(path: str | os.PathLike) -> Controller:
    """Read and validate a controller JSON file; raise ControllerFileError (one line) if invalid."""
    where = os.fspath(path)
    try:
        text = Path(where).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise _err(where, "no such file")
    except (OSError, UnicodeDecodeError) as e:
        raise _err(where, f"cannot read: {e}")
    return loads_controller(text, where)


def loads_controller(text: str, where: str = "controller") -> Controller:
    """Parse and validate controller JSON text; ``where`` names its source in errors."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise _err(where, f"not valid JSON ({e})")
    if not isinstance(doc, dict):
        raise _err(where, f"top level is {type(doc).__name__}, expected an object")
    for k in ("format", "version", "experiment", "architecture", "parameters", "frozen", "provenance"):
        if k not in doc:
            raise _err(where, f"missing key {k!r}")
    if doc["format"] != FORMAT:
        raise _err(where, f"key 'format' is {doc['format']!r}, expected {FORMAT!r}")
    if doc["version"] != VERSION:
        raise _err(where, f"key 'version' is {doc['version']!r}, expected {VERSION}")
    if not isinstance(doc["architecture"], dict):
        raise _err(where, "key 'architecture' is not an object")
    if not isinstance(doc["parameters"], dict):
        raise _err(where, "key 'parameters' is not an object")
    try:
        arch = Architecture.from_dict(doc["architecture"])
    except (TypeError, ValueError) as e:
        raise _err(where, str(e))
    c = Controller(arch, doc["experiment"], doc["parameters"], doc["frozen"], doc["provenance"])
    c.parameters = _check(c, where)
    return c
