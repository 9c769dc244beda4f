"""Frames per second of replay.video: rendering alone, and rendering + H.264 encoding.

Run: ``/opt/kvenv/bin/python benchmarks/render_fps.py [--frames 1000] [--samples 0]
[--camera top] [--shadows] [--no-trail]``. The scene is the eight-goal maze with one planar
robot driven by the scripted controller (script "LRR"), one frame per control step, 640x480,
shadows off, trail on, by default. ``MUJOCO_GL`` defaults to ``egl`` (set it to ``osmesa`` to
compare). Target: >= 50 frames/s rendering on a 2-core machine without GPU (SPEC §9: about 66
without shadows, 166 with ``offsamples=0``, on an idle machine).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout, installed or not

from khepera_mj.scripted import ScriptedController  # noqa: E402
from khepera_mj.sim import Simulator, make_scene  # noqa: E402
from replay.video import FrameRenderer, VideoWriter  # noqa: E402


def trajectory(scene, steps: int) -> np.ndarray:
    """(steps, nq) qpos of one robot driven through the maze by the scripted controller."""
    sim = Simulator(scene, 1)
    ctrl = ScriptedController(["LRR"])
    ir = sim.reset(seeds=[0], steps=steps)
    qpos = []
    for _ in range(steps):
        ir = sim.step(ctrl.step(ir))
        qpos.append(sim.qpos[0].copy())
    return np.array(qpos)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--samples", type=int, default=0, help="multisamples; -1: the model's")
    ap.add_argument("--camera", default="top", choices=("top", "follow"))
    ap.add_argument("--shadows", action="store_true")
    ap.add_argument("--no-trail", action="store_true")
    args = ap.parse_args(argv)

    scene = make_scene("eight-goal", "planar")
    qpos = trajectory(scene, args.frames)
    moved = float(np.hypot(*(qpos[-1, :2] - qpos[0, :2])))
    opts = dict(camera=args.camera, shadows=args.shadows, trail=not args.no_trail,
                samples=None if args.samples < 0 else args.samples)
    print(f"MUJOCO_GL={os.environ['MUJOCO_GL']}  {args.width}x{args.height}  "
          f"frames={args.frames}  {opts}  robot moved {moved:.2f} m")

    with FrameRenderer(scene.model, args.width, args.height, **opts) as fr:
        fr.render(qpos[0])  # warm-up: first frame compiles shaders
        fr.reset()
        t0 = time.perf_counter()
        for q in qpos:
            fr.render(q)
        render_s = time.perf_counter() - t0

    with tempfile.TemporaryDirectory() as tmp, \
            FrameRenderer(scene.model, args.width, args.height, **opts) as fr:
        path = Path(tmp) / "bench.mp4"
        t0 = time.perf_counter()
        with VideoWriter(path, width=args.width, height=args.height, fps=30) as vw:
            for q in qpos:
                vw.write(fr.render(q))
        both_s = time.perf_counter() - t0
        size_kb = path.stat().st_size / 1024

    n = args.frames
    print(f"rendering alone:      {n / render_s:7.1f} frames/s  ({1e3 * render_s / n:.1f} ms/frame)")
    print(f"rendering + encoding: {n / both_s:7.1f} frames/s  ({1e3 * both_s / n:.1f} ms/frame, "
          f"MP4 {size_kb:.0f} KiB)")


if __name__ == "__main__":
    main()
