"""What a seeded variant's added neurons do (BEYOND.md, multiscale-counter): for each task set,
in the maze and with every corridor doubled, the added group's activity, the swing of what it
adds to the control neurons' input over the trial, and the goal with the group's weights to
the control neurons as evolved and cut to 0 (three trial seeds, as ``khepera render --task-set
K [--enlarged] --seed S``). A group whose activity is the same in both mazes is no count of
junctions, and one whose cut changes no goal is not used.

    python examples/beyond/probes/added_neurons.py RUN_DIR_OR_CONTROLLER [--json FILE]

(RUN_DIR: its best_gen50.json; default FILE: results/beyond/diagnosis/NAME-seedS-genG-added-
neurons.json, NAME-seedS from the controller's run, G from its best_genG.json; about two
minutes on 2 cores)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from evolve.episodes import set_trials
from evolve.run import load_run
from khepera_mj.controller import Controller
from khepera_mj.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[3]
SEEDS = (0, 1, 2)


def cut(src: Controller, block: tuple[slice, slice]) -> Controller:
    """``src`` with the weights ``W[block]`` set to 0."""
    p = {k: np.array(v, float) for k, v in src.parameters.items()}
    p["W"][block] = 0.0
    return dataclasses.replace(src, parameters=p)


def probe(src: Controller, own, seeds=SEEDS, sets=None) -> dict:
    group = own.network.add_groups[0][0]
    groups = src.architecture.groups
    block = (groups["control"], groups[group])
    without = cut(src, block)
    w = np.asarray(src.parameters["W"], float)[block]
    rows = []
    trials = {"mazes": ("maze", "doubled"), "seeds": seeds, "sets": sets}
    for (k, name, s, rec), (*_, rec_cut) in zip(set_trials(own, src, **trials),
                                                set_trials(own, without, **trials)):
        if s == seeds[0]:
            act = rec.activity[:, block[1]]
            drive = act @ w.T
            rows.append({"set": k, "maze": name, "goals": [], "goals_cut": [],
                         "max": act.max(0).round(3).tolist(),
                         "mean": act.mean(0).round(3).tolist(),
                         "drive_swing": np.ptp(drive, axis=0).round(3).tolist()})
        rows[-1]["goals"].append(rec.result.get("goal"))
        rows[-1]["goals_cut"].append(rec_cut.result.get("goal"))
    same = sum(x == y for r in rows for x, y in zip(r["goals"], r["goals_cut"]))
    return {"group": group, "weights_to_control": w.round(3).tolist(), "trial_seeds": list(seeds),
            "same_goal_cut": same, "trials": sum(len(r["goals"]) for r in rows), "sets": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    path = args.run / "best_gen50.json" if args.run.is_dir() else args.run
    src, own, _ = load_run(path)
    if not own.network.add_groups:
        raise SystemExit(f"{path}: its network adds no group; give a multiscale-band or "
                         f"multiscale-counter run")
    record = {"controller": str(path)} | probe(src, own)
    for row in record["sets"]:
        print(f"set {row['set']:>2} {row['maze']:>7}: activity max {row['max']}, drive swing "
              f"{row['drive_swing']}, goals {' '.join(map(str, row['goals']))}, cut "
              f"{' '.join(map(str, row['goals_cut']))}")
    print(f"the same goal with the {record['group']} neurons' weights to the control neurons cut "
          f"in {record['same_goal_cut']} of {record['trials']} trials")
    run = src.provenance.get("run", path.parent.name)
    mark = path.stem.removeprefix("best_") if path.stem.startswith("best_gen") else path.stem
    out = args.json or ROOT / "results" / "beyond" / "diagnosis" / f"{run}-{mark}-added-neurons.json"
    atomic_write_text(out, json.dumps(record, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
