"""``khepera analyze``: the paper's analyses of a run, the stability of its count, the flat
comparison and the boundary dimension."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from khepera_mj.files import atomic_write_text
from evolve import analysis, boundary, pick
from evolve.cli.common import UsageError, check_out, say
from evolve.pool import make_pool
from evolve.run import RunError


def _span(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--range {text!r}: expected LO,HI such as -10,10") from None
    if not lo < hi:
        raise UsageError(f"--range {text!r}: expected LO < HI")
    return lo, hi


def cmd_analyze(args) -> int:
    check_out(args.json, ".json", "--json")
    if args.analysis == "compare-flat":
        return _compare_flat(args)
    check_out(args.out, ".png", "--out")
    if args.motor_noise is not None and args.analysis != "stability":
        raise UsageError(f"--motor-noise is for stability, not {args.analysis}")
    if args.original_maze and args.analysis != "retention":
        raise UsageError(f"--original-maze is for retention, not {args.analysis}")
    if args.scale is not None and args.analysis != "scale-map":
        raise UsageError(f"--scale is for scale-map, not {args.analysis}")
    if args.analysis == "stability" and len(args.run) > 1:
        return _stability_of_runs(args)
    if len(args.run) != 1:
        raise RunError(f"{args.analysis} takes one run folder, got {len(args.run)}")
    if args.individual is not None and args.generation is None:
        raise UsageError("--individual needs --generation G as well")
    for option, value in (("--plane", args.plane), ("--task-set", args.task_set)):
        if value is not None and args.analysis not in ("task-phase", "scale-map"):
            raise UsageError(f"{option} is for task-phase and scale-map, not {args.analysis}")
    span = _span(args.range) if args.range else None
    if args.analysis == "pick" and args.generation is not None:
        raise UsageError("pick chooses from the run's last evaluated generation (its "
                         "checkpoint): leave out --generation")
    with make_pool(args.workers, args.scheduler, args.connect_timeout) as pool:
        if args.analysis == "pick":
            _, summary, paths = pick.pick(
                args.run[0], pool, top=args.top, evaluations=args.evaluations, out=args.out,
                json_path=args.json, force=args.force,
                progress=None if args.quiet else args.analysis)
        elif args.analysis == "boundary-dimension":
            _, summary, paths = boundary.analyze(
                args.run[0], pool, grids=args.grids, span=span or (-10.0, 10.0), zoom=args.zoom,
                seed=args.seed, out=args.out, json_path=args.json,
                progress=None if args.quiet else args.analysis, generation=args.generation,
                individual=args.individual, force=args.force, noise=not args.noiseless)
        else:
            _, summary, paths = analysis.analyze(
                args.analysis, args.run[0], pool, grid=args.grid, span=span,
                trials=args.trials, seed=args.seed, out=args.out, json_path=args.json,
                progress=None if args.quiet else args.analysis, generation=args.generation,
                individual=args.individual, force=args.force, motor_noise=_motor_noise(args),
                scale=args.scale, plane=args.plane, task_set=args.task_set,
                original_maze=args.original_maze)
    say(args, f"{args.analysis}: {summary}", f"  wrote {' and '.join(map(str, paths))}")
    return 0


def _motor_noise(args) -> bool | None:
    return None if args.motor_noise is None else args.motor_noise == "on"


def _stability_of_runs(args) -> int:
    """``analyze stability`` of several runs, each to its own default files, and the chance
    that the post-evaluation's rule counts at least the runs' target (6 of 8 goals, 12 of 16)
    in at least 3 of them."""
    if args.out or args.json or args.generation is not None:
        raise UsageError("stability of several runs writes each run's own stability.png and "
                         ".json: leave out --out, --json and --generation, or give one run")
    results = {}
    with make_pool(args.workers, args.scheduler, args.connect_timeout) as pool:
        for run in args.run:
            results[run], summary, paths = analysis.analyze(
                "stability", run, pool, trials=args.trials, seed=args.seed,
                progress=None if args.quiet else f"stability {run}", force=args.force,
                motor_noise=_motor_noise(args))
            say(args, f"{run}: {summary}", f"  wrote {' and '.join(map(str, paths))}")
    st = analysis.stability_summary(results)
    n, k = st["stable_target"], st["runs_target"]
    say(args, f"{len(results)} run{'s' * (len(results) != 1)}: >= {n} stable goals expected in "
              f"{st[f'expected_runs_with_{n}']:.2f} of them; in at least {k} with chance "
              f"{st[f'chance_{k}_or_more_runs_with_{n}']:.2f}")
    return 0


def _compare_flat(args) -> int:
    runs = [Path(r) for r in args.run]
    if args.generation is not None or args.individual is not None:
        raise UsageError("compare-flat compares finished runs; leave out --generation and "
                         "--individual")
    if args.out is not None and (Path(args.out).suffix.lower() in (".png", ".json", ".pdf",
                                                                    ".svg")
                                 or Path(args.out).is_file()):
        raise UsageError(f"--out {args.out}: compare-flat's --out is a folder (for the flat "
                         f"runs, compare_flat.png and compare_flat.json)")
    base = Path(args.out) if args.out else runs[0].parent
    js = Path(args.json) if args.json else base / "compare_flat.json"
    out = base / "compare_flat.png"
    analysis.refuse_existing([out, js], args.force)
    summary, flat_dirs = analysis.compare_flat(
        runs, lambda: make_pool(args.workers, args.scheduler, args.connect_timeout),
        out_dir=base, progress=not args.quiet,
        notice=lambda line: say(args, line, file=sys.stderr))
    atomic_write_text(js, json.dumps(summary, indent=1) + "\n")
    from replay import plots  # lazy (replay/plots.py)
    plots.plot_compare_flat(summary, out)
    rows = summary["runs"]
    counts = "; ".join(f"{arm} " + ", ".join(str(r[arm]["stable_goals"]) for r in rows)
                       for arm in summary["arms"])
    say(args, f"compare-flat: stable goals {counts}",
        f"  flat runs in {', '.join(map(str, flat_dirs))}", f"  wrote {out} and {js}")
    return 0
