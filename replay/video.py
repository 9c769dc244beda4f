"""Videos of trials: frames rendered off-screen with MuJoCo, encoded to MP4 (H.264) with PyAV.

Public API (positions in metres, camera angles in degrees as in ``mujoco.MjvCamera``, sizes in
pixels, ``fps`` in frames per second of video)::

    RenderError(RuntimeError)     no working OpenGL back end (see MUJOCO_GL below)
    FrameRenderer(model, width=640, height=480, *, camera="top", shadows=False, trail=True,
                  samples=0, robot_body="robot/khepera", follow_distance_m=0.5,
                  follow_elevation_deg=-60.0, follow_tau_frames=8.0, trail_width_px=3.0,
                  max_trail_points=1000, sensor_rays=False)
        .render(qpos) -> (height, width, 3) uint8     one frame of the robot at ``qpos``
        .trace(qpos) -> None          add the robot's position at ``qpos`` to the trail only
        .reset() -> None              forget the trail and the follow camera's heading
        .close() -> None              free the GL context (also on leaving a ``with`` block)
    VideoWriter(path, *, width, height, fps=30, crf=23, preset="veryfast")
        .write(frame) -> None; .close() -> Path; .abort() -> None; context manager
    write_video(path, frames, *, fps=30, width=None, height=None, crf=23) -> int frames
    render_trajectory(model, qpos_seq, path, *, fps=30, size=(640, 480), camera="top",
                      every=1, progress=True, shadows=False, trail=True) -> int frames

Cameras: ``"top"`` is the maze scene's fixed camera of that name, framing the whole maze.
``"follow"`` is a free camera looking at the robot (the root body ``robot_body``) from
``follow_distance_m`` away, ``follow_elevation_deg`` below the horizon, from behind the robot:
its azimuth eases towards the robot's yaw with a time constant of ``follow_tau_frames`` rendered
frames (0: locked to the yaw), so that spinning on the spot does not spin the whole picture; the
first frame after construction or :meth:`FrameRenderer.reset` looks exactly along the yaw.

Trail: the positions of the robot at every :meth:`~FrameRenderer.render` and
:meth:`~FrameRenderer.trace` call since construction or ``reset`` (a repeat of the same position
is not added), drawn as one blue line per step (``trail_width_px`` pixels wide, whatever the
camera's distance) a few millimetres above the floor; lines cost far less than capsules under
llvmpipe (700 capsules made a 640x480 frame five times slower, 700 lines add 20%). With more
than ``max_trail_points`` positions every k-th one is drawn (k fixed until the count doubles, so
the trail does not flicker), and never more segments than the scene has free geoms.

Rendering needs an off-screen OpenGL back end: set ``MUJOCO_GL=egl`` (or ``osmesa``) before
``mujoco`` is imported, with the Debian packages ``libegl1 libgl1-mesa-dri libosmesa6``. This
module sets nothing; without a back end :class:`FrameRenderer` raises :class:`RenderError`.
Shadows are off by default (SPEC §9: they are the main cost). ``samples`` is the number of
multisamples of the off-screen buffer; None keeps the model's ``offsamples`` (4 in MuJoCo's
default), 0 (the default here) renders two to three times as fast, edges slightly jagged
(hardly visible once encoded). ``sensor_rays`` draws the IR rangefinders' rays (off: they are
long yellow lines, the colour of the goal markers).

Files are written atomically: to a temporary file in the same folder, renamed at the end; on an
exception the temporary file is removed. H.264 in yuv420p needs even widths and heights.
"""
from __future__ import annotations

import math
import os
import tempfile
import warnings
from fractions import Fraction
from pathlib import Path
from typing import Iterable

import mujoco
import numpy as np

__all__ = ["RenderError", "FrameRenderer", "VideoWriter", "write_video", "render_trajectory"]

CAMERAS = ("top", "follow")
TRAIL_RGBA = np.array([0.1, 0.3, 1.0, 1.0], dtype=np.float32)  # saturated blue: floor is grey
TRAIL_Z_M = 0.003  # above the floor and the goal markers (1 mm), below the robot's shell
_GL_PACKAGES = "libegl1 libgl1-mesa-dri libosmesa6"


class RenderError(RuntimeError):
    """No off-screen OpenGL context could be made (MUJOCO_GL unset or its back end failing)."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _check_size(model: mujoco.MjModel, width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise ValueError(f"frame size {width}x{height}: width and height must be positive "
                         f"integers (pixels)")
    bw, bh = model.vis.global_.offwidth, model.vis.global_.offheight
    if width > bw or height > bh:
        raise ValueError(
            f"frame size {width}x{height} exceeds the model's off-screen buffer {bw}x{bh}: "
            f"use a smaller size or enlarge it in the model XML with "
            f'<visual><global offwidth="{max(width, bw)}" offheight="{max(height, bh)}"/>'
            f"</visual> (spec.visual.global_.offwidth / offheight)")


def _check_even(width: int, height: int) -> None:
    if width % 2 or height % 2:
        raise ValueError(f"frame size {width}x{height}: H.264 in yuv420p needs an even width "
                         f"and height; use e.g. {width + width % 2}x{height + height % 2}")


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class FrameRenderer:
    """Off-screen frames of a maze scene from a robot's ``qpos``; see the module docstring."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, *,
                 camera: str = "top", shadows: bool = False, trail: bool = True,
                 samples: int | None = 0, robot_body: str = "robot/khepera",
                 follow_distance_m: float = 0.5, follow_elevation_deg: float = -60.0,
                 follow_tau_frames: float = 8.0, trail_width_px: float = 3.0,
                 max_trail_points: int = 1000, sensor_rays: bool = False):
        self._renderer = None
        if camera not in CAMERAS:
            raise ValueError(f"camera={camera!r}: choose one of {', '.join(CAMERAS)}")
        _check_size(model, width, height)
        if max_trail_points < 2:
            raise ValueError(f"max_trail_points={max_trail_points}: need at least 2")
        self.model, self.width, self.height = model, int(width), int(height)
        self.camera, self.shadows, self.trail = camera, bool(shadows), bool(trail)
        self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot_body)
        if self._body < 0:
            raise ValueError(f"robot_body={robot_body!r} is not a body of the model")
        if camera == "top":
            cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
            if cam_id < 0:
                raise ValueError('camera="top": the model has no camera named "top"')
            self._cam = mujoco.MjvCamera()
            self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            self._cam.fixedcamid = cam_id
        else:
            self._cam = mujoco.MjvCamera()
            self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            self._cam.distance = float(follow_distance_m)
            self._cam.elevation = float(follow_elevation_deg)
        self.follow_tau_frames = float(follow_tau_frames)
        self.trail_width_px = float(trail_width_px)
        self.max_trail_points = int(max_trail_points)
        self._data = mujoco.MjData(model)
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = bool(sensor_rays)
        self._renderer = self._make_renderer(samples)
        self.reset()

    def _make_renderer(self, samples: int | None) -> mujoco.Renderer:
        quality = self.model.vis.quality
        saved = quality.offsamples
        if samples is not None:
            quality.offsamples = int(samples)  # read once, when the GL buffers are made
        try:
            with warnings.catch_warnings():  # GLFW warns on stderr when there is no display
                warnings.simplefilter("ignore")
                return mujoco.Renderer(self.model, height=self.height, width=self.width)
        except Exception as exc:  # noqa: BLE001  (FatalError, ImportError, RuntimeError, ...)
            gl = os.environ.get("MUJOCO_GL")
            raise RenderError(
                f"no off-screen OpenGL context (MUJOCO_GL={gl if gl else 'unset'}): set "
                f"MUJOCO_GL=egl or MUJOCO_GL=osmesa before importing mujoco, and install the "
                f"Debian packages {_GL_PACKAGES} ({_one_line(exc)})") from None
        finally:
            quality.offsamples = saved

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the trail and the follow camera's heading."""
        self._path: list[tuple[float, float]] = []
        self._azimuth: float | None = None

    def _check_qpos(self, qpos) -> np.ndarray:
        q = np.asarray(qpos, dtype=float).reshape(-1)
        if q.shape[0] != self.model.nq:
            raise ValueError(f"qpos has {q.shape[0]} values, the model's nq is {self.model.nq}")
        return q

    def _add_point(self) -> None:
        x, y = self._data.xpos[self._body, :2]
        if not self._path or (x, y) != self._path[-1]:
            self._path.append((float(x), float(y)))

    def trace(self, qpos) -> None:
        """Add the robot's position at ``qpos`` to the trail without rendering."""
        self._data.qpos[:] = self._check_qpos(qpos)
        mujoco.mj_kinematics(self.model, self._data)
        if self.trail:
            self._add_point()

    # ------------------------------------------------------------------ drawing
    def render(self, qpos) -> np.ndarray:
        """The frame (height, width, 3) uint8 of the robot at ``qpos`` (nq,); adds the robot's
        position to the trail first."""
        if self._renderer is None:
            raise RuntimeError("render() after close()")
        m, d = self.model, self._data
        d.qpos[:] = self._check_qpos(qpos)
        mujoco.mj_forward(m, d)  # poses, camera and light frames: all that drawing needs
        if self.trail:
            self._add_point()
        if self.camera == "follow":
            self._aim_follow()
        r = self._renderer
        r.update_scene(d, self._cam, self._option)
        scn = r.scene
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        if self.shadows:
            for i in range(scn.nlight):
                if not scn.lights[i].headlight:
                    scn.lights[i].castshadow = True
        if self.trail:
            self._draw_trail(scn)
        return r.render()

    def _aim_follow(self) -> None:
        pos, mat = self._data.xpos[self._body], self._data.xmat[self._body]
        yaw = math.degrees(math.atan2(mat[3], mat[0]))  # heading of the body's x axis
        if self._azimuth is None or self.follow_tau_frames <= 0:
            self._azimuth = yaw
        else:
            alpha = 1.0 - math.exp(-1.0 / self.follow_tau_frames)
            self._azimuth = _wrap_deg(self._azimuth + alpha * _wrap_deg(yaw - self._azimuth))
        self._cam.lookat[:] = pos
        self._cam.azimuth = self._azimuth

    def _draw_trail(self, scn: mujoco.MjvScene) -> None:
        n = len(self._path)
        free = scn.maxgeom - scn.ngeom
        limit = min(self.max_trail_points, free + 1)
        if n < 2 or limit < 2:
            return
        # stride a power of two: fixed while the path grows, so old segments stay where they are
        stride = 1
        while (n - 2) // stride + 2 > limit:
            stride *= 2
        idx = list(range(0, n - 1, stride)) + [n - 1]
        pts = np.empty((len(idx), 3))
        pts[:, :2] = np.asarray(self._path)[idx]
        pts[:, 2] = TRAIL_Z_M
        line, width = mujoco.mjtGeom.mjGEOM_LINE, self.trail_width_px
        zero, eye = np.zeros(3), np.eye(3).ravel()
        geoms, k0 = scn.geoms, scn.ngeom
        for k in range(len(idx) - 1):
            g = geoms[k0 + k]
            mujoco.mjv_initGeom(g, line, zero, zero, eye, TRAIL_RGBA)
            mujoco.mjv_connector(g, line, width, pts[k], pts[k + 1])
        scn.ngeom = k0 + len(idx) - 1

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Free the GL context; safe to call twice."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown)
            pass


class VideoWriter:
    """MP4 (H.264, yuv420p) written frame by frame to a temporary file in the target folder,
    renamed to ``path`` by :meth:`close`; :meth:`abort` (or an exception in a ``with`` block)
    removes it. ``crf``: x264 constant rate factor (0 lossless .. 51, 23 default)."""

    def __init__(self, path: str | os.PathLike, *, width: int, height: int, fps: float = 30,
                 crf: int = 23, preset: str = "veryfast"):
        import av

        _check_even(width, height)
        if width < 2 or height < 2:
            raise ValueError(f"frame size {width}x{height}: too small")
        if not fps > 0:
            raise ValueError(f"fps={fps}: must be > 0")
        self.path, self.width, self.height = Path(path), int(width), int(height)
        self.frames = 0
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".tmp")
        os.close(fd)
        self._tmp = Path(tmp)
        try:
            self._container = av.open(str(self._tmp), mode="w", format="mp4",
                                      options={"movflags": "+faststart"})
            rate = Fraction(fps).limit_denominator(1001)
            self._stream = self._container.add_stream("libx264", rate=rate)
            self._stream.width, self._stream.height = self.width, self.height
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": str(int(crf)), "preset": preset}
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self._av = av

    def write(self, frame: np.ndarray) -> None:
        """Append one RGB frame (height, width, 3) uint8."""
        frame = np.asarray(frame)
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(f"frame of shape {frame.shape} {frame.dtype}: expected "
                             f"({self.height}, {self.width}, 3) uint8")
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        vf.pts = self.frames
        self._container.mux(self._stream.encode(vf))
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder and move the file into place; returns the path."""
        if self._container is None:
            return self.path
        try:
            if self.frames == 0:
                raise ValueError(f"{self.path}: no frames written")
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._container = None
            os.replace(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the file being written."""
        if self._container is not None:
            try:
                self._container.close()
            except Exception:  # noqa: BLE001  (half-written file: it is removed anyway)
                pass
            self._container = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], *, fps: float = 30,
                width: int | None = None, height: int | None = None, crf: int = 23) -> int:
    """Encode RGB frames (height, width, 3) uint8 into an MP4 at ``path``; the size is the first
    frame's unless given. Returns the number of frames written."""
    it = iter(frames)
    try:
        first = np.asarray(next(it))
    except StopIteration:
        raise ValueError(f"{path}: no frames to write") from None
    h = height if height is not None else first.shape[0]
    w = width if width is not None else first.shape[1]
    with VideoWriter(path, width=w, height=h, fps=fps, crf=crf) as vw:
        vw.write(first)
        for frame in it:
            vw.write(frame)
    return vw.frames


def render_trajectory(model: mujoco.MjModel, qpos_seq: np.ndarray, path: str | os.PathLike, *,
                      fps: float = 30, size: tuple[int, int] = (640, 480), camera: str = "top",
                      every: int = 1, progress: bool = True, shadows: bool = False,
                      trail: bool = True) -> int:
    """Render control steps 0, every, 2*every, ... of ``qpos_seq`` (T, nq) into an MP4 at
    ``path``, ``size`` = (width, height) pixels, ``fps`` frames per second of video. The trail is
    the robot's path over every control step up to the frame's. Returns the number of frames."""
    qpos_seq = np.asarray(qpos_seq, dtype=float)
    if qpos_seq.ndim != 2 or qpos_seq.shape[1] != model.nq or len(qpos_seq) == 0:
        raise ValueError(f"qpos_seq of shape {qpos_seq.shape}: expected (T >= 1, nq={model.nq})")
    if int(every) != every or every < 1:
        raise ValueError(f"every={every}: must be a positive integer")
    width, height = size
    _check_even(width, height)
    from tqdm import tqdm

    steps = range(0, len(qpos_seq), int(every))
    with FrameRenderer(model, width, height, camera=camera, shadows=shadows, trail=trail) as fr, \
            VideoWriter(path, width=width, height=height, fps=fps) as vw, \
            tqdm(total=len(steps), unit="frame", disable=not progress, desc=Path(path).name) as bar:
        last = -1
        for t in steps:
            if trail:
                for s in range(last + 1, t):
                    fr.trace(qpos_seq[s])
            vw.write(fr.render(qpos_seq[t]))
            last = t
            bar.update(1)
    return vw.frames
