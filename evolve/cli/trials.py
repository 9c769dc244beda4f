"""The commands on one trial: ``render`` (a log, a video), ``view`` (MuJoCo's viewer) and
``replay`` (read a log back, draw it, verify it)."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from khepera_mj import maze
from khepera_mj.controller import loads_controller
from replay.annotate import Annotations
from replay.episode import TrialSpec, run_trial, trial_scene
from replay.log import read_log
from replay.video import MAX_SIZE, render_trajectory
from replay.viewer import check_display, view
from evolve.cli.common import UsageError, check_out, say
from evolve.episodes import default_seed, trial_spec, write_episode
from evolve.evaluate import Evaluator
from evolve.run import load_run

EXP3_STEPS = 2000  # (ours) SPEC §2: experiment 3's trials in the enlarged maze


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


def cmd_render(args) -> int:
    if not args.log and not args.video:
        raise UsageError("khepera render: give --log FILE.mcap and/or --video FILE.mp4")
    check_out(args.log, ".mcap", "--log")
    check_out(args.video, ".mp4", "--video")
    if args.individual is not None and args.generation is None:
        raise UsageError("--individual needs --generation G as well")
    controller, cfg, _ = load_run(args.source, args.generation, args.individual)
    spec = render_spec(controller, cfg, args)
    rec = run_trial(controller, spec)
    r = rec.result
    who = "" if args.generation is None else \
        f"generation {args.generation} individual {controller.provenance['individual']}, "
    say(args, f"{who}{spec.maze['name']} maze, {spec.drive} drive, {rec.steps} steps, "
              f"{spec.label}: turns {r['turns'] or '-'}, goal {r['goal'] or 'none'}, wall "
              f"contacts {r['collisions']}")
    if args.log:
        write_episode(args.log, cfg, controller, spec, rec)
        say(args, f"wrote {args.log}")
    if args.video:
        qpos = np.vstack([rec.qpos0[None], rec.qpos])
        n = render_trajectory(trial_scene(spec).model, qpos, args.video, fps=args.fps,
                              size=args.size, camera=args.camera, progress=not args.quiet,
                              annotations=recording_annotations(rec, spec),
                              overlay=args.overlay, rays=args.rays, panel=args.panel)
        say(args, f"wrote {args.video} ({n} frames)")
    return 0


def recording_annotations(rec, spec: TrialSpec) -> Annotations:
    """What a video or the viewer writes over a live trial: its events, neurons and label."""
    return Annotations(rec.control_dt, rec.events,
                       {g: rec.activity[:, slice(*rec.groups[g])] for g in rec.groups},
                       spec.label, ir=rec.ir)


def cmd_view(args) -> int:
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
        say(args, f"wrote {args.screenshot}")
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


def cmd_replay(args) -> int:
    if not (args.info or args.video or args.plot or args.verify):
        args.info = True
    check_out(args.video, ".mp4", "--video")
    check_out(args.plot, ".png", "--plot")
    log = read_log(args.file, require_complete=not args.info)
    try:
        return _replay(args, log)
    except (KeyError, TypeError, IndexError, AttributeError) as e:
        raise UsageError(f"{args.file}: corrupt log content ({type(e).__name__}: {e})") from None


def _replay(args, log) -> int:
    if args.info:
        say(args, *info_lines(log))
        if not log.complete:
            return 2 if (args.video or args.plot or args.verify) else 0
    if args.plot:
        from replay import plots  # lazy (replay/plots.py)
        plots.plot_episode(log, args.plot)
        say(args, f"wrote {args.plot}")
    if args.video:
        model = mujoco.MjModel.from_xml_string(log.attachments["scene.xml"])
        n = render_trajectory(model, log.qpos(), args.video, fps=args.fps, size=args.size,
                              camera=args.camera, progress=not args.quiet,
                              annotations=Annotations.from_log(log), overlay=args.overlay,
                              rays=args.rays, panel=args.panel)
        say(args, f"wrote {args.video} ({n} frames, from the log alone)")
    if args.verify:
        ok, message = verify(log)
        if ok:
            say(args, "verified: " + message)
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
