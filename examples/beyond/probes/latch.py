"""Why four: the latch (BEYOND.md). Does a run forget its task set once it has turned?

Two parts. From the retention records (no simulation): every run's stable goals at generation
50 and how many times each switches direction (LRL and RLR switch twice; LLL none). Then, for
each run given, each task set's trial in the maze (trial seed 0, as ``khepera render --task-set
K``): its turns, and the state of its control and higher levels ``AHEAD`` steps before each
junction. The sets are grouped by the turns taken so far; for each group, the turns still to
come and the spread of that state over the group (the largest difference, in any neuron,
between two of its sets). A group of two or more sets whose spread is below ``SAME`` has
forgotten which set it is: the same state gives the same turns from there on. A run whose sets
reach one state after their first turn one way can only go on that way from there. And the
sets whose state moves by more than ``MOVES`` (in any neuron) from ahead of the second
junction to ahead of the third: a set whose state does not move there turns at the third
junction as it did at the second, so a run none of whose sets moves there counts no junction
after its first turn (BEYOND.md, Why four: two halves).

    python examples/beyond/probes/latch.py [RUN ...] [--json FILE] [--plot PNG]

(RUN: a run folder, its best_gen50.json, or a controller; default: the top-down baseline's
seeds 1-5 and every multiscale-family run with a retention record at generation 50; default
FILE results/beyond/diagnosis/latch.json, PNG docs/figures/beyond_latch.png, drawn for the
first run and the first multiscale-family run after it; about five minutes on 2 cores)
"""
from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from evolve.episodes import set_trials
from evolve.run import load_run
from khepera_mj.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[3]
AHEAD = 40  # steps before a junction the state is read (the other probes')
SAME = 0.05  # a group's spread below this: one state
MOVES = 0.1  # a set whose state moves more than this from one junction to the next: a count
RETENTION = ROOT / "results" / "beyond" / "retention"


def switches(goal: str) -> int:
    return sum(a != b for a, b in zip(goal, goal[1:]))


def stable_goals() -> dict[str, list[str]]:
    """{run name: its stable goals at generation 50}, from the retention records."""
    out = {}
    for path in sorted(RETENTION.glob("*-gen50.json")):
        record = json.loads(path.read_text())
        if "sets" in record:  # a run with no stable set records an error instead
            out[path.stem.removesuffix("-gen50")] = sorted({s["original"]
                                                            for s in record["sets"]})
    return out


def default_runs() -> list[Path]:
    runs = [ROOT / "results" / "study" / "exp2" / f"seed{s}" for s in range(1, 6)]
    for name in sorted(stable_goals(), key=lambda n: (not n.startswith("multiscale-seed"), n)):
        variant, _, seed = name.rpartition("-seed")
        if variant.startswith("multiscale"):  # multiscale's own first: the figure draws two
            runs.append(ROOT / "results" / "beyond" / variant / f"seed{seed}")
    return runs


def trips(src, own) -> list[dict]:
    """Each set's trial in the maze: its goal (a string of turns, one a junction it passed)
    and the control and higher levels' state ahead of each junction."""
    groups = src.architecture.groups
    upper = np.r_[groups["control"], groups["task"], groups["higher_hidden"]]
    out = []
    for k, _, _, rec in set_trials(own, src):
        at = [t for t, kind, _ in rec.events if kind == "junction"]
        turns = rec.result.get("goal") or ""
        out.append({"set": k, "turns": turns, "junctions": at, "activity": rec.activity[:, upper],
                    "state": [rec.activity[max(j - AHEAD, 0), upper] for j in at]})
    return out


def groups_after_turns(rows: list[dict]) -> list[dict]:
    """For each history of turns (up to the last junction but one), the sets that took it and
    reached the next junction: their turns still to come and their state's spread there."""
    out = []
    for j in range(1, max(len(r["turns"]) for r in rows)):
        for hist in sorted({r["turns"][:j] for r in rows if len(r["turns"]) > j}):
            grp = [r for r in rows if r["turns"][:j] == hist and len(r["state"]) > j]
            spread = max((float(np.abs(a["state"][j] - b["state"][j]).max())
                          for a, b in itertools.combinations(grp, 2)), default=0.0)
            out.append({"after": hist, "sets": len(grp), "spread": round(spread, 3),
                        "futures": sorted({r["turns"][j:] for r in grp})})
    return out


def probe(path: Path) -> tuple[dict, list[dict]]:
    src, own, _ = load_run(path)
    rows = trips(src, own)
    grp = groups_after_turns(rows)
    forgot = [g["after"] for g in grp if g["sets"] > 1 and g["spread"] < SAME]
    late = [r for r in rows if len(r["state"]) > 2]
    moved = [r["set"] for r in late if np.abs(r["state"][2] - r["state"][1]).max() > MOVES]
    return {"controller": str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
            "goals": [r["turns"] for r in rows], "groups": grp, "forgotten_after": forgot,
            "forgotten_after_first_turn": [h for h in forgot if len(h) == 1],
            "two_switch_goals": sum(switches(r["turns"]) == 2 for r in rows),
            "moves_after_second_junction": moved, "reach_third_junction": len(late)}, rows


def run_name(path: Path) -> str:
    """``results/study/exp2/seed1/best_gen50.json`` -> ``baseline seed1``; a variant's the same."""
    run = path.parent
    return f"{'baseline' if run.parent.name == 'exp2' else run.parent.name} {run.name}"


def plot(runs: list[tuple[str, list[dict]]], png: Path) -> None:
    """Each run's sets' control and higher state over the trip, on the state's first principal
    component over that run's trips: grey before the first junction, then blue after a left
    turn and red after a right one (dots: junctions). Lines that merge are sets that forgot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 3.8), squeeze=False)
    colour = {"L": "tab:blue", "R": "tab:red"}
    for ax, (name, rows) in zip(axes[0], runs):
        flat = np.vstack([r["activity"] for r in rows])
        mean = flat.mean(0)
        pc = np.linalg.svd(flat - mean, full_matrices=False)[2][0]
        for r in rows:
            y = (r["activity"] - mean) @ pc
            cuts = [0] + r["junctions"] + [len(y)]
            for i, (a, b) in enumerate(zip(cuts, cuts[1:])):
                turn = r["turns"][i - 1] if 0 < i <= len(r["turns"]) else ""
                ax.plot(range(a, min(b + 1, len(y))), y[a:b + 1], lw=1, alpha=0.8,
                        color=colour.get(turn, "grey"))
            ax.plot(r["junctions"], y[r["junctions"]], "o", color="k", ms=2.5)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step (maze, trial seed 0)")
    axes[0][0].set_ylabel("control and higher state, first PC")
    for turn, c in colour.items():
        axes[0][0].plot([], [], color=c, label=f"after a turn {turn}")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(png)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="*")
    ap.add_argument("--json", type=Path,
                    default=ROOT / "results" / "beyond" / "diagnosis" / "latch.json")
    ap.add_argument("--plot", type=Path, default=ROOT / "docs" / "figures" / "beyond_latch.png")
    args = ap.parse_args()
    table = stable_goals()
    for name, goals in table.items():
        print(f"{name:>40}: stable {' '.join(goals)}; switching twice: "
              f"{sum(switches(g) == 2 for g in goals)}")
    record = {"ahead": AHEAD, "same": SAME, "stable_goals_gen50": table, "runs": []}
    drawn = []
    for run in [r.resolve() for r in args.runs] or default_runs():
        path = run / "best_gen50.json" if run.is_dir() else run
        row, rows = probe(path)
        record["runs"].append(row)
        if not drawn or (len(drawn) == 1 and run_name(path).startswith("multiscale")):
            drawn.append((f"{run_name(path)}: one state after "
                          f"{', '.join(row['forgotten_after']) or 'no turns'}", rows))
        print(f"{row['controller']}: one state after {', '.join(row['forgotten_after']) or '-'}; "
              f"moves between the second and third junctions in "
              f"{len(row['moves_after_second_junction'])} of {row['reach_third_junction']} sets; "
              + "; ".join(f"after {g['after']} {g['sets']} sets, spread {g['spread']:.3f}, "
                          f"then {'/'.join(g['futures'])}" for g in row["groups"]), flush=True)
    first = [r for r in record["runs"] if r["forgotten_after_first_turn"]]
    print(f"one state after the first turn (two or more sets): {len(first)} of "
          f"{len(record['runs'])} runs: "
          + ", ".join(run_name(Path(r["controller"])) for r in first))
    atomic_write_text(args.json, json.dumps(record, indent=1) + "\n")
    plot(drawn, args.plot)
    print(f"wrote {args.json} and {args.plot}")


if __name__ == "__main__":
    main()
