"""A recorded trial played back in MuJoCo's interactive viewer (``mujoco.viewer``, passive mode).

Public API::

    KEYS_HELP                     the keys, as text for --help and the README
    NoDisplayError(RuntimeError)  no display to open a window on; one line naming the fix
    check_display() -> None       raise NoDisplayError now (before a live trial is simulated)
    Player(steps, control_dt, speed=1.0)   the playback clock and the keys, without a window
    view(model, qpos_seq, annotations=None, *, screenshot=None, seconds=None, speed=1.0,
         panel=True, rays=True, trail=True) -> int

:func:`view` opens the viewer on a copy of ``model`` (the floor enlarged to fill the window, as
in :mod:`replay.video`), looking straight down at the maze, and plays ``qpos_seq`` (T + 1, nq:
the state before the first control step and after each) in simulated time: frame ``k`` at
``k * control_dt`` seconds times the speed. Drawn on the scene (the viewer's ``user_scn``): the
trail, the IR rays coloured by reading, the heading arrow (and a disc where the robot would be
under 12 pixels wide); on the window: the overlay of :class:`replay.annotate.Annotations`
(step, time, epoch or task set, turns so far, goal, contacts) at the top left, the speed and
state at the top right, and the neuron panel (control and task neurons, as the paper's Fig. 4,
growing with time) along the bottom. The mouse moves MuJoCo's camera as usual.

``seconds``: play that many seconds of the trial (at ``speed``), show exactly step
``floor(seconds / control_dt)`` (the last one if the trial is shorter), then, with
``screenshot``, save the window's pixels as a PNG (the step, time and label in its text chunks
``khepera:step``, ``khepera:time_s``, ``khepera:label`` and ``khepera:camera``, the viewer's
free camera then as JSON: lookat, distance, azimuth, elevation, fovy) and close. ``screenshot``
without ``seconds`` plays the whole trial first. Without either, the viewer stays open until its
window is closed. Returns 0.

The window's pixels are read from the X server (the viewer draws on its own thread, whose GL
context Python cannot reach): the window is found by its title through Xlib and grabbed with
Pillow. Where that fails (no X11), the same view is rendered off-screen instead, with a warning.

Linux needs an X display (``DISPLAY``; Wayland sessions have XWayland): without one
:func:`view` raises :class:`NoDisplayError` before opening anything. ``xvfb-run -a`` gives a
virtual one (Debian package ``xvfb``).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import json
import math
import os
import queue
import sys
import threading
import time
import warnings
from pathlib import Path

import mujoco
import numpy as np

from replay.annotate import Annotations
from replay.panel import NeuronPanel
from replay.scene import RobotMarks, Trail, fit_top_view, render_model, robot_body_id

__all__ = ["KEYS_HELP", "NoDisplayError", "Player", "check_display", "view"]

KEYS_HELP = """\
keys in the viewer:
  space          pause / play
  right, left    one step forward, back (pauses)
  up, down       twice as fast, half as fast (1/16 to 16 times real time)
  backspace      restart the trial from step 0
  mouse          MuJoCo's camera: drag to rotate (left button) or move (right), scroll to zoom"""

KEY_SPACE, KEY_RIGHT, KEY_LEFT, KEY_DOWN, KEY_UP, KEY_BACKSPACE = 32, 262, 263, 264, 265, 259
SPEEDS = (1 / 16, 16.0)
PANEL_FRACTION = 0.26  # of the window's height
TEXT_LINES, TEXT_LINE_PX = 6, 24  # the overlay at the top: at most six lines of the viewer's font
FRAME_S = 1 / 60  # the playback loop's period
WINDOW_TIMEOUT_S = 30.0


class NoDisplayError(RuntimeError):
    """There is no display to open the viewer's window on; the message names the fix."""


class Player:
    """The playback clock of a trial of ``steps`` control steps (frames 0..steps) and its
    keys: pause, single steps, speed, restart. :meth:`advance` moves it by wall-clock
    seconds; :attr:`step` is the frame to show."""

    def __init__(self, steps: int, control_dt: float, speed: float = 1.0):
        if steps < 0:
            raise ValueError(f"steps={steps}: must be >= 0")
        if not control_dt > 0:
            raise ValueError(f"control_dt={control_dt}: must be > 0")
        if not SPEEDS[0] <= speed <= SPEEDS[1]:
            raise ValueError(f"speed={speed}: must be in {SPEEDS[0]}..{SPEEDS[1]}")
        self.steps, self.control_dt, self.speed = int(steps), float(control_dt), float(speed)
        self.paused = False
        self.time = 0.0  # simulated seconds since step 0
        self.restarts = 0

    @property
    def step(self) -> int:
        return min(int(math.floor(self.time / self.control_dt + 1e-9)), self.steps)

    @property
    def finished(self) -> bool:
        return self.step >= self.steps

    def advance(self, wall_s: float) -> int:
        if not self.paused and not self.finished:
            self.time = min(self.time + wall_s * self.speed, self.steps * self.control_dt)
        return self.step

    def seek(self, step: int) -> None:
        self.time = min(max(int(step), 0), self.steps) * self.control_dt

    def key(self, keycode: int) -> bool:
        """Apply one key (a GLFW key code); False if it is not one of ours."""
        if keycode == KEY_SPACE:
            if self.finished and self.paused is False:
                self.seek(0)  # play again from the start
            else:
                self.paused = not self.paused
        elif keycode in (KEY_RIGHT, KEY_LEFT):
            self.paused = True
            self.seek(self.step + (1 if keycode == KEY_RIGHT else -1))
        elif keycode == KEY_UP:
            self.speed = min(self.speed * 2, SPEEDS[1])
        elif keycode == KEY_DOWN:
            self.speed = max(self.speed / 2, SPEEDS[0])
        elif keycode == KEY_BACKSPACE:
            self.seek(0)
            self.paused = False
            self.restarts += 1
        else:
            return False
        return True

    def status(self) -> tuple[str, str]:
        state = "paused" if self.paused else "end" if self.finished else "playing"
        speed = f"{self.speed:g}x" if self.speed >= 1 else f"1/{1 / self.speed:g}x"
        return "speed\nstate\nkeys", f"{speed}\n{state}\nspace, arrows, backspace"


# ---------------------------------------------------------------------- the display
def _xlib():
    name = ctypes.util.find_library("X11")
    if not name:
        return None
    try:
        x = ctypes.CDLL(name)
    except OSError:
        return None
    x.XOpenDisplay.restype = ctypes.c_void_p
    x.XOpenDisplay.argtypes = [ctypes.c_char_p]
    x.XCloseDisplay.argtypes = [ctypes.c_void_p]
    x.XDefaultRootWindow.restype = ctypes.c_ulong
    x.XDefaultRootWindow.argtypes = [ctypes.c_void_p]
    x.XQueryTree.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                             ctypes.POINTER(ctypes.c_ulong),
                             ctypes.POINTER(ctypes.POINTER(ctypes.c_ulong)),
                             ctypes.POINTER(ctypes.c_uint)]
    x.XFetchName.argtypes = [ctypes.c_void_p, ctypes.c_ulong,
                             ctypes.POINTER(ctypes.c_char_p)]
    x.XFree.argtypes = [ctypes.c_void_p]
    x.XGetGeometry.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.POINTER(ctypes.c_ulong),
                               ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int),
                               ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_uint),
                               ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_uint)]
    x.XTranslateCoordinates.argtypes = [ctypes.c_void_p, ctypes.c_ulong, ctypes.c_ulong,
                                        ctypes.c_int, ctypes.c_int,
                                        ctypes.POINTER(ctypes.c_int),
                                        ctypes.POINTER(ctypes.c_int),
                                        ctypes.POINTER(ctypes.c_ulong)]
    return x


def _no_display(reason: str) -> NoDisplayError:
    return NoDisplayError(
        f"the viewer needs a display and {reason}: run it under a virtual X server, e.g. "
        f"`xvfb-run -a khepera view ...` (Debian package xvfb), or make a video with "
        f"`khepera render ... --video FILE.mp4`")


def check_display() -> None:
    """Raise :class:`NoDisplayError` when no window can be opened (Linux: no X display)."""
    if not sys.platform.startswith("linux"):
        return
    disp = os.environ.get("DISPLAY")
    if not disp:
        if os.environ.get("WAYLAND_DISPLAY"):
            return  # GLFW may manage on Wayland itself
        raise _no_display("DISPLAY is not set")
    x = _xlib()
    if x is not None:
        dpy = x.XOpenDisplay(disp.encode())
        if not dpy:
            raise _no_display(f"the X display {disp!r} cannot be opened")
        x.XCloseDisplay(dpy)


def _find_window(x, dpy, title: str):
    """(left, top, width, height) on the screen of the first window whose name is ``title``
    (or starts with it), depth first from the root; None if there is none."""
    root = x.XDefaultRootWindow(dpy)
    stack = [root]
    while stack:
        w = stack.pop()
        name = ctypes.c_char_p()
        if x.XFetchName(dpy, w, ctypes.byref(name)) and name.value is not None:
            text = name.value.decode(errors="replace")
            x.XFree(name)
            if text == title or text.startswith(title):
                r, gx, gy = ctypes.c_ulong(), ctypes.c_int(), ctypes.c_int()
                gw, gh, bw, dep = (ctypes.c_uint() for _ in range(4))
                x.XGetGeometry(dpy, w, ctypes.byref(r), ctypes.byref(gx), ctypes.byref(gy),
                               ctypes.byref(gw), ctypes.byref(gh), ctypes.byref(bw),
                               ctypes.byref(dep))
                ax, ay, child = ctypes.c_int(), ctypes.c_int(), ctypes.c_ulong()
                x.XTranslateCoordinates(dpy, w, root, 0, 0, ctypes.byref(ax), ctypes.byref(ay),
                                        ctypes.byref(child))
                return ax.value, ay.value, gw.value, gh.value
        r, parent = ctypes.c_ulong(), ctypes.c_ulong()
        children = ctypes.POINTER(ctypes.c_ulong)()
        n = ctypes.c_uint()
        if x.XQueryTree(dpy, w, ctypes.byref(r), ctypes.byref(parent), ctypes.byref(children),
                        ctypes.byref(n)):
            stack.extend(children[i] for i in range(n.value))
            if children:
                x.XFree(children)
    return None


def grab_window(title: str, viewport: mujoco.MjrRect | None = None) -> np.ndarray | None:
    """The pixels (h, w, 3) uint8 of the X window named ``title`` (cropped to ``viewport``,
    in the window's GL coordinates, bottom up), or None where that cannot be done."""
    x = _xlib()
    disp = os.environ.get("DISPLAY")
    if x is None or not disp:
        return None
    dpy = x.XOpenDisplay(disp.encode())
    if not dpy:
        return None
    try:
        rect = _find_window(x, dpy, title)
    finally:
        x.XCloseDisplay(dpy)
    if rect is None:
        return None
    left, top, w, h = rect
    if viewport is not None and viewport.width > 0 and viewport.height > 0:
        left += viewport.left
        top += h - (viewport.bottom + viewport.height)
        w, h = viewport.width, viewport.height
    try:
        from PIL import ImageGrab
        img = ImageGrab.grab(bbox=(left, top, left + w, top + h), xdisplay=disp)
    except Exception:  # noqa: BLE001  (Pillow without XCB, a closed display, ...)
        return None
    return np.asarray(img.convert("RGB"))


# ---------------------------------------------------------------------- the viewer
def _launch(model, data, key_callback):
    import mujoco.viewer

    before = set(threading.enumerate())
    box: dict = {}

    def start():
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                box["handle"] = mujoco.viewer.launch_passive(
                    model, data, key_callback=key_callback, show_left_ui=False,
                    show_right_ui=False)
        except BaseException as e:  # noqa: BLE001  (re-raised below)
            box["error"] = e

    starter = threading.Thread(target=start, name="khepera-view-start", daemon=True)
    starter.start()
    starter.join(WINDOW_TIMEOUT_S)
    if "error" in box:
        e = box["error"]
        raise _no_display(f"the window could not be opened ({type(e).__name__}: "
                          f"{' '.join(str(e).split())})") from None
    if "handle" not in box:
        raise _no_display(f"the window did not open within {WINDOW_TIMEOUT_S:.0f} s")
    threads = [t for t in threading.enumerate() if t not in before and t is not starter]
    return box["handle"], threads


class _Scene:
    """What the viewer shows beyond the model: trail, rays, heading, texts, panel."""

    def __init__(self, handle, model, data, qpos_seq, ann: Annotations, *, panel: bool,
                 rays: bool, trail: bool, robot_body: str = "robot/khepera"):
        self.h, self.model, self.data, self.q, self.ann = handle, model, data, qpos_seq, ann
        self.body = robot_body_id(model, robot_body)
        self.steps = len(qpos_seq) - 1
        vp = handle.viewport
        width, height = (vp.width, vp.height) if vp is not None and vp.width > 0 else (853, 682)
        self.panel = None
        if panel and ann.panel_groups():
            # the viewer draws figures of more than about 400 points as dashed lines
            self.panel = NeuronPanel(ann, self.steps, max_points=300)
        bottom = PANEL_FRACTION if self.panel is not None else 0.0
        top = min(TEXT_LINES * TEXT_LINE_PX / height, 0.25)  # the texts' band
        self.view = fit_top_view(model, width / height, robot_body=robot_body,
                                 bottom_fraction=bottom, top_fraction=top)
        mpp = self.view.metres_per_pixel(height)
        self.marks = RobotMarks(model, robot_body, rays=rays, ir_range_m=ann.ir_range_m)
        robot_px = 2 * self.marks.radius_m / mpp
        if robot_px < 12:
            self.marks.disc_radius_m = 6 * mpp
        self.marks.ray_width_px = float(np.clip(0.045 * robot_px, 1.0, 3.0))
        self.trail = Trail(float(np.clip(round(0.15 * robot_px), 2.0, 6.0)), 2 * mpp) \
            if trail else None
        self.rects = self.panel.rects(0, 0, width, int(height * bottom)) if self.panel else []
        self.shown = -1
        self._kin = mujoco.MjData(model)
        with handle.lock():
            self.view.apply(handle.cam)
            handle.opt.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False  # ours are drawn

    def _trail_to(self, k: int) -> None:
        if self.trail is None:
            return
        if k < self.shown or self.shown < 0:
            self.trail.reset()
            start = 0
        else:
            start = self.shown + 1
        m, d = self.model, self._kin
        for s in range(start, k + 1):
            d.qpos[:] = self.q[s]
            mujoco.mj_kinematics(m, d)
            self.trail.add(*d.xpos[self.body, :2])

    def show(self, k: int, player: Player) -> None:
        """Frame ``k``: the robot's pose, trail, rays, texts and panel, then a sync (the same
        frame again costs only the texts: speed and state may have changed)."""
        h, m, d = self.h, self.model, self.data
        moved = k != self.shown
        if moved:
            self._trail_to(k)
        with h.lock():
            d.qpos[:] = self.q[k]
            d.qvel[:] = 0
            d.time = self.ann.time(k)
            mujoco.mj_forward(m, d)
            scn = h.user_scn
            if moved or scn.ngeom == 0:
                scn.ngeom = 0
                if self.trail is not None:
                    self.trail.draw(scn, reserve=RobotMarks.GEOMS)
                self.marks.draw(scn, d, self.ann.ir_at(k))
        names, values = self.ann.overlay(k, self.steps)
        status = player.status()
        font, grid = mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos
        h.set_texts([(font, grid.mjGRID_TOPLEFT, names, values),
                     (font, grid.mjGRID_TOPRIGHT, *status)])
        if self.panel is not None and moved:
            self.panel.update(k)
            h.set_figures(list(zip(self.rects, self.panel.figures)))
        h.sync()
        self.shown = k


def view(model: mujoco.MjModel, qpos_seq, annotations: Annotations | None = None, *,
         screenshot: str | os.PathLike | None = None, seconds: float | None = None,
         speed: float = 1.0, panel: bool = True, rays: bool = True, trail: bool = True,
         robot_body: str = "robot/khepera") -> int:
    """Play ``qpos_seq`` in MuJoCo's viewer; see the module docstring. Returns 0."""
    qpos_seq = np.asarray(qpos_seq, dtype=float)
    if qpos_seq.ndim != 2 or qpos_seq.shape[1] != model.nq or len(qpos_seq) == 0:
        raise ValueError(f"qpos_seq of shape {qpos_seq.shape}: expected (T >= 1, nq={model.nq})")
    if seconds is not None and not seconds >= 0:
        raise ValueError(f"seconds={seconds}: must be >= 0")
    robot_body_id(model, robot_body)
    check_display()
    ann = annotations or Annotations()
    steps = len(qpos_seq) - 1
    player = Player(steps, ann.control_dt, speed)
    if screenshot is not None and seconds is None:
        seconds = steps * ann.control_dt
    target = None if seconds is None else min(int(math.floor(seconds / ann.control_dt + 1e-9)),
                                              steps)
    base = fit_top_view(model, 1.0, robot_body=robot_body)
    x0, y0, x1, y1 = base.bounds
    span = max(x1 - x0, y1 - y0) + 1.0  # the floor: any window shape, any zoom out
    m = render_model(model, 640, 480, None, (x0 - span, y0 - span, x1 + span, y1 + span))
    d = mujoco.MjData(m)
    d.qpos[:] = qpos_seq[0]
    keys: queue.SimpleQueue = queue.SimpleQueue()
    handle, threads = _launch(m, d, keys.put)
    try:
        scene = _Scene(handle, m, d, qpos_seq, ann, panel=panel, rays=rays, trail=trail,
                       robot_body=robot_body)
        scene.show(0, player)
        last = time.perf_counter()
        while handle.is_running():
            now = time.perf_counter()
            player.advance(now - last)
            last = now
            while not keys.empty():
                player.key(keys.get())
            k = player.step
            if target is not None and k >= target:
                scene.show(target, player)
                break
            scene.show(k, player)
            time.sleep(FRAME_S)
        if target is not None and screenshot is not None and handle.is_running():
            _save_screenshot(handle, m, scene, target, screenshot)
    finally:
        handle.close()
        for t in threads:
            t.join(10)
    return 0


def _save_screenshot(handle, model, scene: _Scene, step: int, path) -> Path:
    from PIL import Image
    from PIL.PngImagePlugin import PngInfo

    for _ in range(3):  # let the viewer's thread draw the last sync (a frame or two)
        time.sleep(0.25)
        handle.sync()
    time.sleep(0.25)
    title = f"MuJoCo : {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MODEL, 0) or ''}".rstrip()
    pixels = grab_window(title, handle.viewport)
    if pixels is None:
        print("khepera view: could not read the viewer's window from the X server; the "
              "screenshot is rendered off-screen instead", file=sys.stderr)
        pixels = _offscreen(model, scene, step, handle.viewport)
    with handle.lock():
        cam = handle.cam
        camera = {"type": int(cam.type), "lookat": [float(v) for v in cam.lookat],
                  "distance": float(cam.distance), "azimuth": float(cam.azimuth),
                  "elevation": float(cam.elevation), "fovy": float(model.vis.global_.fovy)}
    info = PngInfo()
    info.add_text("khepera:camera", json.dumps(camera))
    info.add_text("khepera:step", str(step))
    info.add_text("khepera:time_s", repr(scene.ann.time(step)))
    info.add_text("khepera:label", scene.ann.label)
    path = Path(path)
    Image.fromarray(pixels).save(path, pnginfo=info)
    return path


def _offscreen(model, scene: _Scene, step: int, viewport) -> np.ndarray:
    from replay.video import FrameRenderer
    w = viewport.width if viewport is not None and viewport.width > 0 else 853
    h = viewport.height if viewport is not None and viewport.height > 0 else 682
    with FrameRenderer(model, w - w % 2, h - h % 2, annotations=scene.ann,
                       steps=scene.steps) as fr:
        for s in range(step):
            fr.trace(scene.q[s])
        return fr.render(scene.q[step], step=step)
