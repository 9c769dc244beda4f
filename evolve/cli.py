"""The ``khepera`` command line: the top layer, over the Python API of ``evolve``, ``replay``
and ``khepera_mj``. Each subcommand is a small function that turns options into API calls; bad
input (a config, controller file, log, maze or option) ends in one line on stderr naming the
problem and the fix, and exit status 2, with nothing written (set KHEPERA_DEBUG=1 for the
traceback). A run stopped by its workers or scheduler says so in one line, exit 1, and stays
resumable; anything else is a bug: its traceback, exit 1."""
from __future__ import annotations

import argparse
import errno
import json
import os
import sqlite3
import sys
import traceback
from pathlib import Path

# Off-screen rendering needs a GL back end chosen before mujoco is imported; EGL works headless
# (set MUJOCO_GL=osmesa, or glfw on a desktop, to choose another).
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from khepera_mj import maze, robot  # noqa: E402
from khepera_mj.controller import ControllerFileError, loads_controller  # noqa: E402
from khepera_mj.demo import run_demo  # noqa: E402
from khepera_mj.files import atomic_write_text  # noqa: E402
from replay.episode import TrialSpec, run_trial, trial_scene  # noqa: E402
from khepera_mj.registry import RegistryError  # noqa: E402
from replay.log import LogError, read_log, versions  # noqa: E402
from replay.annotate import Annotations  # noqa: E402
from replay.video import MAX_SIZE, RenderError, render_trajectory  # noqa: E402
from replay.viewer import KEYS_HELP, NoDisplayError, check_display, view  # noqa: E402
from evolve import analysis, bench  # noqa: E402
from evolve import beyond as beyond_mod  # noqa: E402
from evolve import boundary  # noqa: E402
from evolve import config as config_mod  # noqa: E402
from evolve.episodes import default_seed, trial_spec, write_episode  # noqa: E402
from evolve.evaluate import Evaluator  # noqa: E402
from evolve.pool import DEFAULT_CONNECT_TIMEOUT_S, PoolError, WorkerError, WorkerLost, \
    check_memory, make_pool, worker_memory_mb  # noqa: E402
from evolve.records import RecordsError, RunDatabase, find_runs  # noqa: E402
from evolve.reproduce import format_summary, reproduce, summarize  # noqa: E402
from evolve.run import Run, RunError, checkpoint_generation, is_run_folder, load_run, \
    read_run_config, resolve_lower, run_name  # noqa: E402

EXP3_STEPS = 2000  # (ours) SPEC §2: experiment 3's trials in the enlarged maze


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as for every other bad input
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _say(args, *lines, file=None) -> None:
    """What a command reports: hidden only by --quiet --quiet (or --silent)."""
    if getattr(args, "quiet", 0) < 2:
        for line in lines:
            print(line, file=file or sys.stdout, flush=file is sys.stderr)


def _at_least(low, kind=int):
    """An argparse type: a number >= ``low``."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not value >= low:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected {'an integer' if kind is int else 'a number'} >= {low:g}")
        return value
    parse.__name__ = kind.__name__
    return parse


POSITIVE, NONNEGATIVE = _at_least(1), _at_least(0)


# ---------------------------------------------------------------------- maze, demo
def _cmd_maze(args) -> int:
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
    _check_out(args.out, ".xml", "--out")
    out = Path(args.out)
    maze.write_scene(maze.build_scene(layout, args.drive), out)
    print(f"wrote {out}: {params.name}, depth {params.depth}, {len(layout.goals)} goals "
          f"({', '.join(layout.goal_labels)}), drive {args.drive}")
    return 0


def _cmd_demo(args) -> int:
    return run_demo(drive=args.drive, maze_name=args.maze)


# ---------------------------------------------------------------------- evolve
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


def _cmd_evolve(args) -> int:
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
            _say(args, _resume_line(out, run.state.generation, run.generations), file=sys.stderr)
        if not run.finished:
            _say(args, f"{out}: {memory_note}", file=sys.stderr)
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
    _say(args, f"{out}: {len(run.history)} generations, best {last['best']:.4g}, "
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
    _say(args, *lines)


# ---------------------------------------------------------------------- analyze
def _span(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--range {text!r}: expected LO,HI such as -10,10") from None
    if not lo < hi:
        raise UsageError(f"--range {text!r}: expected LO < HI")
    return lo, hi


def _cmd_analyze(args) -> int:
    _check_out(args.json, ".json", "--json")
    if args.analysis == "compare-flat":
        return _compare_flat(args)
    _check_out(args.out, ".png", "--out")
    if args.motor_noise is not None and args.analysis != "stability":
        raise UsageError(f"--motor-noise is for stability, not {args.analysis}")
    if args.analysis == "stability" and len(args.run) > 1:
        return _stability_of_runs(args)
    if len(args.run) != 1:
        raise RunError(f"{args.analysis} takes one run folder, got {len(args.run)}")
    if args.individual is not None and args.generation is None:
        raise UsageError("--individual needs --generation G as well")
    span = _span(args.range)
    with make_pool(args.workers, args.scheduler, args.connect_timeout) as pool:
        if args.analysis == "boundary-dimension":
            _, summary, paths = boundary.analyze(
                args.run[0], pool, grids=args.grids, span=span, zoom=args.zoom,
                seed=args.seed, out=args.out, json_path=args.json,
                progress=None if args.quiet else args.analysis, generation=args.generation,
                individual=args.individual, force=args.force, noise=not args.noiseless)
        else:
            _, summary, paths = analysis.analyze(
                args.analysis, args.run[0], pool, grid=args.grid, span=span,
                trials=args.trials, seed=args.seed, out=args.out, json_path=args.json,
                progress=None if args.quiet else args.analysis, generation=args.generation,
                individual=args.individual, force=args.force, motor_noise=_motor_noise(args))
    _say(args, f"{args.analysis}: {summary}", f"  wrote {' and '.join(map(str, paths))}")
    return 0


def _motor_noise(args) -> bool | None:
    return None if args.motor_noise is None else args.motor_noise == "on"


def _stability_of_runs(args) -> int:
    """``analyze stability`` of several runs, each to its own default files, and the chance
    that the post-evaluation's rule counts at least 6 stable goals in at least 3 of them."""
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
            _say(args, f"{run}: {summary}", f"  wrote {' and '.join(map(str, paths))}")
    st = analysis.stability_summary(results)
    _say(args, f"{len(results)} runs: >= 6 stable goals expected in "
               f"{st['expected_runs_with_6']:.2f} of them; in at least 3 with chance "
               f"{st['chance_3_or_more_runs_with_6']:.2f}")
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
        notice=lambda line: _say(args, line, file=sys.stderr))
    atomic_write_text(js, json.dumps(summary, indent=1) + "\n")
    from replay import plots  # lazy (replay/plots.py)
    plots.plot_compare_flat(summary, out)
    rows = summary["runs"]
    _say(args, "compare-flat: stable goals " + "; ".join(
        f"{arm} " + ", ".join(str(r[arm]["stable_goals"]) for r in rows) for arm in summary["arms"]),
         f"  flat runs in {', '.join(map(str, flat_dirs))}", f"  wrote {out} and {js}")
    return 0


# ---------------------------------------------------------------------- reproduce, bench
def _cmd_reproduce(args) -> int:
    out = Path(args.out)
    if args.summary:
        if not out.is_dir():
            raise UsageError(f"{out}: no study there; give the --out of a khepera reproduce")
        summary = summarize(out, args.seeds)
    else:
        summary = reproduce(out, args.seeds, args.workers, args.exp1_generations, args.long,
                            args.quiet > 0, args.population, args.exp2_generations, args.grid,
                            args.trial_steps)
    _say(args, format_summary(summary), f"wrote {out / 'summary.json'}")
    return 0


def _cmd_beyond(args) -> int:
    options = dict(configs=Path(args.configs), seeds=args.seeds, workers=args.workers,
                   quiet=args.quiet > 0, population=args.population,
                   trial_steps=args.trial_steps, shrink=args.shrink,
                   grids=boundary.parse_grids(args.grids))
    if args.summary:
        summary = beyond_mod.summarize(beyond_mod.Study(Path(args.out), Path(args.study),
                                                        **options))
    else:
        summary = beyond_mod.beyond(Path(args.out), Path(args.study), **options)
    _say(args, beyond_mod.format_summary(summary), f"wrote {Path(args.out) / 'summary.json'}")
    return 0


def _cmd_bench(args) -> int:
    _check_out(args.json, ".json", "--json")
    r = bench.run_bench(quick=args.quick, workers=args.workers,
                        progress=(lambda m: None) if args.quiet else
                        (lambda m: print(m, file=sys.stderr, flush=True)))
    _say(args, bench.format_report(r))
    if args.json:
        atomic_write_text(args.json, json.dumps(r, indent=2) + "\n")
        _say(args, f"wrote {args.json}")
    return 0


# ---------------------------------------------------------------------- render, replay
def render_spec(controller, cfg, args) -> TrialSpec:
    """The trial ``khepera render`` runs: the run's maze (or ``--maze``/``--enlarged``), the
    epoch the task names ``--epoch`` (or ``--task-set``), initial states from ``--gamma``."""
    task = Evaluator(cfg).task
    own = cfg.maze.params()
    m = maze.named_maze(args.maze) if args.maze else own
    if args.enlarged:
        m = maze.enlarged(m)
    steps = args.steps if args.steps is not None else \
        (EXP3_STEPS if args.enlarged or args.maze == "enlarged" else None)
    if steps is not None and steps < 1:
        raise UsageError(f"--steps {steps}: expected an integer >= 1")
    initial = None
    if args.gamma is not None:
        try:
            gamma = [float(x) for x in args.gamma.split(",")]
        except ValueError:
            raise UsageError(f"--gamma {args.gamma!r}: expected numbers like 2.5,-3") from None
        n = controller.architecture.size("task")
        if n == 0:
            raise UsageError("--gamma sets the task neurons' initial states; this controller "
                             "has no task neurons (use --epoch)")
        if len(gamma) != n:
            raise UsageError(f"--gamma needs {n} values, got {len(gamma)}")
        initial = {"task": gamma}
    if args.epoch is not None and args.task_set is not None:
        raise UsageError("give --epoch or --task-set, not both")
    epoch = 0
    if args.task_set is not None or args.epoch is not None:
        name = str(args.task_set) if args.task_set is not None else args.epoch
        try:
            epoch = task.epoch_index(name)
        except ValueError as e:
            raise UsageError(f"--epoch: {e}") from None
    return trial_spec(cfg, controller, task, epoch=epoch, seed=default_seed(args.seed),
                      heading_deg=args.heading, steps=steps, maze=m, drive=args.drive,
                      initial=initial)


def _check_out(path: str | None, suffix: str, option: str) -> None:
    """An output file's name: the extension of what is written there, in a folder that is."""
    if path is None:
        return
    if Path(path).suffix.lower() != suffix:
        raise UsageError(f"{option} {path}: this writes a {suffix} file; give a name ending in "
                         f"{suffix}")
    if not Path(path).resolve().parent.is_dir():
        raise UsageError(f"{path}: folder {Path(path).parent} does not exist")


def _cmd_render(args) -> int:
    if not args.log and not args.video:
        raise UsageError("khepera render: give --log FILE.mcap and/or --video FILE.mp4")
    _check_out(args.log, ".mcap", "--log")
    _check_out(args.video, ".mp4", "--video")
    if args.individual is not None and args.generation is None:
        raise UsageError("--individual needs --generation G as well")
    controller, cfg, _ = load_run(args.source, args.generation, args.individual)
    spec = render_spec(controller, cfg, args)
    rec = run_trial(controller, spec)
    r = rec.result
    who = "" if args.generation is None else \
        f"generation {args.generation} individual {controller.provenance['individual']}, "
    _say(args, f"{who}{spec.maze['name']} maze, {spec.drive} drive, {rec.steps} steps, "
               f"{spec.label}: turns {r['turns'] or '-'}, goal {r['goal'] or 'none'}, wall "
               f"contacts {r['collisions']}")
    if args.log:
        write_episode(args.log, cfg, controller, spec, rec)
        _say(args, f"wrote {args.log}")
    if args.video:
        qpos = np.vstack([rec.qpos0[None], rec.qpos])
        n = render_trajectory(trial_scene(spec).model, qpos, args.video, fps=args.fps,
                              size=args.size, camera=args.camera, progress=not args.quiet,
                              annotations=recording_annotations(rec, spec),
                              overlay=args.overlay, rays=args.rays, panel=args.panel)
        _say(args, f"wrote {args.video} ({n} frames)")
    return 0


def recording_annotations(rec, spec: TrialSpec) -> Annotations:
    """What a video or the viewer writes over a live trial: its events, neurons and label."""
    return Annotations(rec.control_dt, rec.events,
                       {g: rec.activity[:, slice(*rec.groups[g])] for g in rec.groups},
                       spec.label, ir=rec.ir)


def _cmd_view(args) -> int:
    """``khepera view TARGET``: MuJoCo's viewer on a live trial, a log, or a bare scene."""
    check_display()  # before any simulation: no display, one line, exit 2
    target = Path(args.target)
    if not target.exists():
        raise UsageError(f"{target}: no such file or folder; give a run folder, a controller "
                         f"JSON, an episode log (.mcap) or a scene (.xml)")
    if target.suffix == ".mcap":
        log = read_log(target)
        model = mujoco.MjModel.from_xml_string(log.attachments["scene.xml"])
        qpos, notes = log.qpos(), Annotations.from_log(log)
    elif target.suffix == ".xml":
        try:
            model = mujoco.MjModel.from_xml_path(str(target))
        except ValueError as e:
            raise UsageError(f"{target}: not a MuJoCo scene ({' '.join(str(e).split())})") from None
        qpos = (model.key("start").qpos if model.nkey else model.qpos0)[None]
        notes = None
    else:
        if args.individual is not None and args.generation is None:
            raise UsageError("--individual needs --generation G as well")
        controller, cfg, _ = load_run(target, args.generation, args.individual)
        spec = render_spec(controller, cfg, args)
        rec = run_trial(controller, spec)
        model = trial_scene(spec).model
        qpos, notes = np.vstack([rec.qpos0[None], rec.qpos]), recording_annotations(rec, spec)
    if args.screenshot is not None and Path(args.screenshot).suffix.lower() != ".png":
        raise UsageError(f"--screenshot {args.screenshot}: expected a .png file name")
    view(model, qpos, notes, screenshot=args.screenshot, seconds=args.seconds,
         rays=args.rays, panel=args.panel)
    if args.screenshot:
        _say(args, f"wrote {args.screenshot}")
    return 0


def info_lines(log) -> list[str]:
    lines = [f"{log.path}: {'complete' if log.complete else 'TRUNCATED'} episode log, "
             f"{log.steps} steps {'recorded' if log.complete else 'recovered'}"]
    if log.spec:
        spec = log.spec
        m = spec["maze"] if isinstance(spec["maze"], dict) else {"name": spec["maze"]}
        lines.append(f"  maze {m.get('name')} (depth {m.get('depth')}, scale {m.get('scale')}, "
                     f"width {m.get('width')} m), drive {spec['drive']}, trial of "
                     f"{spec['steps']} steps, seed {spec['seed']}, heading "
                     f"{spec['heading_deg']} deg")
        told = _told(spec)
        lines.append(f"  {spec.get('label') or 'trial'}" + (f" ({told})" if told else ""))
    if "controller.json" in log.attachments:
        try:
            prov = loads_controller(log.attachments["controller.json"]).provenance
            lines.append("  controller provenance: " + ", ".join(
                f"{k} {v}" for k, v in prov.items() if k != "lower"))
        except ValueError as e:
            lines.append(f"  controller: unreadable ({e})")
    events = [m for _, m in log.messages.get("/events", []) if isinstance(m, dict)]
    turns = "".join(str(e.get("branch", "?")) for e in events if e.get("kind") == "junction")
    goal = next((e.get("value") for e in events if e.get("kind") == "goal"), None)
    collisions = sum(e.get("kind") == "collision" for e in events)
    lines.append(f"  turn sequence {turns or '-'}, goal {goal or 'none'}, wall contacts "
                 f"{collisions}")
    if "mujoco" in log.metadata:
        lines.append(f"  written by khepera-mj {log.metadata.get('khepera_mj')}, MuJoCo "
                     f"{log.metadata['mujoco']}, Python {log.metadata.get('python')}")
    return lines


def _told(spec: dict) -> str:
    """What the trial set in the controller, in words: the rows of its parameter sets, the
    initial states, the clamps."""
    parts = []
    for key, form in (("select", "{} row {}"), ("initial", "{}(0) = {}"),
                      ("clamp", "{} clamped to {}")):
        value = spec.get(key)
        if isinstance(value, dict):
            parts += [form.format(k, v) for k, v in value.items()]
        elif value:
            parts.append(f"{key} {value}")
    return "; ".join(parts)


def verify(log) -> tuple[bool, str]:
    """Re-simulate from the log's trial spec and controller; compare bit for bit."""
    controller = loads_controller(log.attachments["controller.json"], "controller.json in the log")
    try:
        spec = TrialSpec.from_dict(log.spec)
    except ValueError as e:
        raise UsageError(f"{log.path}: {e}") from None
    scene = trial_scene(spec)
    if scene.xml != log.attachments.get("scene.xml"):
        return False, "the maze the log's spec describes is not the scene attached to the log"
    rec = run_trial(controller, spec)
    logged = log.qpos()
    fresh = np.vstack([rec.qpos0[None], rec.qpos])
    neurons = [m for _, m in log.messages["/neurons"]]
    g = rec.groups
    for k in range(max(len(logged), len(fresh))):
        if k >= len(logged) or k >= len(fresh):
            return False, f"lengths differ: log has {len(logged) - 1} steps, re-run {rec.steps}"
        if not np.array_equal(logged[k], fresh[k]):
            return False, f"first difference at step {k}: qpos {logged[k][:3]} vs {fresh[k][:3]}"
        if 0 < k <= len(neurons) and "control" in g:
            a = rec.activity[k - 1]
            if neurons[k - 1]["control"] != [float(x) for x in a[slice(*g["control"])]]:
                return False, f"first difference at step {k - 1}: control neuron activities"
    return True, f"matches the log bit for bit over {rec.steps} steps in its own maze"


def _cmd_replay(args) -> int:
    if not (args.info or args.video or args.plot or args.verify):
        args.info = True
    _check_out(args.video, ".mp4", "--video")
    _check_out(args.plot, ".png", "--plot")
    log = read_log(args.file, require_complete=not args.info)
    try:
        return _replay(args, log)
    except (KeyError, TypeError, IndexError, AttributeError) as e:
        raise UsageError(f"{args.file}: corrupt log content ({type(e).__name__}: {e})") from None


def _replay(args, log) -> int:
    if args.info:
        _say(args, *info_lines(log))
        if not log.complete:
            return 2 if (args.video or args.plot or args.verify) else 0
    if args.plot:
        from replay import plots  # lazy (replay/plots.py)
        plots.plot_episode(log, args.plot)
        _say(args, f"wrote {args.plot}")
    if args.video:
        model = mujoco.MjModel.from_xml_string(log.attachments["scene.xml"])
        n = render_trajectory(model, log.qpos(), args.video, fps=args.fps, size=args.size,
                              camera=args.camera, progress=not args.quiet,
                              annotations=Annotations.from_log(log), overlay=args.overlay,
                              rays=args.rays, panel=args.panel)
        _say(args, f"wrote {args.video} ({n} frames, from the log alone)")
    if args.verify:
        ok, message = verify(log)
        if ok:
            _say(args, "verified: " + message)
        else:
            print("MISMATCH: " + message)
        return 0 if ok else 1
    return 0


def parse_size(text: str) -> tuple[int, int]:
    """WIDTHxHEIGHT of a video: even (H.264 in yuv420p), 16 to MAX_SIZE pixels a side; the
    off-screen buffer is made that size (the scene is built in code)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if w < 16 or h < 16 or w > MAX_SIZE or h > MAX_SIZE:
        raise UsageError(f"--size {text!r}: expected 16 to {MAX_SIZE} pixels a side")
    if w % 2 or h % 2:
        raise UsageError(f"--size {text!r}: H.264 needs an even width and height, e.g. "
                         f"{w + w % 2}x{h + h % 2}")
    return w, h


# ---------------------------------------------------------------------- runs
def _cmd_runs(args) -> int:
    root = Path(args.folder)
    if not root.is_dir():
        raise UsageError(f"{root}: no such folder; give a folder that holds run folders "
                         f"(default runs)")
    table = [("RUN", "EXPERIMENT", "SEED", "GENERATIONS", "BEST", "POST-EVALUATION", "STATE")]
    for folder in find_runs(root):
        name = str(folder.relative_to(root)) if folder != root else str(root)
        try:
            upto = checkpoint_generation(folder)
            db = RunDatabase(folder / "run.sqlite", readonly=True)
            try:
                s = db.summary(upto)
            finally:
                db.close()
        except (RecordsError, RunError, sqlite3.Error) as e:  # one bad folder, not the list
            table.append((name, "?", "?", "?", "?", f"unreadable ({type(e).__name__})", "?"))
            continue
        table.append((name, s.get("experiment") or "?", str(s.get("seed")),
                      f"{s['done']}/{s.get('generations')}",
                      "-" if s["best"] is None else f"{s['best']:.4g}",
                      _post_words(s), "finished" if s["done"] >= (s.get("generations") or 0)
                      else "resumable"))
    if len(table) == 1:
        _say(args, f"no run folders (with run.sqlite) under {root}")
        return 0
    widths = [max(len(row[k]) for row in table) for k in range(len(table[0]))]
    _say(args, *("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in table))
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


# ---------------------------------------------------------------------- the parser
def _study_options(p, out: str, steps: str = "") -> None:
    """The options ``khepera reproduce`` and ``khepera beyond`` share."""
    p.add_argument("--out", metavar="DIR", default=out, help=f"folder (default {out})")
    p.add_argument("--seeds", type=POSITIVE, default=5, help="seeds per experiment (default 5)")
    p.add_argument("--workers", type=POSITIVE, help="worker processes (default: one per core)")
    p.add_argument("--population", type=_at_least(2),
                   help="a smaller population, to try it quickly (default: the configs', 80)")
    p.add_argument("--trial-steps", type=POSITIVE, metavar="N",
                   help=f"shorter trials, to try the pipeline quickly (default: the "
                        f"configs'{steps})")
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
    p.add_argument("--connect-timeout", type=_at_least(0.1, float), metavar="SECONDS",
                   default=DEFAULT_CONNECT_TIMEOUT_S,
                   help=f"how long to wait for the --scheduler to answer, and to reconnect "
                        f"to it (default {DEFAULT_CONNECT_TIMEOUT_S:g})")


def _individual_options(p, what: str) -> None:
    p.add_argument("--generation", type=NONNEGATIVE, metavar="G",
                   help=f"{what} an individual of generation G of the run (from its "
                        f"run.sqlite) instead of its best.json (default: best.json)")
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
    r.add_argument("--heading", type=float, default=90.0, help="start heading, degrees (default 90)")
    r.add_argument("--drive", choices=robot.DRIVES, help="drive model (default: the run's)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="khepera", description=__doc__.replace("``", ""))
    v = versions()
    p.add_argument("--version", action="version", help="print the versions and exit",
                   version=f"khepera-mj {v['khepera_mj']}, MuJoCo {v['mujoco']}, "
                           f"Python {v['python']}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser,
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
    m.set_defaults(func=_cmd_maze)

    e = sub.add_parser("evolve", help="evolve controllers (experiment 1, 2 or a plug-in's)")
    e.add_argument("experiment", nargs="?", metavar="{tmaze|eight-goal|smoke|FILE.toml}",
                   help="the experiment (default: with --out of an existing run, that run's "
                        "own config.toml)")
    e.add_argument("--out", metavar="DIR", help="run folder (default runs/NAME-seedS)")
    e.add_argument("--generations", type=POSITIVE,
                   help="generations to evolve (default: the config's)")
    e.add_argument("--population", type=_at_least(2),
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
    e.set_defaults(func=_cmd_evolve)

    a = sub.add_parser("analyze", help="the paper's analyses: Figures 3, 5, 6")
    a.add_argument("analysis", choices=(*analysis.ANALYSES, "compare-flat",
                                        "boundary-dimension"),
                   help="control-phase: Figure 3 (a tmaze run); task-phase: Figure 5; "
                        "retention: Figure 6 (eight-goal runs); stability: how much of the "
                        "post-evaluation's stable-goal count is chance (each set's goal "
                        "estimated from --trials trials, the post-evaluation's rule re-drawn "
                        "from it); compare-flat: a flat network "
                        "beside each run; boundary-dimension: the box-counting dimension of "
                        "Figure 5's boundaries at --grids resolutions, with baselines and "
                        "--zoom zooms (RUN_DIR/boundary_dimension.png and .json)")
    a.add_argument("run", metavar="RUN_DIR", nargs="+",
                   help="a run folder (compare-flat: one or more hierarchical eight-goal runs; "
                        "stability: one or more eight-goal runs, and the chance that at least 3 "
                        "count 6 stable goals)")
    a.add_argument("--grid", type=POSITIVE, default=21, help="cells per side (default 21)")
    a.add_argument("--range", default="-10,10",
                   help="task-phase: gamma_task(0) range LO,HI (default -10,10)")
    a.add_argument("--trials", type=POSITIVE,
                   help="retention: trials per set and maze (default 5); stability: trials per "
                        "set (default 100)")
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
    a.add_argument("--motor-noise", choices=("on", "off"),
                   help="stability: the motor noise on or off whatever the run evolved with, "
                        "e.g. how a controller evolved without noise fares with it; files "
                        "named stability-motor-noise-on.png and .json (default: the run's)")
    a.add_argument("--seed", type=NONNEGATIVE, default=0,
                   help="noise seed of the sweep (default 0)")
    a.add_argument("--out", metavar="FILE.png|DIR",
                   help="the figure (default RUN_DIR/fig3.png, fig5.png or fig6.png; with "
                        "--generation G RUN_DIR/figN-genG-indI.png); compare-flat: the folder "
                        "for the flat runs RUN-flat, compare_flat.png and compare_flat.json "
                        "(default: the first run's parent folder)")
    a.add_argument("--json", metavar="FILE.json",
                   help="the numbers (default RUN_DIR/control_phase.json, task_phase.json or "
                        "retention.json, -genG-indI before .json with --generation; "
                        "compare-flat: OUT/compare_flat.json); retention also writes "
                        "RUN_DIR/fig6_original.mcap and fig6_enlarged.mcap")
    a.add_argument("--force", action="store_true",
                   help="overwrite outputs that exist (default off: they are refused)")
    _individual_options(a, "analyse")
    _pool_options(a)
    _quiet_options(a)
    a.set_defaults(func=_cmd_analyze)

    p2 = sub.add_parser("reproduce", help="rerun the whole study end to end (resumable)")
    _study_options(p2, "runs/reproduce", ", 1000 control steps")
    p2.add_argument("--exp1-generations", type=POSITIVE, default=100,
                    help="experiment 1's generations (default 100)")
    p2.add_argument("--long", action="store_true",
                    help="experiment 2 on to 100 and 200 generations (default off: 50)")
    p2.add_argument("--exp2-generations", type=POSITIVE,
                    help="a shorter experiment 2, post-evaluated half-way and at its end "
                         "(default 50: at 24 and 50)")
    p2.add_argument("--grid", type=POSITIVE, default=21,
                    help="analysis grid cells per side (default 21)")
    p2.set_defaults(func=_cmd_reproduce)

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
    by.set_defaults(func=_cmd_beyond)

    b = sub.add_parser("bench", help="evaluation throughput vs MuJoCo's limit and a naive loop")
    b.add_argument("--quick", action="store_true",
                   help="fewer, shorter repetitions, under 2 min (default off)")
    b.add_argument("--json", metavar="FILE.json",
                   help="write every figure under stable keys (default: none)")
    b.add_argument("--workers", type=POSITIVE, help="worker processes (default: one per core)")
    _quiet_options(b, "the progress messages")
    b.set_defaults(func=_cmd_bench)

    r = sub.add_parser("render", help="run one trial of a controller; write a log and/or video")
    r.add_argument("source", metavar="RUN_DIR|CONTROLLER.json",
                   help="a run folder (its best.json) or a controller file")
    _individual_options(r, "render")
    _trial_options(r)
    r.add_argument("--log", metavar="FILE.mcap", help="write the episode log (default: none)")
    r.add_argument("--video", metavar="FILE.mp4", help="write an H.264 video (default: none)")
    _video_options(r)
    r.set_defaults(func=_cmd_render)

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
    q.set_defaults(func=_cmd_replay)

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
    w.set_defaults(func=_cmd_view)

    d = sub.add_parser("demo", help="drive a hand-written controller to every goal and report")
    d.add_argument("--maze", choices=list(maze.MAZES.names()), default="eight-goal",
                   help="the maze (default eight-goal)")
    d.add_argument("--drive", choices=robot.DRIVES, default="planar",
                   help="drive model (default planar)")
    d.set_defaults(func=_cmd_demo)

    ls = sub.add_parser("runs", help="list run folders: experiment, generations, best fitness, "
                                     "post-evaluation, finished or resumable")
    ls.add_argument("folder", nargs="?", default="runs", metavar="DIR",
                    help="a folder of run folders, searched below too (default runs)")
    _quiet_options(ls, "nothing (no progress bar here)")
    ls.set_defaults(func=_cmd_runs)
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


# The project's own input errors: one line, exit 2 (a config, controller file, log, maze,
# option, run folder or database, an executor that cannot be had).
# A machine without what a command needs (no GL back end, no display) is refused the same way.
INPUT_ERRORS = (UsageError, config_mod.ConfigError, RunError, maze.MazeError, ControllerFileError,
                LogError, RegistryError, PoolError, RecordsError, NoDisplayError, RenderError)
# A file named on the command line that cannot be used (exit 2), or a full disk (exit 1).
_FILE_ERRNOS = {errno.ENOENT: 2, errno.EACCES: 2, errno.EPERM: 2, errno.EISDIR: 2,
                errno.ENOTDIR: 2, errno.EROFS: 2, errno.ENOSPC: 1, errno.EDQUOT: 1}
BUG = ("khepera: this is a bug in khepera-mj, not a problem with your input: please report it, "
       "with the traceback above and the command line")


def main(argv: list[str] | None = None) -> int:
    try:
        code = _run(argv)
        sys.stdout.flush()  # a reader that went away shows here rather than at exit
        return code
    except BrokenPipeError:  # khepera ... | head: stop quietly, as Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes at exit
        return 128 + 13  # the status of a process that SIGPIPE ended


def _run(argv: list[str] | None) -> int:
    try:
        argv = _join_negative_values(sys.argv[1:] if argv is None else list(argv))
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version
            return e.code if isinstance(e.code, int) else 0
        return args.func(args)
    except BrokenPipeError:
        raise
    except WorkerError as e:  # a bug or a fault in a worker: its traceback, exit 1
        print(f"error: {e}", file=sys.stderr)
        return 1
    except INPUT_ERRORS as e:
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except WorkerLost as e:  # stopped from outside (workers, scheduler): one line, resumable
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except OSError as e:
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        if e.errno not in _FILE_ERRNOS or not e.filename:
            traceback.print_exc()
            print(BUG, file=sys.stderr)
            return 1
        print(f"error: {e.filename}: {e.strerror}", file=sys.stderr)
        return _FILE_ERRNOS[e.errno]
    except KeyboardInterrupt:
        print("interrupted: a run folder stays resumable (khepera evolve --out DIR --resume)",
              file=sys.stderr)
        return 130
    except Exception:  # noqa: BLE001  (anything else is ours to fix)
        traceback.print_exc()
        print(BUG, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
