"""replay.video: real off-screen renders and real MP4 files, decoded back with PyAV.

The trials are logs that ``khepera render`` writes (made once per module, in parallel), read
with replay.log.read_log; every check is on pixels and timestamps a reader of the video sees.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess  # noqa: E402
import sys  # noqa: E402
from fractions import Fraction  # noqa: E402
from pathlib import Path  # noqa: E402

import av  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from replay.annotate import Annotations  # noqa: E402
from cli_helper import render_logs  # noqa: E402
from replay.panel import panel_height  # noqa: E402
from replay.video import (FrameRenderer, RenderError, VideoWriter, frame_rate,  # noqa: E402
                          render_trajectory, write_video)

ROOT = Path(__file__).resolve().parents[1]
W, H = 320, 240
DT = Fraction(4, 125)  # 32 ms


class Trial:
    def __init__(self, log):
        self.log = log
        self.model = mujoco.MjModel.from_xml_string(log.attachments["scene.xml"])
        self.qpos = log.qpos()
        self.ann = Annotations.from_log(log)
        self.steps = len(self.qpos) - 1


@pytest.fixture(scope="module")
def trials(tmp_path_factory):
    tmaze = ROOT / "examples" / "tmaze"
    logs = render_logs(tmp_path_factory.mktemp("logs"), {
        "tmaze": [tmaze, "--epoch", "right"],
        "enlarged": [tmaze, "--epoch", "right", "--maze", "enlarged", "--steps", 60],
        "wheels": [tmaze, "--epoch", "right", "--drive", "wheels", "--steps", 5]})
    return {k: Trial(v) for k, v in logs.items()}


@pytest.fixture(scope="module")
def tmaze(trials):
    return trials["tmaze"]


def decode(path, keep=None):
    """(codec, width, height, pixel format), the frames (None where not in ``keep``), and the
    presentation times (s, exact fractions)."""
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        info = (s.codec_context.name, s.width, s.height, s.format.name)
        frames, pts = [], []
        for i, f in enumerate(c.decode(video=0)):
            frames.append(f.to_ndarray(format="rgb24") if keep is None or i in keep else None)
            pts.append(f.pts * f.time_base)
    return info, frames, pts


def robot_xy(trial, k):
    """The robot's position after k steps, from the log's /robot/transform."""
    t = round(k * 0.032 * 1e9)
    (msg,) = [m for ts, m in trial.log.messages["/robot/transform"] if ts == t]
    return msg.translation.x, msg.translation.y


def green(img):
    """The robot's shell and marker: green well above red and blue."""
    img = img.astype(int)
    return (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 25)


def trail_blue(img):
    img = img.astype(int)
    return (img[..., 2] > img[..., 0] + 120) & (img[..., 2] > img[..., 1] + 100)


def blob_near(mask, uv, radius):
    ys, xs = np.nonzero(mask)
    near = np.hypot(xs + 0.5 - uv[0], ys + 0.5 - uv[1]) < radius
    return xs[near], ys[near]


def render_at(trial, k, size=(640, 480), **kw):
    """Frame k of the trial (the trail through steps 0..k-1 traced first)."""
    with FrameRenderer(trial.model, *size, annotations=trial.ann, steps=trial.steps,
                       trajectory=trial.qpos, **kw) as fr:
        for s in range(k):
            fr.trace(trial.qpos[s])
        return fr.render(trial.qpos[k], step=k), fr


# ---------------------------------------------------------------------- the annotated video
def test_annotated_video_plays_in_simulated_time_and_shows_everything(tmaze, tmp_path):
    path = tmp_path / "right.mp4"
    n = render_trajectory(tmaze.model, tmaze.qpos, path, panel=True, annotations=tmaze.ann,
                          progress=False)
    (codec, w, h, pix), frames, pts = decode(path, keep={10, 100, 150, 250, 300, 400, 500})
    ph = panel_height(480)
    assert n == tmaze.steps + 1 == len(frames) == 501
    assert (codec, w, h, pix) == ("h264", 640, 480 + ph, "yuv420p")
    # presentation time of frame k = k control steps of simulated time, exactly
    assert pts == [k * DT for k in range(n)]
    assert frame_rate(0.032) == Fraction(125, 4)

    k = 300  # past the junction, in the right arm
    video = frames[k].astype(int)
    view = video[:480]
    # no black bars: the floor reaches every edge of the maze view
    black = view.max(axis=2) < 40
    assert black.mean(axis=0).max() < 0.5 and black.mean(axis=1).max() < 0.5
    for edge in (view[:, :4], view[:, -4:], view[:4], view[-4:]):
        assert np.median(edge) > 150 and (edge.max(axis=2) < 40).mean() < 0.05

    ref, fr = render_at(tmaze, k, panel=True)
    (u, v), = fr.view.project([[*robot_xy(tmaze, k), 0.03]], 640, 480)
    # the robot is where the log says
    xs, ys = blob_near(green(video[:480]), (u, v), 40)
    assert len(xs) > 30 and abs(xs.mean() + 0.5 - u) < 3 and abs(ys.mean() + 0.5 - v) < 3

    def closer(region, a, b, factor=0.5):
        """The video's pixels in ``region`` look like render ``a`` rather than ``b``."""
        return np.abs(video[region] - a[region]).mean() < factor * np.abs(video[region]
                                                                            - b[region]).mean()

    # the overlay: a translucent box with light text in one corner, and what it says
    plain, _ = render_at(tmaze, k, panel=True, overlay=False)
    box = np.abs(ref.astype(int) - plain).sum(axis=2) > 60
    ys, xs = np.nonzero(box)
    assert box.sum() > 2000 and (xs.min() < 20 or xs.max() > 620) and (ys.min() < 20
                                                                       or ys.max() > 460)
    assert closer(box, ref, plain)
    text = (video[ys.min():ys.max(), xs.min():xs.max()] > 200).all(axis=2)
    assert text.sum() > 100
    assert tmaze.ann.overlay(k, 500) == ("step\ntime\ntrial\nturns", "300 / 500\n9.60 s\n"
                                                                      "epoch right\nR")
    # the overlay changes with the step (the numbers), not elsewhere
    later = frames[400].astype(int)
    assert np.abs(later[box] - video[box]).max() > 100

    # the IR rays: lines out of the robot, coloured by reading (teal = nothing in range)
    no_rays, _ = render_at(tmaze, k, panel=True, rays=False)
    rays = np.abs(ref.astype(int) - no_rays).sum(axis=2) > 60
    ys, xs = np.nonzero(rays)
    assert rays.sum() > 100 and np.hypot(xs - u, ys - v).max() < 90
    assert closer(rays, ref, no_rays, 0.8)  # thin lines: blurred by the encoding

    # the panel: dark strip of neuron traces that grow with time
    panel = {i: f[480:].astype(int) for i, f in enumerate(frames) if f is not None}
    assert panel[k].mean() < 70

    def traces(img):
        return (img.max(axis=2) - img.min(axis=2)) > 90  # saturated colour: the lines

    def right_end(img):
        cols = np.nonzero(traces(img)[:, :270].any(axis=0))[0]  # left of the legend
        return cols.max()

    counts = [traces(panel[i]).sum() for i in (10, 150, 300, 500)]
    assert counts == sorted(counts) and counts[-1] > 3 * counts[0]
    ends = [right_end(panel[i]) for i in (100, 250, 400)]
    assert ends[0] < ends[1] < ends[2] and ends[2] - ends[0] > 80


def test_tile_rendering_equals_rendering_everything(trials):
    """The fast path (the empty scene drawn once, a tile around the robot a frame) gives the
    pixels of drawing the whole scene every frame, but for a few on the edges of one-pixel
    lines (the rays, rasterised through another frustum)."""
    for name in ("tmaze", "enlarged"):
        trial = trials[name]
        out = {}
        for fast in (True, False):
            with FrameRenderer(trial.model, W, H, annotations=trial.ann, steps=trial.steps,
                               panel=True, fast=fast, trajectory=trial.qpos) as fr:
                assert fr.fast == fast
                out[fast] = [fr.render(q, step=k) for k, q in enumerate(trial.qpos[:41])]
        for a, b in zip(out[True], out[False]):
            differ = (np.abs(a.astype(int) - b) > 2).any(axis=2)
            assert differ.sum() <= 6, (name, differ.sum())


def test_flags_turn_overlay_rays_and_trail_off(tmaze):
    full, fr = render_at(tmaze, 200, size=(W, H))
    bare, _ = render_at(tmaze, 200, size=(W, H), overlay=False, rays=False, trail=False)
    assert full.shape == bare.shape == (H, W, 3)
    changed = np.abs(full.astype(int) - bare).sum(axis=2) > 60
    assert changed.sum() > 300
    assert trail_blue(full).sum() > 50 and not trail_blue(bare).any()


def test_camera_fits_any_maze_and_the_robot_stays_visible(trials):
    widths = {}
    for name in ("tmaze", "enlarged"):  # depth 1, scale 1; depth 3, scale 2
        trial = trials[name]
        with FrameRenderer(trial.model, 640, 480, annotations=trial.ann) as fr:
            img = fr.render(trial.qpos[0])
            view = fr.view
            widths[name] = (fr.trail_width_px, fr.robot_px)
        x0, y0, x1, y1 = view.bounds
        (a, b), (c, d) = view.project([[x0, y0, 0.05], [x1, y1, 0.05]], 640, 480)
        assert -1 <= a and c <= 641 and -1 <= d and b <= 481  # all of it in the frame
        assert c - a > 0.9 * 640 or b - d > 0.9 * 480  # and filling it
        # the robot: at least 12 px wide, with a dark heading mark towards +y at the start
        (u, v), = view.project([[*trial.qpos[0][:2], 0.03]], 640, 480)
        xs, ys = blob_near(green(img) | (img.max(axis=2) < 60), (u, v), 25)
        assert xs.max() - xs.min() + 1 >= 12 and ys.max() - ys.min() + 1 >= 12, name
        im = img.astype(int)
        dark = (im.max(axis=2) < 70) & (np.abs(im[..., 1] - im[..., 0]) < 15)  # not the shell
        dx, dy = blob_near(dark, (u, v), 0.9 * max(widths[name][1], 12) / 2)
        ahead, behind = v - (dy.min() + 0.5), dy.max() + 0.5 - v  # rows grow downwards
        assert len(dx) > 3 and ahead > behind, name
    # the trail scales with the maze: wider where the robot is drawn bigger
    assert widths["tmaze"][0] > widths["enlarged"][0] >= 2
    assert widths["tmaze"][1] > 3 * widths["enlarged"][1]


def test_trail_width_on_screen(trials):
    trial = trials["enlarged"]  # 60 steps straight up the stem
    img, fr = render_at(trial, 60)
    blue = trail_blue(img)
    (u0, v0), (u1, v1) = fr.view.project([[*trial.qpos[5][:2], 0], [*trial.qpos[40][:2], 0]],
                                         640, 480)
    row = int((v0 + v1) / 2)
    assert abs(blue[row].sum() - fr.trail_width_px) <= 1


# ---------------------------------------------------------------------- renderer and writer
def test_mp4_decodes_to_the_frames_rendered(tmaze, tmp_path):
    path = tmp_path / "trial.mp4"
    q = tmaze.qpos[:24]
    n = render_trajectory(tmaze.model, q, path, fps=30, size=(W, H), every=2, progress=False)
    assert n == 12
    (codec, w, h, pix), frames, pts = decode(path)
    assert (codec, w, h, pix) == ("h264", W, H, "yuv420p")
    assert len(frames) == n and frames[0].shape == (H, W, 3)
    assert pts == [Fraction(k, 30) for k in range(n)]
    assert all(f.std() > 20 for f in frames)  # not blank
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.mp4"]  # no temporary left
    n = render_trajectory(tmaze.model, q, path, size=(W, H), every=2, progress=False)
    assert decode(path)[2] == [k * 2 * DT for k in range(n)]  # every: 2 steps a frame


def test_same_qpos_same_frame_and_cameras_differ(tmaze):
    q = tmaze.qpos
    with FrameRenderer(tmaze.model, W, H, camera="top") as top:
        a, b = top.render(q[50], step=5), top.render(q[50], step=5)
        assert a.shape == (H, W, 3) and a.dtype == np.uint8
        np.testing.assert_array_equal(a, b)
        top.reset()
        for s in q[:50]:
            top.trace(s)
        c = top.render(q[50], step=5)
    with FrameRenderer(tmaze.model, W, H, camera="follow") as follow:
        d, e = follow.render(q[50], step=5), follow.render(q[50], step=5)
    np.testing.assert_array_equal(d, e)
    assert d.std() > 20
    assert np.abs(d.astype(int) - a).mean() > 10  # a close view, not the whole maze
    assert not np.array_equal(a, c)  # c has a trail


def test_follow_camera_trail_is_blue_lines(tmaze):
    frames = {}
    for trail in (True, False):
        with FrameRenderer(tmaze.model, W, H, camera="follow", trail=trail, rays=False,
                           overlay=False) as fr:
            for s in tmaze.qpos[:150]:
                fr.trace(s)
            frames[trail] = fr.render(tmaze.qpos[150]).astype(int)
    changed = np.abs(frames[True] - frames[False]).sum(axis=2) > 60
    assert changed.sum() > 20
    blue = frames[True][changed]
    assert (blue[:, 2] > blue[:, 0] + 60).mean() > 0.8


def test_sizes(tmaze, tmp_path):
    with pytest.raises(ValueError, match="even"):
        VideoWriter(tmp_path / "odd.mp4", width=321, height=240)
    with pytest.raises(ValueError, match="even"):
        render_trajectory(tmaze.model, tmaze.qpos[:3], tmp_path / "odd.mp4", size=(320, 241),
                          progress=False)
    assert list(tmp_path.iterdir()) == []
    # larger than the model's off-screen buffer (1280x960): the renderer's copy is enlarged
    offwidth = tmaze.model.vis.global_.offwidth
    with FrameRenderer(tmaze.model, 1600, 200) as fr:
        img = fr.render(tmaze.qpos[0])
    assert img.shape == (200, 1600, 3) and img[:, :8].mean() > 100 and img[:, -8:].mean() > 100
    assert tmaze.model.vis.global_.offwidth == offwidth  # the caller's model is left alone


def test_writer_removes_its_file_on_error(tmp_path):
    frame = np.zeros((H, W, 3), np.uint8)
    for background in (False, True):
        with pytest.raises(RuntimeError, match="boom"):
            with VideoWriter(tmp_path / "x.mp4", width=W, height=H,
                             background=background) as vw:
                vw.write(frame)
                raise RuntimeError("boom")
    with pytest.raises(ValueError, match="expected"):
        write_video(tmp_path / "y.mp4", [frame, frame[:, :-2]])
    assert list(tmp_path.iterdir()) == []
    assert write_video(tmp_path / "z.mp4", (frame for _ in range(3)), fps=10) == 3
    assert len(decode(tmp_path / "z.mp4")[1]) == 3


def test_background_encoder_errors_reach_the_caller(tmp_path, monkeypatch):
    vw = VideoWriter(tmp_path / "e.mp4", width=W, height=H, background=True)

    def fail(frame):
        raise OSError("disk full")

    monkeypatch.setattr(vw, "_encode", fail)
    vw.write(np.zeros((H, W, 3), np.uint8))
    with pytest.raises(OSError, match="disk full"):
        for _ in range(50):
            vw.write(np.zeros((H, W, 3), np.uint8))
        vw.close()
    vw.abort()
    assert list(tmp_path.iterdir()) == []


def test_no_gl_backend_is_a_one_line_error():
    code = (
        "import mujoco\n"
        "from replay.video import FrameRenderer, RenderError\n"
        "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body name=\"b\"/>"
        "</worldbody></mujoco>')\n"
        "try:\n"
        "    FrameRenderer(m, 64, 48, camera='follow', robot_body='b')\n"
        "except RenderError as e:\n"
        "    print(e)\n"
        "else:\n"
        "    print('no error')\n")
    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    msg = out.stdout.strip()
    assert "\n" not in msg and "MUJOCO_GL" in msg and "libosmesa6" in msg, msg
    assert issubclass(RenderError, RuntimeError)


def test_long_trail_is_decimated_within_the_scene(tmaze):
    xy = np.stack([np.linspace(0, 0.02, 2500), np.linspace(0, 0.3, 2500), np.full(2500, 1.5)], 1)
    for limit in (1000, 20000):
        with FrameRenderer(tmaze.model, W, H, camera="follow", max_trail_points=limit,
                           trail_spacing_px=0, rays=False, overlay=False) as fr:
            fr.render(xy[0])
            base = fr._scn.ngeom  # the scene with a one-point (no) trail
            for q in xy[1:-1]:
                fr.trace(q)
            fr.render(xy[-1])
            scn = fr._scn
            segments = scn.ngeom - base
            if limit >= 2500:
                assert segments == 2499  # one per step
            else:
                assert limit // 2 <= segments <= limit  # every 2**k-th point
            assert scn.ngeom <= scn.maxgeom


def test_wheeled_robot_renders(trials):
    trial = trials["wheels"]
    with FrameRenderer(trial.model, W, H, camera="follow") as fr:
        img = fr.render(trial.qpos[0])
    assert img.std() > 20
    img, fr = render_at(trial, 5, size=(W, H))
    (u, v), = fr.view.project([[*robot_xy(trial, 5), 0.03]], W, H)
    xs, ys = blob_near(green(img), (u, v), 20)
    assert len(xs) > 10 and abs(xs.mean() + 0.5 - u) < 3 and abs(ys.mean() + 0.5 - v) < 3


def test_annotations_from_a_log(tmaze):
    ann = tmaze.ann
    assert ann.control_dt == 0.032 and ann.label == "epoch right"
    assert [k for _, k, _ in ann.events] == ["junction", "goal", "end"]
    junction = ann.events[0][0]
    assert ann.turns(junction - 1) == "" and ann.turns(junction) == "R"
    assert set(ann.neurons) >= {"motor", "control"} and "task" not in ann.neurons
    assert ann.neurons["control"].shape == (500, 2) and ann.ir.shape == (500, 8)
    assert [g for g, _ in ann.panel_groups()] == ["control", "motor"]
    plain = Annotations(0.032, [(10, "junction", "L:"), (20, "junction", "R:L"),
                                (25, "goal", "LR"), (30, "collision", "")],
                        {"control": np.zeros((40, 2)), "task": np.ones((40, 2))}, "task set 3")
    assert plain.turns(19) == "L" and plain.turns(40) == "LR" and plain.goal(25) == "LR"
    assert [g for g, _ in plain.panel_groups()] == ["control", "task"]
    names, values = plain.overlay(30, 40)
    assert names.split("\n") == ["step", "time", "trial", "turns", "goal", "contacts"]
    assert values.split("\n") == ["30 / 40", "0.96 s", "task set 3", "LR", "LR", "1"]
    with pytest.raises(ValueError, match="kind"):
        Annotations(0.032, [(1, "bump", "")])
