"""``khepera render`` (run one trial, log and/or film it) and ``khepera replay`` (read a log:
summary, video from the log alone, figures, bit-for-bit re-simulation)."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from khepera_mj.controller import Controller, dumps_controller, load_controller, loads_controller
from evolve import config as config_mod
from replay.episode import Recording, TrialSpec, default_seed, run_trial, trial_scene
from replay.log import read_log, write_log

EXP3_STEPS = 2000  # (ours) SPEC §2: experiment 3's trials in the enlarged maze


class ReplayError(ValueError):
    """Bad input to render/replay; one line."""


def load_run_controller(source: str | Path) -> tuple[Controller, dict, Path | None]:
    """A controller and the config it was evolved under, from a run folder (best.json +
    config.toml) or a controller JSON file (config.toml beside it if there is one, else the
    default config of its experiment)."""
    src = Path(source)
    if src.is_dir():
        folder, path = src, src / "best.json"
    else:
        folder, path = src.parent, src
    controller = load_controller(path)
    cfg_path = folder / "config.toml"
    if cfg_path.exists():
        cfg = config_mod.loads_config(cfg_path.read_text(), str(cfg_path))
    else:
        cfg = config_mod.load_config(controller.experiment)
    if cfg["experiment"]["kind"] != controller.experiment:
        raise ReplayError(f"{cfg_path}: is a {cfg['experiment']['kind']} config but {path} is a "
                          f"{controller.experiment} controller")
    return controller, cfg, folder if src.is_dir() else None


def make_spec(controller: Controller, cfg: dict, args) -> TrialSpec:
    kind = controller.experiment
    maze = args.maze or ("tmaze" if kind == "tmaze" else "eight-goal")
    steps = args.steps or (EXP3_STEPS if maze == "enlarged" else cfg["fitness"]["steps"])
    gamma = None
    if args.gamma is not None:
        try:
            gamma = [float(x) for x in args.gamma.split(",")]
        except ValueError:
            raise ReplayError(f"--gamma {args.gamma!r}: expected numbers like 2.5,-3") from None
        if len(gamma) != controller.architecture.n_task:
            raise ReplayError(f"--gamma needs {controller.architecture.n_task} values, got "
                              f"{len(gamma)}")
    if kind == "tmaze" and (args.task_set is not None or gamma is not None):
        raise ReplayError("--task-set and --gamma are for eight-goal controllers; a tmaze "
                          "controller takes --epoch left|right")
    if kind == "eight-goal" and args.epoch is not None:
        raise ReplayError("--epoch is for tmaze controllers; an eight-goal controller takes "
                          "--task-set I or --gamma G0,G1")
    n_sets = len(controller.parameters.get("gamma_task0_sets", []))
    if args.task_set is not None and not 0 <= args.task_set < n_sets:
        raise ReplayError(f"--task-set {args.task_set}: the controller has sets 0..{n_sets - 1}")
    epoch = None if kind != "tmaze" else (1 if args.epoch == "right" else 0)
    task_set = None if kind != "eight-goal" or gamma is not None else (args.task_set or 0)
    return TrialSpec(experiment=kind, maze=maze, drive=args.drive or cfg["sim"]["drive"],
                     steps=steps, seed=default_seed(args.seed), heading_deg=args.heading,
                     epoch=epoch, task_set=task_set, gamma=gamma)


def log_recording(path, spec: TrialSpec, cfg: dict, controller: Controller,
                  rec: Recording) -> Path:
    scene = trial_scene(cfg, spec)
    return write_log(path, spec=spec.to_dict(), recording=rec, layout=scene.layout,
                     scene_xml=scene.xml, controller_json=dumps_controller(controller),
                     config_toml=config_mod.dumps_config(cfg))


def render_command(args) -> int:
    if not args.log and not args.video:
        raise ReplayError("khepera render: give --log FILE.mcap and/or --video FILE.mp4")
    for p in (args.log, args.video):
        if p and not Path(p).resolve().parent.is_dir():
            raise ReplayError(f"{p}: folder {Path(p).parent} does not exist")
    controller, cfg, _ = load_run_controller(args.source)
    spec = make_spec(controller, cfg, args)
    rec = run_trial(cfg, controller, spec)
    r = rec.result
    print(f"{spec.maze} maze, {spec.drive} drive, {rec.steps} steps: turns "
          f"{r['turns'] or '-'}, goal {r['goal'] or 'none'}, wall contacts {r['collisions']}")
    if args.log:
        log_recording(args.log, spec, cfg, controller, rec)
        print(f"wrote {args.log}")
    if args.video:
        from replay.video import render_trajectory
        scene = trial_scene(cfg, spec)
        qpos = np.vstack([rec.qpos0[None], np.array(rec.qpos)])
        n = render_trajectory(scene.model, qpos, args.video, fps=args.fps, size=args.size,
                              camera=args.camera, progress=not args.quiet)
        print(f"wrote {args.video} ({n} frames)")
    return 0


def info_lines(log) -> list[str]:
    lines = [f"{log.path}: {'complete' if log.complete else 'TRUNCATED'} episode log, "
             f"{log.steps} steps {'recorded' if log.complete else 'recovered'}"]
    if log.spec:
        spec = log.spec
        lines.append(f"  maze {spec['maze']}, drive {spec['drive']}, trial of {spec['steps']} "
                     f"steps, seed {spec['seed']}, heading {spec['heading_deg']} deg")
        told = {k: spec[k] for k in ("epoch", "task_set", "gamma", "clamp")
                if spec.get(k) is not None}
        lines.append(f"  experiment {spec['experiment']}, controller told {told or 'nothing'}")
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


def verify(log) -> tuple[bool, str]:
    """Re-simulate from the log's controller, config and seed; compare bit for bit."""
    cfg = config_mod.loads_config(log.attachments["config.toml"], "config.toml in the log")
    controller = loads_controller(log.attachments["controller.json"], "controller.json in the log")
    spec = TrialSpec.from_dict(log.spec)
    rec = run_trial(cfg, controller, spec)
    logged = log.qpos()
    fresh = np.vstack([rec.qpos0[None], np.array(rec.qpos)])
    neurons = [m for _, m in log.messages["/neurons"]]
    fresh_act = np.array(rec.activity)
    g = rec.groups
    for k in range(max(len(logged), len(fresh))):
        if k >= len(logged) or k >= len(fresh):
            return False, f"lengths differ: log has {len(logged) - 1} steps, re-run {rec.steps}"
        if not np.array_equal(logged[k], fresh[k]):
            return False, f"first difference at step {k}: qpos {logged[k][:3]} vs {fresh[k][:3]}"
        if 0 < k <= len(neurons):
            a = fresh_act[k - 1]
            if neurons[k - 1]["control"] != [float(x) for x in a[slice(*g["control"])]]:
                return False, f"first difference at step {k - 1}: control neuron activities"
    return True, f"matches the log bit for bit over {rec.steps} steps"


def replay_command(args) -> int:
    if not (args.info or args.video or args.plot or args.verify):
        args.info = True
    log = read_log(args.file, require_complete=not args.info)
    try:
        return _replay(args, log)
    except (KeyError, TypeError, IndexError, AttributeError) as e:
        raise ReplayError(f"{args.file}: corrupt log content ({type(e).__name__}: {e})") from None


def _replay(args, log) -> int:
    if args.info:
        print("\n".join(info_lines(log)))
        if not log.complete:
            return 2 if (args.video or args.plot or args.verify) else 0
    if args.plot:
        from replay.plots import plot_episode
        plot_episode(log, args.plot)
        print(f"wrote {args.plot}")
    if args.video:
        from replay.video import render_trajectory
        model = mujoco.MjModel.from_xml_string(log.attachments["scene.xml"])
        n = render_trajectory(model, log.qpos(), args.video, fps=args.fps, size=args.size,
                              camera=args.camera, progress=not args.quiet)
        print(f"wrote {args.video} ({n} frames, from the log alone)")
    if args.verify:
        ok, message = verify(log)
        print(("verified: " if ok else "MISMATCH: ") + message)
        return 0 if ok else 1
    return 0


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ReplayError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    return w, h

