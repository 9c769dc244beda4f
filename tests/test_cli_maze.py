"""`khepera maze` and `khepera demo` through the real console script, and the bad-input suite
of every command: one line on stderr, exit 2, nothing written."""
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import mujoco
from cli_helper import khepera

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "tmaze"


def test_maze_writes_a_loadable_scene(tmp_path):
    out = tmp_path / "m.xml"
    r = khepera("maze", "eight-goal", "--out", str(out))
    assert r.returncode == 0, r.stderr
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.nsensor == 9 and model.key("start").id == 0


def test_the_command_line_and_its_workers_start_without_matplotlib():
    """Every `khepera` call and every spawned worker imports evolve.cli: figures import
    matplotlib where they are drawn, not at start-up (half a second to a second each)."""
    code = ("import sys, evolve.cli, evolve.pool, evolve.beyond; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "[]", r.stdout


def test_maze_bad_input_is_one_line_exit_2(tmp_path):
    for args in (["maze", "nine-goal", "--out", str(tmp_path / "x.xml")],
                 ["maze", "eight-goal", "--width", "0.05", "--out", str(tmp_path / "x.xml")],
                 ["maze", "eight-goal", "--depth", "0", "--out", str(tmp_path / "x.xml")],
                 ["maze", "eight-goal", "--out", str(tmp_path / "no" / "x.xml")]):
        r = khepera(*args, check=False)
        assert r.returncode == 2, args
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error:"), r.stderr
    assert not list(tmp_path.iterdir()), "nothing written"


def test_demo_reaches_every_goal():
    r = khepera("demo", "--maze", "tmaze")
    assert "2/2 robots reached" in r.stdout


def test_bad_command_lines_are_one_line_exit_2(tmp_path):
    missing = tmp_path / "none.json"
    cases = [["evolve", "smoke", "--generations", "x"],
                 ["evolve", "smoke", "--drive", "tracks"],
                 ["evolve", "smoke", "--post-eval-only", "--out", tmp_path / "none"],
                 ["render", missing, "--log", tmp_path / "x.mcap"],
                 ["render", missing],
                 ["replay", missing, "--info"],
                 ["analyze", "task-phase", tmp_path / "none"],
                 ["analyze", "control-phase", tmp_path / "none", "--grid", "x"],
                 ["maze", "tmaze", "--scale", "-1", "--out", tmp_path / "m.xml"],
                 ["frobnicate"],
                 # issue 19: each refused in one line, before anything is written
                 ["render", EXAMPLE, "--steps", 0, "--log", tmp_path / "x.mcap"],
                 ["render", EXAMPLE, "--video", tmp_path / "a.avi"],
                 ["render", EXAMPLE, "--log", tmp_path / "a.txt"],
                 ["render", EXAMPLE, "--video", tmp_path / "v.mp4", "--size", "641x480"],
                 ["render", EXAMPLE, "--video", tmp_path / "v.mp4", "--size", "9000x480"],
                 ["render", EXAMPLE, "--generation", 0, "--log", tmp_path / "x.mcap"],
                 ["render", EXAMPLE / "best.json", "--generation", 0, "--log", tmp_path / "x.mcap"],
                 ["render", EXAMPLE, "--individual", 1, "--log", tmp_path / "x.mcap"],
                 ["replay", missing, "--plot", tmp_path / "p.jpg"],
                 ["analyze", "control-phase", EXAMPLE, "--out", tmp_path / "f.pdf"],
                 ["analyze", "control-phase", EXAMPLE, "--json", tmp_path / "f.txt"],
                 ["analyze", "compare-flat", tmp_path / "none", "--out", tmp_path / "c.png"],
                 ["maze", "tmaze", "--out", tmp_path / "m.txt"],
                 ["bench", "--json", tmp_path / "b.txt"],
                 ["runs", tmp_path / "none"],
                 ["evolve", "smoke", "--out", tmp_path / "s", "--connect-timeout", 0],
                 ["evolve", "smoke", "--out", tmp_path / "s", "--population", 1]]
    with ThreadPoolExecutor(4) as ex:  # each its own process, two at a time per core
        results = list(ex.map(lambda a: khepera(*a, check=False), cases))
    for args, r in zip(cases, results):
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error:"), r.stderr
    assert not any(tmp_path.iterdir()), "nothing written"


def test_an_unreachable_scheduler_is_one_line_naming_it(tmp_path):
    r = khepera("evolve", "smoke", "--out", tmp_path / "run", "--scheduler", "tcp://127.0.0.1:9",
                "--connect-timeout", 1, check=False, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "tcp://127.0.0.1:9" in r.stderr and "--connect-timeout" in r.stderr
    assert "dask scheduler" in r.stderr and not (tmp_path / "run").exists()


def test_a_closed_pipe_ends_quietly():
    """`khepera demo | head -1`: the reader goes away; no BrokenPipeError traceback."""
    p = subprocess.Popen([sys.executable, "-m", "evolve.cli", "demo", "--maze", "tmaze"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # before the command writes its first line
    err = p.stderr.read()
    p.wait(timeout=120)
    assert err == b"" and p.returncode == 141  # 128 + SIGPIPE, as a Unix tool ends


def test_version_names_the_package_mujoco_and_python():
    import platform
    r = khepera("--version")
    assert r.stdout.strip() == (f"khepera-mj 0.1.0, MuJoCo {mujoco.__version__}, Python "
                                f"{platform.python_version()}")


def test_every_option_has_a_help_line_showing_its_default():
    from evolve.cli import build_parser
    parser = build_parser()
    subs = next(a for a in parser._actions if a.dest == "command").choices
    missing = []
    for name, sub in subs.items():
        for action in sub._actions:
            if action.dest == "help":
                continue
            text = action.help or ""
            takes_value = action.nargs != 0
            if not text or (takes_value and action.required is False and "default" not in text):
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
            if action.option_strings and "default" not in text:
                missing.append(f"{name} {'/'.join(action.option_strings)} (no default shown)")
    assert not missing, missing
    r = khepera("render", "--help")
    assert "--generation G" in r.stdout and "(default 0)" in r.stdout
