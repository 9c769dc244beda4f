"""Cost of one network step for 80 robots (default 12-neuron hierarchical network, 8 IR inputs).

Run: ``/opt/kvenv/bin/python benchmarks/ctrnn_step.py [--robots 80] [--steps 20000]``.
Prints the median over many steps of ``CTRNN.step`` and of ``BatchController.step`` (network
plus motor commands), in microseconds.  Compare with the physics of one 32 ms control step for
80 robots, roughly 80 x 2 x 7.4 us = 1.2 ms (SPEC section 9).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # run from a checkout, installed or not

from khepera_mj.controller import Architecture, BatchController  # noqa: E402
from khepera_mj.genome import GenomeLayout  # noqa: E402


def median_us(fn, inputs: np.ndarray) -> float:
    """Median wall time of ``fn(x)`` over the rows of ``inputs``, in microseconds."""
    times = np.empty(len(inputs))
    clock = time.perf_counter_ns
    for i, x in enumerate(inputs):
        t0 = clock()
        fn(x)
        times[i] = clock() - t0
    return float(np.median(times)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=80)
    ap.add_argument("--steps", type=int, default=20000)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    arch = Architecture()
    layout = GenomeLayout(arch, "eight-goal")
    params = layout.decode_population(rng.integers(0, 2, (args.robots, layout.n_bits), dtype=np.uint8))
    bc = BatchController(arch, params, task_set=rng.integers(0, 12, args.robots))
    ir = rng.uniform(0, 1, (args.steps, args.robots, arch.n_inputs))
    for x in ir[:500]:                                  # warm up
        bc.step(x)
    net_us = median_us(bc.network.step, ir)
    ctl_us = median_us(bc.step, ir)
    print(f"{args.robots} robots, {arch.n} neurons, {arch.n_inputs} inputs, median of {args.steps} steps:")
    print(f"  CTRNN.step            {net_us:7.1f} us")
    print(f"  BatchController.step  {ctl_us:7.1f} us  (network + motor commands)")


if __name__ == "__main__":
    main()
