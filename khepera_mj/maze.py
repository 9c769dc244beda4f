"""Procedurally generated T-junction mazes (SPEC §3): layout as data, and the MJCF scene.

A maze of depth D is a binary tree of corridors, an H-tree: a stem from the start to junction 0,
then at each junction two arms at right angles (left and right of the travel direction), D levels
deep. Depth 1 is the T-maze, depth 3 the eight-goal maze, depth 4 has sixteen goals. Every
corridor is labelled by the turns that lead into it (the stem is ``""``, its arms ``"L"`` and
``"R"``, ...); the leaves' dead ends are the goals, labelled by their turn sequence (``"LRR"``).

World frame: the start is at the origin, the stem runs along +y (heading 90°, as in the paper's
start headings 135°/90°/45°), x to the right. Lengths are metres.

Public interface:
  * :class:`MazeParams` — the generator's inputs; :func:`named_maze` gives the standard ones.
  * :func:`build_layout` — params -> :class:`MazeLayout` (corridors, junctions, goals, start,
    ``segment_at`` from positions to corridors), or :class:`MazeError` naming the bad parameter.
  * :func:`build_scene` — layout + drive -> ``mujoco.MjSpec`` of the whole scene (maze, robot,
    light, top camera); :func:`write_scene` saves its MJCF.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from khepera_mj import robot
from khepera_mj.files import atomic_write_text

# Collision bits (contype/conaffinity): floor touches wheels and balls, walls touch the chassis.
FLOOR_BIT, WALL_BIT = 1, 2
ROBOT_DIAMETER_M = 0.070
ROBOT_PREFIX = "robot/"  # names of the attached robot's elements: robot/ir0, robot/left, ...


class MazeError(ValueError):
    """Maze parameters that cannot make a maze; the message names the parameter."""


@dataclass(frozen=True)
class MazeParams:
    """Generator inputs. ``lengths[0]`` is start -> junction 0, ``lengths[k]`` the arm length of
    level k (junction to next junction, or junction to the dead end for the last level); all
    multiplied by ``scale``. Width, wall sizes, margins and goal depth are not scaled."""

    depth: int = 3
    lengths: tuple[float, ...] = (0.5, 0.75, 0.5, 0.3)  # ours: turns at ~step 200 and ~500
    width: float = 0.14  # ours: corridor width between wall faces
    wall_thickness: float = 0.01
    wall_height: float = 0.05
    scale: float = 1.0
    start_margin: float = 0.10  # free corridor behind the start position
    goal_depth: float = 0.15  # the goal zone: this much of each dead end
    name: str = "maze"

    def scaled_lengths(self) -> tuple[float, ...]:
        return tuple(float(v) * self.scale for v in self.lengths)


NAMED_MAZES = {
    "tmaze": MazeParams(depth=1, lengths=(0.5, 0.5), name="tmaze"),
    "eight-goal": MazeParams(depth=3, lengths=(0.5, 0.75, 0.5, 0.3), name="eight-goal"),
    "enlarged": MazeParams(depth=3, lengths=(0.5, 0.75, 0.5, 0.3), scale=2.0, name="enlarged"),
    "depth4": MazeParams(depth=4, lengths=(0.5, 0.75, 0.5, 0.3, 0.25), name="depth4"),
}


def named_maze(name: str, **overrides) -> MazeParams:
    """A standard maze by name (``tmaze``, ``eight-goal``, ``enlarged``, ``depth4``)."""
    if name not in NAMED_MAZES:
        raise MazeError(f"unknown maze {name!r}: choose one of {', '.join(NAMED_MAZES)}")
    return replace(NAMED_MAZES[name], **overrides)


@dataclass(frozen=True)
class Segment:
    """One corridor. ``rect`` = (xmin, ymin, xmax, ymax) of its free space; a non-leaf corridor's
    rect includes the junction square at its far end, so corridors tile the free space."""

    index: int
    label: str
    level: int
    parent: int
    start: tuple[float, float]  # stem: the start position; arms: their junction's centre
    direction: tuple[float, float]  # unit travel direction
    length: float
    rect: tuple[float, float, float, float]
    is_leaf: bool


@dataclass(frozen=True)
class Junction:
    index: int
    label: str  # turns taken before reaching it ("" for the first junction)
    level: int
    pos: tuple[float, float]
    segment: int  # the corridor that ends in it
    children: dict[str, int]  # "L"/"R" -> corridor index


@dataclass(frozen=True)
class Goal:
    label: str
    rect: tuple[float, float, float, float]
    segment: int
    end: tuple[float, float]  # centre of the dead-end wall face


@dataclass(frozen=True)
class MazeLayout:
    params: MazeParams
    start: tuple[float, float, float]  # x, y (m), yaw (rad)
    segments: tuple[Segment, ...]
    junctions: tuple[Junction, ...]
    goals: tuple[Goal, ...]
    _rects: np.ndarray = field(repr=False, compare=False)  # (nseg, 4)

    @property
    def goal_labels(self) -> tuple[str, ...]:
        return tuple(g.label for g in self.goals)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the maze including its walls."""
        t = self.params.wall_thickness
        r = self._rects
        return (r[:, 0].min() - t, r[:, 1].min() - t, r[:, 2].max() + t, r[:, 3].max() + t)

    def segment_at(self, xy: np.ndarray) -> np.ndarray:
        """Corridor index for each position, (N, 2) m -> (N,) int; -1 outside every corridor."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        r = self._rects
        inside = ((xy[:, None, 0] >= r[:, 0]) & (xy[:, None, 0] < r[:, 2])
                  & (xy[:, None, 1] >= r[:, 1]) & (xy[:, None, 1] < r[:, 3]))
        return np.where(inside.any(axis=1), inside.argmax(axis=1), -1)

    def label_of(self, segment: int) -> str | None:
        return None if segment < 0 else self.segments[segment].label


def _rot_left(d):
    return (-d[1], d[0])


def _rot_right(d):
    return (d[1], -d[0])


def _rect(a, b, d, half_width):
    """Axis-aligned box from point a to point b (along d), half_width either side."""
    (ax, ay), (bx, by) = a, b
    if d[0] == 0:
        return (ax - half_width, min(ay, by), ax + half_width, max(ay, by))
    return (min(ax, bx), ay - half_width, max(ax, bx), ay + half_width)


def _round(v):
    return tuple(round(float(x), 9) for x in v)


def _check_params(p: MazeParams) -> None:
    if not isinstance(p.depth, int) or p.depth < 1:
        raise MazeError(f"depth={p.depth!r}: must be an integer >= 1 (1 = T-maze, 3 = eight goals)")
    if len(p.lengths) != p.depth + 1:
        raise MazeError(f"lengths has {len(p.lengths)} values: depth {p.depth} needs "
                        f"{p.depth + 1} (the stem, then one arm length per level)")
    if not p.scale > 0:
        raise MazeError(f"scale={p.scale!r}: must be > 0")
    if p.width < ROBOT_DIAMETER_M + 0.01:
        raise MazeError(f"width={p.width!r} m is too narrow: the robot is {ROBOT_DIAMETER_M} m wide, "
                        f"use at least {ROBOT_DIAMETER_M + 0.01:.2f} m")
    for name in ("wall_thickness", "wall_height", "start_margin", "goal_depth"):
        if not getattr(p, name) > 0:
            raise MazeError(f"{name}={getattr(p, name)!r}: must be > 0")
    if p.start_margin < ROBOT_DIAMETER_M / 2:
        raise MazeError(f"start_margin={p.start_margin!r} m: the robot needs at least "
                        f"{ROBOT_DIAMETER_M / 2} m behind its centre")
    lengths = p.scaled_lengths()
    for k, length in enumerate(lengths):
        if k == 0:
            need, why = p.width / 2 + ROBOT_DIAMETER_M / 2, "half a junction square + the robot"
        elif k == p.depth:
            need, why = p.width / 2 + p.goal_depth, "half a junction square + goal_depth"
        else:
            need, why = p.width, "half a junction square at each end"
        if not length > need + 0.01:
            raise MazeError(f"lengths[{k}]={p.lengths[k]!r} (scaled {length:.3f} m) is too short: "
                            f"it must exceed {need + 0.01:.3f} m ({why} + 1 cm)")


def build_layout(params: MazeParams) -> MazeLayout:
    """The maze as data; raises :class:`MazeError` for impossible or overlapping geometry."""
    _check_params(params)
    p = params
    lengths = p.scaled_lengths()
    hw = p.width / 2
    segments: list[Segment] = []
    junctions: list[Junction] = []
    goals: list[Goal] = []

    def add_segment(label, level, parent, start, d):
        length = lengths[level]
        end = (start[0] + d[0] * length, start[1] + d[1] * length)
        leaf = level == p.depth
        a = (start[0] - d[0] * p.start_margin, start[1] - d[1] * p.start_margin) if level == 0 \
            else (start[0] + d[0] * hw, start[1] + d[1] * hw)
        b = end if leaf else (end[0] + d[0] * hw, end[1] + d[1] * hw)
        seg = Segment(len(segments), label, level, parent, _round(start), d, length,
                      _round(_rect(a, b, d, hw)), leaf)
        segments.append(seg)
        if leaf:
            g0 = (end[0] - d[0] * p.goal_depth, end[1] - d[1] * p.goal_depth)
            goals.append(Goal(label, _round(_rect(g0, end, d, hw)), seg.index, _round(end)))
            return
        children: dict[str, int] = {}
        jindex = len(junctions)
        junctions.append(None)  # placeholder, filled once the children exist
        for turn, rot in (("L", _rot_left), ("R", _rot_right)):
            children[turn] = len(segments)
            add_segment(label + turn, level + 1, seg.index, end, rot(d))
        junctions[jindex] = Junction(jindex, label, level, _round(end), seg.index, children)

    add_segment("", 0, -1, (0.0, 0.0), (0.0, 1.0))
    rects = np.array([s.rect for s in segments])
    _check_overlap(p, segments, rects)
    goals.sort(key=lambda g: g.label)
    return MazeLayout(p, (0.0, 0.0, math.pi / 2), tuple(segments), tuple(junctions),
                      tuple(goals), rects)


def _check_overlap(p: MazeParams, segments, rects) -> None:
    """Refuse corridors (other than a corridor and its own parent) closer than one wall."""
    grow = p.wall_thickness / 2 + 1e-9
    lo, hi = rects[:, :2] - grow, rects[:, 2:] + grow
    for i, a in enumerate(segments):
        for j in range(i + 1, len(segments)):
            b = segments[j]
            if b.parent == a.index or a.parent == b.index:
                continue
            if np.all(lo[i] < hi[j]) and np.all(lo[j] < hi[i]):
                level = max(a.level, b.level)
                raise MazeError(
                    f"corridors {a.label or 'stem'!r} and {b.label or 'stem'!r} overlap: "
                    f"lengths[{level}]={p.lengths[level]!r} is too long for the corridors around it "
                    f"(or width={p.width!r} too wide); shorten lengths[{level}] or lengthen "
                    f"lengths[{max(level - 2, 0)}]")


def wall_boxes(layout: MazeLayout) -> list[tuple[float, float, float, float]]:
    """Walls as merged axis-aligned rectangles (xmin, ymin, xmax, ymax): every point within one
    wall thickness of the free space (Chebyshev distance, so corners are closed) that is not
    free itself. Computed on the grid of all corridor edges, then merged into maximal runs."""
    t = layout.params.wall_thickness
    rects = layout._rects
    xs = np.unique(np.round(np.concatenate([rects[:, 0], rects[:, 2], rects[:, 0] - t,
                                            rects[:, 2] + t]), 9))
    ys = np.unique(np.round(np.concatenate([rects[:, 1], rects[:, 3], rects[:, 1] - t,
                                            rects[:, 3] + t]), 9))
    cx, cy = (xs[:-1] + xs[1:]) / 2, (ys[:-1] + ys[1:]) / 2
    px, py = np.meshgrid(cx, cy, indexing="ij")

    def covered(grow):
        r = rects[:, None, None, :]
        return ((px >= r[..., 0] - grow) & (px <= r[..., 2] + grow)
                & (py >= r[..., 1] - grow) & (py <= r[..., 3] + grow)).any(axis=0)

    wall = covered(t) & ~covered(0.0)
    boxes = []
    used = np.zeros_like(wall)
    for i in range(wall.shape[0]):  # greedy: extend each run along y, then along x
        for j in range(wall.shape[1]):
            if not wall[i, j] or used[i, j]:
                continue
            j1 = j
            while j1 + 1 < wall.shape[1] and wall[i, j1 + 1] and not used[i, j1 + 1]:
                j1 += 1
            i1 = i
            while i1 + 1 < wall.shape[0] and wall[i1 + 1, j:j1 + 1].all() \
                    and not used[i1 + 1, j:j1 + 1].any():
                i1 += 1
            used[i:i1 + 1, j:j1 + 1] = True
            boxes.append((float(xs[i]), float(ys[j]), float(xs[i1 + 1]), float(ys[j1 + 1])))
    return boxes


def build_scene(layout: MazeLayout, drive: str = "planar", *, timestep: float | None = None
                ) -> mujoco.MjSpec:
    """The complete scene: floor, walls, goal markers, lights, a top camera framing the maze, and
    the Khepera II of the given drive attached at the world origin (its qpos is its world pose),
    with a keyframe ``start`` at the maze's start pose."""
    p = layout.params
    spec = mujoco.MjSpec()
    spec.modelname = f"{p.name}_{drive}"
    bot = robot.load_spec(drive)
    if timestep is not None:
        bot.option.timestep = timestep
    spec.option.timestep = bot.option.timestep
    spec.option.integrator = bot.option.integrator
    spec.option.solver = bot.option.solver
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 960
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.headlight.specular = [0, 0, 0]
    spec.stat.extent = 1.0

    xmin, ymin, xmax, ymax = layout.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    size = max(xmax - xmin, ymax - ymin)
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                           rgb1=[0.86, 0.86, 0.84], rgb2=[0.78, 0.78, 0.76], width=256, height=256)
    mat = spec.add_material(name="floor", texrepeat=[size / 0.14, size / 0.14])
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=[cx, cy, 0],
                   size=[size / 2 + 0.2, size / 2 + 0.2, 0.01], material="floor",
                   contype=FLOOR_BIT, conaffinity=FLOOR_BIT)
    world.add_light(name="sun", pos=[cx, cy, 3.0], dir=[0, 0, -1],
                    type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False,
                    diffuse=[0.5, 0.5, 0.5])
    fovy = 45.0
    height = (size / 2 + 0.1) / math.tan(math.radians(fovy / 2))
    world.add_camera(name="top", pos=[cx, cy, height], quat=[1, 0, 0, 0], fovy=fovy)

    maze = world.add_body(name="maze")
    for k, (x0, y0, x1, y1) in enumerate(wall_boxes(layout)):
        maze.add_geom(name=f"wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      pos=[(x0 + x1) / 2, (y0 + y1) / 2, p.wall_height / 2],
                      size=[(x1 - x0) / 2, (y1 - y0) / 2, p.wall_height / 2],
                      rgba=[0.55, 0.42, 0.3, 1], contype=WALL_BIT, conaffinity=WALL_BIT,
                      solref=[0.016, 1], solimp=[0.95, 0.99, 0.001, 0.5, 2])  # as the chassis
    for g in layout.goals:
        x0, y0, x1, y1 = g.rect
        maze.add_geom(name=f"goal_{g.label}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      pos=[(x0 + x1) / 2, (y0 + y1) / 2, 0.0005],
                      size=[(x1 - x0) / 2, (y1 - y0) / 2, 0.0005], rgba=[0.95, 0.8, 0.1, 0.6],
                      contype=0, conaffinity=0, group=1)

    frame = world.add_frame(pos=[0, 0, 0])
    frame.attach_body(bot.body("khepera"), ROBOT_PREFIX, "")
    spec.add_key(name="start", qpos=robot.start_qpos(drive, layout.start))
    return spec


def write_scene(spec: mujoco.MjSpec, path: str | os.PathLike) -> Path:
    """Compile the scene and write its MJCF atomically; returns the path."""
    spec.compile()
    return atomic_write_text(path, spec.to_xml())
