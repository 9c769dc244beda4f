"""Videos of trials: frames rendered off-screen with MuJoCo, annotated, encoded to MP4 (H.264).

Public API (positions in metres, angles in degrees as in ``mujoco.MjvCamera``, sizes in pixels)::

    RenderError(RuntimeError)     no working OpenGL back end (see MUJOCO_GL below)
    frame_rate(control_dt=0.032, every=1) -> Fraction     125/4 for 32 ms
    FrameRenderer(model, width=640, height=480, *, camera="top", shadows=False, trail=True,
                  samples=0, robot_body="robot/khepera", follow_distance_m=0.5,
                  follow_elevation_deg=-60.0, follow_tau_frames=8.0, trail_width_px=None,
                  trail_spacing_px=1.0, max_trail_points=1000, annotations=None, overlay=True,
                  rays=True, panel=False, steps=None, min_robot_px=12.0, trajectory=None,
                  fast=True)
        .render(qpos, step=None) -> (frame_height, width, 3) uint8   one frame at ``qpos``
        .trace(qpos) -> None          add the robot's position at ``qpos`` to the trail only
        .reset() -> None              forget the trail, the step count, the follow heading
        .close() -> None              free the GL context (also on leaving a ``with`` block)
        .frame_height                 height + the neuron panel's height (panel=True)
        .view, .metres_per_pixel, .robot_px, .trail_width_px
    VideoWriter(path, *, width, height, fps=30, crf=23, preset="veryfast", background=False)
        .write(frame) -> None; .close() -> Path; .abort() -> None; context manager
    write_video(path, frames, *, fps=30, width=None, height=None, crf=23) -> int frames
    render_trajectory(model, qpos_seq, path, *, fps=None, size=(640, 480), camera="top",
                      every=1, progress=True, shadows=False, trail=True, annotations=None,
                      overlay=True, rays=True, panel=False, crf=23) -> int frames

Frames and time: frame ``k`` of a trajectory is its ``qpos_seq[k]``, the state after ``k``
control steps. ``render_trajectory`` with ``fps=None`` writes one frame per ``every`` control
steps at exactly ``1 / (every * control_dt)`` frames per second, a rational time base (125/4
for the 32 ms step), so that frame ``k``'s presentation time is ``k * every * control_dt``
seconds: the video plays in simulated time. ``control_dt`` is the annotations'
(:class:`replay.annotate.Annotations`), 0.032 s without them. A given ``fps`` is used as it is.

Cameras: ``"top"`` looks straight down on the maze from a height at which the static geometry
(walls, goal markers: every non-plane geom outside the robot's subtree), wall tops included,
fills the frame's width or height with a small margin, whatever the maze's scale or depth
(:func:`replay.scene.fit_top_view`). The floor is enlarged in the renderer's private copy of
the model so that it fills the whole frame (no black bars), its checker tiles keeping their
size.
``"follow"`` is a free camera looking at the robot (the root body ``robot_body``) from
``follow_distance_m`` away, ``follow_elevation_deg`` below the horizon, from behind the robot:
its azimuth eases towards the robot's yaw with a time constant of ``follow_tau_frames`` rendered
frames (0: locked to the yaw); the first frame after construction or :meth:`~FrameRenderer.reset`
looks exactly along the yaw.

What a frame shows besides the scene:

* the **trail**: the robot's path since construction or ``reset`` in blue, ``trail_width_px``
  wide (None: 15% of the robot's width in pixels, 2 to 6 px, so it scales with the maze), on
  the floor and the goal markers, under the robot, its rays, the overlay and the walls. On the
  top camera it is painted into the image (:class:`replay.raster.RasterTrail`: the camera does
  not move, so a point of the floor is always the same pixel); on the follow camera it is line
  segments in the scene (:class:`replay.scene.Trail`: a point is kept ``trail_spacing_px``
  from the last one, segments stay in the scene's geom buffer from frame to frame; past
  ``max_trail_points`` points every 2**k-th is drawn, k fixed until the count doubles, so the
  trail does not flicker);
* the **IR rays** (``rays``): from each rangefinder's site along its beam to what it hits, or to
  the sensor's range (the annotations' ``ir_range_m``) from the body's rim when it hits nothing
  nearer, coloured by the reading from
  teal (0, nothing in range) to magenta (1, touching): the logged reading of that step when the
  annotations carry ``ir``, else the noise-free one from the distance;
* the **robot marker**: on the top camera, a disc of the robot's colour ``min_robot_px`` wide
  where the robot itself would be narrower, and on every camera a dark arrow from the robot's
  centre along its heading;
* the **overlay** (``overlay``): step (of the total), simulated time, the trial's label (epoch
  or task set), the turns so far, then the goal and wall contacts once there are any, in
  MuJoCo's font on its translucent box, in the corner of the view (or the middle of its top or
  bottom edge) that covers the least of the maze and of the path (``trajectory``, (T, nq));
* the **neuron panel** (``panel``): a strip :func:`replay.panel.panel_height` tall under the
  maze view (the frame is ``height`` + that tall) with one MuJoCo figure per neuron group of the
  annotations (control and task neurons, as the paper's Fig. 4, or control and motor neurons
  for a T-maze controller) against time over the whole trial (``steps``), traced up to the
  frame's step, the junctions passed as grey vertical lines. MuJoCo draws the figures' axes
  once; the traces are painted in numpy (:class:`replay.raster.PanelPainter`).

Speed (the top camera without shadows, ``fast``): the empty scene (the robot moved out of sight)
is drawn once; a frame copies it and draws the scene again only in a tile around the robot, its
rays and marks, through an off-axis frustum (the same pixels as in the whole view); the trail is
painted, then the overlay's box goes back to GL for MuJoCo to draw the text on. ``fast=False``
draws the whole scene every frame (the same pixels, but for a few on the edges of one-pixel
lines, rasterised through the other frustum; the tests compare them). The model's floor is drawn
as one quad and its texture sampled without mipmaps (through PyOpenGL, when it is there): the
scenes' 1 cm render grid and trilinear filtering cost most of a frame under llvmpipe.
``render_trajectory`` encodes on a background thread while the next frame renders.

Rendering needs an off-screen OpenGL back end: set ``MUJOCO_GL=egl`` (or ``osmesa``) before
``mujoco`` is imported, with the Debian packages ``libegl1 libgl1-mesa-dri libosmesa6``. This
module sets nothing; without a back end :class:`FrameRenderer` raises :class:`RenderError`.
The renderer works on a copy of the model, with an off-screen buffer of the frame's size (any
size up to ``MAX_SIZE`` a side; the caller's model is left as it is). Shadows are off by
default (SPEC §9: they are the main cost). ``samples``: multisamples of the off-screen buffer
(None: the model's ``offsamples``; 0, the default, is two to three times as fast, edges
slightly jagged, hardly visible once encoded).

Files are written atomically: to a temporary file in the same folder, renamed at the end; on an
exception the temporary file is removed. H.264 in yuv420p needs even widths and heights.
"""
from __future__ import annotations

import math
import os
import queue
import tempfile
import threading
import warnings
from fractions import Fraction
from pathlib import Path
from typing import Iterable

import mujoco
import numpy as np

from khepera_mj.files import publish
from replay.annotate import CONTROL_DT_S, Annotations
from replay.panel import NeuronPanel, panel_height
from replay.raster import PanelPainter, RasterTrail
from replay.scene import (TRAIL_RGBA, TRAIL_Z_M, RobotMarks, Trail, fit_top_view, geom_boxes,
                          render_model, robot_body_id, static_geoms, subtree)

__all__ = ["RenderError", "FrameRenderer", "VideoWriter", "write_video", "render_trajectory",
           "frame_rate"]

CAMERAS = ("top", "follow")
MAX_SIZE = 8192
_GL_PACKAGES = "libegl1 libgl1-mesa-dri libosmesa6"


class RenderError(RuntimeError):
    """No off-screen OpenGL context could be made (MUJOCO_GL unset or its back end failing)."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _check_size(width: int, height: int) -> None:
    if int(width) != width or int(height) != height or width < 1 or height < 1:
        raise ValueError(f"frame size {width}x{height}: width and height must be positive "
                         f"integers (pixels)")
    if width > MAX_SIZE or height > MAX_SIZE:
        raise ValueError(f"frame size {width}x{height}: at most {MAX_SIZE} pixels a side")


def _check_even(width: int, height: int) -> None:
    if width % 2 or height % 2:
        raise ValueError(f"frame size {width}x{height}: H.264 in yuv420p needs an even width "
                         f"and height; use e.g. {width + width % 2}x{height + height % 2}")


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def frame_rate(control_dt: float = CONTROL_DT_S, every: int = 1) -> Fraction:
    """Frames per second, exactly, of one frame per ``every`` control steps of ``control_dt``
    seconds (125/4 for 32 ms): the decimal ``control_dt`` as written, not its binary float."""
    return 1 / (Fraction(repr(float(control_dt))).limit_denominator(10**9) * int(every))


# ---------------------------------------------------------------------- the renderer
def _font_scale(height: int) -> int:
    """MuJoCo's font scale (percent) for a maze view ``height`` pixels tall."""
    return 100 if height <= 600 else 150 if height <= 1000 else 200


class FrameRenderer:
    """Off-screen, annotated frames of a maze scene from a robot's ``qpos``; see the module
    docstring."""

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480, *,
                 camera: str = "top", shadows: bool = False, trail: bool = True,
                 samples: int | None = 0, robot_body: str = "robot/khepera",
                 follow_distance_m: float = 0.5, follow_elevation_deg: float = -60.0,
                 follow_tau_frames: float = 8.0, trail_width_px: float | None = None,
                 trail_spacing_px: float = 1.0, max_trail_points: int = 1000,
                 annotations: Annotations | None = None, overlay: bool = True,
                 rays: bool = True, panel: bool = False, steps: int | None = None,
                 min_robot_px: float = 12.0, trajectory=None, fast: bool = True):
        self._con = self._gl = None
        if camera not in CAMERAS:
            raise ValueError(f"camera={camera!r}: choose one of {', '.join(CAMERAS)}")
        _check_size(width, height)
        if max_trail_points < 2:
            raise ValueError(f"max_trail_points={max_trail_points}: need at least 2")
        self.width, self.height = int(width), int(height)
        self.camera, self.shadows, self.trail = camera, bool(shadows), bool(trail)
        self.overlay, self.annotations = bool(overlay), annotations or Annotations()
        self.steps = steps
        self._body = robot_body_id(model, robot_body)
        self.panel = NeuronPanel(self.annotations, steps) if panel else None
        self.panel_height = panel_height(self.height) if panel else 0
        self.frame_height = self.height + self.panel_height
        _check_size(self.width, self.frame_height)

        self.view = fit_top_view(model, self.width / self.height, robot_body=robot_body)
        t = math.tan(math.radians(self.view.fovy_deg) / 2) * self.view.distance
        cx, cy, _ = self.view.lookat
        reach = 1.0 if camera == "follow" else 0.05  # the follow camera sees the horizon
        x0, y0, x1, y1 = self.view.bounds
        cover = (min(cx - t * self.width / self.height, x0) - reach, min(cy - t, y0) - reach,
                 max(cx + t * self.width / self.height, x1) + reach, max(cy + t, y1) + reach)
        self.model = render_model(model, self.width, self.frame_height, samples, cover)
        self._cam = mujoco.MjvCamera()
        if camera == "top":
            self.view.apply(self._cam)
            mpp = self.view.metres_per_pixel(self.height)
        else:
            self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            self._cam.distance = float(follow_distance_m)
            self._cam.elevation = float(follow_elevation_deg)
            mpp = 2 * follow_distance_m * math.tan(math.radians(self.view.fovy_deg) / 2) \
                / self.height
        self.metres_per_pixel = mpp
        marks = RobotMarks(self.model, robot_body, rays=rays,
                           ir_range_m=self.annotations.ir_range_m)
        robot_px = 2 * marks.radius_m / mpp
        if camera == "top" and robot_px < min_robot_px:
            marks.disc_radius_m = min_robot_px / 2 * mpp
        marks.ray_width_px = float(np.clip(0.045 * robot_px, 1.0, 3.0))
        self.marks, self.robot_px = marks, robot_px
        if trail_width_px is None:
            trail_width_px = float(np.clip(round(0.15 * robot_px), 2.0, 6.0))
        self.trail_width_px = float(trail_width_px)
        self._trail = Trail(self.trail_width_px, trail_spacing_px * mpp, max_trail_points)
        self._raster: RasterTrail | None = None  # made with the GL context (needs a render)
        self.max_trail_points = int(max_trail_points)
        self.follow_tau_frames = float(follow_tau_frames)

        self._data = mujoco.MjData(self.model)
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False  # ours are drawn
        self._scn = mujoco.MjvScene(self.model, maxgeom=max(10000, self.model.ngeom
                                                              + max_trail_points + 64))
        self._corner = self._overlay_corner(trajectory) if camera == "top" else \
            mujoco.mjtGridPos.mjGRID_TOPLEFT
        self._view_rect = mujoco.MjrRect(0, self.panel_height, self.width, self.height)
        self._full_rect = mujoco.MjrRect(0, 0, self.width, self.frame_height)
        self._panel_rects = (self.panel.rects(0, 0, self.width, self.panel_height)
                             if self.panel else [])
        self._buf = np.empty((self.frame_height, self.width, 3), dtype=np.uint8)
        self._painter: PanelPainter | None = None
        self._background: np.ndarray | None = None
        # the top camera without shadows: the empty scene is drawn once; a frame draws only a
        # tile around the robot into a copy of it (fast), or everything (fast=False)
        self._static = camera == "top" and not self.shadows
        self.fast = bool(fast) and self._static
        self._make_context()
        if self._static:
            self._background, paintable = self._render_empty()
            if self.trail:
                self._raster = RasterTrail(self.view, self.width, self.height,
                                           self.panel_height, self.trail_width_px,
                                           self._background, paintable,
                                           np.round(TRAIL_RGBA[:3] * 255))
        if self.panel is not None:
            self._gl.make_current()
            self._painter = PanelPainter(self.panel, self._panel_rects, self._con, self._buf,
                                         self.width, self.panel_height)
        self.reset()

    def _make_context(self) -> None:
        try:
            with warnings.catch_warnings():  # GLFW warns on stderr when there is no display
                warnings.simplefilter("ignore")
                gl_cls = getattr(mujoco, "GLContext", None)
                if gl_cls is None:
                    raise RuntimeError("mujoco has no GLContext for this MUJOCO_GL")
                self._gl = gl_cls(self.width, self.frame_height)
                self._gl.make_current()
                self._con = mujoco.MjrContext(self.model, _font_scale(self.height))
                mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
                if self.camera == "top":
                    self._plain_texture_filter()
        except Exception as exc:  # noqa: BLE001  (FatalError, ImportError, RuntimeError, ...)
            self.close()
            gl = os.environ.get("MUJOCO_GL")
            raise RenderError(
                f"no off-screen OpenGL context (MUJOCO_GL={gl if gl else 'unset'}): set "
                f"MUJOCO_GL=egl or MUJOCO_GL=osmesa before importing mujoco, and install the "
                f"Debian packages {_GL_PACKAGES} ({_one_line(exc)})") from None

    def _plain_texture_filter(self) -> None:
        """Sample 2D textures (the floor's checker) without mipmaps: looking straight down at
        a checker, trilinear filtering changes nothing visible and costs a third of a frame
        under llvmpipe. Through PyOpenGL (which MuJoCo's EGL and OSMesa back ends use); left
        as it is if that fails."""
        try:
            from OpenGL import GL
            for i in range(self.model.ntex):
                if self.model.tex_type[i] != mujoco.mjtTexture.mjTEXTURE_2D:
                    continue
                GL.glBindTexture(GL.GL_TEXTURE_2D, int(self._con.texture[i]))
                GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
        except Exception:  # noqa: BLE001  (no PyOpenGL, another platform: keep MuJoCo's)
            pass

    def _render_empty(self) -> tuple[np.ndarray, np.ndarray]:
        """The empty scene (the robot moved out of sight) in colour (GL rows, bottom up), and
        where it shows the floor or a flat geom (the pixels the trail may be painted on)."""
        m, d, scn, con = self.model, mujoco.MjData(self.model), self._scn, self._con
        mujoco.mj_forward(m, d)
        inside = subtree(m, self._body)
        robot_geoms = [g for g in range(m.ngeom) if inside[m.geom_bodyid[g]]]
        d.geom_xpos[robot_geoms] += np.array([1e3, 1e3, 0.0])
        mujoco.mjv_updateScene(m, d, self._option, None, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL, scn)
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._gl.make_current()
        background = np.empty_like(self._buf)
        mujoco.mjr_render(self._view_rect, scn, con)
        mujoco.mjr_readPixels(background, None, self._full_rect, con)
        flat_geoms = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE
                      or (not inside[m.geom_bodyid[g]]
                          and geom_boxes(m, d, np.array([g]))[..., 2].max() < TRAIL_Z_M)]
        segids = {scn.geoms[i].segid for i in range(scn.ngeom)
                  if scn.geoms[i].objtype == mujoco.mjtObj.mjOBJ_GEOM
                  and scn.geoms[i].objid in flat_geoms}
        seg = np.empty_like(self._buf)
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(self._view_rect, scn, con)
            mujoco.mjr_readPixels(seg, None, self._full_rect, con)
        finally:
            scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
            scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        seg = seg.astype(np.int64)
        ids = seg[..., 0] + 256 * seg[..., 1] + 65536 * seg[..., 2] - 1
        paintable = np.isin(ids, sorted(segids))
        paintable[:self.panel_height] = False  # GL rows: the panel is at the bottom
        return background, paintable

    def _band(self, names: str, values: str) -> mujoco.MjrRect:
        """A GL rectangle of the maze view that holds the overlay's box for this text (MuJoCo
        sizes the box to the text: at most 9 px a character and 23 px a line at font scale
        100, with margins)."""
        grid = mujoco.mjtGridPos
        scale = _font_scale(self.height) / 100
        chars = max(len(a) for a in names.split("\n")) + max(len(b) for b in values.split("\n"))
        lines = max(names.count("\n"), values.count("\n")) + 1
        bw = min(self.width, int(math.ceil((chars * 9 + 24) * scale)))
        bh = min(self.height, int(math.ceil((lines * 23 + 16) * scale)))
        c = self._corner
        if c in (grid.mjGRID_TOPLEFT, grid.mjGRID_BOTTOMLEFT):
            left = 0
        elif c in (grid.mjGRID_TOPRIGHT, grid.mjGRID_BOTTOMRIGHT):
            left = self.width - bw
        else:
            left = max((self.width - bw) // 2, 0)
        top = c in (grid.mjGRID_TOPLEFT, grid.mjGRID_TOPRIGHT, grid.mjGRID_TOP)
        bottom = self.panel_height + (self.height - bh if top else 0)
        return mujoco.MjrRect(left, bottom, bw, bh)

    def _tile(self) -> tuple[int, int, int, int] | None:
        """Pixels (x0, x1, y0, y1; rows from the top of the maze view) that the robot, its
        rays and marks can touch in this frame; None if none is in view."""
        pos = self._data.xpos[self._body]
        marks = self.marks
        reach = max(marks.radius_m, marks.disc_radius_m) + 0.005
        if marks.rays:
            reach += marks.ir_range_m + 0.005
        top = pos[2] + marks.top_m + 0.01
        corners = np.array([[pos[0] + sx * reach, pos[1] + sy * reach, z]
                            for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, top)])
        uv = self.view.project(corners, self.width, self.height)
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.width), min(y1, self.height)
        if x1 <= x0 or y1 <= y0:
            return None
        return int(x0), int(x1), int(y0), int(y1)

    def _render_tile(self, scn: mujoco.MjvScene) -> None:
        """Draw the tile of the maze view around the robot (an off-axis frustum: the same
        pixels as in the whole view) over a copy of the empty scene."""
        view = self._buf[self.panel_height:]
        np.copyto(view, self._background[self.panel_height:])
        tile = self._tile()
        if tile is None:
            return
        x0, x1, y0, y1 = tile
        w, h = self.width, self.height
        cam = scn.camera[0]
        near_top, near_bottom = cam.frustum_top, cam.frustum_bottom
        half_h = (near_top - near_bottom) / 2
        half_w = half_h * w / h
        u0, u1 = -half_w + 2 * half_w * x0 / w, -half_w + 2 * half_w * x1 / w
        b = near_bottom + (near_top - near_bottom) * (h - y1) / h
        t = near_bottom + (near_top - near_bottom) * (h - y0) / h
        for i in range(2):
            c = scn.camera[i]
            c.frustum_center, c.frustum_width = (u0 + u1) / 2, (u1 - u0) / 2
            c.frustum_bottom, c.frustum_top = b, t
        rect = mujoco.MjrRect(0, 0, x1 - x0, y1 - y0)
        pixels = np.empty((y1 - y0, x1 - x0, 3), np.uint8)
        mujoco.mjr_render(rect, scn, self._con)
        mujoco.mjr_readPixels(pixels, None, rect, self._con)
        view[h - y1:h - y0, x0:x1] = pixels

    def _draw_overlay(self, names: str, values: str) -> None:
        """The overlay's box and text over what the buffer holds now (the trail included):
        its band goes to GL, MuJoCo draws the overlay on it, the band comes back."""
        band, con = self._band(names, values), self._con
        region = self._buf[band.bottom:band.bottom + band.height,
                           band.left:band.left + band.width]
        pixels = np.ascontiguousarray(region)
        # MuJoCo's 2D state (no depth test) for drawPixels, after a tile's render
        mujoco.mjr_rectangle(mujoco.MjrRect(band.left, band.bottom, 1, 1), 0.0, 0.0, 0.0, 0.0)
        mujoco.mjr_drawPixels(pixels.reshape(-1), None, band, con)
        mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, self._corner, self._view_rect,
                           names, values, con)
        mujoco.mjr_readPixels(pixels, None, band, con)
        region[:] = pixels

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the trail, the step count and the follow camera's heading."""
        self._trail.reset()
        if self._painter is not None:
            self._painter.reset(self._buf)
        if self._raster is not None:
            self._raster.reset()
        self._azimuth: float | None = None
        self._step = 0

    @property
    def trail_points(self) -> int:
        return self._raster.points if self._raster is not None else len(self._trail.points)

    def _add_point(self) -> None:
        x, y = self._data.xpos[self._body, :2]
        if self._raster is not None:
            self._raster.add(x, y)
        else:
            self._trail.add(x, y)

    def _check_qpos(self, qpos) -> np.ndarray:
        q = np.asarray(qpos, dtype=float).reshape(-1)
        if q.shape[0] != self.model.nq:
            raise ValueError(f"qpos has {q.shape[0]} values, the model's nq is {self.model.nq}")
        return q

    def trace(self, qpos) -> None:
        """Add the robot's position at ``qpos`` to the trail without rendering (and count the
        step)."""
        self._data.qpos[:] = self._check_qpos(qpos)
        mujoco.mj_kinematics(self.model, self._data)
        if self.trail:
            self._add_point()
        self._step += 1

    # ------------------------------------------------------------------ drawing
    def render(self, qpos, step: int | None = None) -> np.ndarray:
        """The frame (frame_height, width, 3) uint8 of the robot at ``qpos`` (nq,), a new
        array; adds the robot's position to the trail first. ``step``: the control step the
        overlay, rays and panel show (default: the number of render/trace calls since
        construction or :meth:`reset`)."""
        if self._con is None:
            raise RuntimeError("render() after close()")
        m, d = self.model, self._data
        d.qpos[:] = self._check_qpos(qpos)
        mujoco.mj_forward(m, d)  # poses, sensors (the rays), camera and light frames
        k = self._step if step is None else int(step)
        self._step = k + 1
        if self.trail:
            self._add_point()
        if self.camera == "follow":
            self._aim_follow()
        scn = self._scn
        mujoco.mjv_updateScene(m, d, self._option, None, self._cam,
                               mujoco.mjtCatBit.mjCAT_ALL, scn)
        scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        if self.shadows:
            for i in range(scn.nlight):
                if not scn.lights[i].headlight:
                    scn.lights[i].castshadow = True
        if self.trail and self._raster is None:
            self._trail.draw(scn, reserve=RobotMarks.GEOMS)
        self.marks.draw(scn, d, self.annotations.ir_at(k))
        self._gl.make_current()
        con = self._con
        text = self._overlay_text(k) if self.overlay else None
        if self.fast:
            self._render_tile(scn)
        elif self._static:
            mujoco.mjr_render(self._view_rect, scn, con)
            mujoco.mjr_readPixels(self._buf[self.panel_height:], None, self._view_rect, con)
        else:
            mujoco.mjr_render(self._view_rect, scn, con)
            if text is not None:
                mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, self._corner,
                                   self._view_rect, *text, con)
            mujoco.mjr_readPixels(self._buf[self.panel_height:], None, self._view_rect, con)
        if self._raster is not None:
            self._raster.paint(self._buf)
        if self._static and text is not None:  # over the trail: its box is translucent
            self._draw_overlay(*text)
        if self._painter is not None:  # the panel's rows (GL: the bottom ones), in numpy
            self.panel.update(k)
            self._painter.paint(self._buf, k)
        return self._buf[::-1].copy()  # GL rows run bottom-up

    def _overlay_text(self, k: int) -> tuple[str, str]:
        names, values = self.annotations.overlay(k, self.steps)
        if self._corner in (mujoco.mjtGridPos.mjGRID_TOP, mujoco.mjtGridPos.mjGRID_BOTTOM):
            # MuJoCo overlaps two centred columns: one column of "name  value" lines
            names = "\n".join(f"{a}  {b}" for a, b in zip(names.split("\n"),
                                                          values.split("\n")))
            values = ""
        return names, values

    def _overlay_corner(self, trajectory) -> int:
        """The corner of the maze view whose overlay box covers the least of the walls, goal
        markers and (if given, (T, nq)) the robot's path; the top left among equals."""
        w, h = self.width, self.height
        scale = _font_scale(h) / 100
        bw, bh = 140 * scale, 145 * scale  # the box of six lines of text, about
        boxes = []
        geoms = static_geoms(self.model, self._body)
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        if len(geoms):
            for c in geom_boxes(self.model, data, geoms):
                uv = self.view.project(c, w, h)
                boxes.append((*uv.min(axis=0), *uv.max(axis=0)))
        if trajectory is not None:
            for q in np.asarray(trajectory, dtype=float)[::10]:
                data.qpos[:] = q
                mujoco.mj_kinematics(self.model, data)
                (u, v), = self.view.project(data.xpos[self._body], w, h)
                r = self.robot_px / 2
                boxes.append((u - r, v - r, u + r, v + r))
        grid = mujoco.mjtGridPos
        corners = [(grid.mjGRID_TOPLEFT, 0, 0), (grid.mjGRID_TOPRIGHT, w - bw, 0),
                   (grid.mjGRID_BOTTOMLEFT, 0, h - bh), (grid.mjGRID_BOTTOMRIGHT, w - bw, h - bh),
                   (grid.mjGRID_TOP, (w - bw) / 2, 0), (grid.mjGRID_BOTTOM, (w - bw) / 2, h - bh)]
        best, best_cover = corners[0][0], None
        for pos, x0, y0 in corners:
            cover = sum(max(0.0, min(x1, x0 + bw) - max(a0, x0))
                        * max(0.0, min(y1, y0 + bh) - max(b0, y0))
                        for a0, b0, x1, y1 in boxes)
            if best_cover is None or cover < best_cover - 1e-6 * bw * bh:
                best, best_cover = pos, cover
        return best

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

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Free the GL context; safe to call twice."""
        if self._con is not None:
            try:
                if self._gl is not None:
                    self._gl.make_current()
                self._con.free()
            finally:
                self._con = None
        if self._gl is not None:
            try:
                self._gl.free()
            finally:
                self._gl = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001  (interpreter shutdown)
            pass


# ---------------------------------------------------------------------- encoding
class VideoWriter:
    """MP4 (H.264, yuv420p) written frame by frame to a temporary file in the target folder,
    renamed to ``path`` by :meth:`close`; :meth:`abort` (or an exception in a ``with`` block)
    removes it. ``fps``: frames per second, a float or an exact :class:`~fractions.Fraction`
    (frame ``k`` is presented at ``k / fps`` seconds exactly). ``crf``: x264 constant rate
    factor (0 lossless .. 51, 23 default). ``background``: encode on a thread of its own;
    :meth:`write` then keeps the array it is given until it is encoded (do not change it)."""

    def __init__(self, path: str | os.PathLike, *, width: int, height: int,
                 fps: float | Fraction = 30, crf: int = 23, preset: str = "veryfast",
                 background: bool = False):
        import av

        _check_even(width, height)
        if width < 2 or height < 2:
            raise ValueError(f"frame size {width}x{height}: too small")
        if not fps > 0:
            raise ValueError(f"fps={fps}: must be > 0")
        self.path, self.width, self.height = Path(path), int(width), int(height)
        self.frames = 0
        self.rate = fps if isinstance(fps, Fraction) else \
            Fraction(float(fps)).limit_denominator(1001)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.",
                                   suffix=".tmp")
        os.close(fd)
        self._tmp = Path(tmp)
        try:
            self._container = av.open(str(self._tmp), mode="w", format="mp4",
                                      options={"movflags": "+faststart"})
            self._stream = self._container.add_stream("libx264", rate=self.rate)
            self._stream.width, self._stream.height = self.width, self.height
            self._stream.pix_fmt = "yuv420p"
            self._stream.codec_context.time_base = 1 / self.rate
            self._stream.options = {"crf": str(int(crf)), "preset": preset}
        except BaseException:
            self._tmp.unlink(missing_ok=True)
            raise
        self._av = av
        self._encoded = 0
        self._queue: queue.Queue | None = None
        self._error: BaseException | None = None
        if background:
            self._queue = queue.Queue(maxsize=6)
            self._thread = threading.Thread(target=self._work, name="VideoWriter", daemon=True)
            self._thread.start()

    def _encode(self, frame: np.ndarray) -> None:
        vf = self._av.VideoFrame.from_ndarray(frame, format="rgb24")
        vf.pts = self._encoded
        vf.time_base = 1 / self.rate
        self._container.mux(self._stream.encode(vf))
        self._encoded += 1

    def _work(self) -> None:
        while True:
            frame = self._queue.get()
            if frame is None:
                return
            if self._error is None:
                try:
                    self._encode(frame)
                except BaseException as e:  # noqa: BLE001  (re-raised by write/close)
                    self._error = e

    def write(self, frame: np.ndarray) -> None:
        """Append one RGB frame (height, width, 3) uint8."""
        frame = np.asarray(frame)
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(f"frame of shape {frame.shape} {frame.dtype}: expected "
                             f"({self.height}, {self.width}, 3) uint8")
        frame = np.ascontiguousarray(frame)
        if self._queue is None:
            self._encode(frame)
        else:
            if self._error is not None:
                raise self._error
            self._queue.put(frame)
        self.frames += 1

    def _stop(self) -> None:
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._queue = None

    def close(self) -> Path:
        """Flush the encoder and move the file into place; returns the path."""
        if self._container is None:
            return self.path
        try:
            self._stop()
            if self._error is not None:
                raise self._error
            if self.frames == 0:
                raise ValueError(f"{self.path}: no frames written")
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._container = None
            publish(self._tmp, self.path)  # the umask's permissions, folder synced
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Drop the file being written."""
        if self._queue is not None:
            self._error = self._error or RuntimeError("aborted")
            while True:  # make room for the stop mark
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    break
            self._stop()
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


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], *,
                fps: float | Fraction = 30, width: int | None = None, height: int | None = None,
                crf: int = 23) -> int:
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
                      fps: float | Fraction | None = None, size: tuple[int, int] = (640, 480),
                      camera: str = "top", every: int = 1, progress: bool = True,
                      shadows: bool = False, trail: bool = True,
                      annotations: Annotations | None = None, overlay: bool = True,
                      rays: bool = True, panel: bool = False, crf: int = 23) -> int:
    """Render control steps 0, every, 2*every, ... of ``qpos_seq`` (T + 1, nq: the state
    before the first step and after each) into an MP4 at ``path``. ``size`` = (width, height)
    of the maze view (``panel`` adds a strip under it). ``fps`` None: one frame per ``every``
    control steps in simulated time (:func:`frame_rate`), else that many frames per second.
    The trail is the robot's path over every control step up to the frame's. Returns the
    number of frames."""
    qpos_seq = np.asarray(qpos_seq, dtype=float)
    if qpos_seq.ndim != 2 or qpos_seq.shape[1] != model.nq or len(qpos_seq) == 0:
        raise ValueError(f"qpos_seq of shape {qpos_seq.shape}: expected (T >= 1, nq={model.nq})")
    if int(every) != every or every < 1:
        raise ValueError(f"every={every}: must be a positive integer")
    width, height = size
    _check_even(width, height)
    ann = annotations or Annotations()
    rate = frame_rate(ann.control_dt, int(every)) if fps is None else fps
    from tqdm import tqdm

    steps = range(0, len(qpos_seq), int(every))
    with FrameRenderer(model, width, height, camera=camera, shadows=shadows, trail=trail,
                       annotations=ann, overlay=overlay, rays=rays, panel=panel,
                       steps=len(qpos_seq) - 1, trajectory=qpos_seq) as fr, \
            VideoWriter(path, width=width, height=fr.frame_height, fps=rate, crf=crf,
                        background=True) as vw, \
            tqdm(total=len(steps), unit="frame", disable=not progress, desc=Path(path).name) as bar:
        last = -1
        for t in steps:
            if trail:
                for s in range(last + 1, t):
                    fr.trace(qpos_seq[s])
            vw.write(fr.render(qpos_seq[t], step=t))
            last = t
            bar.update(1)
    return vw.frames
