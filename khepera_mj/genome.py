"""Bit-string genomes for the controller (SPEC section 5): layout, decode, encode.

A genome is a numpy uint8 array of 0/1, ``bits_per_param`` bits (default 8, ours) per free
parameter, plain binary, most significant bit first.  A parameter's integer level
q in [0, 2**bits - 1] maps linearly onto its range, ``lo + (hi - lo) * q / (2**bits - 1)``, or
linearly in log space for ``scale="log"`` (tau); q = 0 gives ``lo`` and the top level ``hi``
exactly.  Default ranges (ours): weights and biases [-5, 5], tau [1, 100] control steps (log),
initial states of parameter sets (``gamma_task0``) [-10, 10].  ``ranges`` maps a kind, or one
block's name (e.g. ``tau_relay``), to its range: a block's own range replaces its kind's.

The genome holds only the free parameters, in named blocks (in this order):
``W_<target>_from_<source>`` for each connected level pair of the architecture,
``V_<level>`` for each level with IR inputs, ``theta_<level>`` (left out for a level whose
biases all come from ``<group>_bias_sets``), ``tau_<level>``, then the parameter sets the
task asks for (``sets``: name -> number of rows, e.g. ``{"control_bias_sets": 2}`` or
``{"gamma_task0_sets": 12}``).  With ``frozen`` (a controller) and ``frozen_blocks`` (block
names, e.g. the lower level and Wc), those blocks are not in the genome: decode copies them
from that controller unchanged (not re-quantised).  Entries that are neither free nor frozen
are 0 (absent connections; theta entries that a bias set replaces).  ``bits_per_param`` may be
1 to 16.

Public API::

    ParamRange(lo, hi, scale="linear" | "log");  DEFAULT_RANGES
    layout = GenomeLayout(architecture, sets={}, *, frozen=None, frozen_blocks=(),
                          bits_per_param=8, ranges=None)
    layout.blocks (Block: name, kind, target, index, shape, offset, n_bits), layout.n_bits
    layout.decode(bits (n_bits,)) -> {"tau", "theta", "W", "V", set name: arrays}
    layout.decode_population(bits (P, n_bits)) -> the same with a leading P axis
    layout.encode(parameters) -> bits (n_bits,) uint8 (nearest level)
    layout.controller(bits, provenance=None, experiment="") -> Controller;  layout.describe()
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from khepera_mj.controller import Architecture, Controller, set_target

__all__ = ["ParamRange", "DEFAULT_RANGES", "Block", "GenomeLayout"]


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


def _as_range(v: Any) -> ParamRange:
    if isinstance(v, ParamRange):
        return v
    if isinstance(v, Mapping):
        return ParamRange(float(v["lo"]), float(v["hi"]), v.get("scale", "linear"))
    return ParamRange(*v)


def _resolve_ranges(ranges: Mapping[str, Any] | None, blocks: Sequence[str]) -> dict[str, ParamRange]:
    """Kind -> range, defaults filled, and block name -> range for the blocks given one."""
    out = dict(DEFAULT_RANGES)
    for k, v in (ranges or {}).items():
        if k not in DEFAULT_RANGES and k not in blocks:
            raise ValueError(f"ranges has unknown key {k!r}, expected a kind ({', '.join(DEFAULT_RANGES)}) "
                             f"or a genome block ({', '.join(blocks)})")
        try:
            out[k] = _as_range(v)
        except (TypeError, ValueError) as e:
            raise ValueError(f"ranges {k!r}: {e}") from None
    for k in ("tau", *(b for b in blocks if b.startswith("tau_") and b in out)):
        if out[k].lo < 1.0:
            raise ValueError(f"ranges {k!r} starts at {out[k].lo!r}, expected >= 1 (Euler, dt = 1 step)")
    return out


def _block_index(arch: Architecture, name: str) -> tuple[str, tuple[slice, ...]]:
    """(target parameter, index) of a W_/V_/theta_/tau_ block named for ``arch``'s levels."""
    lv = arch.levels
    kind, _, rest = name.partition("_")
    if kind == "W":
        target, _, source = rest.partition("_from_")
        return "W", (lv[target], lv[source])
    if kind == "V":
        return "V", (lv[rest], slice(None))
    return kind, (lv[rest],)


class GenomeLayout:
    """Where each free parameter lives in the bit string (see module doc)."""

    def __init__(self, architecture: Architecture, sets: Mapping[str, int] | None = None, *,
                 frozen: Controller | None = None, frozen_blocks: Sequence[str] = (),
                 bits_per_param: int = 8, ranges: Mapping[str, Any] | None = None) -> None:
        arch = self.architecture = architecture
        sets = dict(sets or {})
        if not (isinstance(bits_per_param, int) and 1 <= bits_per_param <= 16):
            raise ValueError(f"bits_per_param is {bits_per_param!r}, expected an integer in [1, 16]")
        self.bits_per_param = bits_per_param
        lv, n = arch.levels, arch.n
        size = {k: s.stop - s.start for k, s in lv.items()}
        biased: set[str] = set()
        set_specs = []
        for name, count in sets.items():
            target = set_target(name)
            if target is None:
                raise ValueError(f"parameter set {name!r}: name it <group>_bias_sets or "
                                 f"gamma_<group>0_sets")
            kind, group = target
            if arch.size(group) < 1 or not isinstance(count, int) or count < 1:
                raise ValueError(f"parameter set {name!r} needs a group {group!r} of at least one "
                                 f"neuron and a count >= 1 (got {arch.size(group)} neurons, "
                                 f"count {count!r})")
            if kind == "theta":
                biased.add(group)
            set_specs.append((name, "bias" if kind == "theta" else "gamma_task0", name,
                              (slice(None), slice(None)), (count, arch.size(group))))
        specs: list[tuple[str, str, str, tuple[slice, ...], tuple[int, ...]]] = []
        for t, s in arch.connections:
            specs.append((f"W_{t}_from_{s}", "weight", "W", (lv[t], lv[s]), (size[t], size[s])))
        for t in arch.inputs:
            specs.append((f"V_{t}", "weight", "V", (lv[t], slice(None)), (size[t], arch.n_inputs)))
        for t in lv:
            in_level = [g.name for g in arch.neurons if g.level == t and g.size]
            if not (in_level and set(in_level) <= biased):
                specs.append((f"theta_{t}", "bias", "theta", (lv[t],), (size[t],)))
        for t in lv:
            specs.append((f"tau_{t}", "tau", "tau", (lv[t],), (size[t],)))
        specs += set_specs
        self.ranges = _resolve_ranges(ranges, [sp[0] for sp in specs])
        self.set_names = tuple(sets)
        self._template = {"tau": np.ones(n), "theta": np.zeros(n), "W": np.zeros((n, n)),
                          "V": np.zeros((n, arch.n_inputs))}
        for name, _, _, _, shape in set_specs:
            self._template[name] = np.zeros(shape)
        self.frozen_info: dict[str, Any] | None = None
        self.frozen_blocks: tuple[str, ...] = ()
        if frozen is not None:
            self._copy_frozen(frozen, tuple(frozen_blocks), {sp[0]: sp[4] for sp in specs})
        elif frozen_blocks:
            raise ValueError(f"frozen blocks {', '.join(frozen_blocks)} need the controller to "
                             f"copy them from")
        blocks, offset = [], 0
        for name, kind, target, index, shape in specs:
            if name in self.frozen_blocks or 0 in shape:
                continue
            nb = int(np.prod(shape)) * bits_per_param
            blocks.append(Block(name, kind, target, index, shape, offset, nb,
                                self.range_of(name, kind).levels(bits_per_param)))
            offset += nb
        self.blocks: tuple[Block, ...] = tuple(blocks)
        self.n_bits = offset
        self.n_params = offset // bits_per_param
        self._shifts = np.arange(bits_per_param - 1, -1, -1, dtype=np.int64)  # MSB first
        self._powers = np.int64(1) << self._shifts

    def range_of(self, block: str, kind: str) -> ParamRange:
        """The decoding range of the block named ``block`` (its own, else its kind's)."""
        return self.ranges.get(block, self.ranges[kind])

    def _copy_frozen(self, frozen: Controller, names: tuple[str, ...],
                     shapes: dict[str, tuple[int, ...]]) -> None:
        if not names:
            raise ValueError("a frozen controller was given but no blocks to freeze")
        a, f = self.architecture, frozen.architecture
        for name in names:
            if name not in shapes:
                raise ValueError(f"frozen block {name!r} is not a block of this architecture "
                                 f"({', '.join(shapes)})")
            target, index = _block_index(a, name)
            try:
                _, src_index = _block_index(f, name)
                src = np.asarray(frozen.parameters[target], dtype=np.float64)[src_index]
            except KeyError:
                src = None
            if src is None or src.shape != shapes[name]:
                raise ValueError(f"the frozen controller's block {name!r} does not fit this "
                                 f"architecture (expected shape {shapes[name]})")
            self._template[target][index] = src
        self.frozen_blocks = names
        self.frozen_info = {"blocks": list(names), "source_experiment": frozen.experiment,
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
            for name in self.frozen_blocks:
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
            q[start:start + blk.size] = self.range_of(blk.name, blk.kind).quantise(x.ravel(), b)
        return ((q[:, None] >> self._shifts) & 1).astype(np.uint8).ravel()

    def seed(self, population: np.ndarray, controller: Controller, names: Sequence[str]
             ) -> np.ndarray:
        """``population`` (P, n_bits) with the blocks ``names`` of every genome set to the
        nearest levels of ``controller``'s values (a curriculum: start from an evolved part).
        A set of biases ``<group>_bias_sets`` the controller lacks starts every row at the
        controller's own bias of that group (so the start runs as the controller did)."""
        out = np.array(population, dtype=np.uint8, copy=True)
        by_name = {blk.name: blk for blk in self.blocks}
        b = self.bits_per_param
        for name in names:
            blk = by_name.get(name)
            if blk is None:
                raise ValueError(f"seed block {name!r} is not a free block of this genome "
                                 f"({', '.join(by_name)})")
            if name in self.set_names:  # a parameter set: the controller's own, by its name
                x = self._seed_set(controller, name, blk.shape[0])
            else:
                target, index = _block_index(controller.architecture, name)
                x = np.asarray(controller.parameters[target], dtype=np.float64)[index]
            if x.shape != blk.shape:
                raise ValueError(f"the seeding controller's block {name!r} has shape {x.shape}, "
                                 f"this genome's {blk.shape}")
            q = self.range_of(blk.name, blk.kind).quantise(x.ravel(), b)
            out[:, blk.offset:blk.offset + blk.n_bits] = \
                ((q[:, None] >> self._shifts) & 1).astype(np.uint8).ravel()
        return out

    @staticmethod
    def _seed_set(controller: Controller, name: str, rows: int) -> np.ndarray:
        if name in controller.parameters:
            return np.asarray(controller.parameters[name], dtype=np.float64)
        kind, group = set_target(name)
        groups = controller.architecture.groups
        if kind != "theta" or group not in groups:
            raise ValueError(f"the seeding controller has no parameter set {name!r}"
                             + (f" and no group {group!r} whose bias could start it"
                                if kind == "theta" else ""))
        bias = np.asarray(controller.parameters["theta"], dtype=np.float64)[groups[group]]
        return np.tile(bias, (rows, 1))

    def controller(self, bits: np.ndarray, provenance: Mapping[str, Any] | None = None,
                   experiment: str = "", control_dt: float = 0.032) -> Controller:
        """Decode one genome into a Controller ready for ``save_controller``; ``experiment``
        labels it with the task that made it, ``control_dt`` (s) is the step it runs at."""
        return Controller(self.architecture, experiment, self.decode(bits),
                          frozen=self.frozen_info, provenance=dict(provenance or {}),
                          control_dt=control_dt)

    def describe(self) -> str:
        """One line per block: name, shape, range, scale, bit offset, bits; then the total."""
        lines = [f"{'block':26} {'shape':9} {'range':14} {'scale':6} {'offset':>6} {'bits':>5}"]
        for blk in self.blocks:
            r = self.range_of(blk.name, blk.kind)
            lines.append(f"{blk.name:26} {str(blk.shape):9} {f'[{r.lo:g}, {r.hi:g}]':14} {r.scale:6} "
                         f"{blk.offset:6d} {blk.n_bits:5d}")
        frozen = f", frozen: {', '.join(self.frozen_blocks)}" if self.frozen_info else ""
        lines.append(f"total {self.n_params} parameters, {self.n_bits} bits{frozen}")
        return "\n".join(lines)
