"""``khepera reproduce``: the whole study end to end, resumable.

Every step is a resumable evolution run or a quick analysis, so running the command again
carries on where it stopped. Under ``--out DIR`` (default ``runs/reproduce``):

  exp1/seedS             experiment 1, ``--exp1-generations`` (default 100)
  exp2/seedS             experiment 2 on the chosen lower level, no motor noise, post-evaluated at
                         generations 24 and 50 (and 100 and 200 with ``--long``)
  exp2-noise/seedS       the same with motor noise
  exp2/seedS-flat        the three-arm comparison's flat arms beside each experiment-2 run, same
  exp2/seedS-flat-pretrained   population, generations and seed (compare-flat)
  exp3/seedS.json, .png  experiment 3 on each experiment-2 run at generation 50
  stability/seedS.json, .png   how much of each experiment-2 run's stable-goal count at
                         generation 50 is the luck of its post-evaluation's 10 trials a set;
                         noise-seedS the same for the motor-noise runs, seedS-motor-noise-on
                         for the noiseless runs' controllers tried with motor noise
  fig3.png, fig5.png, fig6.png, compare_flat.png and their JSON, summary.json

The order: experiment 1; experiment 2 to 24 then 50 generations (every seed reaching a mark
before any goes past it); Figures 3, 5 and 6, experiment 3 and the stability; the same with
motor noise, and the stabilities with and without it; the three arms; then, with ``--long``,
both experiment-2 stages to 200. A study stopped at any point has whole rows.

The lower level for experiment 2 is the experiment-1 run that turns left and right in its
post-evaluation with the fewest wall contacts (ties: the higher fitness), as the paper used one
lower level for all of experiment 2.
"""
from __future__ import annotations

import json
import statistics
import sys
from collections import Counter
from pathlib import Path

from khepera_mj.files import atomic_write_bytes, atomic_write_text
from evolve import analysis, boundary
from evolve.config import load_config
from evolve.pool import pool_factory
from evolve.run import Run, read_history, resolve_lower


def evolve_marks(experiment, out: Path, generations: int, seed: int, pools, quiet: bool,
            lower: Path | None = None, checkpoints: tuple[int, ...] = (),
            population: int | None = None, steps: int | None = None,
            tag: str = "reproduce") -> None:
    """Run (or resume) to ``generations``, keeping the post-evaluation and the controller at
    each of ``checkpoints`` (``post_eval_genG.json``, ``best_genG.json``)."""
    for g in sorted(set(checkpoints) | {generations}):
        if g > generations:
            continue
        kept = out / f"post_eval_gen{g}.json"
        if kept.exists():
            continue
        cfg = load_config(experiment).replace(ga={"generations": g, "seed": seed})
        if population is not None:
            cfg = cfg.replace(ga={"population": population, "parents": max(1, population // 4)})
        if steps is not None:
            cfg = cfg.replace(fitness={"steps": steps})
        if not quiet:
            print(f"[{tag}] {out}: to generation {g}", file=sys.stderr, flush=True)
        run = Run(cfg, out, resume=True, lower=None if lower is None else resolve_lower(lower))
        if not run.finished:
            with pools() as pool:
                run.evolve(pool)
        run.post_evaluate()
        # the controller post-evaluated, kept beside its post-evaluation (the marker of a mark
        # done, so written last): a run carried on past a mark can still be analysed at it
        atomic_write_bytes(out / f"best_gen{g}.json", (out / "best.json").read_bytes())
        atomic_write_bytes(kept, (out / "post_eval.json").read_bytes())


def _choose_lower(runs: list[Path]) -> Path:
    def key(run):
        p = json.loads((run / "post_eval.json").read_text())
        fit = float(read_history(run)[-1]["best"])
        both = p["turns_left_and_right"]
        contacts = p["left"]["collisions"] + p["right"]["collisions"]
        return (not both, contacts, -fit)
    return min(runs, key=key)


def _first_generation_turning(run: Path) -> int | None:
    """First generation whose best individual turned correctly in all its trials of both epochs
    without touching a wall (from history.csv)."""
    for r in read_history(run):
        if float(r["best_left_turns"]) == 1 and float(r["best_right_turns"]) == 1 \
                and int(r["best_collisions"]) == 0:
            return int(r["generation"])
    return None


def stats(values):
    vals = [v for v in values if v is not None]
    if not vals:
        return {"median": None, "min": None, "max": None, "n": 0, "of": len(values)}
    return {"median": statistics.median(vals), "min": min(vals), "max": max(vals),
            "n": len(vals), "of": len(values)}


def reproduce(out: Path, seeds: int = 5, pools=None, exp1_generations: int = 100,
              long: bool = False, quiet: bool = False, population: int | None = None,
              exp2_generations: int | None = None, grid: int = 21,
              trial_steps: int | None = None) -> dict:
    """The study, in the order that gives the most for the compute spent: each stage's seeds
    reach a mark before any of them goes past it, and the rows the paper reports at 50
    generations come before those at 200, so that a study stopped early has whole rows.
    ``pools()`` gives a fresh pool for each run and analysis (:func:`evolve.pool.pool_factory`;
    default: one worker process per core)."""
    pools = pools or pool_factory()
    out.mkdir(parents=True, exist_ok=True)
    seed_list = list(range(1, seeds + 1))
    exp1 = [out / "exp1" / f"seed{s}" for s in seed_list]
    for s, run in zip(seed_list, exp1):
        evolve_marks("tmaze", run, exp1_generations, s, pools, quiet,
                     population=population, steps=trial_steps)
    lower = _choose_lower(exp1)
    marks = (24, 50)
    if exp2_generations is not None:  # a shorter study, e.g. to try the pipeline: its half
        marks = tuple(sorted({max(1, exp2_generations // 2), exp2_generations}))  # and its end
    # 100: the beyond-the-paper variants' baseline (khepera beyond)
    long_marks = tuple(m for m in (100, 200) if long and m > max(marks))
    all_marks = marks + long_marks
    noise_cfg = out / "eight-goal-noise.toml"
    atomic_write_text(noise_cfg, '[experiment]\nkind = "eight-goal"\nname = "eight-goal-noise"\n'
                                 '[sim]\nmotor_noise = true\n')
    exp2 = [out / "exp2" / f"seed{s}" for s in seed_list]
    noisy = [out / "exp2-noise" / f"seed{s}" for s in seed_list]

    def to(g, experiment, runs):
        for s, run in zip(seed_list, runs):
            evolve_marks(experiment, run, g, s, pools, quiet, lower, all_marks, population,
                         trial_steps)

    for g in marks:
        to(g, "eight-goal", exp2)
    _analyses(out, lower, exp2, pools, quiet, grid, max(marks))  # Figures 3, 5, 6 at 50
    for g in marks:
        to(g, noise_cfg, noisy)
    _noise_analyses(out, exp2, noisy, pools, quiet, max(marks))
    _compare_flat(out, exp2, pools, quiet)  # the three arms at 50
    for g in long_marks:
        to(g, "eight-goal", exp2)
        to(g, noise_cfg, noisy)
    return summarize(out, seeds)


def read_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None


EXP2_STAGES = {"no_motor_noise": "exp2", "motor_noise": "exp2-noise"}  # summary key: folder
STABILITY = {"stability": "seed{s}.json", "stability_motor_noise": "noise-seed{s}.json",
             "stability_noise_on": "seed{s}-motor-noise-on.json"}  # summary key: its files


def summarize(out: Path, seeds: int = 5) -> dict:
    """Every number REPRODUCTION.md reports, from whatever part of the study under ``out`` is
    done (a stage or mark not reached yet is left out); written to ``out/summary.json``.
    "Generation G" of a history is its G-th evaluated generation (row G - 1), the one a
    G-generation run ends with and post-evaluates."""
    seed_list = list(range(1, seeds + 1))
    summary: dict = {"seeds": seed_list}
    exp1 = {}
    for s in seed_list:
        run = out / "exp1" / f"seed{s}"
        hist, post = read_history(run), read_json(run / "post_eval.json")
        if not hist:
            continue
        exp1[s] = {"generations": len(hist), "first_generation_turning":
                   _first_generation_turning(run),
                   "best_fitness": {g: float(hist[g - 1]["best"]) for g in (1, 10, 30, 100)
                                    if g <= len(hist)}}
        if post is not None:
            exp1[s]["post_eval"] = {e: {"turn_success": post[e]["turn_success"],
                                        "collisions": post[e]["collisions"]}
                                    for e in ("left", "right")}
    if exp1:
        summary["exp1"] = {"seeds": exp1, "first_generation_turning": stats(
            [r["first_generation_turning"] for r in exp1.values()])}
        for g in (1, 10, 30, 100):
            vals = [r["best_fitness"].get(g) for r in exp1.values()]
            if None not in vals:
                summary["exp1"][f"best_fitness_gen{g}"] = stats(vals)
    lower = read_json(out / "exp2" / "seed1" / "lower.json")
    if lower is not None:
        summary["lower"] = lower.get("provenance", {})
    under_way: dict = {}
    for name, stage in EXP2_STAGES.items():
        rows, rules = {}, {}  # rules: each seed's stable fraction, read once for all its marks
        marks = sorted(int(p.stem.removeprefix("post_eval_gen"))
                       for p in (out / stage / "seed1").glob("post_eval_gen*.json"))
        for g in marks:
            per_seed, posts, where = {}, [], {}  # where: each seed's numbers, or its progress
            for s in seed_list:
                run = out / stage / f"seed{s}"
                post, hist = read_json(run / f"post_eval_gen{g}.json"), read_history(run)
                if post is None or len(hist) < g:
                    where[str(s)] = {"generations": len(hist)}
                    continue
                where[str(s)] = {k: post[k] for k in ("goals_found", "stable_goals")}
                posts.append(post)
                h = hist[g - 1]
                if s not in rules:
                    rules[s] = load_config(run / "config.toml").post_eval.stable_fraction
                per_seed[s] = {"best_goals_found": int(float(h["best_goals_found"])),
                               "best_goals_every_trial": int(float(h["best_goals_every_trial"])),
                               "goals_found": post["goals_found"],
                               "stable_goals": post["stable_goals"], "stable": post["stable"],
                               "sets_holding_turns": sets_holding_turns(post, rules[s])}
            if len(per_seed) == len(seed_list):  # only whole rows
                rows[str(g)] = {"seeds": per_seed, "seeds_with_6_stable": sum(
                    r["stable_goals"] >= 6 for r in per_seed.values()),
                    "first_stray_turn": _first_stray_turns(posts)}
                for k in ("best_goals_found", "best_goals_every_trial", "goals_found",
                          "stable_goals"):
                    rows[str(g)][k] = stats([r[k] for r in per_seed.values()])
                turns = sorted({t for r in per_seed.values() for t in r["sets_holding_turns"]},
                               key=int)  # a seed that reaches no goal holds no turn
                rows[str(g)]["sets_holding_turns"] = {t: stats(
                    [r["sets_holding_turns"].get(t, 0) for r in per_seed.values()]) for t in turns}
            elif per_seed:  # a mark some seeds have reached: where each stands
                under_way.setdefault(name, {})[str(g)] = where
        if rows:
            summary.setdefault("exp2", {})[name] = rows
    if under_way:
        summary["exp2_under_way"] = under_way
    for key, fname in (("control_phase", "control_phase.json"), ("task_phase", "task_phase.json"),
                       ("compare_flat", "compare_flat.json")):
        data = read_json(out / fname)
        if data is not None:
            summary[key] = data
    if "compare_flat" not in summary and (partial := _arms_under_way(out, seed_list)):
        summary["compare_flat_under_way"] = partial
    if "compare_flat" in summary and (kept := _curriculum_kept(out, seed_list)):
        summary["compare_flat_curriculum_kept"] = kept
    exp3 = {}
    for s in seed_list:
        r = read_json(out / "exp3" / f"seed{s}.json")
        if r is not None:
            exp3[s] = r if "error" in r else {
                "stable_goals_original": r["stable_goals_original"],
                "scales": {f: {k: v[k] for k in ("retained", "of", "fraction")}
                           for f, v in r["scales"].items()},
                "changes": [f"{x['original']}->{x['enlarged']}" for x in r["sets"]]}
    if exp3:
        summary["exp3"] = exp3
    for key, name in STABILITY.items():
        stab = {s: r for s in seed_list
                if (r := read_json(out / "stability" / name.format(s=s))) is not None}
        if len(stab) == len(seed_list):
            summary[key] = analysis.stability_summary(stab)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


def sets_holding_turns(post: dict, fraction: float) -> dict:
    """How far each set's sequence repeats: for t = 1, 2, ..., the number of sets whose most
    frequent first t turns take at least ``fraction`` of its trials (the stable rule applied to
    the start of the sequence; a trial that reaches no goal counts against). At the last turn
    this is the number of stable sets. A run evolving under motor noise can hold its first
    turns long before it holds a whole sequence."""
    depth = max((len(g) for st in post["sets"] for g in st["goals"] if g), default=0)
    held = {}
    for t in range(1, depth + 1):
        held[str(t)] = 0
        for st in post["sets"]:
            top = max(Counter(g[:t] for g in st["goals"] if g).values(), default=0)
            held[str(t)] += top > 0 and top / len(st["goals"]) >= fraction  # as summarise_post
    return held


def _first_stray_turns(posts) -> dict:
    """Where the instability lies: over the unstable sets that reach some goal, the trials
    whose goal is not their set's most frequent one, counted by the first turn at which their
    sequence differs from it (``none``: no goal reached)."""
    counts = {"1": 0, "2": 0, "3": 0, "none": 0}
    for post in posts:
        for st in post["sets"]:
            if st["stable"] or st["most_frequent"] is None:
                continue
            for goal in st["goals"]:
                if goal is None:
                    counts["none"] += 1
                elif goal != st["most_frequent"]:
                    turn = next(i for i, (a, b) in enumerate(zip(goal, st["most_frequent"]))
                                if a != b)
                    counts[str(turn + 1)] = counts.get(str(turn + 1), 0) + 1
    return counts


def fmt_range(st: dict, spec: str = "g") -> str:
    """Median (min-max) of :func:`stats`, each formatted by ``spec`` (``".0%"``: whole
    percent, ``20% (8%-67%)``)."""
    if st["median"] is None:
        return "none"
    return f"{st['median']:{spec}} ({st['min']:{spec}}-{st['max']:{spec}})"


def _arms_under_way(out: Path, seed_list: list[int]) -> dict:
    """Each flat arm begun before the three-arm comparison is whole: its post-evaluation, or
    how many generations it has evaluated."""
    partial = {}
    for s in seed_list:
        arms = {}
        for arm in analysis.ARMS[1:]:
            run = out / "exp2" / f"seed{s}-{arm}"
            if (post := read_json(run / "post_eval.json")) is not None:
                arms[arm] = {"goals_found": post["goals_found"],
                             "stable_goals": post["stable_goals"]}
            elif hist := read_history(run):
                arms[arm] = {"generations": len(hist)}
        if arms:
            partial[str(s)] = arms
    return partial


def _curriculum_kept(out: Path, seed_list: list[int]) -> dict:
    """Of each arm that starts from experiment 1's blocks, how much of them its best
    controller still carries (:func:`analysis.seeded_kept`), by seed, with the medians."""
    kept = {}
    for arm in analysis.ARMS[1:]:
        rows = {str(s): r for s in seed_list
                if (out / "exp2" / f"seed{s}-{arm}" / "best.json").exists()
                and (r := analysis.seeded_kept(out / "exp2" / f"seed{s}-{arm}")) is not None}
        if rows:
            kept[arm] = {"seeds": rows, **{k: stats([r[k] for r in rows.values()]) for k in (
                "parameters_unchanged", "bits_unchanged_fraction", "median_shift_of_range")}}
    return kept


def format_summary(summary: dict) -> str:
    """The study's headline numbers, one line each, for the terminal."""
    lines = []
    e1 = summary.get("exp1")
    if e1:
        st = e1["first_generation_turning"]
        lines.append(f"experiment 1: {len(e1['seeds'])} seeds; turning both ways at generation "
                     f"{fmt_range(st)} in {st['n']} of {st['of']}")
    for name in EXP2_STAGES:
        stage = f"experiment 2, {name.replace('_', ' ')}"
        for g, r in summary.get("exp2", {}).get(name, {}).items():
            lines.append(f"{stage}, generation {g}: found {fmt_range(r['goals_found'])}, stable "
                         f"{fmt_range(r['stable_goals'])}; "
                         f"{r['seeds_with_6_stable']} of {len(r['seeds'])} seeds with >= 6 stable"
                         + ("; sets holding their first 1, 2, ... turns (median) " + ", ".join(
                             f"{v['median']:g}" for v in r["sets_holding_turns"].values())
                            if "sets_holding_turns" in r else ""))
        for g, seeds in summary.get("exp2_under_way", {}).get(name, {}).items():
            lines.append(f"{stage}, generation {g}, under way (stable goals, found): " + ", ".join(
                f"seed {s} at generation {r['generations']}" if "generations" in r
                else f"seed {s} {r['stable_goals']} ({r['goals_found']})"
                for s, r in seeds.items()))
    for s, r in summary.get("exp3", {}).items():
        lines.append(f"experiment 3, seed {s}: " + (r["error"] if "error" in r else
                     f"{r['scales']['2']['retained']} of {r['scales']['2']['of']} stable sets "
                     f"keep their goal at scale 2"))
    for key, what in (("stability", ""), ("stability_motor_noise", ", evolved with motor noise"),
                      ("stability_noise_on", ", evolved without motor noise and tried with it")):
        if not (st := summary.get(key)):
            continue
        g = sorted({r["generation"] for r in st["runs"].values()})
        lines.append(f"stability at generation {', '.join(map(str, g))}{what}: goals held by a "
                     f"set at the rule's fraction {fmt_range(st['stable_goals_by_estimate'])}; "
                     f"mean count by seed " + ", ".join(f"{r['stable_goals_mean']:.2f}"
                                                         for r in st["runs"].values())
                     + "; fitness of an evaluation by seed " + ", ".join(
                         "?" if r.get("fitness_mean") is None else f"{r['fitness_mean']:.2f}"
                         for r in st["runs"].values())
                     + "; chance the rule counts >= 6 by seed " + ", ".join(
                         f"{r['chance_at_least_6']:.2f}" for r in st["runs"].values())
                     + f"; >= 3 such seeds with chance {st['chance_3_or_more_runs_with_6']:.2f}")
    cf = summary.get("compare_flat")
    if cf:
        lines.append("three arms, stable goals (median): " + ", ".join(
            f"{a} {cf[f'{a}_stable_goals_median']:g}" for a in cf["arms"]))
    for arm, k in summary.get("compare_flat_curriculum_kept", {}).items():
        n = next(iter(k["seeds"].values()))["parameters"]
        shift = k["median_shift_of_range"]
        lines.append(f"three arms, {arm}: of the {n} parameters it took from experiment 1, "
                     f"{fmt_range(k['parameters_unchanged'])} are unchanged; the median one "
                     f"moved by {shift['median']:.1%} ({shift['min']:.1%}-{shift['max']:.1%}) "
                     f"of its range")
    if partial := summary.get("compare_flat_under_way"):
        lines.append("three arms, under way (stable goals, found): " + "; ".join(
            f"seed {s} " + ", ".join(
                f"{arm} at generation {r['generations']}" if "generations" in r else
                f"{arm} {r['stable_goals']} ({r['goals_found']})" for arm, r in arms.items())
            for s, arms in partial.items()))
    return "\n".join(lines) or "nothing of the study is done yet"


def _analyses(out: Path, lower: Path, exp2: list[Path], pools, quiet: bool, grid: int,
              mark: int) -> None:
    """Figures 3 and 5 on the chosen lower level and the experiment-2 run with the most stable
    goals at generation ``mark``; experiment 3 (Figure 6) on every experiment-2 run, in
    ``exp3/seedS``, with the figure of the best one copied to ``fig6.png``; the stability of
    every experiment-2 run's count of stable goals at ``mark``, in ``stability/seedS``."""
    best = max(exp2, key=lambda r: (json.loads((r / f"post_eval_gen{mark}.json").read_text())
                                    ["stable_goals"], str(r)))
    jobs = [("control-phase", lower, out / "fig3.png", out / "control_phase.json"),
            ("task-phase", best, out / "fig5.png", out / "task_phase.json")]
    jobs += [("retention", run, out / "exp3" / f"{run.name}.png",
              out / "exp3" / f"{run.name}.json") for run in exp2]
    # how much of each run's stable-goal count at the mark is the luck of its 10 trials a set
    jobs += [("stability", run / f"best_gen{mark}.json", out / "stability" / f"{run.name}.png",
              out / "stability" / f"{run.name}.json") for run in exp2]
    for name, run, fig, js in jobs:
        analyse_once(name, run, fig, js, pools, quiet, grid=grid)
    fig6 = out / "exp3" / f"{best.name}.png"
    if fig6.exists():
        atomic_write_bytes(out / "fig6.png", fig6.read_bytes())


def _noise_analyses(out: Path, exp2: list[Path], noisy: list[Path], pools, quiet: bool,
                    mark: int) -> None:
    """What motor noise costs, in ``stability/``: every noisy run's controller at ``mark``
    with its own noise (``noise-seedS``), and every noiseless run's with the motor noise
    switched on (``seedS-motor-noise-on``), beside the noiseless ones of :func:`_analyses`."""
    for run in noisy:
        analyse_once("stability", run / f"best_gen{mark}.json",
                     out / "stability" / f"noise-{run.name}.png",
                     out / "stability" / f"noise-{run.name}.json", pools, quiet)
    for run in exp2:
        analyse_once("stability", run / f"best_gen{mark}.json",
                     out / "stability" / f"{run.name}-motor-noise-on.png",
                     out / "stability" / f"{run.name}-motor-noise-on.json", pools, quiet,
                     motor_noise=True)


def analyse_once(kind: str, source: Path, fig: Path, js: Path, pools, quiet: bool,
                 tag: str = "reproduce", **options) -> dict:
    """One analysis (``analysis.analyze``'s, or ``boundary-dimension``) of a run or kept
    controller, written to ``fig`` and ``js`` unless ``js`` exists; an analysis that cannot be
    made (e.g. no stable set to test for retention) writes its reason instead."""
    if not js.exists():
        if not quiet:
            print(f"[{tag}] {kind} on {source}", file=sys.stderr, flush=True)
        fig.parent.mkdir(parents=True, exist_ok=True)
        try:
            with pools() as pool:
                if kind == "boundary-dimension":
                    boundary.analyze(source, pool, out=fig, json_path=js, force=True, **options)
                else:
                    analysis.analyze(kind, source, pool, out=fig, json_path=js, force=True,
                                     **options)
        except ValueError as e:
            atomic_write_text(js, json.dumps({"error": str(e)}) + "\n")
    return json.loads(js.read_text())


def _compare_flat(out: Path, exp2: list[Path], pools, quiet: bool) -> None:
    """The hierarchical network against the two flat arms, each evolved beside its run."""
    js = out / "compare_flat.json"
    if not js.exists():
        summary, _ = analysis.compare_flat(exp2, pools,
                                           progress=not quiet)
        from replay.plots import plot_compare_flat  # lazy (replay/plots.py)
        plot_compare_flat(summary, out / "compare_flat.png")
        atomic_write_text(js, json.dumps(summary, indent=1) + "\n")
