"""``khepera beyond``: the beyond-the-paper study of BEYOND.md, end to end and resumable.

It builds on a study made by ``khepera reproduce --long`` (``--study``, default
``results/study``): the lower level its experiment 2 used, and its experiment-2 runs as the
top-down baseline, analysed at the controllers it keeps at generations 50, 100 and 200
(``best_genG.json``). The experiments are the configs of ``examples/beyond`` (``--configs``).
Under ``--out DIR`` (default ``results/beyond``), in this order, every seed of a stage reaching
a mark before any goes past it, so that a study stopped early has whole rows:

  1. retention: the retention analysis (stable sets kept at corridor scales 1.5, 2 and 3;
     scale 2 is experiment 3) of the baseline at 50, 100 and 200, with its task-phase and
     scale maps (``--grid`` cells a side); then the variants of ``VARIANTS`` in that order
     (those nearest the target first), seeds 1-5, all to generation 50, then all to 100
     (VARIANT/seedS, post-evaluated at each), each analysed as the baseline at each mark as it
     gets there: in retention/NAME-seedS-genG.json and .png, the maps in
     diagnosis/NAME-seedS-genG-KIND (and a scale map over a held bias where the sets hold
     one). Multiscale-from-baseline's and multiscale-credit's genomes start as the baseline's
     best at generation 50 of their seed, and those in ``STARTS`` as the best at 50 of the
     variant it names, same seed
  2. the fractal question at depth 3: the boundary dimension of the baseline at generation 50,
     with the run's noise and without, boundary/depth3-seedS.json and .png and
     depth3-seedS-noiseless (two zooms on seed 1)
  3. sixteen goals: sixteen-goals seeds 1-5 to 50, and the same at depth 4
  4. sixteen-goals seeds 1-3 on to 200
  5. a third level: third-level and two-level-same-neurons, seeds 1-5 to 50, then to 100,
     each seed's kept controller at each mark re-run ``STABILITY_TRIALS`` trials a set (the
     stability analysis, in diagnosis/ARM-seedS-genG-stability.json: the goals a set holds
     by 100 trials, not by the post-evaluation's 10); the summary draws their goals seed by
     seed at each mark, third-level-genG.png
  6. the best retention variant (one that meets the target at 100, then the highest median
     fraction kept at scale 2, then the most median stable goals) seeds 1-5 on to 200, and
     its retention at 200; then each seed's kept controller chosen again by re-evaluation
     (``analyze pick``: VARIANT/seedS/picked_gen200.json), and that one's retention (both
     measures) and stability, in diagnosis/VARIANT-seedS-gen200-picked-KIND.json
  7. the sixteen-goals seed with the most stable goals at 200 on to 500
  8. sixteen goals with the best variant's changes (sixteen-goals-VARIANT), seeds 1-3 to 200
     (a seeded variant's seed S starting from sixteen-goals seed S's best at generation 50)
  9. its seed with the most stable goals at 200 on to 500

The summary (``summarize``, ``--summary``) writes summary.json, every number BEYOND.md
reports, and retention-target.png: every row's seeds against the retention target, by the
issue's measure.

``--shrink N`` divides every generation count by N (at least 1), and stage 5's stability
trials (at least 2), to try the pipeline; with
``khepera reproduce --exp2-generations`` of 100/N it finds the baseline's marks.
"""
from __future__ import annotations

import json
import statistics
import sys
import tomllib
from pathlib import Path

from khepera_mj.controller import bias_sets
from khepera_mj.files import atomic_write_text
from evolve import boundary
from evolve.analysis import plane_tag
from evolve.config import dumps_config, load_config
from evolve.pick import pick
from evolve.pool import pool_factory
from evolve.reproduce import analyse_once, evolve_marks, fmt_range, read_json, stats
from evolve.run import RunError, checkpoint_generation, is_run_folder

TARGET_KEPT, TARGET_STABLE = 0.8, 6  # BEYOND.md's retention target, at corridor scale 2
VARIANTS = ("multiscale", "multiscale-from-baseline", "multiscale-credit", "multiscale-band",
            "multiscale-counter", "multiscale-unlatched", "multiscale-held",
            "multiscale-held-from-multiscale", "multiscale-held-frozen",
            "multiscale-held-trials4", "multiscale-held-frozen-trials4",
            "multiscale-held-control-frozen", "multiscale-held-control-frozen-trials4",
            "multiscale-tiebreak", "multiscale-lowpass",
            "bottom-up-lowpass", "bottom-up-ir", "bottom-up-lower")  # nearest the target first
SEED_FROM = 50  # a seeded variant starts from its top-down run's best at this generation
# seeded variants that start from a variant's runs (the others from the study's experiment 2)
STARTS = {"multiscale-band": "multiscale", "multiscale-counter": "multiscale",
          "multiscale-held-from-multiscale": "multiscale",
          "multiscale-held-frozen": "multiscale", "multiscale-held-trials4": "multiscale",
          "multiscale-held-frozen-trials4": "multiscale",
          "multiscale-held-control-frozen": "multiscale",
          "multiscale-held-control-frozen-trials4": "multiscale"}
THIRD_LEVEL = ("third-level", "two-level-same-neurons")
STABILITY_TRIALS = 100  # stage 5's trials a set, as analyze stability's default
# the boundary dimension's two maps: with the run's noise, a set's unsteady trials speckle
# the map where its sequences meet (the baseline at 50: 1.76, 1.61-1.96, its shuffled labels
# 2.01), so the map without noise is the deterministic boundary the fractal question asks of
BOUNDARY_NOISE = (("", True), ("-noiseless", False))
CONFIGS = Path(__file__).resolve().parent.parent / "examples" / "beyond"


class Study:
    """One beyond-the-paper study: where it reads and writes, its budget, its helpers."""

    def __init__(self, out: Path, study: Path, configs: Path = CONFIGS, seeds: int = 5,
                 pools=None, quiet: bool = False, population: int | None = None,
                 trial_steps: int | None = None, shrink: int = 1,
                 grids=boundary.DEFAULT_GRIDS, grid: int = 21):
        self.out, self.study, self.configs = Path(out), Path(study), Path(configs)
        self.seeds = list(range(1, seeds + 1))
        self.pools, self.quiet = pools or pool_factory(), quiet
        self.population, self.trial_steps, self.shrink = population, trial_steps, shrink
        self.grids, self.grid = tuple(grids), grid
        lower = self.study / "exp2" / "seed1" / "lower.json"
        if not lower.exists():
            raise RunError(f"{lower}: missing; khepera beyond builds on a study: run khepera "
                           f"reproduce --long --out {self.study} first (or give --study)")
        self.lower = lower
        for name in VARIANTS + THIRD_LEVEL + ("sixteen-goals",):
            if not (self.configs / f"{name}.toml").exists():
                raise RunError(f"{self.configs / name}.toml: missing; give --configs, the "
                               f"folder of the beyond-the-paper configs (examples/beyond)")

    def g(self, generations: int) -> int:
        return max(1, generations // self.shrink)

    def say(self, line: str) -> None:
        if not self.quiet:
            print(f"[beyond] {line}", file=sys.stderr, flush=True)

    def config(self, name: str) -> Path:
        return self.configs / f"{name}.toml"

    def evolve(self, experiment, folder: str, seeds, generations: int, marks=(),
               top_down: Path | None = None) -> None:
        """Every seed of ``folder`` to each mark in turn (marks and ``generations`` unshrunk).
        A config that seeds its genomes (``genome.seed``) starts each seed from the best
        controller at generation ``SEED_FROM`` of that seed's run in ``top_down`` (default the
        study's experiment 2, the top-down baseline; :meth:`start_run` gives a variant's)."""
        marks = sorted({self.g(m) for m in (*marks, generations)})
        seeded = bool(load_config(experiment).genome.seed)
        for m in marks:
            for s in seeds:
                lower = self.start(experiment, top_down, s) if seeded else self.lower
                evolve_marks(experiment, self.out / folder / f"seed{s}", m, s, self.pools,
                             self.quiet, lower, tuple(marks), self.population,
                             self.trial_steps, tag="beyond")

    def start_run(self, variant: str) -> Path | None:
        """Where a seeded variant's seeds start (None: the study's experiment 2)."""
        return self.out / STARTS[variant] if variant in STARTS else None

    def start(self, experiment, top_down: Path | None, s: int) -> Path:
        """The controller a seeded config's seed ``s`` starts from."""
        run = (top_down or self.study / "exp2") / f"seed{s}"
        path = run / f"best_gen{self.g(SEED_FROM)}.json"
        if not path.exists():
            raise RunError(f"{path}: missing; {Path(experiment).stem} starts from that "
                           f"run's best at generation {self.g(SEED_FROM)}: take {run} that far "
                           f"first")
        return path

    def analyse(self, kind: str, controller: Path | None, stem: Path, **options) -> dict | None:
        """An analysis of one kept controller, written to STEM.json and STEM.png once; None
        for a controller not there yet."""
        if controller is None:
            return None
        if kind == "boundary-dimension":
            options["grids"] = self.grids
        return analyse_once(kind, controller, stem.with_suffix(".png"),
                            stem.with_suffix(".json"), self.pools, self.quiet, "beyond",
                            **options)

    def stability(self, folder: str, s: int, generations: int) -> dict | None:
        """The stability analysis of a run's controller kept at a mark (None: not there yet),
        ``STABILITY_TRIALS`` trials a set (shrunk with the generations), in
        diagnosis/FOLDER-seedS-genG-stability.json, which the summary reads."""
        return self.analyse("stability", self.kept(self.out / folder / f"seed{s}", generations),
                            self.stability_stem(folder, s, generations),
                            trials=max(2, STABILITY_TRIALS // self.shrink))

    def stability_stem(self, folder: str, s: int, generations: int) -> Path:
        """Where :meth:`stability` writes (STEM.json, STEM.png) and the summary reads."""
        return self.out / "diagnosis" / f"{folder}-seed{s}-gen{generations}-stability"

    def boundary(self, controller: Path | None, depth: int, s: int) -> None:
        """The boundary dimension of a kept controller of seed ``s`` in the depth-``depth``
        maze, once with the run's noise and once without (``BOUNDARY_NOISE``), two zooms on
        seed 1."""
        for tag, noise in BOUNDARY_NOISE:
            self.analyse("boundary-dimension", controller,
                         self.out / "boundary" / f"depth{depth}-seed{s}{tag}",
                         zoom=2 if s == 1 else 0, noise=noise)

    def kept(self, run: Path, generations: int) -> Path | None:
        """A run's controller kept at a mark; None (said) where the run has not reached it:
        the baseline's analyses wait for the study, and a later call makes them."""
        path = run / f"best_gen{self.g(generations)}.json"
        if not path.exists():
            self.say(f"{path} is not there yet (its run has not reached generation "
                     f"{self.g(generations)}); its analysis waits for a later call")
            return None
        return path

    def post(self, folder: str, s: int, generations: int) -> dict:
        return json.loads((self.out / folder / f"seed{s}" /
                           f"post_eval_gen{self.g(generations)}.json").read_text())

    def retention(self, name: str, run: Path, s: int, generations: int) -> dict | None:
        """The retention analysis of a run's controller kept at a mark, and beside it (in
        diagnosis/NAME-seedS-genG-KIND) the maps that say why: its task-phase map (Figure 5)
        and its scale map (the same map at corridor scale 2, cell by cell). Where its sets
        also hold a bias (``fitness.held_biases``), which then picks a set's sequence as much
        as gamma_task(0) does, a scale map over that bias too (KIND scale-map-GROUP-bias).
        Returns the record of the issue's measure: for a variant trained on several corridor
        scales, the one from its maze alone (retention/NAME-seedS-genG-original-maze.json,
        ``analyze retention --original-maze``), made beside the default."""
        kept = self.kept(run, generations)
        stem = self.out / "diagnosis" / f"{name}-seed{s}-gen{generations}"
        for kind in ("task-phase", "scale-map"):
            self.analyse(kind, kept, Path(f"{stem}-{kind}"), grid=self.grid)
        held = load_config(self.config(name)).fitness.held_biases if name in VARIANTS else ()
        for plane in map(bias_sets, held):
            self.analyse("scale-map", kept, Path(f"{stem}-scale-map{plane_tag(plane)}"),
                         grid=self.grid, plane=plane)
        stem = self.out / "retention" / f"{name}-seed{s}-gen{generations}"
        record = self.analyse("retention", kept, stem)
        if not self.multiscale(name):
            return record
        # trained on several scales, its post-evaluation takes them in turn: the issue's
        # measure takes the stable sets and goals from its maze alone, as the baseline's
        return self.analyse("retention", kept, Path(f"{stem}-original-maze"), original_maze=True)

    def multiscale(self, name: str) -> bool:
        """Whether variant ``name`` trains on several corridor scales (``fitness.scales``)."""
        return name in VARIANTS and len(
            getattr(load_config(self.config(name)).fitness, "scales", ())) > 1

    def picked(self, folder: str, s: int, generations: int) -> dict | None:
        """Stage 6's remedy for a one-draw pick: the kept controller of a run at a mark chosen
        again by re-evaluation (``analyze pick``, its defaults; made only while the run's
        checkpoint is at the mark), then that controller's retention (in its maze alone too,
        for a variant trained on several scales) and its stability, in
        diagnosis/FOLDER-seedS-genG-picked-KIND.json. Returns the pick's record (None: the
        run is not at the mark)."""
        run, g = self.out / folder / f"seed{s}", self.g(generations)
        stem = self.out / "diagnosis" / f"{folder}-seed{s}-gen{generations}-picked"
        record = read_json(Path(f"{stem}-pick.json"))
        if record is None:
            if checkpoint_generation(run) != g:
                self.say(f"{run} is not at generation {g}; its pick waits for it")
                return None
            self.say(f"pick on {run}")
            with self.pools() as pool:
                record = pick(run, pool, out=Path(f"{stem}-pick.png"),
                              json_path=Path(f"{stem}-pick.json"), force=True,
                              progress=None if self.quiet else "pick")[0]
        controller = run / f"picked_gen{g}.json"
        self.analyse("retention", controller, Path(f"{stem}-retention"))
        if self.multiscale(folder):
            self.analyse("retention", controller, Path(f"{stem}-original-maze"),
                         original_maze=True)
        self.analyse("stability", controller, Path(f"{stem}-stability"),
                     trials=max(2, STABILITY_TRIALS // self.shrink))
        return record

    def best_variant(self) -> str:
        """The variant that meets the retention target at 100 (median kept at scale 2 >=
        ``TARGET_KEPT``, median stable goals in the original maze >= ``TARGET_STABLE``), then
        with the highest median kept, then the most median stable goals, then by name. A
        variant trained on several scales is measured in its maze alone (:meth:`retention`)."""
        def key(v):
            rs = [self.retention(v, self.out / v / f"seed{s}", s, 100) for s in self.seeds]
            kept = statistics.median(r["scales"]["2"]["fraction"] if "scales" in r else 0.0
                                     for r in rs)
            stable = statistics.median(r.get("stable_goals_original", 0) for r in rs)
            return kept >= TARGET_KEPT and stable >= TARGET_STABLE, kept, stable, v
        return max(VARIANTS, key=key)

    def carry_best(self, experiment, folder: str, seeds, generations: int,
                   top_down: Path | None = None) -> None:
        """The seed of ``folder`` with the most stable goals at 200 (then the most goals found,
        then the lowest seed) on to ``generations``."""
        at200 = {s: self.post(folder, s, 200) for s in seeds}
        top = max(seeds, key=lambda s: (at200[s]["stable_goals"], at200[s]["goals_found"], -s))
        self.evolve(experiment, folder, [top], generations, marks=(50, 200), top_down=top_down)

    def merged(self, base: str, variant: str) -> Path:
        """``base``'s config with ``variant``'s changes to the network, genome and fitness
        (its experiment and GA tables left out), written to OUT/BASE-VARIANT.toml."""
        changes = {k: v for k, v in tomllib.loads(self.config(variant).read_text()).items()
                   if k in ("network", "genome", "fitness")}
        cfg = load_config(self.config(base)).replace(
            experiment={"name": f"{base}-{variant}"}, **changes)
        path = self.out / f"{base}-{variant}.toml"
        atomic_write_text(path, dumps_config(cfg))
        return path


def beyond(out: Path, study: Path, **options) -> dict:
    st = Study(out, study, **options)
    st.out.mkdir(parents=True, exist_ok=True)
    baseline = [st.study / "exp2" / f"seed{s}" for s in st.seeds]
    # 1. retention: the baseline at each mark it keeps; then every variant at a mark, and its
    # retention there, before any variant goes past it (early rows compare them all)
    for g in (50, 100, 200):
        for s, run in zip(st.seeds, baseline):
            st.retention("baseline", run, s, g)
    for m in (50, 100):
        for v in VARIANTS:  # a variant another starts from comes before it
            st.evolve(st.config(v), v, st.seeds, m, marks=(50,), top_down=st.start_run(v))
            for s in st.seeds:
                st.retention(v, st.out / v / f"seed{s}", s, m)
    # 2., 3. the boundary dimension at depth 3 and depth 4, sixteen goals to 50
    for s, run in zip(st.seeds, baseline):
        st.boundary(st.kept(run, 50), 3, s)
    st.evolve(st.config("sixteen-goals"), "sixteen-goals", st.seeds, 50)
    for s in st.seeds:
        st.boundary(st.kept(st.out / "sixteen-goals" / f"seed{s}", 50), 4, s)
    # 4. sixteen goals to 200
    three = st.seeds[:3]
    st.evolve(st.config("sixteen-goals"), "sixteen-goals", three, 200, marks=(50,))
    # 5. a third level against two levels of as many neurons
    for m in (50, 100):
        for arm in THIRD_LEVEL:
            st.evolve(st.config(arm), arm, st.seeds, m, marks=(50,))
            for s in st.seeds:
                st.stability(arm, s, m)
    # 6. the best variant to 200
    best = st.best_variant()
    st.say(f"the best retention variant: {best}")
    st.evolve(st.config(best), best, st.seeds, 200, marks=(50, 100), top_down=st.start_run(best))
    for s in st.seeds:
        st.retention(best, st.out / best / f"seed{s}", s, 200)
        st.picked(best, s, 200)
    # 7. the best sixteen-goals seed to 500
    st.carry_best(st.config("sixteen-goals"), "sixteen-goals", three, 500)
    # 8., 9. sixteen goals with the best variant's changes to 200, its best seed to 500
    # (a seeded variant's sixteen-goals twin starts from the sixteen-goals run of its seed)
    merged, top_down = st.merged("sixteen-goals", best), st.out / "sixteen-goals"
    st.evolve(merged, f"sixteen-goals-{best}", three, 200, marks=(50,), top_down=top_down)
    st.carry_best(merged, f"sixteen-goals-{best}", three, 500, top_down=top_down)
    return summarize(st)


def top_level_split(post: dict, task_sets: int, turns: int = 2) -> float | None:
    """The third level's division of work: of the top sets whose stable combinations hold at
    least two distinct goals, the fraction whose goals all share their first ``turns`` turns
    (the top level choosing them); None when no top set holds two. One goal held under several
    task sets divides nothing, so it does not count."""
    goals: dict[int, set] = {}
    for row in post["sets"]:
        if row["stable"] and row["most_frequent"]:
            goals.setdefault(row["set"] // task_sets, set()).add(row["most_frequent"])
    tops = [g for g in goals.values() if len(g) >= 2]
    return sum(len({s[:turns] for s in g}) == 1 for g in tops) / len(tops) if tops else None


def _stability_row(r: dict) -> dict:
    """A stability analysis's goals held by its estimate (a set at the rule's fraction of its
    trials), the sets that hold them, the sets at 97% or more, the rule's mean stable goals
    and an evaluation's mean fitness, drawn from the same trials."""
    return {"held": r["stable_goals_by_estimate"],
            "held_sets": sum(x["stable_by_estimate"] for x in r["sets"]),
            "sets_97": sum(x["chance"] >= 0.97 for x in r["sets"]),
            "rule_mean": r["stable_goals_mean"],
            "fitness": r["fitness"]["mean"] if r["fitness"] else None}


def _posts(st: Study, folder: str, generations: int) -> dict:
    """Goals found and stable goals by seed at a mark, for the seeds that reached it (and, for
    a run with a top level, :func:`top_level_split`; where a stability analysis of its kept
    controller is in diagnosis/, :func:`_stability_row`)."""
    rows = {}
    for s in st.seeds:
        run = st.out / folder / f"seed{s}"
        p = read_json(run / f"post_eval_gen{st.g(generations)}.json")
        if p is None:
            continue
        rows[s] = {"goals_found": p["goals_found"], "stable_goals": p["stable_goals"]}
        fitness = tomllib.loads((run / "config.toml").read_text()).get("fitness", {})
        if fitness.get("top_sets"):
            # None where no top set holds two stable goals: no division to measure
            rows[s]["top_level_split"] = top_level_split(p, fitness["task_sets"])
        r = read_json(st.stability_stem(folder, s, generations).with_suffix(".json"))
        if r is not None and "error" not in r:
            rows[s].update(_stability_row(r))
    return rows


def _marks(st: Study, folder: str) -> list[int]:
    """The study's marks, and at full scale (no ``--shrink``, where a file's generation is its
    mark) every other generation a run of ``folder`` was post-evaluated at by hand
    (``khepera evolve --post-eval-only`` on a run whole there: sixteen-goals seed 1's
    260-450)."""
    marks = {50, 100, 200, 500}
    if st.shrink == 1:
        names = (p.stem.removeprefix("post_eval_gen")
                 for p in (st.out / folder).glob("seed*/post_eval_gen*.json"))
        marks |= {int(n) for n in names if n.isdigit()}
    return sorted(marks)


def _with_stats(rows: dict) -> dict:
    """Each key's stats over the seeds, a seed without it counting as None (n < of)."""
    keys = dict.fromkeys(k for r in rows.values() for k in r)
    return {"seeds": rows, **{k: stats([r.get(k) for r in rows.values()]) for k in keys}}


def _retention_row(r: dict) -> dict:
    if "error" in r:  # no stable set to test: none kept
        return {"stable_goals": 0, **{f"kept_x{f}": 0.0 for f in ("1.5", "2", "3")}}
    return {"stable_goals": r["stable_goals_original"],
            **{f"kept_x{f}": v["fraction"] for f, v in r["scales"].items()}}


def _map_row(r: dict) -> dict:
    """The goals' sequences a scale map holds in the maze, the cells kept at scale 2 and the
    sequences they hold."""
    goals = {lab for labs, reached in zip(r["labels"], r["goal_reached"])
             for lab, ok in zip(labs, reached) if ok}
    return {"sequences": len(goals), "cells_kept": r["fraction_same"],
            "sequences_kept": len(r["counts_same"])}


def _by_mark(st: Study, folder: str, suffix: str, row) -> dict:
    """{name: {mark: stats of ``row(record)`` over the seeds}} for the baseline and every
    variant at generations 50, 100 and 200, from OUT/FOLDER/NAME-seedS-genG{suffix}.json."""
    out: dict = {}
    for name in ("baseline",) + VARIANTS:
        for g in (50, 100, 200):
            rows = {s: row(r) for s in st.seeds if (r := read_json(
                st.out / folder / f"{name}-seed{s}-gen{g}{suffix}.json")) is not None}
            if rows:
                out.setdefault(name, {})[str(g)] = _with_stats(rows)
    return out


def summarize(st: Study) -> dict:
    """Every number BEYOND.md reports, from whatever part of the study is done; written to
    OUT/summary.json."""
    summary: dict = {"seeds": st.seeds, "study": str(st.study), "shrink": st.shrink}
    if retention := _by_mark(st, "retention", "", _retention_row):
        summary["retention"] = retention
    # a multiscale run's sets stable in its maze alone (analyze retention --original-maze)
    if retention := _by_mark(st, "retention", "-original-maze", _retention_row):
        summary["retention_original_maze"] = retention
    # stage 6's kept controllers chosen again by re-evaluation (analyze pick)
    for key, suffix in (("retention_picked", "-picked-retention"),
                        ("retention_picked_original_maze", "-picked-original-maze")):
        if retention := _by_mark(st, "diagnosis", suffix, _retention_row):
            summary[key] = retention
    if maps := _by_mark(st, "diagnosis", "-scale-map", _map_row):
        summary["scale_maps"] = maps
    if maps := _by_mark(st, "diagnosis", "-scale-map" + plane_tag(bias_sets("task")), _map_row):
        summary["scale_maps_task_bias"] = maps  # over the held bias (multiscale-held)
    dims = {}
    # the study's maps (generation 50), and any made by hand of a controller kept at 200
    # (``analyze boundary-dimension .../best_gen200.json --json boundary/depthD-seedS-gen200...``)
    for depth, gen, tag in ((d, g, t) for d in (3, 4) for g in ("", "-gen200")
                            for t, _ in BOUNDARY_NOISE):
        rows = {}
        for s in st.seeds:
            r = read_json(st.out / "boundary" / f"depth{depth}-seed{s}{gen}{tag}.json")
            if r is not None and "error" not in r:
                d = r["dimension"]
                rows[s] = {"dimension": d["dimension"], "ci95": d["ci95"],
                           "across_grids": r["dimension_grids"]["dimension"],
                           "smooth": r["baselines"]["smooth"]["dimension"]["dimension"],
                           "shuffled": r["baselines"]["shuffled"]["dimension"]["dimension"]}
        if rows:
            dims[f"depth{depth}{gen}{tag}"] = {"seeds": rows, **{
                k: stats([r[k] for r in rows.values()])
                for k in ("dimension", "across_grids", "smooth", "shuffled")}}
    if dims:
        summary["boundary_dimension"] = dims
    for folder in ("sixteen-goals", *(f"sixteen-goals-{v}" for v in VARIANTS), *THIRD_LEVEL,
                   *VARIANTS):
        marks = {str(g): _with_stats(rows) for g in _marks(st, folder)
                 if (rows := _posts(st, folder, g))}
        if marks:
            summary.setdefault("goals", {})[folder] = marks
    _third_level_figures(st, summary.get("goals", {}))
    _retention_figure(st, summary)
    if runs := _runs(st):
        summary["runs"] = runs
    atomic_write_text(st.out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def _runs(st: Study) -> dict:
    """The generations each run folder's checkpoint holds, by folder and seed: where every run
    of the study stands, between its marks too (what ``khepera beyond`` carries on next)."""
    runs: dict = {}
    found = [p for p in st.out.glob("*/seed*") if p.name[4:].isdigit() and is_run_folder(p)]
    for run in sorted(found, key=lambda p: (p.parent.name, int(p.name[4:]))):
        runs.setdefault(run.parent.name, {})[run.name[4:]] = checkpoint_generation(run)
    return runs


def _third_level_figures(st: Study, goals: dict) -> None:
    """Stage 5's comparison at each mark both arms have reached on some seed: goals found and
    stable goals, seed by seed, in OUT/third-level-genG.png."""
    arms = [goals.get(arm, {}) for arm in THIRD_LEVEL]
    for g in sorted(set(arms[0]) & set(arms[1]), key=int):
        seeds = sorted(set(arms[0][g]["seeds"]) & set(arms[1][g]["seeds"]))
        if seeds:
            # lazy (matplotlib), as reproduce's: a summary with no figure to draw never loads it
            from replay.plots import plot_compare_flat
            rows = [{"seed": s, **{arm: by_g[g]["seeds"][s] for arm, by_g in
                                   zip(THIRD_LEVEL, arms)}} for s in seeds]
            plot_compare_flat({"arms": list(THIRD_LEVEL), "runs": rows},
                              st.out / f"third-level-gen{g}.png")


def _retention_figure(st: Study, summary: dict) -> None:
    """The issue's retention measure, row by row and seed by seed, against the target, in
    OUT/retention-target.png (rows: :func:`retention_rows`)."""
    if rows := retention_rows(st, summary):
        from replay.plots import plot_retention_target  # lazy, as _third_level_figures's
        plot_retention_target(rows, TARGET_KEPT, TARGET_STABLE, st.out / "retention-target.png",
                              seeds=len(st.seeds))


def retention_rows(st: Study, summary: dict) -> list[dict]:
    """The issue's retention measure of the baseline and every variant at each mark it has
    reached, a variant trained on several corridor scales in its maze alone, and stage 6's
    re-picked controllers as rows of their own: [{label, seeds: {seed: (stable goals in the
    original maze, fraction of stable sets kept at scale 2)}}]."""
    rows = []
    for name in ("baseline",) + VARIANTS:
        alone = st.multiscale(name)  # False for the baseline, not a variant
        for key, tag in (("retention", ""), ("retention_picked", ", re-picked")):
            by_g = summary.get(f"{key}_original_maze" if alone else key, {}).get(name, {})
            for g, r in by_g.items():
                rows.append({"label": f"{name}, generation {g}{tag}", "seeds": {
                    s: (v["stable_goals"], v["kept_x2"]) for s, v in r["seeds"].items()}})
    return rows


def _map_line(r: dict) -> str:
    return (f"sequences in the map {fmt_range(r['sequences'])}; cells kept at scale 2 "
            f"{fmt_range(r['cells_kept'], '.0%')}, in {fmt_range(r['sequences_kept'])} "
            f"sequences")


def _seeds(r: dict) -> str:
    n = len(r["seeds"])
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _seed_list(seeds: list[str]) -> str:
    """'seed 3', 'seeds 1, 2', 'seeds 1-5', 'seeds 1, 3-5'."""
    ns, spans = sorted(map(int, seeds)), []
    for n in ns:
        if spans and n == spans[-1][1] + 1:
            spans[-1][1] = n
        else:
            spans.append([n, n])
    text = ", ".join(f"{a}-{b}" if b > a + 1 else ", ".join(map(str, range(a, b + 1)))
                     for a, b in spans)
    return f"seed{'s' * (len(ns) > 1)} {text}"


def format_summary(summary: dict) -> str:
    lines = []
    def kept(r):
        return (f"stable goals {fmt_range(r['stable_goals'])}; stable sets kept at scale 1.5 "
                f"{fmt_range(r['kept_x1.5'], '.0%')}, 2 {fmt_range(r['kept_x2'], '.0%')}, 3 "
                f"{fmt_range(r['kept_x3'], '.0%')}")
    by_mark = (("retention", "retention", kept),
               ("retention_original_maze", "retention in the original maze", kept),
               ("retention_picked", "retention, controller re-picked", kept),
               ("retention_picked_original_maze",
                "retention in the original maze, controller re-picked", kept),
               ("scale_maps", "scale map", _map_line),
               ("scale_maps_task_bias", "scale map over the held bias", _map_line))
    for key, label, line in by_mark:
        for name, by_g in summary.get(key, {}).items():
            for g, r in by_g.items():
                lines.append(f"{label}, {name}, generation {g}: {line(r)} ({_seeds(r)})")
    for depth, r in summary.get("boundary_dimension", {}).items():
        d = ".2f"  # two decimals, as BEYOND.md's tables give them
        lines.append(f"boundary dimension, {depth}: {fmt_range(r['dimension'], d)} (smooth "
                     f"{fmt_range(r['smooth'], d)}, shuffled {fmt_range(r['shuffled'], d)}; "
                     f"{_seeds(r)})")
    for folder, by_g in summary.get("goals", {}).items():
        for g, r in by_g.items():
            split = ""
            if "top_level_split" in r:
                t = r["top_level_split"]
                split = f", top level choosing the first two turns {fmt_range(t, '.0%')}"
                if t["n"] < t["of"]:
                    split += (f" in the {t['n']} of {t['of']} seeds with a top set of two "
                              f"stable goals")
            held = ""
            if "held" in r:
                h = r["held"]
                held = (f"; by its stability trials, held {fmt_range(h)} in "
                        f"{fmt_range(r['held_sets'])} sets, sets at 97% or more "
                        f"{fmt_range(r['sets_97'])}, the rule's mean "
                        f"{fmt_range(r['rule_mean'], '.2f')}, fitness "
                        f"{fmt_range(r['fitness'], '.1f')}")
                if h["n"] < h["of"]:
                    held += f", from {h['n']} of the {h['of']} seeds"
            lines.append(f"{folder}, generation {g}: found {fmt_range(r['goals_found'])}, stable "
                         f"{fmt_range(r['stable_goals'])}{split}{held} ({_seeds(r)})")
    for folder, by_seed in summary.get("runs", {}).items():
        at: dict = {}
        for s, g in by_seed.items():
            at.setdefault(g, []).append(s)
        lines.append(f"runs, {folder}, generations evolved: " + ", ".join(
            f"{g} ({_seed_list(seeds)})" for g, seeds in sorted(at.items(), reverse=True)))
    return "\n".join(lines) or "nothing of the study is done yet"
