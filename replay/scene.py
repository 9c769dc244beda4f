"""What a trial's picture is drawn from, shared by the video renderer (:mod:`replay.video`) and
the interactive viewer (:mod:`replay.viewer`): the model's static geometry and the top camera
fitted to it, the renderer's copy of the model, and the marks appended to a MuJoCo scene (the
robot's trail as line segments, its IR rays, heading arrow and disc).

    TopView                 the top camera fitted to a maze:
                            .apply(), .project(), .metres_per_pixel()
    fit_top_view(model, aspect, *, robot_body="robot/khepera", margin=0.03, qpos=None,
                 bottom_fraction=0.0, top_fraction=0.0) -> TopView
    render_model(model, width, height, samples, cover) -> MjModel   a copy for drawing
    Trail(width_px, spacing_m, max_points)   .add(x, y), .draw(scn, reserve), .reset()
    RobotMarks(model, robot_body, *, rays, ray_width_px, disc_radius_m, ir_range_m)
        .draw(scn, data, readings=None)

Positions in metres, sizes in pixels. :mod:`replay.video`'s docstring says what each mark
looks like.
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from replay.annotate import IR_RANGE_M_DEFAULT

__all__ = ["TopView", "fit_top_view", "render_model", "Trail", "RobotMarks", "robot_body_id",
           "subtree", "geom_boxes", "static_geoms"]

TRAIL_RGBA = np.array([0.1, 0.3, 1.0, 1.0], dtype=np.float32)  # saturated blue: floor is grey
TRAIL_Z_M = 0.003  # above the floor and the goal markers (1 mm), below the robot's shell
ROBOT_RGBA = np.array([0.2, 0.55, 0.25, 1.0], dtype=np.float32)  # the shell's green
HEADING_RGBA = np.array([0.08, 0.08, 0.1, 1.0], dtype=np.float32)
RAY_RGBA_FAR = np.array([0.0, 0.72, 0.8, 1.0], dtype=np.float32)  # reading 0
RAY_RGBA_NEAR = np.array([1.0, 0.05, 0.45, 1.0], dtype=np.float32)  # reading 1
_LINE = mujoco.mjtGeom.mjGEOM_LINE
_ZERO3, _EYE9 = np.zeros(3), np.eye(3).ravel()


# ---------------------------------------------------------------------- the model's geometry
def subtree(model: mujoco.MjModel, body: int) -> np.ndarray:
    """A mask (nbody,) of ``body`` and every body below it."""
    inside = np.zeros(model.nbody, bool)
    inside[body] = True
    for b in range(body + 1, model.nbody):  # parents come before their children
        inside[b] = inside[model.body_parentid[b]]
    return inside


def robot_body_id(model: mujoco.MjModel, name: str) -> int:
    """The id of the body ``name``; ValueError naming it if the model has none."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if body < 0:
        raise ValueError(f"robot_body={name!r} is not a body of the model")
    return body


def geom_boxes(model, data, geoms) -> np.ndarray:
    """World-frame corners (n, 8, 3) of the geoms' local bounding boxes."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    aabb = model.geom_aabb[geoms]  # centre (3), half sizes (3), in the geom's frame
    local = aabb[:, None, :3] + signs[None] * aabb[:, None, 3:]
    mats = data.geom_xmat[geoms].reshape(-1, 3, 3)
    return data.geom_xpos[geoms][:, None, :] + np.einsum("nij,nkj->nki", mats, local)


def static_geoms(model: mujoco.MjModel, robot: int) -> np.ndarray:
    """The geoms outside the robot's subtree, planes left out: walls and goal markers."""
    inside = subtree(model, robot)
    keep = [g for g in range(model.ngeom) if not inside[model.geom_bodyid[g]]
            and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]
    return np.array(keep, dtype=int)


@dataclass(frozen=True)
class TopView:
    """A free camera looking straight down (image x = world +x, image up = world +y) at
    ``lookat`` from ``distance`` above it, with the model's free-camera field of view."""

    lookat: tuple[float, float, float]
    distance: float
    fovy_deg: float
    bounds: tuple[float, float, float, float]  # the static geometry's (xmin, ymin, xmax, ymax)
    azimuth: float = 90.0
    elevation: float = -90.0

    def apply(self, cam: mujoco.MjvCamera) -> mujoco.MjvCamera:
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = self.lookat
        cam.distance, cam.azimuth, cam.elevation = self.distance, self.azimuth, self.elevation
        return cam

    def metres_per_pixel(self, height_px: int, z: float = 0.0) -> float:
        """World metres per image pixel at height ``z`` in an image ``height_px`` tall."""
        depth = self.distance - (z - self.lookat[2])
        return 2.0 * depth * math.tan(math.radians(self.fovy_deg) / 2) / height_px

    def project(self, xyz, width: int, height: int) -> np.ndarray:
        """Pixel coordinates (column, row; row 0 at the top, (0.5, 0.5) the first pixel's
        centre) of world points (n, 3) in an image ``width`` x ``height``."""
        p = np.atleast_2d(np.asarray(xyz, dtype=float))
        f = (height / 2) / math.tan(math.radians(self.fovy_deg) / 2)
        depth = self.distance - (p[:, 2] - self.lookat[2])
        u = width / 2 + f * (p[:, 0] - self.lookat[0]) / depth
        v = height / 2 - f * (p[:, 1] - self.lookat[1]) / depth
        return np.stack([u, v], axis=1)


def fit_top_view(model: mujoco.MjModel, aspect: float, *, robot_body: str = "robot/khepera",
                 margin: float = 0.03, qpos=None, bottom_fraction: float = 0.0,
                 top_fraction: float = 0.0) -> TopView:
    """The top camera for an image of ``aspect`` = width / height: centred on the static
    geometry (and the robot at ``qpos``, the model's ``qpos0`` by default), from just high
    enough that it fits, wall tops included, with ``margin`` of the larger extent to spare,
    in the image less its bottom ``bottom_fraction`` and top ``top_fraction`` (bands kept for
    what is drawn over the view: a panel, texts)."""
    if not (0.0 <= bottom_fraction and 0.0 <= top_fraction
            and bottom_fraction + top_fraction < 0.9):
        raise ValueError(f"bottom_fraction={bottom_fraction}, top_fraction={top_fraction}: "
                         f"must be >= 0 and leave a tenth of the image")
    robot = robot_body_id(model, robot_body)
    data = mujoco.MjData(model)
    if qpos is not None:
        data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    geoms = static_geoms(model, robot)
    rx, ry = data.xpos[robot, :2]
    pts = [np.array([[rx - 0.05, ry - 0.05, 0.0], [rx + 0.05, ry + 0.05, 0.0]])]
    if len(geoms):
        pts.append(geom_boxes(model, data, geoms).reshape(-1, 3))
    pts = np.vstack(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = margin * max(hi[0] - lo[0], hi[1] - lo[1])
    half_w, half_h = (hi[0] - lo[0]) / 2 + pad, (hi[1] - lo[1]) / 2 + pad
    fovy = float(model.vis.global_.fovy)
    t = math.tan(math.radians(fovy) / 2)
    top = max(float(hi[2]), 0.0)
    free = 1.0 - bottom_fraction - top_fraction
    distance = top + max(half_h / free, half_w / aspect) / t
    # the free band's middle is (bottom - top) / 2 of the image's height above its middle
    shift = (bottom_fraction - top_fraction) * distance * t
    centre = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2 - shift, 0.0)
    return TopView(centre, distance, fovy, (float(lo[0]), float(lo[1]), float(hi[0]),
                                            float(hi[1])))


def render_model(model: mujoco.MjModel, width: int, height: int, samples: int | None,
                  cover: tuple[float, float, float, float]) -> mujoco.MjModel:
    """A copy of ``model`` for drawing: off-screen buffer of the frame's size, and every plane
    of the world body enlarged to cover the rectangle ``cover`` (xmin, ymin, xmax, ymax) and
    drawn as one quad, its texture repeated in proportion (the tiles keep their size)."""
    m = copy.deepcopy(model)
    m.vis.global_.offwidth, m.vis.global_.offheight = int(width), int(height)
    if samples is not None:
        m.vis.quality.offsamples = int(samples)
    x0, y0, x1, y1 = cover
    for g in range(m.ngeom):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE or m.geom_bodyid[g] != 0:
            continue
        px, py = m.geom_pos[g, :2]
        old = m.geom_size[g, :2].copy()
        if old[0] <= 0 or old[1] <= 0:  # an infinite plane: leave it
            continue
        need = np.array([max(abs(x0 - px), abs(x1 - px)), max(abs(y0 - py), abs(y1 - py))])
        new = np.maximum(old, need)
        m.geom_size[g, :2] = new
        m.geom_size[g, 2] = float(new.max())  # grid spacing for rendering: one quad
        mat = m.geom_matid[g]
        if mat >= 0 and not m.mat_texuniform[mat]:
            m.mat_texrepeat[mat] = m.mat_texrepeat[mat] * (new / old)
    return m


# ---------------------------------------------------------------------- drawing into a scene
def _segment(g, kind, width, a, b, rgba) -> None:
    mujoco.mjv_initGeom(g, kind, _ZERO3, _ZERO3, _EYE9, rgba)
    mujoco.mjv_connector(g, kind, width, a, b)


class Trail:
    """The robot's path as line segments in a scene's geom buffer, kept between frames."""

    def __init__(self, width_px: float = 3.0, spacing_m: float = 0.0, max_points: int = 1000,
                 rgba=TRAIL_RGBA, z: float = TRAIL_Z_M):
        if max_points < 2:
            raise ValueError(f"max_trail_points={max_points}: need at least 2")
        self.width_px, self.spacing_m, self.max_points = float(width_px), float(spacing_m), \
            int(max_points)
        self.rgba, self.z = np.asarray(rgba, dtype=np.float32), float(z)
        self.reset()

    def reset(self) -> None:
        self.points: list[np.ndarray] = []  # the points kept
        self.current: np.ndarray | None = None
        self._base, self._stride, self._drawn = -1, 1, 0

    def add(self, x: float, y: float) -> None:
        p = np.array([x, y, self.z])
        self.current = p
        if not self.points:
            self.points.append(p)
            return
        last = self.points[-1]
        d = math.hypot(p[0] - last[0], p[1] - last[1])
        if d > 0 and d >= self.spacing_m:
            self.points.append(p)

    def invalidate(self) -> None:
        """The scene's buffer was written by someone else: draw everything again."""
        self._base = -1

    def draw(self, scn: mujoco.MjvScene, reserve: int = 0) -> None:
        """Append the trail's segments at ``scn.ngeom``, leaving ``reserve`` geoms free."""
        pts, base = self.points, scn.ngeom
        if self.current is None:
            return
        limit = min(self.max_points, scn.maxgeom - base - reserve)  # segments
        if limit < 1:
            return
        n = len(pts)
        stride = 1
        while (n - 1) // stride + 1 > limit:  # the kept points drawn, plus the current one
            stride *= 2
        if stride != self._stride or base != self._base:
            self._base, self._stride, self._drawn = base, stride, 0
        fixed = (n - 1) // stride  # segments between points already kept
        geoms, w, rgba = scn.geoms, self.width_px, self.rgba
        for k in range(self._drawn, fixed):
            _segment(geoms[base + k], _LINE, w, pts[k * stride], pts[(k + 1) * stride], rgba)
        self._drawn = fixed
        last = pts[fixed * stride]
        count = fixed
        if count < limit and (self.current[0] != last[0] or self.current[1] != last[1]):
            _segment(geoms[base + count], _LINE, w, last, self.current, rgba)
            count += 1
        scn.ngeom = base + count


class RobotMarks:
    """The IR rays, the heading arrow and (when the robot is drawn too small) a disc, appended
    to a scene for one robot pose in ``data``."""

    GEOMS = 16  # at most this many geoms per call

    def __init__(self, model: mujoco.MjModel, robot_body: str = "robot/khepera", *,
                 rays: bool = True, ray_width_px: float = 2.0, disc_radius_m: float = 0.0,
                 ir_range_m: float = IR_RANGE_M_DEFAULT):
        self.model = model
        self.body = robot_body_id(model, robot_body)
        inside = subtree(model, self.body)
        self.rays, self.ray_width_px, self.ir_range_m = bool(rays), float(ray_width_px), \
            float(ir_range_m)
        rf = mujoco.mjtSensor.mjSENS_RANGEFINDER
        self.sensors = [(int(model.sensor_objid[s]), int(model.sensor_adr[s]))
                        for s in range(model.nsensor)
                        if model.sensor_type[s] == rf
                        and model.sensor_objtype[s] == mujoco.mjtObj.mjOBJ_SITE
                        and inside[model.site_bodyid[model.sensor_objid[s]]]][:self.GEOMS - 3]
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        shown = mujoco.MjvOption().geomgroup  # the groups drawn by default (not collision's)
        geoms = [g for g in range(model.ngeom) if inside[model.geom_bodyid[g]]
                 and shown[min(max(int(model.geom_group[g]), 0), len(shown) - 1)]]
        if geoms:
            corners = geom_boxes(model, data, np.array(geoms))
            self.top_m = float(corners[..., 2].max() - data.xpos[self.body, 2])
            round_types = {int(t) for t in (mujoco.mjtGeom.mjGEOM_SPHERE,
                                            mujoco.mjtGeom.mjGEOM_CAPSULE,
                                            mujoco.mjtGeom.mjGEOM_CYLINDER,
                                            mujoco.mjtGeom.mjGEOM_ELLIPSOID)}
            reach = []
            for i, g in enumerate(geoms):  # round shapes by their radius, others by corners
                off = data.geom_xpos[g, :2] - data.xpos[self.body, :2]
                if int(model.geom_type[g]) in round_types:
                    reach.append(math.hypot(*off) + model.geom_size[g, 0])
                else:
                    rel = corners[i] - data.xpos[self.body]
                    reach.append(float(np.hypot(rel[:, 0], rel[:, 1]).max()))
            self.radius_m = float(max(reach))
        else:
            self.radius_m, self.top_m = 0.035, 0.03
        self.disc_radius_m = float(disc_radius_m)
        # where each beam leaves the body: sites may sit inside it, readings count from the rim
        body_mat = data.xmat[self.body].reshape(3, 3)
        self.insets = []
        for site, _ in self.sensors:
            p = body_mat.T @ (data.site_xpos[site] - data.xpos[self.body])
            d = body_mat.T @ data.site_xmat[site].reshape(3, 3)[:, 2]
            pd, pp = float(p[:2] @ d[:2]), float(p[:2] @ p[:2])
            dd = float(d[:2] @ d[:2])
            disc = pd * pd - dd * (pp - self.radius_m ** 2)
            t = (-pd + math.sqrt(disc)) / dd if dd > 1e-12 and disc >= 0 and \
                pp < self.radius_m ** 2 else 0.0
            self.insets.append(max(t, 0.0))

    def ray_rgba(self, reading: float) -> np.ndarray:
        r = min(max(float(reading), 0.0), 1.0)
        return (1 - r) * RAY_RGBA_FAR + r * RAY_RGBA_NEAR

    def draw(self, scn: mujoco.MjvScene, data: mujoco.MjData, readings=None) -> None:
        if scn.maxgeom - scn.ngeom < self.GEOMS:
            return
        geoms = scn.geoms
        n = scn.ngeom
        if self.rays:
            for i, (site, adr) in enumerate(self.sensors):
                inset = self.insets[i]
                dist = float(data.sensordata[adr])  # from the site; <= 0: nothing hit
                hit = 0.0 < dist < inset + self.ir_range_m
                length = max(dist - inset, 0.0) if hit else self.ir_range_m  # from the rim
                if readings is not None and i < len(readings):
                    reading = readings[i]
                else:
                    reading = 1.0 - length / self.ir_range_m if hit else 0.0
                beam = data.site_xmat[site].reshape(3, 3)[:, 2]
                a = data.site_xpos[site] + inset * beam
                b = a + length * beam
                _segment(geoms[n], _LINE, self.ray_width_px, a, b, self.ray_rgba(reading))
                n += 1
        pos, mat = data.xpos[self.body], data.xmat[self.body]
        heading = np.array([mat[0], mat[3], 0.0])
        heading /= max(np.linalg.norm(heading), 1e-12)
        z = pos[2] + self.top_m
        r = max(self.radius_m, self.disc_radius_m)
        if self.disc_radius_m > self.radius_m:
            g = geoms[n]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER,  # size: radius, half height
                                np.array([r, 0.0005, 0.0]), np.array([pos[0], pos[1], z + 0.001]),
                                _EYE9, ROBOT_RGBA)
            n += 1
        centre = np.array([pos[0], pos[1], z + 0.003])
        # from just behind the centre to near the rim; MuJoCo draws an arrow over half the
        # length of its connector
        tail = centre - 0.1 * r * heading
        _segment(geoms[n], mujoco.mjtGeom.mjGEOM_ARROW, 0.16 * r, tail,
                 tail + 2 * 1.0 * r * heading, HEADING_RGBA)
        n += 1
        scn.ngeom = n
