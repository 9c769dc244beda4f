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

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from khepera_mj import robot
from khepera_mj.files import atomic_write_text
from khepera_mj.registry import Registry, RegistryError

# Collision bits (contype/conaffinity): floor touches wheels and balls, walls touch the chassis.
FLOOR_BIT, WALL_BIT = robot.FLOOR_BIT, robot.WALL_BIT  # read from the robot's MJCF
ROBOT_DIAMETER_M = 2 * robot.BODY_RADIUS_M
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

    def to_dict(self) -> dict:
        """The full parameters, as a trial spec, a log or a TOML ``[maze]`` table holds them."""
        d = dataclasses.asdict(self)
        d["lengths"] = list(self.lengths)
        return d


#: Named mazes (presets of the generator's parameters); plug-ins add theirs through the
#: ``khepera_mj.mazes`` entry-point group or a ``package.module:NAME`` reference.
MAZES: Registry[MazeParams] = Registry("maze", "khepera_mj.mazes")
MAZES.register("tmaze", MazeParams(depth=1, lengths=(0.5, 0.5), name="tmaze"))
MAZES.register("eight-goal", MazeParams(depth=3, lengths=(0.5, 0.75, 0.5, 0.3), name="eight-goal"))
MAZES.register("enlarged", MazeParams(depth=3, lengths=(0.5, 0.75, 0.5, 0.3), scale=2.0,
                                      name="enlarged"))
MAZES.register("depth4", MazeParams(depth=4, lengths=(0.5, 0.75, 0.5, 0.3, 0.25), name="depth4"))
MAZE_KEYS = tuple(f.name for f in dataclasses.fields(MazeParams))


def named_maze(name: str, **overrides) -> MazeParams:
    """A registered maze by name (``tmaze``, ``eight-goal``, ``enlarged``, ``depth4``, plug-ins),
    with any parameter overridden."""
    try:
        base = MAZES.get(name)
    except RegistryError as e:
        raise MazeError(str(e)) from None
    if not isinstance(base, MazeParams):
        raise MazeError(f"maze {name!r} is a {type(base).__name__}, expected MazeParams")
    return replace(base, **overrides)


def with_depth(params: MazeParams, depth: int) -> MazeParams:
    """The same maze ``depth`` levels deep: lengths cut, or extended by 0.8 x the last one."""
    lengths = list(params.lengths[: depth + 1])
    while len(lengths) < depth + 1:
        lengths.append(round(lengths[-1] * 0.8, 4))
    return replace(params, depth=depth, lengths=tuple(lengths))


def maze_from_dict(d: Mapping) -> MazeParams:
    """One maze description -> parameters. ``d`` names a registered maze (``name``), gives the
    full parameters, or both (the named maze with some parameters changed). A depth change
    without lengths extends or cuts the named maze's lengths."""
    d = dict(d)
    unknown = set(d) - set(MAZE_KEYS)
    if unknown:
        raise MazeError(f"maze has unknown key {sorted(unknown)[0]!r}; allowed: "
                        f"{', '.join(MAZE_KEYS)}")
    name = d.pop("name", None)
    if name is not None and (":" in name or name in MAZES.names()):
        base = named_maze(name)
    elif "depth" in d and "lengths" in d:  # the full parameters, under any name
        base = MazeParams(name=name or "maze")
    else:
        named_maze(str(name))  # raises: unknown maze, choose one of ...
    if "lengths" in d:
        d["lengths"] = tuple(float(v) for v in d["lengths"])
    if "depth" in d and "lengths" not in d and d["depth"] != base.depth:
        base = with_depth(base, d["depth"])
    return replace(base, **d)


def enlarged(params: MazeParams, factor: float = 2.0) -> MazeParams:
    """The same tree with every corridor length times ``factor`` (widths kept); 2 is
    experiment 3's enlarged maze."""
    name = f"{params.name}-enlarged" if factor == 2.0 else f"{params.name}-x{factor:g}"
    return replace(params, lengths=tuple(factor * v for v in params.lengths), name=name)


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


# ------------------------------------------------------------------------------ the MJCF scene
WALL_RGBA = (0.55, 0.42, 0.3, 1.0)
GOAL_RGBA = (0.95, 0.8, 0.1, 0.6)
ROBOT_MODEL = "khepera2"  # the scene's <model> asset: the robot's own MJCF file, attached
STANDARD_SCENES = ("tmaze", "eight-goal", "enlarged")  # committed as models/mazes/NAME_DRIVE.xml
_FRAME_MARGIN = 1.05  # the viewer's default free camera leaves 5% around the maze


def _num(*values: float) -> str:
    """Numbers as MJCF text that reads back as the very same doubles (repr is the shortest
    exact form; to_xml's 6 significant digits are not)."""
    out = []
    for v in values:
        s = repr(float(v))
        out.append(s[:-2] if s.endswith(".0") else s)
    return " ".join(out)


def _el(parent: ET.Element, tag: str, **attrib) -> ET.Element:
    return ET.SubElement(parent, tag, {k: v if isinstance(v, str) else _num(*np.ravel(v))
                                       for k, v in attrib.items()})


def scene_statistic(layout: MazeLayout) -> tuple[tuple[float, float, float], float]:
    """``<statistic>`` center (m) and extent (m) such that MuJoCo's default free camera (looking
    at center from 1.5 x extent away, at the default azimuth, elevation and field of view) shows
    the whole maze, walls included, in a square or wider window."""
    xmin, ymin, xmax, ymax = layout.bounds
    center = ((xmin + xmax) / 2, (ymin + ymax) / 2, 0.0)
    vis = mujoco.MjSpec().visual.global_  # the defaults the viewer uses
    az, el = math.radians(vis.azimuth), math.radians(vis.elevation)
    forward = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    up = np.array([-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)])
    right = np.cross(forward, up)
    tan_half = math.tan(math.radians(vis.fovy) / 2)
    corners = np.array([(x, y, z) for x in (xmin, xmax) for y in (ymin, ymax)
                        for z in (0.0, layout.params.wall_height)]) - center
    # a point p is in view from distance D if |p.right| and |p.up| <= tan_half * (D + p.forward)
    need = np.maximum(abs(corners @ right), abs(corners @ up)) / tan_half - corners @ forward
    return center, float(need.max()) * _FRAME_MARGIN / 1.5


# The walls' contact parameters, the chassis's own (defaults.xml, class "collision")
WALL_SOLREF = (0.016, 1.0)
WALL_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
_WALL_FRICTION = (1.0, 0.005, 0.0001)  # MuJoCo's default geom friction, which the walls have


def _wall_pair(drive: str) -> dict:
    """The attributes of a chassis-wall ``<pair>``: what MuJoCo's mixing of the two geoms gave
    the dynamic contact (equal solref and solimp, the larger of each friction, condim, margin
    and gap), so that an explicit pair makes the very same contact, bit for bit. Refuses a
    robot whose chassis no longer has the walls' parameters (the mix would then differ)."""
    g = robot.robot_model(drive).geom("chassis")
    # MuJoCo 4.1 dropped solmix (the weight of a geom's solref and solimp in a mix): with
    # equal parameters on both sides any weight gives the same contact, so 1.0 stands for it
    solmix = float(g.solmix[0]) if hasattr(g, "solmix") else 1.0
    mine = (tuple(g.solref), tuple(g.solimp), tuple(g.friction), solmix, int(g.priority[0]))
    if mine != (WALL_SOLREF, WALL_SOLIMP, _WALL_FRICTION, 1.0, 0):
        raise ValueError(f"the chassis's contact parameters {mine} differ from the walls' "
                         f"(khepera_mj.maze.WALL_SOLREF, ...): give the walls and the "
                         f"chassis-wall pairs the chassis's values")
    f = _WALL_FRICTION
    return {"condim": str(max(int(g.condim[0]), 3)), "friction": (f[0], f[0], f[1], f[2], f[2]),
            "solref": WALL_SOLREF, "solimp": WALL_SOLIMP,
            "margin": max(float(g.margin[0]), 0.0), "gap": max(float(g.gap[0]), 0.0)}


def _robot_option(drive: str) -> dict[str, str]:
    """The robot file's ``<option>`` attributes. A scene that attaches the robot must repeat
    them: on attach MuJoCo keeps the parent's options (and warns where they differ)."""
    option = ET.parse(robot.robot_xml(drive)).getroot().find("option")
    if option is None:
        raise ValueError(f"{robot.robot_xml(drive)} has no <option>")
    return dict(option.attrib)


def scene_mjcf(layout: MazeLayout, drive: str = "planar", *,
               robot_file: str | os.PathLike | None = None) -> str:
    """The scene as MJCF text: floor, walls, goal markers, light, a top camera framing the maze,
    and the Khepera II of ``drive`` attached (not copied) from its own file at the world origin
    (its qpos is its world pose), a keyframe ``start`` at the maze's start pose. The walls
    touch the chassis through explicit contact pairs, one per wall, and take no part in the
    dynamic collision: the same contacts, bit for bit, for a quarter less per physics step.
    ``robot_file``: the robot's MJCF, by default the installed one (absolute); a path relative
    to the folder the scene is written to makes a file that opens wherever models/ is (see
    write_standard_scenes)."""
    p = layout.params
    robot_file = robot.robot_xml(drive) if robot_file is None else robot_file
    root = ET.Element("mujoco", model=f"{p.name}_{drive}")
    _el(root, "compiler", angle="radian")
    _el(root, "option", **_robot_option(drive))
    center, extent = scene_statistic(layout)
    _el(root, "statistic", center=center, extent=extent)
    visual = _el(root, "visual")
    _el(visual, "global", offwidth="1280", offheight="960")
    _el(visual, "headlight", ambient=(0.35, 0.35, 0.35), diffuse=(0.5, 0.5, 0.5),
        specular=(0, 0, 0))

    xmin, ymin, xmax, ymax = layout.bounds
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    size = max(xmax - xmin, ymax - ymin)
    asset = _el(root, "asset")
    _el(asset, "model", name=ROBOT_MODEL, file=Path(robot_file).as_posix())
    _el(asset, "texture", name="grid", type="2d", builtin="checker", rgb1=(0.86, 0.86, 0.84),
        rgb2=(0.78, 0.78, 0.76), width="256", height="256")
    _el(asset, "material", name="floor", texture="grid", texrepeat=(size / 0.14, size / 0.14))

    world = _el(root, "worldbody")
    _el(world, "geom", name="floor", type="plane", pos=(cx, cy, 0),
        size=(size / 2 + 0.2, size / 2 + 0.2, 0.01), material="floor",
        contype=str(FLOOR_BIT), conaffinity=str(FLOOR_BIT))
    _el(world, "light", name="sun", pos=(cx, cy, 3.0), dir=(0, 0, -1), type="directional",
        castshadow="false", diffuse=(0.5, 0.5, 0.5))
    fovy = 45.0
    height = (size / 2 + 0.1) / math.tan(math.radians(fovy / 2))
    _el(world, "camera", name="top", pos=(cx, cy, height), quat=(1, 0, 0, 0), fovy=fovy)
    maze = _el(world, "body", name="maze")
    walls = wall_boxes(layout)
    for k, (x0, y0, x1, y1) in enumerate(walls):
        # out of the dynamic collision (contype = conaffinity = 0, so the broadphase skips the
        # maze body): each wall meets the chassis through its own <pair> below
        _el(maze, "geom", name=f"wall{k}", type="box",
            pos=((x0 + x1) / 2, (y0 + y1) / 2, p.wall_height / 2),
            size=((x1 - x0) / 2, (y1 - y0) / 2, p.wall_height / 2), rgba=WALL_RGBA,
            contype="0", conaffinity="0", solref=WALL_SOLREF, solimp=WALL_SOLIMP)
    for g in layout.goals:
        x0, y0, x1, y1 = g.rect
        _el(maze, "geom", name=f"goal_{g.label}", type="box",
            pos=((x0 + x1) / 2, (y0 + y1) / 2, 0.0005),
            size=((x1 - x0) / 2, (y1 - y0) / 2, 0.0005), rgba=GOAL_RGBA,
            contype="0", conaffinity="0", group="1")
    frame = _el(world, "frame")
    _el(frame, "attach", model=ROBOT_MODEL, body="khepera", prefix=ROBOT_PREFIX)
    contact = _el(root, "contact")
    pair = _wall_pair(drive)
    for k in range(len(walls)):
        _el(contact, "pair", name=f"chassis_wall{k}", geom1=f"{ROBOT_PREFIX}chassis",
            geom2=f"wall{k}", **pair)

    keyframe = _el(root, "keyframe")
    _el(keyframe, "key", name="start", qpos=robot.start_qpos(drive, layout.start))
    ET.indent(root, "  ")
    return (f"<!-- Maze {p.name}, {drive} drive: generated by khepera_mj.maze.scene_mjcf, "
            f"edit the generator,\n     not this file. The robot is attached from its own MJCF "
            f"(asset {ROBOT_MODEL}); its keyframe home\n     comes along as {ROBOT_PREFIX}home. "
            f"-->\n"
            + ET.tostring(root, encoding="unicode").replace(" />", "/>") + "\n")


def build_scene(layout: MazeLayout, drive: str = "planar", *, timestep: float | None = None
                ) -> mujoco.MjSpec:
    """The complete scene of :func:`scene_mjcf` as an MjSpec (``spec.to_xml()`` is the
    self-contained MJCF, the robot copied in); ``timestep`` (s) replaces the robot's."""
    spec = mujoco.MjSpec.from_string(scene_mjcf(layout, robot.check_drive(drive)))
    if timestep is not None:
        spec.option.timestep = timestep
    return spec


def write_scene(spec: mujoco.MjSpec, path: str | os.PathLike) -> Path:
    """Compile the scene and write its self-contained MJCF atomically; returns the path."""
    spec.compile()
    return atomic_write_text(path, spec.to_xml())


def write_standard_scenes(folder: str | os.PathLike | None = None) -> list[Path]:
    """Write every standard scene (:data:`STANDARD_SCENES` x drives) as ``NAME_DRIVE.xml`` into
    ``folder`` (default: models/mazes/), each attaching the robot's MJCF by a path relative to
    the folder, so that an edit of the robot needs no new scenes. Returns the paths."""
    folder = Path(robot.MODELS_DIR / "mazes" if folder is None else folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in STANDARD_SCENES:
        layout = build_layout(named_maze(name))
        for drive in robot.DRIVES:
            build_scene(layout, drive).compile()  # refuse to write a scene that does not compile
            robot_file = os.path.relpath(robot.robot_xml(drive), folder.resolve())
            paths.append(atomic_write_text(folder / f"{name}_{drive}.xml",
                                           scene_mjcf(layout, drive, robot_file=robot_file)))
    return paths
