"""``khepera analyze pick``: a run's kept controller chosen again, by re-evaluation.

A generation's best is the individual with the highest fitness on one evaluation (the task's
trials a set, once), so the kept controller is the luckiest of a population's draws, often a
loose one (BEYOND.md, Generation 200). This takes the ``top`` fittest of a run's last evaluated
generation (its checkpoint's), scores each ``evaluations`` times as evolution does, on trials
of their own (seed purpose ``PICK``, which neither evolution nor the post-evaluation draws), and
keeps the one with the highest mean: ``RUN/picked_genG.json``, a controller that every analysis
takes. The run itself is left as it is, and evolution never sees the pick."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from khepera_mj.controller import save_controller
from khepera_mj.files import atomic_write_text
from evolve.analysis import refuse_existing
from evolve.evaluate import PICK
from evolve.run import Run, RunError

TOP, EVALUATIONS = 10, 10  # the defaults: the ten fittest, each scored ten times


def output_paths(run_dir: Path, generation: int, out=None, json_path=None) -> list[Path]:
    """The figure (default RUN/pick_genG.png), the numbers (RUN/pick_genG.json) and the
    controller (always RUN/picked_genG.json: its config and lower level are the run's)."""
    tag = f"_gen{generation}"
    return [Path(out) if out else run_dir / f"pick{tag}.png",
            Path(json_path) if json_path else run_dir / f"pick{tag}.json",
            run_dir / f"picked{tag}.json"]


def pick(run_dir: str | Path, pool, *, top: int = TOP, evaluations: int = EVALUATIONS,
         out=None, json_path=None, force: bool = False,
         progress: str | None = None) -> tuple[dict, str, list[Path]]:
    """Re-pick a run's kept controller (see the module); returns (the record, a one-line
    summary, the files written). Files that exist are refused unless ``force``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir}: pick takes a run folder (its checkpoint holds the "
                       f"generation it picks from), not a controller file")
    run = Run.open(run_dir)
    population, fitness = run.last_evaluated()
    generation = run.state.generation  # generations evaluated; the last is generation - 1
    paths = output_paths(run_dir, generation, out, json_path)
    refuse_existing(paths, force)
    ranks = run.ga.ranking(fitness)[:top]
    scores = np.empty((evaluations, len(ranks)))
    for e in tqdm(range(evaluations), desc=progress, unit="evaluation", disable=not progress):
        scores[e] = run.evaluate(pool, population[ranks], e, purpose=PICK)[0]
    mean = scores.mean(axis=0)
    best = int(np.argmax(mean))  # among equal means, the one evolution ranked higher
    controller = run.individual(int(ranks[best]))
    candidates = [{"rank": r, "individual": int(i), "fitness": float(fitness[i]),
                   "mean": float(m), "sd": float(s)}
                  for r, (i, m, s) in enumerate(zip(ranks, mean, scores.std(axis=0)))]
    record = {"run": str(run_dir), "name": controller.provenance["run"],
              "generation": generation - 1, "top": len(ranks),
              "evaluations": evaluations, "trials_per_set": run.task.trials,
              "candidates": candidates, "picked": candidates[best],
              "controller": str(paths[2])}
    from replay.plots import plot_pick  # lazy (replay/plots.py)
    plot_pick(record, paths[0])
    save_controller(paths[2], controller)
    atomic_write_text(paths[1], json.dumps(record, indent=1) + "\n")
    summary = (f"rank {best} of the {len(ranks)} fittest of generation {generation - 1} "
               f"(individual {candidates[best]['individual']}): mean fitness "
               f"{mean[best]:.2f} over {evaluations} evaluations, against "
               f"{mean[0]:.2f} for the generation's best")
    return record, summary, paths
