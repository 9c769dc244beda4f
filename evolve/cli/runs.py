"""The commands that make things: a maze scene, the demo, a run (``evolve``), the two studies
(``reproduce``, ``beyond``), the benchmark; and ``runs``, the list of run folders."""
from __future__ import annotations

import json
import os
import sqlite3
import sys
from pathlib import Path

from tqdm import tqdm

from khepera_mj import maze, robot
from khepera_mj.demo import run_demo
from khepera_mj.files import atomic_write_text
from evolve import bench, boundary
from evolve import beyond as beyond_mod
from evolve import config as config_mod
from evolve.cli.common import UsageError, check_out, say
from evolve.pool import check_memory, make_pool, pool_factory, worker_memory_mb
from evolve.records import RecordsError
from evolve.reproduce import format_summary, reproduce, summarize
from evolve.run import Run, RunError, find_run_folders, is_run_folder, read_run_config, \
    resolve_lower, run_name, run_summary


def cmd_maze(args) -> int:
    if args.standard:
        for path in maze.write_standard_scenes(robot.MODELS_DIR / "mazes"):
            print(f"wrote {path}")
        return 0
    if not args.name or not args.out:
        raise UsageError("khepera maze: give NAME and --out FILE.xml (or --standard)")
    d = {"name": args.name, **{k: getattr(args, k) for k in ("depth", "scale", "width")
                               if getattr(args, k) is not None}}
    params = maze.maze_from_dict(d)
    layout = maze.build_layout(params)
    check_out(args.out, ".xml", "--out")
    out = Path(args.out)
    maze.write_scene(maze.build_scene(layout, args.drive), out)
    print(f"wrote {out}: {params.name}, depth {params.depth}, {len(layout.goals)} goals "
          f"({', '.join(layout.goal_labels)}), drive {args.drive}")
    return 0


def cmd_demo(args) -> int:
    return run_demo(drive=args.drive, maze_name=args.maze)


def resolve_config(args) -> config_mod.Config:
    """The run's settings: the experiment named (over its task's defaults), or, with only
    ``--out`` of an existing run, that run's own ``config.toml``; then the options."""
    if args.experiment is not None:
        cfg = config_mod.load_config(args.experiment)
    elif args.out and is_run_folder(Path(args.out)):
        cfg = read_run_config(args.out)
    else:
        raise UsageError("khepera evolve: give the experiment (tmaze, eight-goal, smoke or "
                         "FILE.toml), or --out of an existing run to resume it")
    ga: dict = {}
    if args.generations is not None:
        ga["generations"] = args.generations
    if args.population is not None:
        ga["population"] = args.population
        ga["parents"] = max(1, args.population // 4)  # the paper's 80 / 20, as TOML does
    if args.seed is not None:
        ga["seed"] = args.seed
    changes = {"ga": ga} if ga else {}
    if args.drive is not None:
        changes["sim"] = {"drive": args.drive}
    return cfg.replace(**changes) if changes else cfg


def cmd_evolve(args) -> int:
    cfg = resolve_config(args)
    out = Path(args.out) if args.out else Path("runs") / run_name(cfg)
    workers = args.workers or os.cpu_count() or 1
    per_worker = worker_memory_mb(cfg.eval.batch_size, cfg.fitness.steps)
    memory_note = check_memory(workers if not args.scheduler else 1, per_worker)
    lower = resolve_lower(args.lower) if args.lower else None
    existed = is_run_folder(out)
    if args.post_eval_only and not existed:
        raise RunError(f"{out}: no run to post-evaluate; give the run folder with --out")
    pool = None
    if args.scheduler and not args.post_eval_only and not existed:
        # reach the scheduler before anything is written: a wrong address leaves no folder
        pool = make_pool(args.workers, args.scheduler, args.connect_timeout)
    try:
        run = Run(cfg, out, resume=args.resume or args.post_eval_only, lower=lower)
        if args.post_eval_only:
            _report_post(args, run.post_evaluate(), out)
            return 0
        if args.resume and existed:
            say(args, _resume_line(out, run.state.generation, run.generations), file=sys.stderr)
        if not run.finished:
            say(args, f"{out}: {memory_note}", file=sys.stderr)
            pool = pool or make_pool(args.workers, args.scheduler, args.connect_timeout)
            with tqdm(total=run.generations, initial=run.state.generation, unit="gen",
                      desc=run_name(run.cfg), disable=args.quiet > 0, file=sys.stderr,
                      dynamic_ncols=True) as bar:
                def progress(row):
                    bar.set_postfix(best=f"{row['best']:.4g}", mean=f"{row['mean']:.4g}")
                    bar.update(1)
                run.evolve(pool, progress)
    finally:
        if pool is not None:
            pool.close()
    summary = run.post_evaluate()
    last = run.history[-1]
    say(args, f"{out}: {len(run.history)} generations, best {last['best']:.4g}, "
              f"mean {last['mean']:.4g}")
    _report_post(args, summary, out)
    return 0


def _resume_line(out: Path, done: int, asked: int) -> str:
    if done >= asked:
        return f"{out}: finished, {done} of {asked} generations (raise --generations to go on)"
    if done == 0:
        return f"{out}: resuming at generation 0 of {asked} (none done yet)"
    return (f"{out}: resuming at generation {done} of {asked} from its checkpoint (generations "
            f"0-{done - 1} done)")


def _report_post(args, summary: dict, out: Path) -> None:
    lines = []
    known = "sets" in summary or "left" in summary
    if not known:  # a plug-in's summary: its own keys, on one line
        lines.append("  " + json.dumps({k: v for k, v in summary.items()
                                        if k not in ("experiment", "trials_per_epoch")}))
    if "sets" in summary:
        lines.append(f"  goals found {summary['goals_found']}, stable goals "
                     f"{summary['stable_goals']} ({', '.join(summary['stable']) or 'none'})")
    for side in ("left", "right"):
        if side in summary:
            s = summary[side]
            lines.append(f"  {side} epoch: correct first turn {s['turn_success']:.0%} of "
                         f"{s['trials']} trials, goal reached {s['goal_reached']:.0%}, wall "
                         f"contacts {s['collisions']}")
    lines.append(f"  post-evaluation written to {out / 'post_eval.json'}")
    say(args, *lines)


def cmd_reproduce(args) -> int:
    out = Path(args.out)
    if args.summary:
        if not out.is_dir():
            raise UsageError(f"{out}: no study there; give the --out of a khepera reproduce")
        summary = summarize(out, args.seeds)
    else:
        summary = reproduce(out, args.seeds, _pools(args), args.exp1_generations, args.long,
                            args.quiet > 0, args.population, args.exp2_generations, args.grid,
                            args.trial_steps)
    say(args, format_summary(summary), f"wrote {out / 'summary.json'}")
    return 0


def _pools(args):
    """A study's pools, one fresh for each run and analysis, as ``--workers`` and
    ``--scheduler`` ask. A scheduler that does not answer is refused before anything is
    written, as ``khepera evolve`` refuses it."""
    pools = pool_factory(args.workers, args.scheduler, args.connect_timeout)
    if args.scheduler and args.scheduler != "local" and not args.summary:
        pools().close()
    return pools


def cmd_beyond(args) -> int:
    options = dict(configs=Path(args.configs), seeds=args.seeds, pools=_pools(args),
                   quiet=args.quiet > 0, population=args.population,
                   trial_steps=args.trial_steps, shrink=args.shrink,
                   grids=boundary.parse_grids(args.grids), grid=args.grid)
    out = Path(args.out)
    if args.summary:
        if not out.is_dir():
            raise UsageError(f"{out}: no beyond study there; give the --out of a khepera beyond")
        summary = beyond_mod.summarize(beyond_mod.Study(out, Path(args.study), **options))
    else:
        summary = beyond_mod.beyond(out, Path(args.study), **options)
    say(args, beyond_mod.format_summary(summary), f"wrote {out / 'summary.json'}")
    return 0


def cmd_bench(args) -> int:
    check_out(args.json, ".json", "--json")
    r = bench.run_bench(quick=args.quick, workers=args.workers,
                        progress=(lambda m: None) if args.quiet else
                        (lambda m: print(m, file=sys.stderr, flush=True)))
    say(args, bench.format_report(r))
    if args.json:
        atomic_write_text(args.json, json.dumps(r, indent=2) + "\n")
        say(args, f"wrote {args.json}")
    return 0


def cmd_runs(args) -> int:
    root = Path(args.folder)
    if not root.is_dir():
        raise UsageError(f"{root}: no such folder; give a folder that holds run folders "
                         f"(default runs)")
    table = [("RUN", "EXPERIMENT", "SEED", "GENERATIONS", "BEST", "POST-EVALUATION", "STATE")]
    for folder in find_run_folders(root):
        name = str(folder.relative_to(root)) if folder != root else str(root)
        try:
            s = run_summary(folder)
        except (RecordsError, RunError, sqlite3.Error, OSError, KeyError,
                ValueError) as e:  # one bad folder, not the list
            table.append((name, "?", "?", "?", "?", f"unreadable ({type(e).__name__})", "?"))
            continue
        table.append((name, s.get("experiment") or "?", str(s.get("seed")),
                      f"{s['done']}/{s.get('generations')}",
                      "-" if s["best"] is None else f"{s['best']:.4g}",
                      _post_words(s), "finished" if s["done"] >= (s.get("generations") or 0)
                      else "resumable"))
    if len(table) == 1:
        say(args, f"no run folders (with a run.sqlite or checkpoint) under {root}")
        return 0
    widths = [max(len(row[k]) for row in table) for k in range(len(table[0]))]
    say(args, *("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table))
    return 0


def _post_words(s: dict) -> str:
    post = s.get("post")
    if not post:
        return "-"
    if "goals_found" in post:
        words = f"goals {post['goals_found']} found / {post['stable_goals']} stable"
    elif "left" in post and "right" in post:
        words = (f"turns left {post['left']['turn_success']:.0%} / right "
                 f"{post['right']['turn_success']:.0%}")
    else:
        words = "done"
    if s.get("post_generation") is not None and s["post_generation"] < s["done"] - 1:
        words += f" (generation {s['post_generation']})"
    return words
