"""An evolution run and its folder.

Folder layout (``--out DIR``):

  config.toml      the resolved configuration
  lower.json       experiment 2: the frozen experiment-1 controller
  checkpoint.npz   the single source of truth, written atomically after every generation: the
                   next population, the last evaluated population and its fitness, the history
  history.csv      one row per generation (no wall-clock columns: runs compare byte for byte)
  timings.csv      seconds per generation
  best.json        the best controller of the last evaluated generation
  fitness.png      best and mean fitness over generations
  post_eval.json   the best controller re-tested with fresh seeds (at the end, or on demand)

Every file is written to a temporary name and renamed. A run killed at any moment leaves a
checkpoint of its last whole generation; ``--resume`` rewrites the derived files from it and
carries on, drawing exactly the random numbers the uninterrupted run would have drawn.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import time
from pathlib import Path
from typing import Callable

import numpy as np

from khepera_mj.controller import Controller, load_controller, save_controller
from khepera_mj.files import atomic_write_bytes, atomic_write_text
from evolve import config as config_mod
from evolve.evaluate import (EVOLVE, POST_EVAL, Evaluator, chunk_calls, concat_results,
                             make_context, run_chunk, trial_table)
from evolve.ga import GA, GAState

CHECKPOINT = "checkpoint.npz"


class RunError(ValueError):
    """A run folder or its inputs cannot be used; one line."""


def run_name(cfg: dict) -> str:
    return f"{cfg['experiment']['name']}-seed{cfg['ga']['seed']}"


def is_run_folder(path: Path) -> bool:
    return (path / "config.toml").exists() or (path / CHECKPOINT).exists()


def resolve_lower(path: str | Path) -> Controller:
    """An experiment-1 controller from a run folder (its best.json) or a JSON file."""
    p = Path(path)
    if p.is_dir():
        p = p / "best.json"
    c = load_controller(p)
    if c.experiment != "tmaze":
        raise RunError(f"{p}: is an {c.experiment!r} controller; --lower needs an experiment-1 "
                       f"(tmaze) controller")
    return c


class Run:
    """Set up (or reopen) a run folder, then ``evolve()`` it generation by generation."""

    def __init__(self, cfg: dict, out: Path, *, resume: bool = False,
                 lower: Controller | None = None):
        self.out = Path(out)
        if resume:
            cfg, lower = self._reopen(cfg, lower)
        else:
            self._create(cfg, lower)
        self.cfg, self.lower = cfg, lower
        self.kind = cfg["experiment"]["kind"]
        self.context = make_context(cfg, lower)
        self.evaluator = Evaluator(cfg, lower)
        self.task = self.evaluator.task
        ga = cfg["ga"]
        self.ga = GA(ga["population"], ga["parents"], ga["mutation_rate"], ga["seed"])
        self.generations = ga["generations"]
        self._load_state()

    # ------------------------------------------------------------------ folder
    def _create(self, cfg: dict, lower: Controller | None) -> None:
        if cfg["experiment"]["kind"] == "eight-goal" and lower is None \
                and cfg["network"]["connectivity"] == "hierarchical":
            raise RunError("eight-goal needs an experiment-1 controller: pass --lower RUN_DIR "
                           "(a tmaze run folder) or --lower FILE.json")
        if self.out.exists() and is_run_folder(self.out):
            raise RunError(f"{self.out} already holds a run: pass --resume to continue it, or "
                           f"choose another --out")
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            probe = self.out / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise RunError(f"--out {self.out}: cannot write there ({e.strerror})")
        if lower is not None:
            Evaluator(cfg, lower)  # refuses a lower controller that does not fit, before writing
            save_controller(self.out / "lower.json", lower)
        config_mod.save_config(cfg, self.out / "config.toml")

    def _reopen(self, cfg: dict, lower: Controller | None) -> tuple[dict, Controller | None]:
        path = self.out / "config.toml"
        if not path.exists():  # nothing to resume yet: start the run (resume-or-start)
            self._create(cfg, lower)
            return cfg, lower
        saved = config_mod.loads_config(path.read_text(), str(path))
        # a resumed run may go further, and run in other batches (results do not depend on them)
        want = {**cfg, "ga": {**cfg["ga"], "generations": saved["ga"]["generations"]},
                "eval": saved["eval"]}
        if want != saved:
            diff = _first_difference(saved, want)
            raise RunError(f"{path}: the run was made with {diff[0]} = {diff[1]!r}, the command "
                           f"asks for {diff[2]!r}; resume with the run's own settings")
        if cfg != saved:
            config_mod.save_config(cfg, path)
        lower = load_controller(self.out / "lower.json") if (self.out / "lower.json").exists() \
            else None
        return cfg, lower

    def _load_state(self) -> None:
        for stale in self.out.glob(".*.tmp"):  # left by a write that was killed midway
            stale.unlink(missing_ok=True)
        path = self.out / CHECKPOINT
        self.history: list[dict] = []
        self.timings: list[dict] = []
        self.evaluated: tuple[np.ndarray, np.ndarray] | None = None
        if not path.exists():
            self.state = self.ga.initial(self.evaluator.layout.n_bits)
            return
        try:
            with np.load(path, allow_pickle=False) as z:
                self.state = GAState(int(z["generation"]), z["population"].copy())
                self.history = json.loads(str(z["history"]))
                self.timings = json.loads(str(z["timings"]))
                if "evaluated_population" in z:
                    self.evaluated = (z["evaluated_population"].copy(),
                                      z["evaluated_fitness"].copy())
        except Exception as e:  # a corrupt checkpoint is reported, never overwritten silently
            raise RunError(f"{path}: unreadable checkpoint ({type(e).__name__}); move it away to "
                           f"restart the run") from None
        if self.state.population.shape != (self.ga.population, self.evaluator.layout.n_bits):
            raise RunError(f"{path}: population shape {self.state.population.shape} does not fit "
                           f"the config")
        self._write_derived()

    def _save_checkpoint(self) -> None:
        buf = io.BytesIO()
        arrays = {"generation": np.int64(self.state.generation),
                  "population": self.state.population,
                  "history": np.array(json.dumps(self.history)),
                  "timings": np.array(json.dumps(self.timings))}
        if self.evaluated is not None:
            arrays["evaluated_population"], arrays["evaluated_fitness"] = self.evaluated
        np.savez(buf, **arrays)
        data = buf.getvalue()
        fault = os.environ.get("KHEPERA_FAULT", "")  # reliability tests: die while writing
        if fault == f"die-in-checkpoint@{self.state.generation - 1}":
            (self.out / f".{CHECKPOINT}.partial.tmp").write_bytes(data[: len(data) // 2])
            os.kill(os.getpid(), signal.SIGKILL)
        atomic_write_bytes(self.out / CHECKPOINT, data)
        if fault == f"die-after-checkpoint@{self.state.generation - 1}":
            os.kill(os.getpid(), signal.SIGKILL)

    def _write_derived(self) -> None:
        if self.history:
            atomic_write_text(self.out / "history.csv", _csv(self.history))
            atomic_write_text(self.out / "timings.csv", _csv(self.timings))
            from replay.plots import plot_fitness
            plot_fitness(self.history, self.out / "fitness.png", title=run_name(self.cfg))
        if self.evaluated is not None:
            save_controller(self.out / "best.json", self.best_controller())

    # ------------------------------------------------------------------ evolution
    def best_controller(self) -> Controller:
        if self.evaluated is None:
            raise RunError(f"{self.out}: no generation has been evaluated yet; resume the run")
        pop, fit = self.evaluated
        i = int(self.ga.ranking(fit)[0])
        gen = self.state.generation - 1
        return self.evaluator.layout.controller(pop[i], provenance={
            "experiment": self.kind, "run": run_name(self.cfg), "generation": gen,
            "individual": i, "fitness": float(fit[i]), "seed": self.cfg["ga"]["seed"],
            "lower": None if self.lower is None else self.lower.provenance})

    def evaluate(self, pool, population: np.ndarray, generation: int) -> tuple[np.ndarray, dict]:
        task = self.task
        trials = trial_table(self.cfg["ga"]["seed"], EVOLVE, generation, len(population),
                             task.n_epochs, task.trials)
        calls = chunk_calls(self.context, population, trials, self.cfg["eval"]["batch_size"],
                            getattr(pool, "workers", 1))
        res = concat_results(pool.map(run_chunk, calls))
        return task.fitness(trials.individual, trials.epoch, res, len(population))

    def evolve(self, pool, progress: Callable[[dict], None] | None = None) -> None:
        """Evaluate and breed until ``generations`` have been evaluated."""
        while self.state.generation < self.generations:
            g = self.state.generation
            t0 = time.perf_counter()
            fit, measures = self.evaluate(pool, self.state.population, g)
            row = {"generation": g, "best": float(fit.max()), "mean": float(fit.mean()),
                   **measures}
            self.evaluated = (self.state.population, fit)
            self.state = self.ga.next(self.state, fit)
            self.history.append(row)
            self.timings.append({"generation": g, "seconds": round(time.perf_counter() - t0, 3)})
            self._save_checkpoint()
            self._write_derived()
            every = self.cfg["episodes"]["every"]
            if self.finished or (every and (g + 1) % every == 0):
                self.log_episodes()
            if progress is not None:
                progress(row)

    @property
    def finished(self) -> bool:
        return self.state.generation >= self.generations

    def log_episodes(self) -> list[Path]:
        """MCAP logs of the best individual's trials of the last evaluated generation, with
        the very seeds it was scored on, in ``episodes/``."""
        from replay.commands import log_recording
        from replay.episode import TrialSpec, run_trial
        ctrl = self.best_controller()
        g, i = ctrl.provenance["generation"], ctrl.provenance["individual"]
        folder = self.out / "episodes"
        folder.mkdir(exist_ok=True)
        paths = []
        for epoch in range(self.task.n_epochs):
            for trial in range(self.task.trials):
                spec = TrialSpec(
                    experiment=self.kind, maze=self.cfg["maze"]["name"],
                    drive=self.cfg["sim"]["drive"], steps=self.task.steps,
                    seed=[self.cfg["ga"]["seed"], EVOLVE, g, i, epoch, trial],
                    heading_deg=math.degrees(float(self.task.heading(trial))),
                    epoch=epoch if self.kind == "tmaze" else None,
                    task_set=epoch if self.kind == "eight-goal" else None)
                name = (f"gen{g:04d}_{'left' if epoch == 0 else 'right'}" if self.kind == "tmaze"
                        else f"gen{g:04d}_set{epoch:02d}") + f"_trial{trial}.mcap"
                rec = run_trial(self.cfg, ctrl, spec)
                paths.append(log_recording(folder / name, spec, self.cfg, ctrl, rec))
        return paths

    # ------------------------------------------------------------------ post-evaluation
    def post_evaluate(self) -> dict:
        """Re-test the best controller with fresh seeds; writes post_eval.json."""
        ctrl = self.best_controller()
        summary = post_evaluate(self.cfg, ctrl, self.lower)
        summary["generation"] = ctrl.provenance["generation"]
        atomic_write_text(self.out / "post_eval.json", json.dumps(summary, indent=2) + "\n")
        return summary


def post_evaluate(cfg: dict, controller: Controller, lower: Controller | None = None) -> dict:
    ev = Evaluator(cfg, lower)
    task = ev.task
    n_trials = cfg["post_eval"]["trials"]
    trials = trial_table(cfg["ga"]["seed"], POST_EVAL, 0, 1, task.n_epochs, n_trials)
    params = {k: np.repeat(np.asarray(v)[None], len(trials), axis=0)
              for k, v in controller.parameters.items()}
    res = ev.run(params, trials)
    return {"experiment": task.kind, "trials_per_epoch": n_trials,
            **task.summarise_post(trials.epoch, res)}


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    return buf.getvalue()


def _first_difference(a: dict, b: dict, prefix: str = "") -> tuple[str, object, object]:
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            if va != vb:
                return _first_difference(va, vb, f"{prefix}{k}.")
        elif va != vb:
            return f"{prefix}{k}", va, vb
    return prefix, None, None
