"""The ``khepera`` parser: every command, its options, and the defaults its help shows."""
from __future__ import annotations

import argparse
import sys

from khepera_mj import maze, robot
from replay.log import versions
from replay.viewer import KEYS_HELP
from evolve import analysis, boundary, pick
from evolve import beyond as beyond_mod
from evolve.cli.analyze import cmd_analyze
from evolve.cli.common import NONNEGATIVE, POSITIVE, Parser, at_least
from evolve.cli.runs import cmd_bench, cmd_beyond, cmd_demo, cmd_evolve, cmd_maze, \
    cmd_reproduce, cmd_runs
from evolve.cli.trials import cmd_render, cmd_replay, cmd_view, parse_size
from evolve.pool import DEFAULT_CONNECT_TIMEOUT_S


def _study_options(p, out: str, steps: str = "") -> None:
    """The options ``khepera reproduce`` and ``khepera beyond`` share."""
    p.add_argument("--out", metavar="DIR", default=out, help=f"folder (default {out})")
    p.add_argument("--seeds", type=POSITIVE, default=5, help="seeds per experiment (default 5)")
    _pool_options(p)
    p.add_argument("--population", type=at_least(2),
                   help="a smaller population, to try it quickly (default: the configs', 80)")
    p.add_argument("--trial-steps", type=POSITIVE, metavar="N",
                   help=f"shorter trials, to try the pipeline quickly (default: the "
                        f"configs'{steps})")
    p.add_argument("--grid", type=POSITIVE, default=21,
                   help="cells per side of the analyses' maps (reproduce: Figures 3 and 5; "
                        "beyond: the task-phase and scale maps) (default 21)")
    p.add_argument("--summary", action="store_true",
                   help="run nothing: write summary.json from the parts of the study that are "
                        "done, and print it (default off)")
    _quiet_options(p, "the progress messages")


def _quiet_options(p, what: str = "the progress bar") -> None:
    p.add_argument("--quiet", "-q", action="count", default=0,
                   help=f"hide {what}; twice: print nothing but errors (default: show all)")
    p.add_argument("--silent", dest="quiet", action="store_const", const=2,
                   help="print nothing but errors, as --quiet --quiet (default off)")


def _pool_options(p, workers: bool = True) -> None:
    if workers:
        p.add_argument("--workers", type=POSITIVE,
                       help="worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDR",
                   help="evaluate on a Dask cluster: tcp://HOST:PORT of its scheduler, or "
                        "'local' for a LocalCluster of --workers processes (default: local "
                        "worker processes, no Dask)")
    p.add_argument("--connect-timeout", type=at_least(0.1, float), metavar="SECONDS",
                   default=DEFAULT_CONNECT_TIMEOUT_S,
                   help=f"how long to wait for the --scheduler to answer, and to reconnect "
                        f"to it (default {DEFAULT_CONNECT_TIMEOUT_S:g})")


def _individual_options(p, what: str) -> None:
    p.add_argument("--generation", type=NONNEGATIVE, metavar="G",
                   help=f"{what} an individual of generation G of the run (from its "
                        f"run.sqlite; G counts from 0 as history.csv does, so best_gen50.json "
                        f"is of generation 49) instead of its best.json (default: best.json)")
    p.add_argument("--individual", type=NONNEGATIVE, metavar="I",
                   help="with --generation: individual I (default: the generation's fittest)")


def _video_options(p) -> None:
    p.add_argument("--camera", choices=("top", "follow"), default="top",
                   help="top: the whole maze from above; follow: behind the robot (default top)")
    p.add_argument("--fps", type=POSITIVE, default=None,
                   help="video frame rate (default: simulated time, one frame per control "
                        "step, 31.25 frames/s)")
    p.add_argument("--size", type=parse_size, default=(640, 480), metavar="WxH",
                   help="video size in pixels, even, up to 8192 a side (default 640x480)")
    _drawing_options(p)
    p.add_argument("--panel", action="store_true",
                   help="add a strip of the neuron traces under the maze, drawn as the trial "
                        "plays (Fig. 4; default off)")
    _quiet_options(p)


def _drawing_options(p) -> None:
    p.add_argument("--no-overlay", dest="overlay", action="store_false",
                   help="no step, time, epoch and turns overlay (default: shown)")
    p.add_argument("--no-rays", dest="rays", action="store_false",
                   help="no IR rays (default: drawn, coloured by reading)")


def _trial_options(r) -> None:
    r.add_argument("--maze", metavar="NAME",
                   help=f"a registered maze instead of the run's own: "
                        f"{', '.join(maze.MAZES.names())} (default: the run's maze)")
    r.add_argument("--enlarged", action="store_true",
                   help="the maze with every corridor length doubled, experiment 3 (default off)")
    r.add_argument("--epoch", metavar="E",
                   help="the task's epoch: tmaze left|right, eight-goal a task set (default: "
                        "the first, left or task set 0)")
    r.add_argument("--task-set", type=NONNEGATIVE, metavar="I",
                   help="eight-goal: gamma_task(0) set I (default 0)")
    r.add_argument("--gamma", metavar="G0,G1",
                   help="the task neurons' gamma(0) given directly (default: from the epoch)")
    r.add_argument("--seed", type=NONNEGATIVE, default=0, help="noise seed (default 0)")
    r.add_argument("--steps", type=POSITIVE,
                   help="trial length (default: the run's; enlarged mazes 2000)")
    r.add_argument("--heading", type=float, default=90.0,
                   help="start heading, degrees (default 90)")
    r.add_argument("--drive", choices=robot.DRIVES, help="drive model (default: the run's)")


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="khepera", description=sys.modules[__package__].__doc__.replace("``", ""))
    v = versions()
    p.add_argument("--version", action="version", help="print the versions and exit",
                   version=f"khepera-mj {v['khepera_mj']}, MuJoCo {v['mujoco']}, "
                           f"Python {v['python']}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser,
                           metavar="COMMAND")

    m = sub.add_parser("maze", help="write a generated maze scene (MJCF)")
    m.add_argument("name", nargs="?", metavar="NAME",
                   help=f"a registered maze: {', '.join(maze.MAZES.names())} (default: none; "
                        f"needed unless --standard)")
    m.add_argument("--depth", type=int,
                   help="levels of T junctions, 1 = T-maze, 3 = 8 goals (default: the maze's)")
    m.add_argument("--scale", type=float,
                   help="length scale, 2 = the enlarged maze (default: the maze's)")
    m.add_argument("--width", type=float, help="corridor width in m (default: the maze's)")
    m.add_argument("--drive", choices=robot.DRIVES, default="planar",
                   help="drive model (default planar)")
    m.add_argument("--out", metavar="FILE.xml", help="the scene to write (default: none)")
    m.add_argument("--standard", action="store_true",
                   help="rewrite the standard scenes in models/mazes/ (default off)")
    m.set_defaults(func=cmd_maze)

    e = sub.add_parser("evolve", help="evolve controllers (experiment 1, 2 or a plug-in's)")
    e.add_argument("experiment", nargs="?", metavar="{tmaze|eight-goal|smoke|FILE.toml}",
                   help="the experiment (default: with --out of an existing run, that run's "
                        "own config.toml)")
    e.add_argument("--out", metavar="DIR", help="run folder (default runs/NAME-seedS)")
    e.add_argument("--generations", type=POSITIVE,
                   help="generations to evolve (default: the config's)")
    e.add_argument("--population", type=at_least(2),
                   help="population size, parents = population / 4 (default: the config's)")
    e.add_argument("--seed", type=NONNEGATIVE, help="run seed (default: the config's)")
    e.add_argument("--drive", choices=robot.DRIVES, help="drive model (default: the config's)")
    e.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its checkpoint, or start it (default "
                        "off: an existing run is refused)")
    _pool_options(e)
    e.add_argument("--lower", metavar="DIR_OR_JSON",
                   help="the controller whose blocks the config freezes (eight-goal: an "
                        "experiment-1 run folder or best.json; default: none)")
    e.add_argument("--post-eval-only", action="store_true",
                   help="only re-run the post-evaluation of the run in --out (default off)")
    _quiet_options(e)
    e.set_defaults(func=cmd_evolve)

    a = sub.add_parser("analyze", help="the paper's analyses: Figures 3, 5, 6")
    a.add_argument("analysis", choices=(*analysis.ANALYSES, "compare-flat",
                                        "boundary-dimension", "pick"),
                   help="control-phase: Figure 3 (a tmaze run); task-phase: Figure 5; "
                        "scale-map: Figure 5 in the run's maze and at corridor scale --scale, "
                        "and the cells whose sequence is the same in both; "
                        "retention: Figure 6 (eight-goal runs); stability: how much of the "
                        "post-evaluation's stable-goal count is chance (each set's goal "
                        "estimated from --trials trials, the post-evaluation's rule re-drawn "
                        "from it); compare-flat: a flat network "
                        "beside each run; boundary-dimension: the box-counting dimension of "
                        "Figure 5's boundaries at --grids resolutions, with baselines and "
                        "--zoom zooms (RUN_DIR/boundary_dimension.png and .json); pick: "
                        "the kept controller chosen again, the --top fittest of the run's "
                        "last generation each scored --evaluations times on trials of its "
                        "own (RUN_DIR/picked_genG.json, pick_genG.png and .json)")
    a.add_argument("run", metavar="RUN_DIR", nargs="+",
                   help="a run folder (compare-flat: one or more hierarchical eight-goal runs; "
                        "stability: one or more runs, and the chance that at least 3 count three "
                        "quarters of their maze's goals stable, 6 of 8 or 12 of 16)")
    a.add_argument("--grid", type=POSITIVE, default=21, help="cells per side (default 21)")
    a.add_argument("--range",
                   help="task-phase, scale-map, boundary-dimension: the map's range LO,HI "
                        "(default -10,10 over gamma_task(0); over another --plane, its "
                        "genome range)")
    a.add_argument("--plane", metavar="SET",
                   help="task-phase, scale-map: the parameter set whose two columns the map "
                        "sweeps, the controller's other sets at their row 0 (default "
                        "gamma_task0_sets, the task neurons' initial states: Figure 5; e.g. "
                        "task_bias_sets, the bias multiscale-held's sets hold); files named "
                        "-task-bias before .png and .json")
    a.add_argument("--task-set", type=NONNEGATIVE, metavar="K",
                   help="task-phase, scale-map: the controller's other parameter sets at task "
                        "set K's row, e.g. its gamma_task(0) in a map over --plane "
                        "task_bias_sets (default 0); files named -setK")
    a.add_argument("--scale", type=at_least(0.1, float), metavar="F",
                   help="scale-map: every corridor length times F, trials F times as long "
                        "(default 2: experiment 3's enlarged maze)")
    a.add_argument("--original-maze", action="store_true",
                   help="retention of a run trained on several corridor scales: its stable "
                        "sets and goals from a post-evaluation in its maze alone, not from its "
                        "own (whose trials alternate the scales); files named -original-maze "
                        "(default off)")
    a.add_argument("--trials", type=POSITIVE,
                   help="retention: trials per set and maze (default 5); stability: trials per "
                        "set (default 100); scale-map: trials per cell and maze, a cell keeping "
                        "its sequence when both mazes' most frequent one is the same and stable "
                        "(default 1)")
    a.add_argument("--grids", default=",".join(map(str, boundary.DEFAULT_GRIDS)),
                   metavar="N1,N2,...",
                   help="boundary-dimension: increasing cells per side, one sweep each over "
                        "--range (default 21,41,81,161: 34,564 trials)")
    a.add_argument("--zoom", type=NONNEGATIVE, default=0, metavar="N",
                   help=f"boundary-dimension: N nested zooms, each {boundary.ZOOM_FACTOR}x "
                        f"narrower, at the finest grid's cells around a boundary point "
                        f"(default 0)")
    a.add_argument("--noiseless", action="store_true",
                   help="boundary-dimension: sensor and motor noise off (default: the "
                        "run's)")
    a.add_argument("--top", type=POSITIVE, default=pick.TOP, metavar="K",
                   help=f"pick: the K fittest of the generation are the candidates (default "
                        f"{pick.TOP})")
    a.add_argument("--evaluations", type=POSITIVE, default=pick.EVALUATIONS, metavar="N",
                   help=f"pick: evaluations of each candidate, each as evolution scores it "
                        f"(default {pick.EVALUATIONS})")
    a.add_argument("--motor-noise", choices=("on", "off"),
                   help="stability: the motor noise on or off whatever the run evolved with, "
                        "e.g. how a controller evolved without noise fares with it; files "
                        "named stability-motor-noise-on.png and .json (default: the run's)")
    a.add_argument("--seed", type=NONNEGATIVE, default=0,
                   help="noise seed of the sweep (default 0)")
    a.add_argument("--out", metavar="FILE.png|DIR",
                   help="the figure (default RUN_DIR/fig3.png, fig5.png, scale_map.png or "
                        "fig6.png; with --generation G RUN_DIR/figN-genG-indI.png; pick: "
                        "RUN_DIR/pick_genG.png); "
                        "compare-flat: the folder "
                        "for the flat runs RUN-flat, compare_flat.png and compare_flat.json "
                        "(default: the first run's parent folder)")
    a.add_argument("--json", metavar="FILE.json",
                   help="the numbers (default RUN_DIR/control_phase.json, task_phase.json, "
                        "scale_map.json or retention.json, -genG-indI before .json with "
                        "--generation; pick: RUN_DIR/pick_genG.json; "
                        "compare-flat: OUT/compare_flat.json); retention also writes "
                        "RUN_DIR/fig6_original.mcap and fig6_enlarged.mcap")
    a.add_argument("--force", action="store_true",
                   help="overwrite outputs that exist (default off: they are refused)")
    _individual_options(a, "analyse")
    _pool_options(a)
    _quiet_options(a)
    a.set_defaults(func=cmd_analyze)

    p2 = sub.add_parser("reproduce", help="rerun the whole study end to end (resumable)")
    _study_options(p2, "runs/reproduce", ", 1000 control steps")
    p2.add_argument("--exp1-generations", type=POSITIVE, default=100,
                    help="experiment 1's generations (default 100)")
    p2.add_argument("--long", action="store_true",
                    help="experiment 2 on to 100 and 200 generations (default off: 50)")
    p2.add_argument("--exp2-generations", type=POSITIVE,
                    help="a shorter experiment 2, post-evaluated half-way and at its end "
                         "(default 50: at 24 and 50)")
    p2.set_defaults(func=cmd_reproduce)

    by = sub.add_parser("beyond", help="the beyond-the-paper study of BEYOND.md, on a study of "
                                       "khepera reproduce (resumable)")
    by.add_argument("--study", metavar="DIR", default="results/study",
                    help="the khepera reproduce --long study it builds on: its lower level and "
                         "its experiment-2 runs as the baseline (default results/study)")
    _study_options(by, "results/beyond")
    by.add_argument("--configs", metavar="DIR", default=str(beyond_mod.CONFIGS),
                    help="the beyond-the-paper configs (default examples/beyond)")
    by.add_argument("--shrink", type=POSITIVE, default=1, metavar="N",
                    help="divide every generation count by N, to try the pipeline (default 1)")
    by.add_argument("--grids", default=",".join(map(str, boundary.DEFAULT_GRIDS)),
                    help="boundary-dimension's grids (default %(default)s)")
    by.set_defaults(func=cmd_beyond)

    b = sub.add_parser("bench", help="evaluation throughput vs MuJoCo's limit and a naive loop")
    b.add_argument("--quick", action="store_true",
                   help="fewer, shorter repetitions, under 2 min (default off)")
    b.add_argument("--json", metavar="FILE.json",
                   help="write every figure under stable keys (default: none)")
    b.add_argument("--workers", type=POSITIVE, help="worker processes (default: one per core)")
    _quiet_options(b, "the progress messages")
    b.set_defaults(func=cmd_bench)

    r = sub.add_parser("render", help="run one trial of a controller; write a log and/or video")
    r.add_argument("source", metavar="RUN_DIR|CONTROLLER.json",
                   help="a run folder (its best.json) or a controller file")
    _individual_options(r, "render")
    _trial_options(r)
    r.add_argument("--log", metavar="FILE.mcap", help="write the episode log (default: none)")
    r.add_argument("--video", metavar="FILE.mp4", help="write an H.264 video (default: none)")
    _video_options(r)
    r.set_defaults(func=cmd_render)

    q = sub.add_parser("replay", help="read an episode log: --info, --video, --plot, --verify")
    q.add_argument("file", metavar="FILE.mcap", help="an episode log")
    q.add_argument("--info", action="store_true",
                   help="print a summary (default on when nothing else is asked)")
    q.add_argument("--video", metavar="FILE.mp4", help="render from the log alone (default: none)")
    q.add_argument("--plot", metavar="FILE.png",
                   help="Figures 2 and 4 for this trial (default: none)")
    q.add_argument("--verify", action="store_true",
                   help="re-simulate from the log's controller and trial spec, bit for bit "
                        "(default off)")
    _video_options(q)
    q.set_defaults(func=cmd_replay)

    w = sub.add_parser("view", help="MuJoCo's interactive viewer on a trial, a log or a scene",
                       epilog=KEYS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    w.add_argument("target", metavar="RUN_DIR|CONTROLLER.json|FILE.mcap|SCENE.xml",
                   help="a run folder or controller file (a live trial, with render's options), "
                        "an episode log (playback) or a scene")
    _individual_options(w, "view")
    _trial_options(w)
    _drawing_options(w)
    w.add_argument("--no-panel", dest="panel", action="store_false",
                   help="no neuron traces in the window (default: shown)")
    w.add_argument("--screenshot", metavar="FILE.png",
                   help="save the window's frame after --seconds and exit (default: none)")
    w.add_argument("--seconds", type=float, metavar="S",
                   help="with --screenshot: simulated seconds of the trial to play first "
                        "(default: the whole trial)")
    _quiet_options(w)
    w.set_defaults(func=cmd_view)

    d = sub.add_parser("demo", help="drive a hand-written controller to every goal and report")
    d.add_argument("--maze", choices=list(maze.MAZES.names()), default="eight-goal",
                   help="the maze (default eight-goal)")
    d.add_argument("--drive", choices=robot.DRIVES, default="planar",
                   help="drive model (default planar)")
    d.set_defaults(func=cmd_demo)

    ls = sub.add_parser("runs", help="list run folders: experiment, generations, best fitness, "
                                     "post-evaluation, finished or resumable")
    ls.add_argument("folder", nargs="?", default="runs", metavar="DIR",
                    help="a folder of run folders, searched below too (default runs)")
    _quiet_options(ls, "nothing (no progress bar here)")
    ls.set_defaults(func=cmd_runs)
    return p
