"""The ``khepera`` command line. Each subcommand is a small function; bad input of any kind ends
in one line on stderr naming the problem and the fix, and exit status 2 (set KHEPERA_DEBUG=1 for
the traceback)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

# Off-screen rendering needs a GL back end chosen before mujoco is imported; EGL works headless
# (set MUJOCO_GL=osmesa, or glfw on a desktop, to choose another).
os.environ.setdefault("MUJOCO_GL", "egl")

from khepera_mj import maze, robot  # noqa: E402
from evolve.pool import WorkerError  # noqa: E402

STANDARD_SCENES = ("tmaze", "eight-goal", "enlarged")


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as for every other bad input
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _cmd_maze(args) -> int:
    if args.standard:
        out = robot.MODELS_DIR / "mazes"
        out.mkdir(exist_ok=True)
        for name in STANDARD_SCENES:
            for drive in robot.DRIVES:
                lay = maze.build_layout(maze.named_maze(name))
                path = maze.write_scene(maze.build_scene(lay, drive), out / f"{name}_{drive}.xml")
                print(f"wrote {path}")
        return 0
    if not args.name or not args.out:
        raise UsageError("khepera maze: give NAME and --out FILE.xml (or --standard)")
    overrides = {}
    if args.depth is not None:
        overrides["depth"] = args.depth
        base = maze.named_maze(args.name)
        if args.depth != base.depth:  # extend or cut the per-level lengths to the new depth
            lengths = list(base.lengths[: args.depth + 1])
            while len(lengths) < args.depth + 1:
                lengths.append(round(lengths[-1] * 0.8, 4))
            overrides["lengths"] = tuple(lengths)
    if args.scale is not None:
        overrides["scale"] = args.scale
    if args.width is not None:
        overrides["width"] = args.width
    params = maze.named_maze(args.name, **overrides)
    layout = maze.build_layout(params)
    out = Path(args.out)
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: folder {out.parent} does not exist")
    maze.write_scene(maze.build_scene(layout, args.drive), out)
    print(f"wrote {out}: {params.name}, depth {params.depth}, {len(layout.goals)} goals "
          f"({', '.join(layout.goal_labels)}), drive {args.drive}")
    return 0


def _cmd_demo(args) -> int:
    from khepera_mj.demo import run_demo
    return run_demo(drive=args.drive, maze_name=args.maze)


def _cmd_evolve(args) -> int:
    from evolve.commands import evolve_command
    return evolve_command(args)


def _cmd_analyze(args) -> int:
    from evolve.commands import analyze_command
    return analyze_command(args)


def _cmd_reproduce(args) -> int:
    from evolve.reproduce import reproduce_command
    return reproduce_command(args)


def _cmd_bench(args) -> int:
    from evolve.bench import bench_command
    return bench_command(args)


def _cmd_render(args) -> int:
    from replay.commands import render_command
    return render_command(args)


def _cmd_replay(args) -> int:
    from replay.commands import replay_command
    return replay_command(args)


def _size(text: str) -> tuple[int, int]:
    from replay.commands import parse_size
    return parse_size(text)


def _video_options(p) -> None:
    p.add_argument("--camera", choices=("top", "follow"), default="top")
    p.add_argument("--fps", type=int, default=30, help="video frame rate (one frame per step)")
    p.add_argument("--size", type=_size, default=(640, 480), metavar="WxH",
                   help="video size (default 640x480)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="khepera", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    m = sub.add_parser("maze", help="write a generated maze scene (MJCF)")
    m.add_argument("name", nargs="?", choices=list(maze.NAMED_MAZES), metavar="NAME",
                   help=f"one of {', '.join(maze.NAMED_MAZES)}")
    m.add_argument("--depth", type=int)
    m.add_argument("--scale", type=float, help="length scale (2 = the enlarged maze)")
    m.add_argument("--width", type=float, help="corridor width (m)")
    m.add_argument("--drive", choices=robot.DRIVES, default="planar")
    m.add_argument("--out", help="FILE.xml")
    m.add_argument("--standard", action="store_true",
                   help="rewrite the standard scenes in models/mazes/")
    m.set_defaults(func=_cmd_maze)

    e = sub.add_parser("evolve", help="evolve controllers (experiment 1 or 2)")
    e.add_argument("experiment", metavar="{tmaze|eight-goal|smoke|FILE.toml}")
    e.add_argument("--out", help="run folder (default runs/NAME-seedS)")
    e.add_argument("--generations", type=int)
    e.add_argument("--population", type=int, help="population size (parents = population / 4)")
    e.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    e.add_argument("--seed", type=int)
    e.add_argument("--drive", choices=robot.DRIVES)
    e.add_argument("--resume", action="store_true", help="continue the run in --out")
    e.add_argument("--scheduler", metavar="ADDR",
                   help="Dask scheduler tcp://HOST:PORT, or 'local' for a LocalCluster")
    e.add_argument("--lower", metavar="DIR_OR_JSON",
                   help="experiment-1 controller (run folder or best.json) for eight-goal")
    e.add_argument("--post-eval-only", action="store_true",
                   help="only re-run the post-evaluation of the run in --out")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_cmd_evolve)

    a = sub.add_parser("analyze", help="the paper's analyses: Figures 3, 5, 6")
    a.add_argument("analysis", choices=("control-phase", "task-phase", "retention",
                                        "compare-flat"))
    a.add_argument("run", metavar="RUN_DIR", nargs="+",
                   help="a run folder (compare-flat: one or more hierarchical eight-goal runs)")
    a.add_argument("--grid", type=int, default=21, help="cells per side (default 21)")
    a.add_argument("--range", default="-10,10", help="task-phase: gamma_task(0) range LO,HI")
    a.add_argument("--trials", type=int, default=5, help="retention: trials per set and maze")
    a.add_argument("--seed", type=int, default=0)
    a.add_argument("--out", metavar="FILE.png", help="figure (default RUN_DIR/figN.png)")
    a.add_argument("--json", metavar="FILE", help="numbers (default RUN_DIR/<analysis>.json)")
    a.add_argument("--workers", type=int)
    a.add_argument("--scheduler", metavar="ADDR")
    a.add_argument("--quiet", action="store_true")
    a.set_defaults(func=_cmd_analyze)

    p2 = sub.add_parser("reproduce", help="rerun the whole study end to end (resumable)")
    p2.add_argument("--seeds", type=int, default=5)
    p2.add_argument("--out", default="runs/reproduce")
    p2.add_argument("--workers", type=int)
    p2.add_argument("--exp1-generations", type=int, default=100)
    p2.add_argument("--long", action="store_true", help="experiment 2 to 200 generations")
    p2.add_argument("--exp2-generations", type=int, help="a shorter experiment 2 (default 50)")
    p2.add_argument("--population", type=int, help="a smaller population, to try it quickly")
    p2.add_argument("--grid", type=int, default=21, help="analysis grid cells per side")
    p2.add_argument("--quiet", action="store_true")
    p2.set_defaults(func=_cmd_reproduce)

    b = sub.add_parser("bench", help="evaluation throughput vs MuJoCo's limit and a naive loop")
    b.add_argument("--quick", action="store_true", help="fewer, shorter repetitions (< 2 min)")
    b.add_argument("--json", metavar="FILE", help="write every figure under stable keys")
    b.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    b.add_argument("--quiet", action="store_true")
    b.set_defaults(func=_cmd_bench)

    r = sub.add_parser("render", help="run one trial of a controller; write a log and/or video")
    r.add_argument("source", metavar="RUN_DIR|CONTROLLER.json")
    r.add_argument("--maze", choices=("tmaze", "eight-goal", "enlarged", "depth4"))
    r.add_argument("--epoch", choices=("left", "right"), help="tmaze controllers: bias set")
    r.add_argument("--task-set", type=int, metavar="I", help="eight-goal: gamma_task(0) set")
    r.add_argument("--gamma", metavar="G0,G1", help="eight-goal: gamma_task(0) given directly")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--steps", type=int, help="trial length (default: the run's; enlarged 2000)")
    r.add_argument("--heading", type=float, default=90.0, help="start heading, degrees")
    r.add_argument("--drive", choices=robot.DRIVES)
    r.add_argument("--log", metavar="FILE.mcap")
    r.add_argument("--video", metavar="FILE.mp4")
    _video_options(r)
    r.set_defaults(func=_cmd_render)

    q = sub.add_parser("replay", help="read an episode log: --info, --video, --plot, --verify")
    q.add_argument("file", metavar="FILE.mcap")
    q.add_argument("--info", action="store_true", help="print a summary")
    q.add_argument("--video", metavar="FILE.mp4", help="render from the log alone")
    q.add_argument("--plot", metavar="FILE.png", help="Figures 2 and 4 for this trial")
    q.add_argument("--verify", action="store_true",
                   help="re-simulate from the log's controller, config and seed")
    _video_options(q)
    q.set_defaults(func=_cmd_replay)

    d = sub.add_parser("demo", help="drive a hand-written controller to every goal and report")
    d.add_argument("--maze", choices=list(maze.NAMED_MAZES), default="eight-goal")
    d.add_argument("--drive", choices=robot.DRIVES, default="planar")
    d.set_defaults(func=_cmd_demo)
    return p


NEGATIVE_VALUED = ("--range", "--gamma")  # take values such as -10,10 that look like options


def _join_negative_values(argv: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(argv):
        if argv[i] in NEGATIVE_VALUED and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    try:
        argv = _join_negative_values(sys.argv[1:] if argv is None else list(argv))
        args = build_parser().parse_args(argv)
        return args.func(args)
    except WorkerError as e:  # a bug or a fault in a worker: its traceback, exit 1
        print(f"error: {e}", file=sys.stderr)
        return 1
    except (UsageError, maze.MazeError, ValueError, FileNotFoundError, RuntimeError) as e:
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: a run folder stays resumable (khepera evolve ... --resume)",
              file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
