"""``khepera evolve``: resolve the config from the command line, run, post-evaluate, report."""
from __future__ import annotations

import sys
from pathlib import Path

from tqdm import tqdm

from evolve import config as config_mod
from evolve.pool import make_pool
from evolve.run import Run, resolve_lower, run_name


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
    lower = resolve_lower(args.lower) if args.lower else None
    run = Run(cfg, out, resume=args.resume or args.post_eval_only, lower=lower)
    if args.post_eval_only:
        _report_post(run.post_evaluate(), out)
        return 0
    if not run.finished:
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
