"""A band built by hand on multiscale seed 1's count (BEYOND.md, "A band by hand").

Multiscale seed 1's best at generation 50 counts junctions in its slow control neuron c1 and
its frozen lower level turns left when the control neurons are high enough (``clamp``: the
turns with both control neurons held at constants). This adds multiscale-band's two band
neurons to that controller and sets one of them by hand, b = sigmoid(k (t1 - c1)) (tau 1),
the rest of the network unchanged: a second threshold t1 on the count. It feeds c0 with weight
w0 and c1 with w1 (route "control", as multiscale-band's network can), or the lower level as
c0 does, times w0 (route "lower", a connection that network lacks), so that the count does not
hear it, or c0 and c1 only where a junction opens (route "junction", gated by a side sensor).
For each setting it sweeps Figure 5's map over gamma_task(0) (``--grid`` cells a side, one
trial a cell) in the maze and with every corridor doubled, and
records the goals' sequences in the maze map and those kept at both scales (same goal in both
mazes). The genome's weights are in [-5, 5]; k = 20 and w0 = 10 are outside it.

    python examples/beyond/probes/band_by_hand.py [--grid 11] [--json FILE]

(default FILE: results/beyond/diagnosis/band-by-hand.json; about 12 minutes on 2 cores)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from evolve.analysis import _sweep, cell_labels, sequence_grid
from evolve.config import load_config
from evolve.episodes import set_trials
from evolve.pool import SerialPool
from evolve.run import load_run
from khepera_mj.controller import Controller
from khepera_mj.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[3]
RUN = ROOT / "results" / "beyond" / "multiscale" / "seed1" / "best_gen50.json"
BAND = ROOT / "examples" / "beyond" / "multiscale-band.toml"
C0, C1, B0 = 6, 7, 12  # neuron indices: control neurons, the first band neuron
LOWER = slice(0, 6)  # the lower level: motor and lower hidden neurons
SIDE, GATE = 5, 20  # the right side IR sensor (90 degrees), and the weight a junction gate takes
# (route, k, t1, w0, w1): "control", b feeds c0 (w0) and c1 (w1), as multiscale-band's
# network can; "lower", b feeds the lower level as c0 does, times w0 (a connection
# multiscale-band's network lacks), so the count does not hear it; "junction", as "control"
# but b also hears the right side sensor, which reads 0.1-0.5 along a corridor and 0 where a
# junction opens, so b is on only at a junction (IR to the band: another change)
SETTINGS = [("control", 0, 0.3, 0, 0)] + [
    ("control", 5, t, 5, w1) for t in (0.2, 0.3, 0.4) for w1 in (-1, -2)] + [
    ("control", 20, t, w0, w1) for t in (0.25, 0.3, 0.35) for w0 in (5, 10)
    for w1 in (-1, -2, -3)] + [
    ("lower", k, t, w0, 0) for k in (5, 20) for t in (0.25, 0.3, 0.35) for w0 in (0.5, 1)] + [
    ("junction", 20, t, w0, w1) for t in (0.25, 0.35, 0.5) for w0 in (5, 10) for w1 in (0, -2)]


def with_band(src: Controller, arch, route: str, k: float, t1: float, w0: float,
              w1: float) -> Controller:
    c = src.widened(arch)
    W, V, theta = (c.parameters[key] for key in ("W", "V", "theta"))
    W[B0, C1], theta[B0] = -k, k * t1  # b = sigmoid(k (t1 - c1))
    if route == "lower":
        W[LOWER, B0] = w0 * W[LOWER, C0]
    else:
        W[C0, B0], W[C1, B0] = w0, w1
    if route == "junction":  # and on only where the right side sensor sees no wall (< 0.15)
        V[B0, SIDE], theta[B0] = -GATE, k * t1 + GATE * 0.15
    return c


def band_config(own):
    """The run's config with multiscale-band's band neurons, and the connections and IR
    inputs every route needs."""
    band = load_config(BAND).network
    return own.replace(network={"add_groups": band.add_groups, "inputs": ["lower", "band"],
                                "connections": band.connections + [["lower", "band"]]})


def count_at_junctions(src: Controller, own, before: int = 40) -> list[dict]:
    """The count, c1, ``before`` steps ahead of each junction, for each of the run's sets in
    the maze and in the doubled maze (one trial each, as ``khepera render --task-set K
    [--enlarged]``): how far the count drifts with the corridors' length."""
    rows = {}
    for k, name, _, rec in set_trials(own, src, mazes=("maze", "doubled")):
        at = [step for step, kind, _ in rec.events if kind == "junction"]
        rows.setdefault(k, {"set": k})[name] = {"goal": rec.result.get("goal"), "c1": [
            round(float(rec.activity[max(j - before, 0), C1]), 3) for j in at]}
    return list(rows.values())


def goals(labels, reached) -> set[str]:
    return {str(x) for x in np.asarray(labels)[np.asarray(reached)]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=11)
    ap.add_argument("--route", choices=("control", "lower", "junction"),
                    help="only this route's settings")
    ap.add_argument("--json", type=Path,
                    default=ROOT / "results" / "beyond" / "diagnosis" / "band-by-hand.json")
    args = ap.parse_args()
    src, own, lower = load_run(RUN)
    cfg = band_config(own)
    arch = cfg.network.architecture()
    record = {"run": str(RUN.relative_to(ROOT)), "grid": args.grid, "settings": [],
              "count": count_at_junctions(src, own)}
    for row in record["count"]:
        print(f"set {row['set']:>2}: c1 ahead of its junctions "
              + "; ".join(f"{m} {row[m]['goal']} " + " ".join(f"{x:.2f}" for x in row[m]["c1"])
                          for m in ("maze", "doubled")), flush=True)
    with SerialPool() as pool:
        a = np.linspace(0.02, 0.98, 13)  # the turns with the control neurons held
        g0, g1 = np.meshgrid(a, a, indexing="ij")
        held = np.stack([g0.ravel(), g1.ravel()], 1)
        res = _sweep(pool, own, src, lower, len(held),  # the analyses' sweep, for a clamp
                     {"clamp": {"control": held},
                      "select": {"gamma_task0_sets": np.zeros(len(held), int)}}, 0,
                     own.eval.batch_size)
        record["clamp"] = {"values": a.tolist(),
                           "labels": cell_labels(res).reshape(g0.shape).tolist()}
        values = np.linspace(-10, 10, args.grid)
        for route, k, t1, w0, w1 in SETTINGS:
            if args.route and route != args.route:
                continue
            c = with_band(src, arch, route, k, t1, w0, w1)
            (lab, ok), (big, ok2) = (sequence_grid(pool, cfg, c, lower, values, values, 0,
                                                   scale=f) for f in (1.0, 2.0))
            same = (lab == big) & ok & ok2
            row = {"route": route, "k": k, "t1": t1, "w0": w0, "w1": w1,
                   "goals_maze": sorted(goals(lab, ok)), "goals_kept": sorted(goals(lab, same)),
                   "cells_kept": float(same.mean())}
            record["settings"].append(row)
            print(f"{route:>7} k {k:>2} t1 {t1:.2f} w0 {w0:>3} w1 {w1:>2}: maze "
                  f"{' '.join(row['goals_maze'])}; kept {' '.join(row['goals_kept'])} "
                  f"({row['cells_kept']:.0%} of cells)",
                  flush=True)
    atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
