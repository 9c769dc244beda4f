"""An evolution run and its folder.

Folder layout (``--out DIR``):

  config.toml      the resolved configuration
  lower.json       experiment 2: the frozen experiment-1 controller
  checkpoint.npz   the single source of truth, written atomically after every generation: the
                   next population, the last evaluated population and its fitness, the history,
                   the numerics of the machine that wrote it (evolve.pool.numerics)
  run.sqlite       every individual of every generation: genome, fitness, parent, trials
                   (evolve.records); each generation's rows are committed before its checkpoint
  history.csv      one row per generation: best, mean, the fitness quartiles (q1, median, q3)
                   and the experiment's measures (no wall-clock columns: runs compare byte for
                   byte)
  timings.csv      seconds per generation
  best.json        the best controller of the last evaluated generation
  fitness.png      best and mean fitness over generations
  post_eval.json   the best controller re-tested with fresh seeds (at the end, or on demand)

Every file is written to a temporary name and renamed (the folder synced after). A run killed
at any moment leaves a checkpoint of its last whole generation; ``--resume`` deletes the
database rows past it, rewrites the derived files from it and carries on, drawing exactly the
random numbers the uninterrupted run would have drawn (on a machine that computes
differently, it says so: the last bits may then differ). Nothing is written until the settings
have been checked (the maze built, the task and genome made).
"""
from __future__ import annotations

import csv
import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from khepera_mj.controller import Controller, dumps_controller, load_controller, save_controller
from khepera_mj.files import atomic_write_bytes, atomic_write_text
from evolve import config as config_mod
from evolve.config import Config
from evolve.episodes import run_scored, trial_spec, write_episode
from evolve.evaluate import (EVOLVE, POST_EVAL, Evaluator, chunk_calls, concat_results,
                             make_context, run_chunk, trial_table)
from evolve.ga import GA, GAState
from evolve.pool import numerics, numerics_changed
from evolve.records import DATABASE, RecordsError, RunDatabase, run_info, spread, trial_rows
from evolve.tasks import epoch_label

CHECKPOINT = "checkpoint.npz"


class RunError(ValueError):
    """A run folder or its inputs cannot be used; one line."""


def checkpoint_generation(folder: Path) -> int:
    """The generations a run folder's checkpoint holds (0 with none), read without the rest."""
    path = Path(folder) / CHECKPOINT
    if not path.exists():
        return 0
    try:
        with np.load(path, allow_pickle=False) as z:
            return int(z["generation"])
    except Exception as e:
        raise RunError(f"{path}: unreadable checkpoint ({type(e).__name__})") from None


def run_name(cfg: Config) -> str:
    return f"{cfg.experiment.name}-seed{cfg.ga.seed}"


def is_run_folder(path: Path) -> bool:
    return (path / "config.toml").exists() or (path / CHECKPOINT).exists()


def find_run_folders(root: str | Path) -> list[Path]:
    """The run folders in ``root`` and below it, sorted: those with a run.sqlite, or with a
    checkpoint (a run's small records as git keeps them, without the database)."""
    return sorted({p.parent for name in (DATABASE, CHECKPOINT) for p in Path(root).rglob(name)
                   if p.is_file()})


def read_history(folder: str | Path) -> list[dict]:
    """history.csv's rows (strings, by column), none without the file."""
    path = Path(folder) / "history.csv"
    return list(csv.DictReader(path.read_text().splitlines())) if path.exists() else []


def run_summary(folder: str | Path) -> dict:
    """What ``khepera runs`` lists of a run folder: the generations its checkpoint holds (rows
    past it are a kill's leftovers, which a resume deletes), the last best fitness among them
    and the post-evaluation, with the run's settings. Read from its run.sqlite, or where there
    is none (a run's records as git keeps them), from config.toml, history.csv and
    post_eval.json."""
    folder = Path(folder)
    upto = checkpoint_generation(folder)
    if (folder / DATABASE).exists():
        db = RunDatabase(folder / DATABASE, readonly=True)
        try:
            return db.summary(upto)
        finally:
            db.close()
    cfg = read_run_config(folder)
    rows = [r for r in read_history(folder) if int(r["generation"]) < upto]
    path = folder / "post_eval.json"
    try:
        post = json.loads(path.read_text()) if path.exists() else None
    except ValueError:
        raise RunError(f"{path}: not JSON") from None
    return {"experiment": cfg.experiment.name, "seed": cfg.ga.seed,
            "generations": cfg.ga.generations, "done": len(rows),
            "best": float(rows[-1]["best"]) if rows else None,
            "post_generation": None if post is None else post.get("generation"), "post": post}


def read_run_config(folder: str | Path) -> Config:
    """The settings a run folder was made with (its ``config.toml``)."""
    path = Path(folder) / "config.toml"
    if not path.exists():
        raise RunError(f"{folder}: not a run folder (no config.toml); give the experiment to "
                       f"start one")
    return config_mod.loads_config(path.read_text(), str(path))


def resolve_lower(path: str | Path) -> Controller:
    """A controller to freeze blocks from: a run folder (its best.json) or a JSON file."""
    p = Path(path)
    if p.is_dir():
        p = p / "best.json"
    return load_controller(p)


def load_run(source: str | Path, generation: int | None = None, individual: int | None = None
             ) -> tuple[Controller, Config, Path | None]:
    """A controller and the config it was evolved under, from a run folder (best.json +
    config.toml) or a controller JSON file (config.toml beside it if there is one, else the
    built-in config its ``experiment`` label names). Returns the folder for a run folder.
    ``generation`` (and ``individual``, default the generation's fittest): any individual of
    a run folder, from its ``run.sqlite``."""
    src = Path(source)
    if generation is not None or individual is not None:
        return load_individual(src, generation, individual), read_run_config(src), src
    folder, path = (src, src / "best.json") if src.is_dir() else (src.parent, src)
    controller = load_controller(path)
    cfg_path = folder / "config.toml"
    if cfg_path.exists():
        cfg = config_mod.loads_config(cfg_path.read_text(), str(cfg_path))
    elif controller.experiment in config_mod.NAMED:
        cfg = config_mod.load_config(controller.experiment)
    else:
        raise RunError(f"{path}: no config.toml beside it, and its experiment "
                       f"{controller.experiment!r} has no built-in config; put the run's "
                       f"config.toml next to it")
    controller.check_control_dt(cfg.sim.control_dt, str(path))
    return controller, cfg, folder if src.is_dir() else None


def load_individual(folder: str | Path, generation: int | None, individual: int | None = None
                    ) -> Controller:
    """Individual ``individual`` (default: the fittest) of generation ``generation`` of the run
    in ``folder``, decoded from its genome in ``run.sqlite``, with its provenance."""
    folder = Path(folder)
    if not folder.is_dir():
        raise RunError(f"{folder}: --generation and --individual need a run folder (with "
                       f"run.sqlite), not a controller file")
    if generation is None:
        raise RunError("--individual needs --generation G as well")
    cfg = read_run_config(folder)
    path = folder / DATABASE
    if not path.exists():
        raise RunError(f"{path}: missing (the run was made before runs kept a database); "
                       f"use its best.json, or the logs in {folder / 'episodes'}")
    lower = load_controller(folder / "lower.json") if (folder / "lower.json").exists() else None
    try:
        db = RunDatabase(path, readonly=True)
        try:
            i, fitness, bits = db.individual(generation, individual)
        finally:
            db.close()
    except RecordsError as e:
        raise RunError(str(e)) from None
    layout = Evaluator(cfg, lower).layout
    if len(bits) != layout.n_bits:
        raise RunError(f"{path}: genome of {len(bits)} bits, the run's config needs "
                       f"{layout.n_bits}")
    return _controller(layout, cfg, lower, bits, generation, i, fitness)


def _controller(layout, cfg: Config, lower: Controller | None, bits: np.ndarray,
                generation: int, individual: int, fitness: float) -> Controller:
    kind = cfg.experiment.kind
    return layout.controller(
        bits, experiment=kind, control_dt=cfg.sim.control_dt, provenance={
            "experiment": kind, "run": run_name(cfg), "generation": generation,
            "individual": individual, "fitness": float(fitness), "seed": cfg.ga.seed,
            "lower": None if lower is None else lower.provenance})


class Run:
    """Set up (or reopen) a run folder, then ``evolve()`` it generation by generation.
    ``Run.open(folder)`` reopens a run with nothing but its folder. Nothing is written before
    the settings have been checked: a refused config leaves no folder behind."""

    def __init__(self, cfg: Config, out: Path, *, resume: bool = False,
                 lower: Controller | None = None):
        self.out = Path(out)
        reopen = resume and (self.out / "config.toml").exists()
        if reopen:
            cfg, lower = self._reopen(cfg, lower)
        else:
            self._check_new(cfg, lower)
        self.cfg, self.lower = cfg, lower
        self.kind = cfg.experiment.kind
        self.context = make_context(cfg, lower)
        try:
            self.evaluator = Evaluator(cfg, lower)  # refuses a lower controller that does not fit
        except ValueError as e:
            if lower is None or reopen:
                raise
            raise RunError(f"--lower: {e}") from None
        self.task = self.evaluator.task
        self.ga = GA(cfg.ga.population, cfg.parents, cfg.ga.mutation_rate, cfg.ga.seed)
        self.generations = cfg.ga.generations
        if not reopen:
            self._create(cfg, lower)
        self.db = RunDatabase(self.out / DATABASE)
        self._load_state()

    @classmethod
    def open(cls, out: str | Path, generations: int | None = None) -> "Run":
        """Reopen the run in ``out`` with its own settings (``generations`` may go further)."""
        cfg = read_run_config(out)
        if generations is not None:
            cfg = cfg.replace(ga={"generations": generations})
        return cls(cfg, Path(out), resume=True)

    # ------------------------------------------------------------------ folder
    def _check_new(self, cfg: Config, lower: Controller | None) -> None:
        if cfg.genome.freeze and lower is None:
            raise RunError(f"{cfg.experiment.kind} freezes {', '.join(cfg.genome.freeze)} from "
                           f"another controller: pass --lower RUN_DIR (a tmaze run folder) or "
                           f"--lower FILE.json")
        if lower is not None and not (cfg.genome.freeze or cfg.genome.seed):
            raise RunError("--lower given, but the config neither freezes nor seeds a block "
                           "from it (genome.freeze and genome.seed are empty): leave out "
                           "--lower, or list the blocks")
        if cfg.genome.seed and lower is None:
            raise RunError(f"the config seeds {', '.join(cfg.genome.seed)} from another "
                           f"controller: pass --lower RUN_DIR or --lower FILE.json")
        if self.out.exists() and is_run_folder(self.out):
            raise RunError(f"{self.out} already holds a run: pass --resume to continue it, or "
                           f"choose another --out")
        if self.out.exists() and not self.out.is_dir():
            raise RunError(f"--out {self.out}: is a file; give a folder")
        if lower is not None:
            lower.check_control_dt(cfg.sim.control_dt, "--lower")

    def _create(self, cfg: Config, lower: Controller | None) -> None:
        try:
            self.out.mkdir(parents=True, exist_ok=True)
            probe = self.out / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise RunError(f"--out {self.out}: cannot write there ({e.strerror})")
        if lower is not None:
            save_controller(self.out / "lower.json", lower)
        config_mod.save_config(cfg, self.out / "config.toml")

    def _reopen(self, cfg: Config, lower: Controller | None) -> tuple[Config, Controller | None]:
        path = self.out / "config.toml"
        saved = config_mod.loads_config(path.read_text(), str(path))
        # a resumed run may go further, and run in other batches (results do not depend on them)
        want = cfg.to_dict()
        want["ga"]["generations"] = saved.ga.generations
        want["eval"] = saved.to_dict()["eval"]
        if want != saved.to_dict():
            diff = _first_difference(saved.to_dict(), want)
            raise RunError(f"{path}: the run was made with {diff[0]} = {diff[1]!r}, the command "
                           f"asks for {diff[2]!r}; resume with the run's own settings (or give "
                           f"only --out and --resume)")
        if cfg.to_dict() != saved.to_dict():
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
            if self.cfg.genome.seed:  # a curriculum: every genome starts from --lower's blocks
                self.state = GAState(0, self.evaluator.layout.seed(
                    self.state.population, self.lower, self.cfg.genome.seed))
            self._open_records()
            return
        try:
            with np.load(path, allow_pickle=False) as z:
                self.state = GAState(int(z["generation"]), z["population"].copy())
                self.history = json.loads(str(z["history"]))
                self.timings = json.loads(str(z["timings"]))
                if "evaluated_population" in z:
                    self.evaluated = (z["evaluated_population"].copy(),
                                      z["evaluated_fitness"].copy())
                saved = json.loads(str(z["numerics"])) if "numerics" in z else None
        except Exception as e:  # a corrupt checkpoint is reported, never overwritten silently
            raise RunError(f"{path}: unreadable checkpoint ({type(e).__name__}); move it away to "
                           f"restart the run") from None
        if self.state.population.shape != (self.ga.population, self.evaluator.layout.n_bits):
            raise RunError(f"{path}: population shape {self.state.population.shape} does not fit "
                           f"the config")
        changed = saved and numerics_changed(saved, numerics())
        if changed and self.state.generation < self.generations:
            print(f"khepera: warning: {self.out}: generations 0-{self.state.generation - 1} were "
                  f"computed where the numerics differ from here ({changed}): the run goes on, "
                  f"but not byte for byte as it would have gone there (README, Determinism)",
                  file=sys.stderr)
        self._open_records()
        self._write_derived()

    def _open_records(self) -> None:
        """The run row and epochs; no row past the checkpoint (a kill after a generation's
        rows were committed, before its checkpoint was renamed, left some)."""
        task = self.task
        epochs = [(e, task.epoch_name(e), epoch_label(task, e)) for e in range(task.n_epochs)]
        info = run_info(self.cfg, (self.out / "config.toml").read_text(),
                        None if self.lower is None else dumps_controller(self.lower),
                        self.evaluator.layout.n_bits, run_name(self.cfg))
        self.db.open_run(info, epochs, self.state.generation, self.history)

    def _save_checkpoint(self) -> None:
        buf = io.BytesIO()
        arrays = {"generation": np.int64(self.state.generation),
                  "population": self.state.population,
                  "history": np.array(json.dumps(self.history)),
                  "timings": np.array(json.dumps(self.timings)),
                  "numerics": np.array(json.dumps(numerics()))}  # a resume elsewhere warns
        if self.evaluated is not None:
            arrays["evaluated_population"], arrays["evaluated_fitness"] = self.evaluated
        np.savez(buf, **arrays)
        atomic_write_bytes(self.out / CHECKPOINT, buf.getvalue())

    def _write_derived(self) -> None:
        """history.csv, timings.csv, fitness.png and best.json, from the checkpoint's state."""
        if self.history:
            atomic_write_text(self.out / "history.csv", _csv(self.history))
            atomic_write_text(self.out / "timings.csv", _csv(self.timings))
            from replay.plots import plot_fitness  # lazy (replay/plots.py)
            plot_fitness(self.history, self.out / "fitness.png", title=run_name(self.cfg))
        if self.evaluated is not None:
            save_controller(self.out / "best.json", self.best_controller())

    # ------------------------------------------------------------------ evolution
    def last_evaluated(self) -> tuple[np.ndarray, np.ndarray]:
        """The last evaluated generation's population and fitness (a one-line error if none)."""
        if self.evaluated is None:
            raise RunError(f"{self.out}: no generation has been evaluated yet; resume the run")
        return self.evaluated

    def best_controller(self) -> Controller:
        return self.individual(int(self.ga.ranking(self.last_evaluated()[1])[0]))

    def individual(self, i: int) -> Controller:
        """Individual ``i`` of the last evaluated generation, as a controller."""
        pop, fit = self.last_evaluated()
        gen = self.state.generation - 1
        return _controller(self.evaluator.layout, self.cfg, self.lower, pop[i], gen, i, fit[i])

    def _trials(self, pool, population: np.ndarray, generation: int, purpose: int = EVOLVE):
        task = self.task
        trials = trial_table(self.cfg.ga.seed, purpose, generation, len(population),
                             task.n_epochs, task.trials)
        calls = chunk_calls(self.context, population, trials, self.cfg.eval.batch_size,
                            getattr(pool, "workers", 1))
        return trials, concat_results(pool.map(run_chunk, calls))

    def evaluate(self, pool, population: np.ndarray, generation: int,
                 purpose: int = EVOLVE) -> tuple[np.ndarray, dict]:
        """Fitness (P,) and the task's measures of one generation's population (``purpose``:
        the seeds' purpose, evolution's unless told; evolve.pick scores on its own)."""
        trials, res = self._trials(pool, population, generation, purpose)
        return self.task.fitness(trials.individual, trials.epoch, res, len(population))

    def evolve(self, pool, progress: Callable[[dict], None] | None = None) -> None:
        """Evaluate and breed until ``generations`` have been evaluated. Each generation: its
        rows in run.sqlite (one transaction), then its checkpoint, then the derived files."""
        while self.state.generation < self.generations:
            g = self.state.generation
            t0 = time.perf_counter()
            pop = self.state.population
            trials, res = self._trials(pool, pop, g)
            fit, measures = self.task.fitness(trials.individual, trials.epoch, res, len(pop))
            row = {"generation": g, "best": float(fit.max()), "mean": float(fit.mean()),
                   **spread(fit), **measures}
            parents = None if g == 0 or self.evaluated is None else \
                self.ga.parent_indices(self.evaluated[1])
            keys = np.stack([trials.individual, trials.epoch, trials.trial], axis=1)
            self.db.write_generation(
                row, fit, self.ga.ranking(fit), pop, parents,
                [(g, *map(int, k), *cols) for k, cols in
                 zip(keys, trial_rows(self.task, trials.seeds, res))])
            self.evaluated = (pop, fit)
            self.state = self.ga.next(self.state, fit)
            self.history.append(row)
            self.timings.append({"generation": g, "seconds": round(time.perf_counter() - t0, 3)})
            self._save_checkpoint()
            self._write_derived()
            every = self.cfg.episodes.every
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
        ctrl = self.best_controller()
        g, i = ctrl.provenance["generation"], ctrl.provenance["individual"]
        folder = self.out / "episodes"
        folder.mkdir(exist_ok=True)
        paths = []
        for epoch in range(self.task.n_epochs):
            for trial in range(self.task.trials):
                spec = trial_spec(self.cfg, ctrl, self.task, epoch=epoch,
                                  seed=[self.cfg.ga.seed, EVOLVE, g, i, epoch, trial],
                                  heading_deg=math.degrees(float(self.task.heading(trial))))
                name = f"gen{g:04d}_{self.task.epoch_name(epoch)}_trial{trial}.mcap"
                rec = run_scored(ctrl, spec, self.task, epoch)
                paths.append(write_episode(folder / name, self.cfg, ctrl, spec, rec)[1])
        return paths

    # ------------------------------------------------------------------ post-evaluation
    def post_evaluate(self) -> dict:
        """Re-test the best controller with fresh seeds; writes post_eval.json and the
        post-evaluation's rows in run.sqlite."""
        ctrl = self.best_controller()
        summary, trials, res = _post_evaluation(self.cfg, ctrl, self.lower)
        summary["generation"] = ctrl.provenance["generation"]
        keys = np.stack([trials.epoch, trials.trial], axis=1)
        self.db.write_post_eval(summary["generation"], ctrl.provenance["individual"], summary,
                                [(*map(int, k), *cols) for k, cols in
                                 zip(keys, trial_rows(self.task, trials.seeds, res))])
        atomic_write_text(self.out / "post_eval.json", json.dumps(summary, indent=2) + "\n")
        return summary


def post_evaluate(cfg: Config, controller: Controller, lower: Controller | None = None) -> dict:
    """The controller re-tested with fresh seeds: ``post_eval.trials`` trials per epoch."""
    return _post_evaluation(cfg, controller, lower)[0]


def _post_evaluation(cfg: Config, controller: Controller, lower: Controller | None = None):
    ev = Evaluator(cfg, lower)
    task = ev.task
    n_trials = cfg.post_eval.trials
    trials = trial_table(cfg.ga.seed, POST_EVAL, 0, 1, task.n_epochs, n_trials)
    params = {k: np.repeat(np.asarray(v)[None], len(trials), axis=0)
              for k, v in controller.parameters.items()}
    res = ev.run(params, trials)
    return ({"experiment": cfg.experiment.kind, "trials_per_epoch": n_trials,
             **task.summarise_post(trials.epoch, res)}, trials, res)


def _csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    fields = list(dict.fromkeys(k for r in rows for k in r))  # a resumed older run's rows too
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n", restval="")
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
