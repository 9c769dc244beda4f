"""Bit-string genomes for the controller (SPEC section 5): layout, decode, encode.

A genome is a numpy uint8 array of 0/1, ``bits_per_param`` bits (default 8, ours) per free
parameter, plain binary, most significant bit first.  A parameter's integer level
q in [0, 2**bits - 1] maps linearly onto its range, ``lo + (hi - lo) * q / (2**bits - 1)``, or
linearly in log space for ``scale="log"`` (tau); q = 0 gives ``lo`` and the top level ``hi``
exactly.  Default ranges (ours): weights and biases [-5, 5], tau [1, 100] control steps (log),
gamma_task(0) [-10, 10].

The genome holds only the free parameters of an experiment, in named blocks (in this order):
``W_<target>_from_<source>`` for each connected level pair (levels lower, control, higher),
``V_<level>`` for each level with IR inputs, ``theta_<level>``, ``tau_<level>``, then the
experiment's sets.  Experiment 1 (``"tmaze"``): every block, except that the control biases
are ``control_bias_sets`` (2, n_control) (0 = left, 1 = right) instead of ``theta_control``.
Experiment 2 (``"eight-goal"``): every block plus ``gamma_task0_sets`` (12, n_task); with
``frozen`` (an experiment-1 Controller) the lower level and Wc (``FROZEN_BLOCKS``) are not in
the genome: decode copies them from that controller unchanged (not re-quantised).  Entries
that are neither free nor frozen are 0 (absent connections; theta's control entries in
experiment 1, which the chosen bias set replaces).  ``bits_per_param`` may be 1 to 16.

Public API::

    ParamRange(lo, hi, scale="linear" | "log");  DEFAULT_RANGES
    layout = GenomeLayout(architecture, experiment, *, frozen=None, bits_per_param=8,
                          ranges=None, n_bias_sets=2, n_task_sets=12)
    layout.blocks (Block: name, kind, target, index, shape, offset, n_bits), layout.n_bits
    layout.decode(bits (n_bits,)) -> {"tau", "theta", "W", "V", set name: arrays}
    layout.decode_population(bits (P, n_bits)) -> the same with a leading P axis
    layout.encode(parameters) -> bits (n_bits,) uint8 (nearest level)
    layout.controller(bits, provenance=None) -> Controller;  layout.describe() -> str
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from khepera_mj.controller import LEVELS, Architecture, Controller

__all__ = ["ParamRange", "DEFAULT_RANGES", "Block", "GenomeLayout", "FROZEN_BLOCKS"]


@dataclass(frozen=True)
class ParamRange:
    """Decoding range [lo, hi] of one kind of parameter; ``scale`` "linear" or "log"."""

    lo: float
    hi: float
    scale: str = "linear"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"range [{self.lo!r}, {self.hi!r}] must be finite with lo < hi")
        if self.scale not in ("linear", "log"):
            raise ValueError(f"range scale is {self.scale!r}, expected 'linear' or 'log'")
        if self.scale == "log" and self.lo <= 0:
            raise ValueError(f"log-scale range needs lo > 0, got {self.lo!r}")

    def levels(self, bits: int) -> np.ndarray:
        """All 2**bits decoded values, ascending, ends exactly lo and hi."""
        if self.scale == "log":
            v = np.exp(np.linspace(math.log(self.lo), math.log(self.hi), 2 ** bits))
        else:
            v = np.linspace(self.lo, self.hi, 2 ** bits)
        v[0], v[-1] = self.lo, self.hi
        return v

    def quantise(self, x: np.ndarray, bits: int) -> np.ndarray:
        """Nearest level index (int64) of each value (log space for "log"); clipped to the range."""
        top = 2 ** bits - 1
        if self.scale == "log":
            f = (np.log(np.maximum(x, self.lo)) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        else:
            f = (x - self.lo) / (self.hi - self.lo)
        return np.clip(np.rint(f * top), 0, top).astype(np.int64)


DEFAULT_RANGES: dict[str, ParamRange] = {
    "weight": ParamRange(-5.0, 5.0),
    "bias": ParamRange(-5.0, 5.0),
    "tau": ParamRange(1.0, 100.0, "log"),
    "gamma_task0": ParamRange(-10.0, 10.0),
}

#: Experiment 2 blocks copied from the experiment-1 controller: lower level and Wc.
FROZEN_BLOCKS = ("W_lower_from_lower", "W_lower_from_control", "W_control_from_lower",
                 "V_lower", "theta_lower", "tau_lower")


@dataclass(frozen=True)
class Block:
    """One named block of parameters: ``target[index]`` of shape ``shape``, genome bits
    ``[offset, offset + n_bits)``, decoded in range ``kind`` (key of the ranges)."""

    name: str
    kind: str
    target: str
    index: tuple[slice, ...]
    shape: tuple[int, ...]
    offset: int
    n_bits: int
    levels: np.ndarray = field(repr=False, compare=False)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


def _resolve_ranges(ranges: Mapping[str, Any] | None) -> dict[str, ParamRange]:
    out = dict(DEFAULT_RANGES)
    for k, v in (ranges or {}).items():
        if k not in DEFAULT_RANGES:
            raise ValueError(f"ranges has unknown key {k!r}, expected some of {', '.join(DEFAULT_RANGES)}")
        if isinstance(v, ParamRange):
            out[k] = v
        elif isinstance(v, Mapping):
            out[k] = ParamRange(float(v["lo"]), float(v["hi"]), v.get("scale", "linear"))
        else:
            out[k] = ParamRange(*v)
    if out["tau"].lo < 1.0:
        raise ValueError(f"ranges 'tau' starts at {out['tau'].lo!r}, expected >= 1 (Euler, dt = 1 step)")
    return out


def _block_index(arch: Architecture, name: str) -> tuple[str, tuple[slice, ...]]:
    """(target parameter, index) of a W_/V_/theta_/tau_ block named for ``arch``'s levels."""
    lv = arch.levels
    parts = name.split("_")
    if parts[0] == "W":
        return "W", (lv[parts[1]], lv[parts[3]])
    if parts[0] == "V":
        return "V", (lv[parts[1]], slice(None))
    return parts[0], (lv[parts[1]],)


class GenomeLayout:
    """Where each free parameter of ``experiment`` lives in the bit string (see module doc)."""

    def __init__(self, architecture: Architecture, experiment: str, *, frozen: Controller | None = None,
                 bits_per_param: int = 8, ranges: Mapping[str, Any] | None = None,
                 n_bias_sets: int = 2, n_task_sets: int = 12) -> None:
        arch = self.architecture = architecture
        if experiment not in ("tmaze", "eight-goal"):
            raise ValueError(f"experiment is {experiment!r}, expected 'tmaze' or 'eight-goal'")
        if not (isinstance(bits_per_param, int) and 1 <= bits_per_param <= 16):
            raise ValueError(f"bits_per_param is {bits_per_param!r}, expected an integer in [1, 16]")
        if experiment == "tmaze" and (arch.n_control < 1 or n_bias_sets < 1):
            raise ValueError("experiment 'tmaze' needs n_control >= 1 and n_bias_sets >= 1")
        if experiment == "eight-goal" and (arch.n_task < 1 or n_task_sets < 1):
            raise ValueError("experiment 'eight-goal' needs n_task >= 1 and n_task_sets >= 1")
        if frozen is not None and experiment != "eight-goal":
            raise ValueError("frozen parameters are only for experiment 'eight-goal'")
        self.experiment, self.bits_per_param = experiment, bits_per_param
        self.ranges = _resolve_ranges(ranges)
        lv, n = arch.levels, arch.n
        size = {k: s.stop - s.start for k, s in lv.items()}
        specs: list[tuple[str, str, str, tuple[slice, ...], tuple[int, ...]]] = []
        for t, s in arch.connections:
            specs.append((f"W_{t}_from_{s}", "weight", "W", (lv[t], lv[s]), (size[t], size[s])))
        for t in arch.input_levels:
            specs.append((f"V_{t}", "weight", "V", (lv[t], slice(None)), (size[t], arch.n_inputs)))
        for t in LEVELS:
            if not (experiment == "tmaze" and t == "control"):
                specs.append((f"theta_{t}", "bias", "theta", (lv[t],), (size[t],)))
        for t in LEVELS:
            specs.append((f"tau_{t}", "tau", "tau", (lv[t],), (size[t],)))
        if experiment == "tmaze":
            self.set_key, set_kind, set_shape = "control_bias_sets", "bias", (n_bias_sets, arch.n_control)
        else:
            self.set_key, set_kind, set_shape = "gamma_task0_sets", "gamma_task0", (n_task_sets, arch.n_task)
        specs.append((self.set_key, set_kind, self.set_key, (slice(None), slice(None)), set_shape))
        self._template = {"tau": np.ones(n), "theta": np.zeros(n), "W": np.zeros((n, n)),
                          "V": np.zeros((n, arch.n_inputs)), self.set_key: np.zeros(set_shape)}
        self.frozen_info: dict[str, Any] | None = None
        frozen_names: set[str] = set()
        if frozen is not None:
            self._copy_frozen(frozen)
            frozen_names = set(FROZEN_BLOCKS)
        blocks, offset = [], 0
        for name, kind, target, index, shape in specs:
            if name in frozen_names or 0 in shape:
                continue
            nb = int(np.prod(shape)) * bits_per_param
            blocks.append(Block(name, kind, target, index, shape, offset, nb,
                                self.ranges[kind].levels(bits_per_param)))
            offset += nb
        self.blocks: tuple[Block, ...] = tuple(blocks)
        self.n_bits = offset
        self.n_params = offset // bits_per_param
        self._shifts = np.arange(bits_per_param - 1, -1, -1, dtype=np.int64)  # MSB first
        self._powers = np.int64(1) << self._shifts

    def _copy_frozen(self, frozen: Controller) -> None:
        a, f = self.architecture, frozen.architecture
        if a.connectivity != "hierarchical" or f.connectivity != "hierarchical":
            raise ValueError("a frozen lower level needs hierarchical connectivity in both controllers")
        for k in ("n_motor", "n_lower_hidden", "n_control", "n_inputs"):
            if getattr(a, k) != getattr(f, k):
                raise ValueError(f"frozen controller has {k} = {getattr(f, k)}, this architecture {getattr(a, k)}")
        for name in FROZEN_BLOCKS:
            target, index = _block_index(a, name)
            _, src_index = _block_index(f, name)
            self._template[target][index] = np.asarray(frozen.parameters[target], dtype=np.float64)[src_index]
        self.frozen_info = {"blocks": list(FROZEN_BLOCKS), "source_experiment": frozen.experiment,
                            "source_provenance": dict(frozen.provenance)}

    def _check_bits(self, bits: np.ndarray, ndim: int) -> np.ndarray:
        bits = np.asarray(bits)
        if bits.ndim != ndim or bits.shape[-1] != self.n_bits:
            want = f"({self.n_bits},)" if ndim == 1 else f"(P, {self.n_bits})"
            raise ValueError(f"genome has shape {bits.shape}, expected {want}")
        if bits.size and (bits.min() < 0 or bits.max() > 1):
            raise ValueError("genome bits must be 0 or 1")
        return bits

    def decode_population(self, bits: np.ndarray) -> dict[str, np.ndarray]:
        """Genomes (P, n_bits) -> parameter arrays with a leading P axis (frozen blocks copied)."""
        bits = self._check_bits(bits, 2)
        P, b = bits.shape[0], self.bits_per_param
        q = bits.reshape(P, self.n_params, b).astype(np.int64) @ self._powers
        out = {k: np.repeat(v[None], P, axis=0) for k, v in self._template.items()}
        for blk in self.blocks:
            start = blk.offset // b
            vals = blk.levels[q[:, start:start + blk.size]].reshape((P,) + blk.shape)
            out[blk.target][(slice(None),) + blk.index] = vals
        return out

    def decode(self, bits: np.ndarray) -> dict[str, np.ndarray]:
        """One genome (n_bits,) -> parameters {"tau", "theta", "W", "V", set name}."""
        bits = self._check_bits(bits, 1)
        return {k: v[0] for k, v in self.decode_population(bits[None]).items()}

    def encode(self, parameters: Mapping[str, np.ndarray]) -> np.ndarray:
        """Parameters (as decode returns) -> genome (n_bits,) uint8, each value's nearest level.

        Raises ValueError if a frozen block differs from the frozen controller's."""
        if self.frozen_info is not None:
            for name in FROZEN_BLOCKS:
                target, index = _block_index(self.architecture, name)
                if not np.array_equal(np.asarray(parameters[target])[index], self._template[target][index]):
                    raise ValueError(f"parameters' frozen block {name!r} differs from the frozen controller's")
        q = np.empty(self.n_params, dtype=np.int64)
        b = self.bits_per_param
        for blk in self.blocks:
            x = np.asarray(parameters[blk.target], dtype=np.float64)[blk.index]
            if x.shape != blk.shape or not np.all(np.isfinite(x)):
                raise ValueError(f"block {blk.name!r} has shape {x.shape} or non-finite values, "
                                 f"expected finite values of shape {blk.shape}")
            start = blk.offset // b
            q[start:start + blk.size] = self.ranges[blk.kind].quantise(x.ravel(), b)
        return ((q[:, None] >> self._shifts) & 1).astype(np.uint8).ravel()

    def controller(self, bits: np.ndarray, provenance: Mapping[str, Any] | None = None) -> Controller:
        """Decode one genome into a Controller ready for ``save_controller``."""
        return Controller(self.architecture, self.experiment, self.decode(bits),
                          frozen=self.frozen_info, provenance=dict(provenance or {}))

    def describe(self) -> str:
        """One line per block: name, shape, range, scale, bit offset, bits; then the total."""
        lines = [f"{'block':26} {'shape':9} {'range':14} {'scale':6} {'offset':>6} {'bits':>5}"]
        for blk in self.blocks:
            r = self.ranges[blk.kind]
            lines.append(f"{blk.name:26} {str(blk.shape):9} {f'[{r.lo:g}, {r.hi:g}]':14} {r.scale:6} "
                         f"{blk.offset:6d} {blk.n_bits:5d}")
        frozen = f", frozen: {', '.join(FROZEN_BLOCKS)}" if self.frozen_info else ""
        lines.append(f"total {self.n_params} parameters, {self.n_bits} bits{frozen}")
        return "\n".join(lines)
