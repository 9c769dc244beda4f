"""A counter fitted by hand to multiscale seed 1's IR (BEYOND.md, multiscale-counter).

Can two CTRNN neurons that hear only the IR inputs and themselves, in the genome's ranges
(weights and biases [-5, 5], tau [1, 100] control steps), count junctions the same way in the
maze and with every corridor doubled? Multiscale seed 1's best at generation 50 is run for
each of its 12 sets in both mazes, trial seeds 0 and 1 (``khepera render --task-set K
[--enlarged] --seed S``), and its IR recorded; a counter that does not feed back leaves those
trials as they are, so the counter is fitted on the recorded IR, open loop. An evolution
strategy (seeded) fits its 24 parameters on trial seed 0 so that, 40 steps ahead of junctions
1, 2 and 3 (0, 1 and 2 junctions passed), one counter neuron's three levels are apart by as many
of their spreads as can be. The counter found is set into multiscale-counter's network on that
controller, with no weight to the control neurons and none from the higher level, quantised
to the genome's levels, and run again in both mazes, both trial seeds (closed loop, so nothing
else changes): the gap between its levels over all 48 trials (> 0: one pair of thresholds
reads the count right in every trial at both scales). It writes the record and that start
controller, from which ``examples/beyond/probes/multiscale-counter-fitted.toml`` evolves:

    python examples/beyond/probes/counter_by_hand.py [--generations 200] [--json FILE]

(default FILE: results/beyond/diagnosis/counter-by-hand.json, the start controller beside it
as counter-by-hand-start.json; about 10 minutes on 2 cores)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from evolve.config import load_config
from evolve.episodes import set_trials
from evolve.evaluate import Evaluator
from evolve.run import load_run
from khepera_mj.controller import Controller, save_controller
from khepera_mj.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[3]
RUN = ROOT / "results" / "beyond" / "multiscale" / "seed1" / "best_gen50.json"
COUNTER = ROOT / "examples" / "beyond" / "multiscale-counter.toml"
AHEAD = 40  # steps ahead of a junction the count is read (the band probe's)
N_PAR = 24  # tau 2, theta 2, W 2 x 2, V 2 x 8


def trials(src: Controller, own, seeds=(0, 1)) -> list[dict]:
    """Each set's trials in the maze and the doubled maze: IR, junction steps, goal."""
    return [{"set": k, "maze": name, "seed": s, "ir": rec.ir,
             "junctions": [t for t, kind, _ in rec.events if kind == "junction"],
             "goal": rec.result.get("goal"), "rec": rec}
            for k, name, s, rec in set_trials(own, src, mazes=("maze", "doubled"), seeds=seeds)]


def decode(x: np.ndarray):
    """(P, 24) in [0, 1] -> tau, theta, W, V of P counters, in the genome's ranges."""
    return (np.exp(x[:, 0:2] * np.log(100.0)), -5 + 10 * x[:, 2:4],
            (-5 + 10 * x[:, 4:8]).reshape(-1, 2, 2), (-5 + 10 * x[:, 8:24]).reshape(-1, 2, 8))


def levels(tau, theta, W, V, ir: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Counter activities (P, trials, 3, 2) at the steps ``at`` (trials, 3), the CTRNN's Euler
    step (khepera_mj.ctrnn), from gamma 0, on IR (trials, T, 8)."""
    g = np.zeros((len(tau), ir.shape[0], 2))
    a = 1 / (1 + np.exp(-(g + theta[:, None])))
    out = np.zeros((len(tau), ir.shape[0], 3, 2))
    for t in range(ir.shape[1]):
        g = g + (np.einsum("pij,pbj->pbi", W, a) + np.einsum("pik,bk->pbi", V, ir[:, t])
                 - g) / tau[:, None]
        a = 1 / (1 + np.exp(-(g + theta[:, None])))
        b, j = np.nonzero(at == t)
        out[:, b, j] = a[:, b]
    return out


def scores(lv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per counter: the separation of the levels (the smaller step between level means over
    the sum of their spreads), the hard gap (the smaller of min(level j+1) - max(level j)),
    and the neuron and sign (+1 rising) that give the separation."""
    sep, gap, which = np.full(len(lv), -np.inf), np.full(len(lv), -np.inf), np.zeros((len(lv), 2))
    for n in range(2):
        for sign in (1, -1):
            v = sign * lv[..., n]
            m, sd = v.mean(1), v.std(1)
            s = np.minimum((m[:, 1] - m[:, 0]) / (sd[:, 0] + sd[:, 1] + 0.01),
                           (m[:, 2] - m[:, 1]) / (sd[:, 1] + sd[:, 2] + 0.01))
            h = np.minimum(v[:, :, 1].min(1) - v[:, :, 0].max(1),
                           v[:, :, 2].min(1) - v[:, :, 1].max(1))
            better = s > sep
            sep[better], gap[better], which[better] = s[better], h[better], (n, sign)
    return sep, gap, which


def fit(ir, at, generations: int, seed: int = 1, population: int = 128, parents: int = 16,
        sigma: float = 0.15, rate: float = 0.3, say=print) -> np.ndarray:
    """A (mu + lambda) evolution strategy over the 24 parameters in [0, 1]."""
    rng = np.random.default_rng(seed)
    x = rng.random((population, N_PAR))
    for gen in range(generations):
        sep = scores(levels(*decode(x), ir, at))[0]
        elite = x[np.argsort(-sep)[:parents]]
        if gen % 20 == 0:
            say(f"generation {gen}: separation {sep.max():.3f}")
        kids = elite[rng.integers(0, parents, population - parents)]
        kids = kids + sigma * rng.standard_normal(kids.shape) * (rng.random(kids.shape) < rate)
        x = np.vstack([elite, np.clip(kids, 0, 1)])
    return x[np.argmax(scores(levels(*decode(x), ir, at))[0])]


def stack(rows):
    T = max(len(r["ir"]) for r in rows)
    ir = np.stack([np.vstack([r["ir"], np.repeat(r["ir"][-1:], T - len(r["ir"]), 0)])
                   for r in rows])
    return ir, np.array([[j - AHEAD for j in r["junctions"]] for r in rows])


def with_counter(src: Controller, own, lower: Controller, x: np.ndarray):
    """multiscale-counter's network on ``own``, and ``src`` with the counter ``x`` in it (no
    weight to the control neurons, none from the higher level), quantised to the genome of that
    network on ``lower``."""
    net = load_config(COUNTER).network
    cfg = own.replace(network={"add_groups": net.add_groups, "inputs": net.inputs,
                               "connections": net.connections})
    arch = cfg.network.architecture()
    tau, theta, W, V = (a[0] for a in decode(x[None]))
    start = src.widened(arch)
    full, c = start.parameters, arch.groups["counter"]
    full["tau"][c], full["theta"][c], full["W"][c, c], full["V"][c] = tau, theta, W, V
    layout = Evaluator(cfg, lower).layout
    quantised = layout.decode(layout.encode(start.parameters))
    return cfg, Controller(arch, src.experiment, quantised, frozen=src.frozen,
                           control_dt=src.control_dt, provenance={
                               "made_by": "examples/beyond/probes/counter_by_hand.py",
                               "from": src.provenance})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=200)
    ap.add_argument("--json", type=Path,
                    default=ROOT / "results" / "beyond" / "diagnosis" / "counter-by-hand.json")
    args = ap.parse_args()
    src, own, lower = load_run(RUN)
    rows = trials(src, own)
    fit_rows = [r for r in rows if r["seed"] == 0]
    x = fit(*stack(fit_rows), args.generations)
    cfg, start = with_counter(src, own, lower, x)
    closed = trials(start, cfg)
    c = start.architecture.groups["counter"]
    lv = np.stack([[r["rec"].activity[j - AHEAD, c] for j in r["junctions"]]
                   for r in closed])[None]
    sep, gap, which = scores(lv)
    n, sign = int(which[0, 0]), int(which[0, 1])
    per = {m: {"min": lv[0, [r["maze"] == m for r in closed], :, n].min(0).round(3).tolist(),
               "max": lv[0, [r["maze"] == m for r in closed], :, n].max(0).round(3).tolist()}
           for m in ("maze", "doubled")}
    same = sum(r["goal"] == q["goal"] for r, q in zip(rows, closed))
    tau, theta, W, V = (np.asarray(v)[0].round(3).tolist() for v in decode(x[None]))
    record = {"run": str(RUN.relative_to(ROOT)), "generations": args.generations,
              "ahead": AHEAD, "counter": {"tau": tau, "theta": theta, "W": W, "V": V},
              "neuron": n, "rising": sign > 0, "separation": float(sep[0]),
              "gap": float(gap[0]), "levels": per, "trials": len(closed),
              "same_goal_as_the_run": same}
    for m in ("maze", "doubled"):
        print(f"{m:>7}: counter {n} ahead of junctions 1-3 in {per[m]['min']} .. {per[m]['max']}")
    print(f"gap {gap[0]:.3f} over {len(closed)} trials (> 0: read right in each); the same goal "
          f"as the run in {same} of {len(closed)}")
    start_path = args.json.with_name(args.json.stem + "-start.json")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    save_controller(start_path, start)
    atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.json} and {start_path}")


if __name__ == "__main__":
    main()
