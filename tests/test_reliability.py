"""Faults injected for real: SIGKILL of the main process at many points, workers that die or
raise, simulations that go unstable, and files read while being written."""
import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_helper import khepera
from evolve.records import table_rows

RUN = ["evolve", "smoke", "--generations", 5, "--quiet"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "run"
    khepera(*RUN, "--workers", 1, "--out", out)
    return out


def rows(path: Path) -> int:
    try:
        return len(path.read_text().splitlines()) - 1
    except FileNotFoundError:
        return 0


def kill_when(args, out: Path, ready, delay: float, workers: int) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "evolve.cli", *map(str, args), "--out",
                             str(out), "--workers", str(workers)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not ready() and proc.poll() is None:
        time.sleep(0.02)
    time.sleep(delay)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


# (name, when to kill, extra delay, workers): every point must leave a resumable folder
TIMED = [
    ("while starting", lambda out: True, 0.6, 1),
    ("during generation 0", lambda out: (out / "config.toml").exists(), 0.3, 1),
    ("mid generation 2", lambda out: rows(out / "history.csv") >= 2, 0.1, 2),
    ("mid generation 3", lambda out: rows(out / "history.csv") >= 3, 0.05, 1),
    ("during the last episodes", lambda out: rows(out / "history.csv") >= 5, 0.0, 1),
]


@pytest.mark.parametrize("name,ready,delay,workers", TIMED, ids=[t[0] for t in TIMED])
def test_sigkill_at_a_moment_then_resume(reference, tmp_path, name, ready, delay, workers):
    out = tmp_path / "run"
    kill_when(RUN, out, lambda: ready(out), delay, workers)
    khepera(*RUN, "--workers", 1, "--out", out, "--resume")
    assert (out / "history.csv").read_bytes() == (reference / "history.csv").read_bytes()
    assert (out / "best.json").read_bytes() == (reference / "best.json").read_bytes()
    assert table_rows(out / "run.sqlite") == table_rows(reference / "run.sqlite"), \
        "run.sqlite of the killed and resumed run equals the uninterrupted one's, row for row"


@pytest.mark.parametrize("fault", ["die-in-checkpoint@1", "die-in-checkpoint@3",
                                   "die-after-checkpoint@2"])
def test_sigkill_during_the_checkpoint_write_then_resume(reference, tmp_path, fault):
    out = tmp_path / "run"
    r = khepera(*RUN, "--workers", 1, "--out", out, check=False, env={"KHEPERA_FAULT": fault})
    assert r.returncode == -signal.SIGKILL
    assert not (out / "checkpoint.npz").exists() or rows(out / "history.csv") < 5
    khepera(*RUN, "--workers", 1, "--out", out, "--resume")
    assert (out / "history.csv").read_bytes() == (reference / "history.csv").read_bytes()
    assert table_rows(out / "run.sqlite") == table_rows(reference / "run.sqlite")


@pytest.mark.parametrize("executor", [[], ["--scheduler", "local"]], ids=["local", "dask"])
def test_a_worker_killed_mid_evaluation_changes_nothing(reference, tmp_path, executor):
    out = tmp_path / "run"
    marker = tmp_path / "died"
    khepera(*RUN, "--workers", 2, *executor, "--out", out,
            env={"KHEPERA_FAULT": f"die-once@2:{marker}"})
    assert marker.exists(), "a worker did die"
    assert (out / "history.csv").read_bytes() == (reference / "history.csv").read_bytes()


@pytest.mark.parametrize("executor", [[], ["--scheduler", "local"]], ids=["local", "dask"])
def test_a_worker_that_keeps_dying_ends_the_run_cleanly(tmp_path, executor):
    out = tmp_path / "run"
    t = time.time()
    r = khepera(*RUN, "--workers", 2, *executor, "--out", out, check=False,
                env={"KHEPERA_FAULT": "die@1"})
    assert r.returncode != 0 and time.time() - t < 200
    assert "resumable" in r.stderr
    assert rows(out / "history.csv") == 1 and (out / "checkpoint.npz").exists()
    khepera(*RUN, "--workers", 1, "--out", out, "--resume")  # and it resumes
    assert rows(out / "history.csv") == 5


def test_a_worker_exception_reaches_the_user_with_its_traceback(tmp_path):
    r = khepera(*RUN, "--workers", 2, "--out", tmp_path / "run", check=False,
                env={"KHEPERA_FAULT": "raise@1"})
    assert r.returncode == 1
    assert "Traceback" in r.stderr and "injected_fault" in r.stderr and "khepera_faults" in r.stderr
    assert "fault injected by KHEPERA_FAULT" in r.stderr


def test_an_internal_bug_shows_its_traceback_and_exit_1(tmp_path):
    """Not bad input: the traceback, a line saying it is a bug to report, exit 1."""
    r = khepera(*RUN, "--workers", 1, "--out", tmp_path / "run", check=False,
                env={"KHEPERA_FAULT": "bug@1"})
    assert r.returncode == 1, r.stderr
    assert "Traceback" in r.stderr and "ValueError: an internal error injected" in r.stderr
    assert "this is a bug in khepera-mj" in r.stderr.splitlines()[-1]
    assert "report it" in r.stderr


@contextlib.contextmanager
def dask_cluster(*worker_envs: dict):
    """A real Dask scheduler on a free local port and one single-threaded worker process per
    environment given (added to this one's); yields the address and the scheduler process."""
    dask = Path(sys.executable).parent / "dask"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    scheduler = subprocess.Popen([str(dask), "scheduler", "--port", str(port),
                                  "--no-dashboard"], stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
    workers = [subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads",
                                 "1", "--no-dashboard"], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True,
                                env={**os.environ, **env}) for env in worker_envs]
    try:
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(len(worker_envs), timeout=60)
        yield address, scheduler
    finally:
        for p in (scheduler, *workers):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def test_a_lost_scheduler_ends_the_run_resumable_in_one_line(tmp_path):
    out = tmp_path / "run"
    with dask_cluster({}) as (address, scheduler):
        run = subprocess.Popen([sys.executable, "-m", "evolve.cli", "evolve", "smoke",
                                "--generations", "100", "--quiet", "--out", str(out),
                                "--scheduler", address, "--connect-timeout", "3"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 120
        while time.time() < deadline and rows(out / "history.csv") < 2 and run.poll() is None:
            time.sleep(0.05)
        assert rows(out / "history.csv") >= 2, run.stderr.read() if run.poll() else "too slow"
        os.killpg(scheduler.pid, signal.SIGKILL)  # mid-run
        _, err = run.communicate(timeout=120)
    assert run.returncode == 1, err
    assert "Traceback" not in err and "warning" not in err  # one worker computes like itself
    last = err.strip().splitlines()[-1]
    assert address in last and "lost" in last and "resumable" in last
    done = rows(out / "history.csv")
    assert 2 <= done < 100
    khepera("evolve", "--out", out, "--resume", "--generations", done + 1, "--workers", 1,
            "--quiet")
    assert rows(out / "history.csv") == done + 1


def test_an_unstable_trial_is_scored_failed_and_counted(reference, tmp_path):
    out = tmp_path / "run"
    khepera(*RUN, "--workers", 2, "--out", out, env={"KHEPERA_FAULT": "nan@1:0:0:0:10"})
    lines = (out / "history.csv").read_text().splitlines()
    col = lines[0].split(",").index("unstable_trials")
    assert [line.split(",")[col] for line in lines[1:]] == ["0", "1", "0", "0", "0"]


def test_readers_never_see_half_a_file(tmp_path):
    import json
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "evolve.cli", *map(str, RUN), "--workers",
                             "1", "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    reads = 0
    while proc.poll() is None:
        for name in ("best.json", "history.csv", "post_eval.json"):
            try:
                text = (out / name).read_text()
            except FileNotFoundError:
                continue
            if name.endswith(".json"):
                json.loads(text)  # complete JSON, every time
            else:
                assert text.endswith("\n") and all(line.count(",") == text.count(",")
                                                   // len(text.splitlines())
                                                   for line in text.splitlines())
            reads += 1
    assert proc.returncode == 0 and reads > 10


def test_too_many_workers_for_the_memory_is_refused(tmp_path):
    r = khepera("evolve", "smoke", "--workers", 1000000, "--out", tmp_path / "run", check=False)
    assert r.returncode == 2 and "MB" in r.stderr and "--workers" in r.stderr
    assert not (tmp_path / "run").exists()


def test_killing_the_main_process_leaves_no_worker_behind(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "evolve.cli", *map(str, RUN), "--workers",
                             "2", "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and rows(out / "history.csv") < 1:
        time.sleep(0.05)

    def workers():
        found = []
        for pid in os.listdir("/proc"):
            try:
                stat = open(f"/proc/{pid}/stat").read()
                cmd = open(f"/proc/{pid}/cmdline", "rb").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == proc.pid and b"spawn_main" in cmd:
                found.append(int(pid))
        return found

    children = workers()
    assert children, "the run has worker processes"
    proc.kill()  # SIGKILL: no chance to clean up
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(os.path.exists(f"/proc/{c}") for c in children):
        time.sleep(0.1)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert not alive, f"workers {alive} outlived the main process"


def _sleep_then(x):
    time.sleep(30)
    return x


def test_a_local_dask_cluster_left_with_no_worker_ends_the_generation(monkeypatch):
    """Under heavy load the nannies of a local cluster can stop restarting workers that keep
    dying, leaving tasks queued for ever: a real cluster whose workers are all retired
    mid-map ends it as a lost worker (resumable), not a hang."""
    import threading
    from evolve import pool as pool_mod
    monkeypatch.setattr(pool_mod, "NO_WORKER_S", 3.0)
    with pool_mod.DaskPool("local", 1) as pool:
        threading.Timer(2.0, lambda: pool._cluster.scale(0)).start()
        t = time.time()
        with pytest.raises(pool_mod.WorkerLost, match="no worker for 3 s"):
            pool.map(_sleep_then, [(1,), (2,)])
        assert time.time() - t < 25


def best_cpu_feature() -> str:
    """numpy's best kernels on this CPU: a process with them switched off
    (NPY_DISABLE_CPU_FEATURES) stands for one on another CPU type."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    return [f for f in __cpu_dispatch__ if __cpu_features__.get(f)][-1]


def test_workers_that_compute_differently_are_named_in_one_warning(tmp_path):
    # the run goes on, its results valid but not byte for byte those of another cluster
    best = best_cpu_feature()
    with dask_cluster({}, {"NPY_DISABLE_CPU_FEATURES": best}) as (address, _):
        r = khepera("evolve", "smoke", "--generations", 1, "--quiet", "--out", tmp_path / "run",
                    "--scheduler", address)
    warning = [line for line in r.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1, r.stderr
    # this process's features, the best among them, against a worker's without it
    assert best in warning[0].split("cpu ")[1].split(" here")[0], warning[0]
    assert "on 1 of 2 workers" in warning[0]
    assert rows(tmp_path / "run" / "history.csv") == 1


def test_a_run_resumed_where_numpy_computes_differently_says_so(tmp_path):
    out = tmp_path / "run"
    khepera("evolve", "smoke", "--generations", 1, "--quiet", "--out", out)
    same = khepera("evolve", "--out", out, "--resume", "--generations", 2, "--quiet")
    assert "warning" not in same.stderr
    best = best_cpu_feature()
    moved = khepera("evolve", "--out", out, "--resume", "--generations", 3, "--quiet",
                    env={"NPY_DISABLE_CPU_FEATURES": best})
    warning = [line for line in moved.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1, moved.stderr
    assert "generations 0-1" in warning[0]
    assert best in warning[0].split("cpu ")[1].split(" then")[0], warning[0]
    assert rows(out / "history.csv") == 3
