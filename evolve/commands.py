"""``khepera evolve``: resolve the config from the command line, run, post-evaluate, report."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from tqdm import tqdm

from evolve import config as config_mod
from evolve.pool import check_memory, make_pool, worker_memory_mb
from evolve.run import Run, RunError, is_run_folder, resolve_lower, run_name


def resolve_config(args) -> dict:
    cfg = config_mod.load_config(args.experiment)
    if args.generations is not None:
        cfg["ga"]["generations"] = args.generations
    if args.population is not None:
        cfg["ga"]["population"] = args.population
        cfg["ga"]["parents"] = max(1, args.population // 4)  # the paper's 80 / 20
    if args.seed is not None:
        cfg["ga"]["seed"] = args.seed
    if args.drive is not None:
        cfg["sim"]["drive"] = args.drive
    return config_mod.check_consistent(cfg, "command line")


def evolve_command(args) -> int:
    cfg = resolve_config(args)
    if args.workers is not None and args.workers < 1:
        raise config_mod.ConfigError(f"--workers {args.workers}: expected an integer >= 1")
    out = Path(args.out) if args.out else Path("runs") / run_name(cfg)
    workers = args.workers or os.cpu_count() or 1
    per_worker = worker_memory_mb(cfg["eval"]["batch_size"], cfg["fitness"]["steps"])
    memory_note = check_memory(workers if not args.scheduler else 1, per_worker)
    lower = resolve_lower(args.lower) if args.lower else None
    if args.post_eval_only and not is_run_folder(out):
        raise RunError(f"{out}: no run to post-evaluate; give the run folder with --out")
    run = Run(cfg, out, resume=args.resume or args.post_eval_only, lower=lower)
    if args.post_eval_only:
        _report_post(run.post_evaluate(), out)
        return 0
    if not run.finished:
        if not args.quiet:
            print(f"{out}: {memory_note}", file=sys.stderr)
        pool = make_pool(args.workers, args.scheduler)
        bar = tqdm(total=run.generations, initial=run.state.generation, unit="gen",
                   desc=run_name(run.cfg), disable=args.quiet, file=sys.stderr, dynamic_ncols=True)

        def progress(row):
            bar.set_postfix(best=f"{row['best']:.4g}", mean=f"{row['mean']:.4g}")
            bar.update(1)

        try:
            run.evolve(pool, progress)
        finally:
            bar.close()
            pool.close()
    summary = run.post_evaluate()
    if not args.quiet:
        last = run.history[-1]
        print(f"{out}: {len(run.history)} generations, best {last['best']:.4g}, "
              f"mean {last['mean']:.4g}")
        _report_post(summary, out)
    return 0


def _report_post(summary: dict, out: Path) -> None:
    if summary["experiment"] == "tmaze":
        for side in ("left", "right"):
            s = summary[side]
            print(f"  {side} epoch: correct first turn {s['turn_success']:.0%} of {s['trials']} "
                  f"trials, goal reached {s['goal_reached']:.0%}, wall contacts {s['collisions']}")
    else:
        print(f"  goals found {summary['goals_found']}, stable goals {summary['stable_goals']} "
              f"({', '.join(summary['stable']) or 'none'})")
    print(f"  post-evaluation written to {out / 'post_eval.json'}")


def analyze_command(args) -> int:
    """``khepera analyze control-phase|task-phase|retention RUN_DIR``: sweep, draw, write JSON."""
    import json

    from evolve import analysis
    from khepera_mj.files import atomic_write_text
    from replay import plots
    from replay.commands import load_run_controller
    from evolve.run import RunError

    if args.analysis == "compare-flat":
        return compare_flat_command(args)
    if len(args.run) != 1:
        raise RunError(f"{args.analysis} takes one run folder, got {len(args.run)}")
    args.run = args.run[0]
    controller, cfg, folder = load_run_controller(args.run)
    base = folder or Path(args.run).parent
    lower_path = base / "lower.json"
    lower = resolve_lower(lower_path) if lower_path.exists() else None
    want = {"control-phase": "tmaze", "task-phase": "eight-goal", "retention": "eight-goal"}
    if controller.experiment != want[args.analysis]:
        raise RunError(f"{args.run}: {args.analysis} needs a {want[args.analysis]} run, this is a "
                       f"{controller.experiment} one")
    desc = None if args.quiet else args.analysis
    pool = make_pool(args.workers, args.scheduler)
    try:
        if args.analysis == "control-phase":
            result = analysis.control_phase(pool, cfg, controller, grid=args.grid, seed=args.seed,
                                            progress=desc)
            draw, name = plots.plot_control_phase, "fig3"
            t0, t1 = result["threshold_c0"], result["threshold_c1"]
            summary = (f"left {result['counts']['L']}, right {result['counts']['R']}, collision "
                       f"{result['counts']['C']}; left/right threshold on control neuron 0: "
                       f"{_fmt(t0)}; on control neuron 1: {_fmt(t1)}")
        elif args.analysis == "task-phase":
            lo, hi = _span(args.range)
            result = analysis.task_phase(pool, cfg, controller, lower, grid=args.grid,
                                         span=(lo, hi), seed=args.seed, progress=desc)
            draw, name = plots.plot_task_phase, "fig5"
            summary = "; ".join(f"{k.replace('_', ' ')} {v['observed']:.3f} (shuffled "
                                f"{v['shuffled_mean']:.3f} ± {v['shuffled_std']:.3f})"
                                for k, v in result["order"].items())
        else:
            post = base / "post_eval.json"
            if not post.exists():
                raise RunError(f"{post}: missing; run khepera evolve ... --post-eval-only first")
            sets = [s["set"] for s in json.loads(post.read_text())["sets"] if s["stable"]]
            if not sets:
                raise RunError(f"{post}: the controller has no stable task set to test")
            result = analysis.retention(pool, cfg, controller, lower, sets, trials=args.trials,
                                        seed=args.seed, progress=desc)
            result["figure6"] = _figure6(cfg, controller, result, base, args)
            draw, name = None, "fig6"
            summary = (f"{result['retained']} of {result['of']} stable sets reach the same goal "
                       f"in the enlarged maze: " + ", ".join(
                           f"{r['original']}->{r['enlarged']}" for r in result["sets"]))
    finally:
        pool.close()
    out = Path(args.out) if args.out else base / f"{name}.png"
    if draw is not None:
        draw(result, out)
    js = Path(args.json) if args.json else base / f"{args.analysis.replace('-', '_')}.json"
    atomic_write_text(js, json.dumps(result, indent=1) + "\n")
    print(f"{args.analysis}: {summary}")
    print(f"  wrote {out} and {js}")
    return 0


def _fmt(t: dict) -> str:
    if t["threshold"] is None:
        return "no switch"
    return (f"{t['threshold']:.2f} ({t['below']} below it, {t['lines_with_switch']} of "
            f"{t['lines']} lines switch)")


def _span(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise config_mod.ConfigError(f"--range {text!r}: expected LO,HI such as -10,10") from None
    if not lo < hi:
        raise config_mod.ConfigError(f"--range {text!r}: expected LO < HI")
    return lo, hi


def _figure6(cfg, controller, result, base: Path, args) -> dict:
    """Figure 6: the Fig. 4 traces in the enlarged maze for one set whose sequence changed."""
    from replay.commands import log_recording
    from replay.episode import TrialSpec, default_seed, run_trial
    from replay.log import read_log
    from replay.plots import plot_episode
    changed = [r for r in result["sets"] if not r["retained"]] or result["sets"]
    row = changed[0]
    spec = TrialSpec(experiment="eight-goal", maze="enlarged", drive=cfg["sim"]["drive"],
                     steps=2000, seed=default_seed(args.seed), task_set=row["set"])
    rec = run_trial(cfg, controller, spec)
    log_path = base / "fig6_enlarged.mcap"
    log_recording(log_path, spec, cfg, controller, rec)
    out = Path(args.out) if args.out else base / "fig6.png"
    plot_episode(read_log(log_path), out)
    return {"set": row["set"], "original": row["original"], "enlarged": rec.result["turns"],
            "log": str(log_path)}


def flat_config(cfg: dict) -> dict:
    """The flat counterpart of a hierarchical eight-goal run: the same neurons, budget and
    seed, every neuron connected to every neuron and to the IR inputs, all parameters free."""
    import copy
    flat = copy.deepcopy(cfg)
    flat["network"]["connectivity"] = "flat"
    flat["experiment"]["name"] = cfg["experiment"]["name"] + "-flat"
    return flat


def compare_flat_command(args) -> int:
    """Evolve the flat counterpart of each hierarchical eight-goal run (resumable, in
    ``RUN-flat``) and compare goals found and stable goals after post-evaluation."""
    import json
    import statistics

    from khepera_mj.files import atomic_write_text
    from replay.plots import plot_compare_flat
    from evolve.run import Run, RunError

    rows = []
    for run_dir in map(Path, args.run):
        path = run_dir / "config.toml"
        if not path.exists():
            raise RunError(f"{run_dir}: not a run folder (no config.toml)")
        cfg = config_mod.loads_config(path.read_text(), str(path))
        if cfg["experiment"]["kind"] != "eight-goal" or \
                cfg["network"]["connectivity"] != "hierarchical":
            raise RunError(f"{run_dir}: compare-flat needs hierarchical eight-goal runs")
        hier = Run(cfg, run_dir, resume=True)
        if not hier.finished:
            raise RunError(f"{run_dir}: unfinished; resume it first (khepera evolve ... --resume)")
        flat_dir = run_dir.parent / f"{run_dir.name}-flat"
        flat = Run(flat_config(cfg), flat_dir, resume=True)
        if not flat.finished:
            pool = make_pool(args.workers, args.scheduler)
            bar = tqdm(total=flat.generations, initial=flat.state.generation, unit="gen",
                       desc=f"flat {run_dir.name}", disable=args.quiet, file=sys.stderr)
            try:
                flat.evolve(pool, lambda row: bar.update(1))
            finally:
                bar.close()
                pool.close()
        h, f = hier.post_evaluate(), flat.post_evaluate()
        rows.append({"run": str(run_dir), "flat_run": str(flat_dir),
                     "seed": cfg["ga"]["seed"], "generations": cfg["ga"]["generations"],
                     "hierarchical": {"goals_found": h["goals_found"],
                                      "stable_goals": h["stable_goals"],
                                      "best_fitness": hier.history[-1]["best"]},
                     "flat": {"goals_found": f["goals_found"], "stable_goals": f["stable_goals"],
                              "best_fitness": flat.history[-1]["best"]}})
    summary = {"runs": rows}
    for net in ("hierarchical", "flat"):
        for k in ("goals_found", "stable_goals"):
            vals = [r[net][k] for r in rows]
            summary[f"{net}_{k}_median"] = statistics.median(vals)
    base = Path(args.run[0]).parent
    js = Path(args.json) if args.json else base / "compare_flat.json"
    out = Path(args.out) if args.out else base / "compare_flat.png"
    atomic_write_text(js, json.dumps(summary, indent=1) + "\n")
    plot_compare_flat(summary, out)
    print("compare-flat: stable goals hierarchical "
          + ", ".join(str(r["hierarchical"]["stable_goals"]) for r in rows)
          + " vs flat " + ", ".join(str(r["flat"]["stable_goals"]) for r in rows))
    print(f"  wrote {out} and {js}")
    return 0
