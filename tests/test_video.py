"""replay.video: real off-screen renders and real MP4 files, decoded back with PyAV."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import subprocess  # noqa: E402
import sys  # noqa: E402

import av  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from khepera_mj.sim import make_scene  # noqa: E402
from replay.video import (FrameRenderer, RenderError, VideoWriter, render_trajectory,  # noqa: E402
                          write_video)

W, H = 320, 240


@pytest.fixture(scope="module")
def model():
    return make_scene("eight-goal", "planar").model


@pytest.fixture(scope="module")
def qpos_seq(model):
    """A planar robot driving 0.3 m up the start corridor while turning a little."""
    assert model.nq == 3
    t = np.linspace(0.0, 1.0, 24)
    return np.stack([0.01 * np.sin(3 * t), 0.3 * t, np.pi / 2 + 0.4 * t], axis=1)


def decode(path):
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        info = (s.codec_context.name, s.width, s.height, s.format.name)
        frames = [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]
    return info, frames


def test_mp4_decodes_to_the_frames_rendered(model, qpos_seq, tmp_path):
    path = tmp_path / "trial.mp4"
    n = render_trajectory(model, qpos_seq, path, fps=30, size=(W, H), every=2, progress=False)
    assert n == 12
    (codec, w, h, pix), frames = decode(path)
    assert (codec, w, h, pix) == ("h264", W, H, "yuv420p")
    assert len(frames) == n and frames[0].shape == (H, W, 3)
    assert all(f.std() > 20 for f in frames)  # not blank
    moved = np.abs(frames[0].astype(int) - frames[-1]).sum(axis=2) > 60
    assert moved.sum() > 50  # the robot moved 0.3 m (about 20 px) and left a trail
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trial.mp4"]  # no temporary left


def test_same_qpos_same_frame_and_cameras_differ(model, qpos_seq):
    with FrameRenderer(model, W, H, camera="top") as top:
        a, b = top.render(qpos_seq[5]), top.render(qpos_seq[5])
        assert a.shape == (H, W, 3) and a.dtype == np.uint8
        np.testing.assert_array_equal(a, b)
        top.reset()
        for q in qpos_seq[:5]:
            top.trace(q)
        c = top.render(qpos_seq[5])
    with FrameRenderer(model, W, H, camera="follow") as follow:
        d, e = follow.render(qpos_seq[5]), follow.render(qpos_seq[5])
    np.testing.assert_array_equal(d, e)
    assert d.std() > 20
    assert np.abs(d.astype(int) - a).mean() > 10  # a close view, not the whole maze
    assert not np.array_equal(a, c)  # c has a trail


def test_trail_draws_the_path(model, qpos_seq):
    frames = {}
    for trail in (True, False):
        with FrameRenderer(model, W, H, trail=trail) as fr:
            for q in qpos_seq[:-1]:
                fr.trace(q)
            frames[trail] = fr.render(qpos_seq[-1]).astype(int)
    changed = np.abs(frames[True] - frames[False]).sum(axis=2) > 60
    assert changed.sum() > 20  # a line of pixels along the 0.3 m path
    blue = frames[True][changed]
    assert (blue[:, 2] > blue[:, 0] + 60).mean() > 0.8  # drawn in blue


def test_sizes_refused(model, qpos_seq, tmp_path):
    with pytest.raises(ValueError, match="even"):
        VideoWriter(tmp_path / "odd.mp4", width=321, height=240)
    with pytest.raises(ValueError, match="even"):
        render_trajectory(model, qpos_seq, tmp_path / "odd.mp4", size=(320, 241), progress=False)
    with pytest.raises(ValueError, match="offwidth"):
        FrameRenderer(model, 2000, 480)
    with pytest.raises(ValueError, match="offheight"):
        FrameRenderer(model, 640, 2000)
    assert list(tmp_path.iterdir()) == []


def test_writer_removes_its_file_on_error(tmp_path):
    frame = np.zeros((H, W, 3), np.uint8)
    with pytest.raises(RuntimeError, match="boom"):
        with VideoWriter(tmp_path / "x.mp4", width=W, height=H) as vw:
            vw.write(frame)
            raise RuntimeError("boom")
    with pytest.raises(ValueError, match="expected"):
        write_video(tmp_path / "y.mp4", [frame, frame[:, :-2]])
    assert list(tmp_path.iterdir()) == []
    assert write_video(tmp_path / "z.mp4", (frame for _ in range(3)), fps=10) == 3
    assert len(decode(tmp_path / "z.mp4")[1]) == 3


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
                         timeout=60)
    assert out.returncode == 0, out.stderr
    msg = out.stdout.strip()
    assert "\n" not in msg and "MUJOCO_GL" in msg and "libosmesa6" in msg, msg
    assert issubclass(RenderError, RuntimeError)


def test_long_trail_is_decimated_within_the_scene(model):
    xy = np.stack([np.linspace(0, 0.02, 2500), np.linspace(0, 0.3, 2500), np.full(2500, 1.5)], 1)
    for limit in (1000, 20000):
        with FrameRenderer(model, W, H, max_trail_points=limit) as fr:
            fr.render(xy[0])
            base = fr._renderer.scene.ngeom  # the scene with a one-point (no) trail
            for q in xy[1:-1]:
                fr.trace(q)
            fr.render(xy[-1])
            scn = fr._renderer.scene
            segments = scn.ngeom - base
            if limit >= 2500:
                assert segments == 2499  # one per step
            else:
                assert limit // 2 <= segments <= limit - 1  # every 2**k-th point
            assert scn.ngeom <= scn.maxgeom


def test_wheeled_robot_renders(tmp_path):
    scene = make_scene("eight-goal", "wheels")
    q0 = scene.model.key("start").qpos
    with FrameRenderer(scene.model, W, H, camera="follow") as fr:
        img = fr.render(q0)
    assert img.std() > 20
