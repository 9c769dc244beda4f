"""The CTRNN controller: its architecture as data, its batch runner and its JSON file.

An :class:`Architecture` is data: neuron *groups* (name, size, level) in the order of the neuron
vector, the *connections* between levels (target level, source level: every neuron of the
source feeds every neuron of the target), and the levels that receive the IR inputs. The group
``motor`` (2 neurons: left, right) drives the wheels. Presets, in the registry
:data:`ARCHITECTURES`, build the paper's networks from group sizes:

- ``"hierarchical"`` (Paine & Tani 2004): groups motor + lower_hidden (level ``lower``),
  control (level ``control``), task + higher_hidden (level ``higher``); lower fully connected and
  the only level with IR inputs; control <-> lower in both directions (the paper's Wc) and
  control <-> control; higher fully connected and <-> control only.
- ``"flat"``: the same groups, every neuron to every neuron, every neuron receives the IR inputs.

A preset's connections or input levels can be replaced (``Architecture.from_preset(...,
connections=..., inputs=...)``), so a new connectivity is a config change.

Per-robot parameters (one dict, as ``genome.GenomeLayout.decode`` returns and the JSON holds):
``tau`` (n,) in control steps, ``theta`` (n,), ``W`` (n, n) (``W[i, j]`` from j to i, zero
outside the connections), ``V`` (n, n_inputs), and any number of named *parameter sets*, of
which a trial uses one row each (the task chooses which):

- ``<group>_bias_sets`` (k, size of group): the group's biases theta (its entries in ``theta``
  are then unused and stored as 0) — the paper's control biases per epoch;
- ``gamma_<group>0_sets`` (k, size of group): the group's initial states gamma(0) — the paper's
  gamma_task(0) sets.

Public API::

    Architecture.from_preset("hierarchical", n_lower_hidden=4, n_control=2, n_task=2,
                             n_higher_hidden=2, n_inputs=8, v_max=10.0)
    BatchController(architecture, parameters, *, select=None, initial=None, clamp=None)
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
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike

from khepera_mj.ctrnn import CTRNN
from khepera_mj.files import atomic_write_text
from khepera_mj.registry import Registry, RegistryError

__all__ = ["Architecture", "Group", "BatchController", "Controller", "ControllerFileError",
           "save_controller", "load_controller", "dumps_controller", "loads_controller",
           "ARCHITECTURES", "set_target", "bias_sets", "FORMAT", "VERSION"]

FORMAT = "khepera-mj-controller"
VERSION = 2  # 2 added control_dt; version-1 files were all evolved at 32 ms
V1_CONTROL_DT = 0.032
_BIAS_SET = re.compile(r"^(\w+?)_bias_sets$")
_GAMMA_SET = re.compile(r"^gamma_(\w+?)0_sets$")


class ControllerFileError(ValueError):
    """A controller file (or a controller about to be written) is invalid; message is one line."""


def bias_sets(group: str) -> str:
    """The name of the parameter set whose rows bias ``group``'s neurons, one row a set
    (``task`` -> ``task_bias_sets``): the name :func:`set_target` reads as ("theta", group)."""
    return f"{group}_bias_sets"


def set_target(name: str) -> tuple[str, str] | None:
    """What a parameter set named ``name`` sets: ("theta" | "gamma0", group), or None if the
    name is not a set's."""
    m = _BIAS_SET.match(name)
    if m:
        return "theta", m.group(1)
    m = _GAMMA_SET.match(name)
    if m:
        return "gamma0", m.group(1)
    return None


@dataclass(frozen=True)
class Group:
    """``size`` neurons named ``name`` in level ``level``."""

    name: str
    size: int
    level: str


@dataclass(frozen=True)
class Architecture:
    """Neuron groups, level connections (target, source), IR-input levels, v_max (Khepera
    units). ``preset`` and ``sizes`` record the preset it came from, for a compact file form."""

    neurons: tuple[Group, ...]
    connections: tuple[tuple[str, str], ...]
    inputs: tuple[str, ...]
    n_inputs: int = 8
    v_max: float = 10.0
    preset: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        names = [g.name for g in self.neurons]
        if len(set(names)) != len(names):
            raise ValueError(f"architecture has repeated group names: {names}")
        for g in self.neurons:
            if not isinstance(g.size, int) or isinstance(g.size, bool) or g.size < 0:
                raise ValueError(f"architecture group {g.name!r} has size {g.size!r}, "
                                 f"expected an integer >= 0")
        if self.size("motor") != 2:
            raise ValueError(f"architecture needs a 'motor' group of 2 neurons (left, right), "
                             f"has {self.size('motor')}")
        order = [g.level for g in self.neurons]
        seen = []
        for lvl in order:
            if seen and lvl != seen[-1] and lvl in seen:
                raise ValueError(f"architecture level {lvl!r} is split: a level's groups must "
                                 f"be next to each other")
            if not seen or lvl != seen[-1]:
                seen.append(lvl)
        for t, s in self.connections:
            for lvl in (t, s):
                if lvl not in seen:
                    raise ValueError(f"architecture connection {[t, s]} names level {lvl!r}; "
                                     f"levels are {', '.join(seen)}")
        for lvl in self.inputs:
            if lvl not in seen:
                raise ValueError(f"architecture inputs name level {lvl!r}; levels are "
                                 f"{', '.join(seen)}")
        if not isinstance(self.n_inputs, int) or self.n_inputs < 0:
            raise ValueError(f"architecture 'n_inputs' is {self.n_inputs!r}, expected an integer >= 0")
        if (not isinstance(self.v_max, (int, float)) or isinstance(self.v_max, bool)
                or not math.isfinite(self.v_max) or self.v_max <= 0):
            raise ValueError(f"architecture 'v_max' is {self.v_max!r}, expected a finite number > 0")

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_preset(cls, preset: str = "hierarchical", *, connections=None, inputs=None,
                    add_groups=(), **sizes) -> Architecture:
        """A registered preset built from group sizes (``n_lower_hidden=4``, ...), with its
        connections or IR-input levels optionally replaced, and ``add_groups`` ((name, size,
        level) triples) appended after its groups, in its last level or in new ones."""
        try:
            make = ARCHITECTURES.get(preset)
        except RegistryError as e:
            raise ValueError(str(e)) from None
        arch = make(**sizes)
        if connections is None and inputs is None and not add_groups:
            return dataclasses.replace(arch, preset=preset)
        return dataclasses.replace(
            arch, preset=None,
            neurons=arch.neurons + tuple(Group(str(n), s, str(lvl)) for n, s, lvl in add_groups),
            connections=arch.connections if connections is None else
            tuple((str(t), str(s)) for t, s in connections),
            inputs=arch.inputs if inputs is None else tuple(inputs))

    # ---------------------------------------------------------------- derived
    @property
    def n(self) -> int:
        """Total number of neurons."""
        return sum(g.size for g in self.neurons)

    def size(self, group: str) -> int:
        """Neurons in ``group`` (0 if there is no such group)."""
        return next((g.size for g in self.neurons if g.name == group), 0)

    @property
    def groups(self) -> dict[str, slice]:
        """Group name -> slice of the neuron vector."""
        out, k = {}, 0
        for g in self.neurons:
            out[g.name] = slice(k, k + g.size)
            k += g.size
        return out

    @property
    def levels(self) -> dict[str, slice]:
        """Level name -> slice of the neuron vector, in neuron order."""
        out: dict[str, slice] = {}
        k = 0
        for g in self.neurons:
            start = out[g.level].start if g.level in out else k
            k += g.size
            out[g.level] = slice(start, k)
        return out

    @property
    def level_of(self) -> dict[str, str]:
        return {g.name: g.level for g in self.neurons}

    @property
    def input_levels(self) -> tuple[str, ...]:
        return self.inputs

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
        for lvl in self.inputs:
            m[self.levels[lvl]] = True
        return m

    def describe(self) -> str:
        """One line: groups by level, connections, IR-input levels."""
        lv = " | ".join(f"{lvl}: " + ", ".join(f"{g.name} {g.size}" for g in self.neurons
                                               if g.level == lvl) for lvl in self.levels)
        con = ", ".join(f"{s}->{t}" for t, s in self.connections)
        return f"{lv}; connections {con}; IR -> {', '.join(self.inputs) or 'none'}"

    # ---------------------------------------------------------------- file form
    def to_dict(self) -> dict[str, Any]:
        """The file form: a preset's name and sizes when it is one, else every field."""
        if self.preset is not None:
            sizes = {f"n_{g.name}": g.size for g in self.neurons}
            try:
                base = ARCHITECTURES.get(self.preset)(
                    **{k: v for k, v in sizes.items() if k != "n_motor"},
                    n_inputs=self.n_inputs, v_max=self.v_max)
            except (TypeError, ValueError):
                base = None
            if base == self:
                return {**sizes, "n_inputs": self.n_inputs, "connectivity": self.preset,
                        "v_max": self.v_max}
        return {"groups": [[g.name, g.size, g.level] for g in self.neurons],
                "connections": [list(c) for c in self.connections],
                "inputs": list(self.inputs), "n_inputs": self.n_inputs, "v_max": self.v_max}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Architecture:
        """Read :meth:`to_dict`'s form (either one); unknown keys refused."""
        d = dict(d)
        if "groups" in d:
            allowed = {"groups", "connections", "inputs", "n_inputs", "v_max"}
            for k in d:
                if k not in allowed:
                    raise ValueError(f"architecture has unknown key {k!r}, expected some of "
                                     f"{', '.join(sorted(allowed))}")
            try:
                groups = tuple(Group(str(n), s, str(lvl)) for n, s, lvl in d["groups"])
                return cls(groups, tuple((str(t), str(s)) for t, s in d.get("connections", ())),
                           tuple(d.get("inputs", ())), d.get("n_inputs", 8),
                           d.get("v_max", 10.0))
            except (TypeError, ValueError) as e:
                raise ValueError(f"architecture is malformed: {e}") from None
        preset = d.pop("connectivity", "hierarchical")
        if d.pop("n_motor", 2) != 2:
            raise ValueError("architecture 'n_motor' must be 2 (left, right)")
        return cls.from_preset(preset, **d)


def _paper_groups(n_lower_hidden, n_control, n_task, n_higher_hidden):
    return (Group("motor", 2, "lower"), Group("lower_hidden", n_lower_hidden, "lower"),
            Group("control", n_control, "control"), Group("task", n_task, "higher"),
            Group("higher_hidden", n_higher_hidden, "higher"))


def _preset(make_links: Callable[[tuple[str, ...]], tuple]) -> Callable[..., Architecture]:
    def preset(n_lower_hidden: int = 4, n_control: int = 2, n_task: int = 2,
               n_higher_hidden: int = 2, n_inputs: int = 8, v_max: float = 10.0,
               **unknown) -> Architecture:
        if unknown:
            raise ValueError(f"architecture has unknown key {sorted(unknown)[0]!r}, expected "
                             f"some of n_lower_hidden, n_control, n_task, n_higher_hidden, "
                             f"n_inputs, v_max")
        groups = _paper_groups(n_lower_hidden, n_control, n_task, n_higher_hidden)
        for g in groups:
            if not isinstance(g.size, int) or isinstance(g.size, bool) or g.size < 0:
                raise ValueError(f"architecture 'n_{g.name}' is {g.size!r}, expected an "
                                 f"integer >= 0")
        connections, inputs = make_links(("lower", "control", "higher"))
        return Architecture(groups, connections, inputs, n_inputs, v_max)
    return preset


#: Network architectures by name; plug-ins add theirs (a callable taking group sizes and
#: returning an Architecture) through the ``khepera_mj.architectures`` entry-point group.
ARCHITECTURES: Registry[Callable[..., Architecture]] = Registry(
    "architecture", "khepera_mj.architectures")
ARCHITECTURES.register("hierarchical", _preset(lambda lv: (
    (("lower", "lower"), ("lower", "control"), ("control", "lower"), ("control", "control"),
     ("control", "higher"), ("higher", "control"), ("higher", "higher")), ("lower",))))
ARCHITECTURES.register("flat", _preset(lambda lv: (
    tuple((t, s) for t in lv for s in lv), lv)))


def three_level(n_lower_hidden: int = 4, n_control: int = 2, n_task: int = 2,
                n_higher_hidden: int = 2, n_top: int = 2, n_top_hidden: int = 0,
                n_inputs: int = 8, v_max: float = 10.0) -> Architecture:
    """The hierarchical network with a third, slowest level above the task neurons' (paper
    section 5: "higher levels representing sequences" of sequences): groups ``top`` and
    ``top_hidden`` (level ``top``), fully connected and <-> the higher level only, so that
    the top level reaches the motors through the higher level and the control neurons."""
    base = ARCHITECTURES.get("hierarchical")(n_lower_hidden, n_control, n_task,
                                            n_higher_hidden, n_inputs, v_max)
    groups = base.neurons + (Group("top", n_top, "top"), Group("top_hidden", n_top_hidden, "top"))
    connections = base.connections + (("higher", "top"), ("top", "higher"), ("top", "top"))
    return Architecture(groups, connections, base.inputs, n_inputs, v_max)


ARCHITECTURES.register("three-level", three_level)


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
    leading B axis (``GenomeLayout.decode_population``). ``select`` maps each parameter set the
    parameters carry to the row each robot uses (an int or a sequence of B), e.g.
    ``{"control_bias_sets": [0, 1]}``; every set must be selected, except that ``initial``
    (group name -> (B, size) gamma(0), e.g. ``{"task": ...}`` for Figure 5) may give a group's
    initial states directly instead of a ``gamma_<group>0_sets`` row. gamma(0) of every other
    neuron is 0. ``clamp`` maps a group name to (B, size) activities in [0, 1] held for the
    whole trial (Figure 3: ``{"control": ...}``).
    """

    def __init__(
        self,
        architecture: Architecture,
        parameters: Mapping[str, ArrayLike] | Sequence[Mapping[str, ArrayLike]],
        *,
        select: Mapping[str, int | Sequence[int]] | None = None,
        initial: Mapping[str, ArrayLike] | None = None,
        clamp: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        arch = self.architecture = architecture
        p = _stack(arch, parameters)
        B, n = p["tau"].shape
        self.groups = g = arch.groups
        select, initial = dict(select or {}), dict(initial or {})
        theta = p["theta"].copy()
        gamma0 = np.zeros((B, n))
        for name in select:
            if name not in p:
                raise ValueError(f"select names {name!r} but the parameters carry no such set "
                                 f"(they carry {', '.join(k for k in p if set_target(k)) or 'none'})")
        for name in initial:
            if name not in g:
                raise ValueError(f"initial names group {name!r}, expected one of {', '.join(g)}")
            gamma0[:, g[name]] = np.broadcast_to(np.asarray(initial[name], dtype=np.float64),
                                                 (B, arch.size(name)))
        for name, sets in p.items():
            target = set_target(name)
            if target is None:
                continue
            kind, group = target
            if kind == "gamma0" and group in initial:
                if name in select:
                    raise ValueError(f"give select[{name!r}] or initial[{group!r}], not both")
                continue
            if name not in select:
                raise ValueError(f"parameters carry {sets.shape[1]} {name}: pass select="
                                 f"{{{name!r}: index per robot}}")
            rows = sets[np.arange(B), _per_robot_index(name, select[name], B, sets.shape[1])]
            (theta if kind == "theta" else gamma0)[:, g[group]] = rows
        clamp_mask = np.zeros(n, dtype=bool)
        clamp_values = np.zeros((B, n))
        for name, vals in (clamp or {}).items():
            if name not in g:
                raise ValueError(f"clamp group {name!r} unknown, expected one of {', '.join(g)}")
            sl = g[name]
            clamp_mask[sl] = True
            clamp_values[:, sl] = np.broadcast_to(np.asarray(vals, dtype=np.float64), (B, sl.stop - sl.start))
        self.network = CTRNN(p["tau"], theta, p["W"], p["V"], w_mask=arch.w_mask(), v_mask=arch.v_mask(),
                             clamp_mask=clamp_mask if clamp_mask.any() else None,
                             clamp_values=clamp_values if clamp_mask.any() else None)
        self.network.reset(gamma0)
        self.batch_size = B
        self._motor_slice = self.groups["motor"]
        self._motor = np.empty((B, 2))
        self._commands = np.empty((B, 2), dtype=np.int64)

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

    ``experiment``: the name of the task that made it — a label for people and for the code
    that made it; nothing here reads it. ``frozen``: which blocks were copied from which
    controller, e.g. ``{"blocks": ["W_lower_from_lower", ...], "source_experiment": "tmaze",
    "source_provenance": {...}}`` (``GenomeLayout.frozen_info``); None otherwise.
    ``provenance``: free-form (run, generation, fitness, seed ...).
    """

    architecture: Architecture
    experiment: str
    parameters: dict[str, np.ndarray]
    frozen: dict[str, Any] | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    control_dt: float = V1_CONTROL_DT  # s: the step its time constants (tau) are counted in

    def check_control_dt(self, control_dt: float, where: str = "controller") -> None:
        """Refuse to run it at another control step: its time constants count control steps,
        so another step would silently rescale every one of them."""
        if abs(control_dt - self.control_dt) > 1e-12:
            raise ControllerFileError(
                f"{where}: its time constants count control steps of {self.control_dt * 1000:g} "
                f"ms, but this trial steps every {control_dt * 1000:g} ms; run it with "
                f"sim.control_dt = {self.control_dt}")

    @property
    def sets(self) -> dict[str, np.ndarray]:
        """The named parameter sets it carries (``control_bias_sets``, ``gamma_task0_sets``...)."""
        return {k: v for k, v in self.parameters.items() if set_target(k)}

    def widened(self, architecture: Architecture) -> Controller:
        """The same network in ``architecture``, whose first neurons are this one's (added
        groups after them): the added neurons have tau 1, bias 0 and no weights in or out, so
        the network runs as before until they are set."""
        p = {k: np.asarray(v, float) for k, v in self.parameters.items()}
        n, m = architecture.n, len(p["tau"])
        if n < m or p["V"].shape[1] != architecture.n_inputs:
            raise ValueError(f"cannot widen a {m}-neuron controller with {p['V'].shape[1]} "
                             f"inputs to {n} neurons with {architecture.n_inputs}")
        full = {"tau": np.ones(n), "theta": np.zeros(n), "W": np.zeros((n, n)),
                "V": np.zeros((n, p["V"].shape[1]))}
        full["tau"][:m], full["theta"][:m], full["W"][:m, :m], full["V"][:m] = \
            p["tau"], p["theta"], p["W"], p["V"]
        return dataclasses.replace(self, architecture=architecture, parameters={**p, **full})


def _err(where: str, msg: str) -> ControllerFileError:
    return ControllerFileError(f"{where}: {msg}".replace("\n", " "))


def _check(controller: Controller, where: str) -> dict[str, np.ndarray]:
    """Validate a controller; return its parameters as float64 arrays."""
    arch, label = controller.architecture, controller.experiment
    if not isinstance(label, str):
        raise _err(where, f"key 'experiment' is {label!r}, expected the name of the task that "
                          f"made the controller")
    shapes = _one_robot_shapes(arch)
    params = controller.parameters
    for k in params:
        if k in shapes:
            continue
        target = set_target(k)
        if target is None:
            raise _err(where, f"unknown parameter {k!r}, expected {', '.join(shapes)} or "
                              f"parameter sets named <group>_bias_sets or gamma_<group>0_sets")
        if arch.size(target[1]) < 1:
            raise _err(where, f"parameter set {k!r} is for group {target[1]!r}, which the "
                              f"architecture lacks (groups: {', '.join(arch.groups)})")
    out = {}
    for k in list(shapes) + [k for k in params if k not in shapes]:
        if k not in params:
            raise _err(where, f"missing parameter {k!r}")
        try:
            a = np.asarray(params[k], dtype=np.float64)
        except (TypeError, ValueError):
            raise _err(where, f"parameter {k!r} is not a (nested) list of numbers")
        if k not in shapes:
            width = arch.size(set_target(k)[1])
            if a.ndim != 2 or a.shape[1] != width or a.shape[0] < 1:
                raise _err(where, f"parameter {k!r} has shape {a.shape}, expected (k >= 1, {width})")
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
                         f"architecture has no connection, expected 0")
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
           "control_dt": controller.control_dt,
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
    if doc["version"] not in (1, VERSION):
        raise _err(where, f"key 'version' is {doc['version']!r}, expected 1 or {VERSION}")
    control_dt = doc.get("control_dt", V1_CONTROL_DT) if doc["version"] == 1 else \
        doc.get("control_dt")
    if isinstance(control_dt, bool) or not isinstance(control_dt, (int, float)) \
            or not math.isfinite(control_dt) or control_dt <= 0:
        raise _err(where, f"key 'control_dt' is {control_dt!r}, expected the control step in "
                          f"seconds (> 0)")
    if not isinstance(doc["architecture"], dict):
        raise _err(where, "key 'architecture' is not an object")
    if not isinstance(doc["parameters"], dict):
        raise _err(where, "key 'parameters' is not an object")
    try:
        arch = Architecture.from_dict(doc["architecture"])
    except (TypeError, ValueError) as e:
        raise _err(where, str(e))
    c = Controller(arch, doc["experiment"], doc["parameters"], doc["frozen"], doc["provenance"],
                   float(control_dt))
    c.parameters = _check(c, where)
    return c
