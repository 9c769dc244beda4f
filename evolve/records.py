"""The run database, ``RUN/run.sqlite`` (the standard ``sqlite3`` module): every individual of
every generation, so that a run is queried instead of parsed.

Tables (``epoch`` is the task's epoch index: T-maze 0 left / 1 right, eight-goal the task
set; the ``epoch`` table names them)::

  run         one row: name, experiment (its name), kind (its task), seed, population, parents,
              generations (asked), n_bits, config (config.toml), lower (lower.json or NULL),
              the versions (khepera_mj, mujoco, python, numpy) and schema
  epoch       epoch, name ("left", "set03"), label ("epoch left", "task set 3")
  generation  generation, best, mean, q1, median, q3 (the fitness quartiles), best_individual,
              measures (JSON: the experiment's history.csv measures)
  individual  generation, individual, fitness, rank (0 = fittest), parent (its parent's index
              in the previous generation; NULL in generation 0), elite (1: the unmutated copy
              of the previous generation's fittest), genome (the bits, numpy.packbits)
  trial       generation, individual, epoch, trial, seed (JSON list: the trial's seed tuple),
              turns (the branches taken, "-" for none), goal (NULL for none), collisions,
              unstable (1: the simulation went unstable, scored as failed), score (NULL where
              the task scores no single trial), extra (JSON of the task's other per-trial results,
              e.g. reentries)
  post_eval   one row: the generation and individual re-tested, goals_found and stable_goals
              (NULL for a task without them), summary (post_eval.json)
  post_trial  the post-evaluation's trials: epoch, trial, seed, turns, goal, collisions,
              unstable, score, extra

The checkpoint stays the one source of truth. Each generation's rows are written in one
transaction before its checkpoint is renamed into place, and reopening a run deletes every
row past the checkpoint's generation, so a run killed at any moment and resumed has, row for
row, the database of a run that was never interrupted.
"""
from __future__ import annotations

import json
import os
import sqlite3
from pathlib import Path

import numpy as np

DATABASE = "run.sqlite"
SCHEMA_VERSION = 1

_TRIAL_COLUMNS = "seed TEXT, turns TEXT, goal TEXT, collisions INTEGER, unstable INTEGER, " \
                 "score REAL, extra TEXT"
SCHEMA = f"""
CREATE TABLE IF NOT EXISTS run (
  id INTEGER PRIMARY KEY CHECK (id = 1), name TEXT, experiment TEXT, kind TEXT, seed INTEGER,
  population INTEGER, parents INTEGER, generations INTEGER, n_bits INTEGER, config TEXT,
  lower TEXT, khepera_mj TEXT, mujoco TEXT, python TEXT, numpy TEXT, schema INTEGER);
CREATE TABLE IF NOT EXISTS epoch (epoch INTEGER PRIMARY KEY, name TEXT, label TEXT);
CREATE TABLE IF NOT EXISTS generation (
  generation INTEGER PRIMARY KEY, best REAL, mean REAL, q1 REAL, median REAL, q3 REAL,
  best_individual INTEGER, measures TEXT);
CREATE TABLE IF NOT EXISTS individual (
  generation INTEGER, individual INTEGER, fitness REAL, rank INTEGER, parent INTEGER,
  elite INTEGER, genome BLOB, PRIMARY KEY (generation, individual)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS trial (
  generation INTEGER, individual INTEGER, epoch INTEGER, trial INTEGER, {_TRIAL_COLUMNS},
  PRIMARY KEY (generation, individual, epoch, trial)) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS post_eval (
  id INTEGER PRIMARY KEY CHECK (id = 1), generation INTEGER, individual INTEGER,
  goals_found INTEGER, stable_goals INTEGER, summary TEXT);
CREATE TABLE IF NOT EXISTS post_trial (
  epoch INTEGER, trial INTEGER, {_TRIAL_COLUMNS}, PRIMARY KEY (epoch, trial)) WITHOUT ROWID;
"""
TABLES = ("run", "epoch", "generation", "individual", "trial", "post_eval", "post_trial")
_ORDER = {"run": "id", "epoch": "epoch", "generation": "generation",
          "individual": "generation, individual", "trial": "generation, individual, epoch, trial",
          "post_eval": "id", "post_trial": "epoch, trial"}
_KNOWN = {"turns", "first_turn", "goal", "goal_index", "collisions", "unstable", "score"}


class RecordsError(ValueError):
    """A run database that cannot be read, or lacks what was asked; one line."""


def _value(v):
    return v.item() if isinstance(v, np.generic) else v


def trial_rows(task, seeds: np.ndarray, res: dict) -> list[tuple]:
    """The seed, turns, goal, collisions, unstable, score and extra columns of each trial, from
    the task's per-trial results (``first_turn`` for a T-maze, ``goal_index`` into the maze's
    goal labels for a goal-reaching task)."""
    n = len(seeds)
    turns = res.get("turns", res.get("first_turn"))
    if "goal" in res:
        goal = [str(g) or None for g in res["goal"]]
    elif "goal_index" in res:
        labels = getattr(task, "labels", None)
        goal = [None if int(i) < 0 else (labels[int(i)] if labels else str(int(i)))
                for i in res["goal_index"]]
    else:
        goal = [None] * n
    extra_keys = sorted(set(res) - _KNOWN)
    rows = []
    for k in range(n):
        extra = {key: _value(res[key][k]) for key in extra_keys}
        rows.append((json.dumps([int(s) for s in seeds[k]], separators=(",", ":")),
                     None if turns is None else str(turns[k]), goal[k],
                     None if "collisions" not in res else int(res["collisions"][k]),
                     None if "unstable" not in res else int(bool(res["unstable"][k])),
                     None if "score" not in res else float(res["score"][k]),
                     json.dumps(extra, sort_keys=True) if extra else None))
    return rows


def spread(fitness: np.ndarray) -> dict:
    """The quartiles of a generation's fitness (history.csv and the generation table)."""
    q1, median, q3 = np.percentile(np.asarray(fitness, dtype=float), [25, 50, 75])
    return {"q1": float(q1), "median": float(median), "q3": float(q3)}


def pack(bits: np.ndarray) -> bytes:
    return np.packbits(np.asarray(bits, dtype=np.uint8)).tobytes()


def unpack(blob: bytes, n_bits: int) -> np.ndarray:
    return np.unpackbits(np.frombuffer(blob, dtype=np.uint8), count=n_bits)


def _connect_readonly(path: Path) -> sqlite3.Connection:
    if not path.exists():
        raise RecordsError(f"{path}: no such file")
    try:
        con = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True, timeout=30)
        con.execute("SELECT schema FROM run")
    except sqlite3.Error as e:
        raise RecordsError(f"{path}: not a readable run database ({e})") from None
    return con


class RunDatabase:
    """``run.sqlite`` of a run folder, opened for writing by :class:`evolve.run.Run` (each
    method one transaction) or read-only (``readonly=True``: the commands that query runs)."""

    def __init__(self, path: str | os.PathLike, *, readonly: bool = False):
        self.path = Path(path)
        if readonly:
            self.con = _connect_readonly(self.path)
            return
        if not self.path.exists():  # created by open(), so that the umask sets its mode
            os.close(os.open(self.path, os.O_CREAT | os.O_WRONLY, 0o666))
        self.con = sqlite3.connect(self.path, timeout=60, isolation_level=None)
        self.con.execute("PRAGMA synchronous = FULL")  # a commit survives a power cut
        with self._transaction():
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    self.con.execute(statement)

    def _transaction(self):
        con = self.con

        class _T:
            def __enter__(self):
                con.execute("BEGIN IMMEDIATE")

            def __exit__(self, exc_type, *_):
                con.execute("COMMIT" if exc_type is None else "ROLLBACK")
        return _T()

    def close(self) -> None:
        self.con.close()

    # ------------------------------------------------------------------ writing
    def open_run(self, info: dict, epochs: list[tuple[int, str, str]], generation: int,
                 history: list[dict]) -> None:
        """On (re)opening a run whose checkpoint holds ``generation`` evaluated generations:
        the run row, the epochs, no row past the checkpoint, and a generation row for every
        row of its history (a run made before the database existed gets those only)."""
        with self._transaction():
            self.con.execute("DELETE FROM run")
            cols = ", ".join(info)
            self.con.execute(f"INSERT INTO run (id, {cols}) VALUES (1, "
                             f"{', '.join('?' * len(info))})", list(info.values()))
            self.con.execute("DELETE FROM epoch")
            self.con.executemany("INSERT INTO epoch VALUES (?, ?, ?)", epochs)
            for table in ("generation", "individual", "trial"):
                self.con.execute(f"DELETE FROM {table} WHERE generation >= ?", (generation,))
            post = self.con.execute("SELECT generation FROM post_eval").fetchone()
            if post is not None and post[0] >= generation:
                self.con.execute("DELETE FROM post_eval")
                self.con.execute("DELETE FROM post_trial")
            for row in history:
                self.con.execute("INSERT OR IGNORE INTO generation VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                                 _generation_row(row, None))

    def write_generation(self, row: dict, fitness: np.ndarray, ranking: np.ndarray,
                         genomes: np.ndarray, parents: np.ndarray | None,
                         trials: list[tuple]) -> None:
        """One generation in one transaction: its history row, its individuals (``parents``:
        each one's parent in the previous generation, None for generation 0), its trials
        (generation, individual, epoch, trial, then :func:`trial_rows`' columns)."""
        g = int(row["generation"])
        rank = np.empty(len(fitness), dtype=int)
        rank[ranking] = np.arange(len(fitness))
        individuals = [(g, i, float(fitness[i]), int(rank[i]),
                        None if parents is None else int(parents[i]),
                        int(parents is not None and i == 0), pack(genomes[i]))
                       for i in range(len(fitness))]
        with self._transaction():
            self.con.execute("INSERT OR REPLACE INTO generation VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                             _generation_row(row, int(ranking[0])))
            self.con.executemany("INSERT OR REPLACE INTO individual VALUES (?, ?, ?, ?, ?, ?, ?)",
                                 individuals)
            self.con.executemany("INSERT OR REPLACE INTO trial VALUES "
                                 "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", trials)

    def write_post_eval(self, generation: int, individual: int, summary: dict,
                        trials: list[tuple]) -> None:
        with self._transaction():
            self.con.execute("DELETE FROM post_eval")
            self.con.execute("DELETE FROM post_trial")
            self.con.execute("INSERT INTO post_eval VALUES (1, ?, ?, ?, ?, ?)",
                             (generation, individual, summary.get("goals_found"),
                              summary.get("stable_goals"), json.dumps(summary, sort_keys=True)))
            self.con.executemany("INSERT INTO post_trial VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                                 trials)

    # ------------------------------------------------------------------ reading
    def generations(self) -> list[int]:
        return [g for (g,) in self.con.execute("SELECT generation FROM generation "
                                               "ORDER BY generation")]

    def individual(self, generation: int, individual: int | None = None
                   ) -> tuple[int, float, np.ndarray]:
        """(index, fitness, genome bits) of one individual of ``generation`` (default: its
        fittest); a missing generation or individual is a one-line :class:`RecordsError`."""
        n_bits = self.con.execute("SELECT n_bits FROM run").fetchone()[0]
        have = self.generations()
        done = [g for (g,) in self.con.execute("SELECT DISTINCT generation FROM individual "
                                               "ORDER BY generation")]
        if generation not in done:
            span = f"generations {done[0]}-{done[-1]}" if done else "no individuals yet"
            missing = " (made before the run kept its individuals)" if generation in have else ""
            raise RecordsError(f"--generation {generation}: not in {self.path}{missing}; it "
                               f"holds {span}")
        if individual is None:
            row = self.con.execute("SELECT individual, fitness, genome FROM individual WHERE "
                                   "generation = ? AND rank = 0", (generation,)).fetchone()
        else:
            row = self.con.execute("SELECT individual, fitness, genome FROM individual WHERE "
                                   "generation = ? AND individual = ?",
                                   (generation, individual)).fetchone()
            if row is None:
                n = self.con.execute("SELECT count(*) FROM individual WHERE generation = ?",
                                     (generation,)).fetchone()[0]
                raise RecordsError(f"--individual {individual}: generation {generation} has "
                                   f"individuals 0-{n - 1}")
        return int(row[0]), float(row[1]), unpack(row[2], n_bits)

    def summary(self, upto: int | None = None) -> dict:
        """What ``khepera runs`` lists: the run row, generations done, the last best fitness
        and the post-evaluation; ``upto``: only the generations before it (the checkpoint's:
        rows past it are a kill's leftovers, which a resume deletes)."""
        run = dict(zip([d[0] for d in self.con.execute("SELECT * FROM run").description],
                       self.con.execute("SELECT * FROM run").fetchone() or ()))
        done, best = self.con.execute(
            "SELECT count(*), (SELECT best FROM generation WHERE generation < ?1 ORDER BY "
            "generation DESC LIMIT 1) FROM generation WHERE generation < ?1",
            (2 ** 62 if upto is None else upto,)).fetchone()
        post = self.con.execute("SELECT generation, summary FROM post_eval").fetchone()
        return {**run, "done": int(done), "best": best,
                "post_generation": None if post is None else post[0],
                "post": None if post is None else json.loads(post[1])}


def _generation_row(row: dict, best_individual: int | None) -> tuple:
    measures = {k: v for k, v in row.items()
                if k not in ("generation", "best", "mean", "q1", "median", "q3")}
    return (int(row["generation"]), row["best"], row["mean"], row.get("q1"), row.get("median"),
            row.get("q3"), best_individual, json.dumps(measures))


def run_info(cfg, config_toml: str, lower_json: str | None, n_bits: int, name: str) -> dict:
    """The run row: its settings and the versions that made it."""
    from replay.log import versions
    v = versions()
    return {"name": name, "experiment": cfg.experiment.name, "kind": cfg.experiment.kind,
            "seed": cfg.ga.seed,
            "population": cfg.ga.population, "parents": cfg.parents,
            "generations": cfg.ga.generations, "n_bits": n_bits, "config": config_toml,
            "lower": lower_json, "khepera_mj": v["khepera_mj"], "mujoco": v["mujoco"],
            "python": v["python"], "numpy": np.__version__, "schema": SCHEMA_VERSION}


def table_rows(path: str | os.PathLike) -> dict[str, list[tuple]]:
    """Every row of every table, in key order: two runs' databases compare with ``==``."""
    con = _connect_readonly(Path(path))
    try:
        return {t: con.execute(f"SELECT * FROM {t} ORDER BY {key}").fetchall()
                for t, key in _ORDER.items()}
    finally:
        con.close()
