"""Executors that evaluate a generation's chunks: in this process, on a local process pool, or on
a Dask cluster. All three take the same calls and return results in submission order, so the
GA never knows which one ran its trials.
"""
from __future__ import annotations

import functools
import logging
import multiprocessing
import os
import sys
import time
import traceback
from concurrent.futures import CancelledError, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import Callable, Sequence


DEFAULT_CONNECT_TIMEOUT_S = 10.0
NO_WORKER_S = 60.0  # a local Dask cluster left with no worker this long is given up


class PoolError(ValueError):
    """The executor asked for cannot be had (no scheduler at the address, too little memory
    for the workers): bad input, one line naming the fix."""


class WorkerLost(RuntimeError):
    """Workers kept dying; the run folder stays resumable."""


class SchedulerLost(WorkerLost):
    """The Dask scheduler went away mid-run; the run folder stays resumable."""


class WorkerError(RuntimeError):
    """A worker raised; the message carries the worker's traceback."""

    def __init__(self, exc: BaseException):
        tb = "".join(traceback.format_exception(exc))
        cause = exc.__cause__  # concurrent.futures keeps the worker's own traceback here
        if cause is not None and "Traceback" in str(cause):
            tb = str(cause).strip() + "\n"
        super().__init__(f"a worker raised {type(exc).__name__}: {exc}\n{tb}")


def numerics() -> dict[str, str]:
    """:func:`_measure_numerics` of this process, measured once (a copy)."""
    return dict(_measure_numerics())


@functools.cache
def _measure_numerics() -> dict[str, str]:
    """What decides a trial's last bits besides its seed and the code: MuJoCo's and numpy's
    versions, the CPU features numpy picks its kernels by (an AVX-512 machine takes numpy's own
    exp, sin and cos, another the C library's), and those functions' values on a fixed probe.
    Processes that differ in any of them may compute a trial's last bits differently."""
    import hashlib
    import mujoco
    import numpy as np
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
        cpu = ",".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f))
    except ImportError:  # numpy < 2 keeps them elsewhere; the probe still tells
        cpu = "?"
    x = np.linspace(-40.0, 40.0, 4099)
    probe = hashlib.sha256()
    for y in (np.exp(x), np.sin(x), np.cos(x), np.arctan2(x, x[::-1] + 0.5)):
        probe.update(y.tobytes())
    return {"mujoco": mujoco.__version__, "numpy": np.__version__, "cpu": cpu or "baseline",
            "kernels": probe.hexdigest()[:12]}


def _differing(here: dict[str, str], others: list[dict]) -> list[tuple[str, list[str]]]:
    """Each key of :func:`numerics` on which some of ``others`` differ from ``here``, with
    their values."""
    odd = {key: [str(o.get(key)) for o in others if o.get(key) != here[key]] for key in here}
    return [(key, values) for key, values in odd.items() if values]


def numerics_mismatch(here: dict[str, str], workers: dict[str, dict[str, str]]) -> str | None:
    """One line naming what the workers (address -> :func:`numerics`) and this process do not
    share, or None when all compute alike."""
    differ = [f"{key} {here[key]} here, {' or '.join(sorted(set(odd)))} on {len(odd)} of "
              f"{len(workers)} workers" for key, odd in _differing(here, list(workers.values()))]
    if not differ:
        return None
    return ("the Dask workers do not all compute alike: " + "; ".join(differ) + ". The same "
            "seed may then not give the same results byte for byte; for that, use workers of "
            "one CPU type with the same install (README, Determinism)")


def numerics_changed(saved: dict[str, str], here: dict[str, str]) -> str | None:
    """What differs between the :func:`numerics` a run's checkpoint was written with and this
    process's ("cpu X86_V4 then, X86_V3 now"), or None."""
    differ = [f"{key} {odd[0]} then, {here[key]} now" for key, odd in _differing(here, [saved])]
    return "; ".join(differ) or None


def memory_available_mb() -> float:
    """MemAvailable from /proc/meminfo (Linux), else physical memory."""
    try:
        for line in open("/proc/meminfo"):
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20


def worker_memory_mb(batch_size: int, steps: int) -> float:
    """Peak memory one worker needs (MB): Python, MuJoCo and numpy, plus per robot of a batch its
    MuJoCo data and pre-drawn noise. Fitted to khepera bench: 117 MB with 80 robots, 187 MB with
    240 robots, 500 steps each."""
    return 82.0 + batch_size * (0.4 + (steps + 1) * 80 / 2**20)


def check_memory(workers: int, per_worker_mb: float) -> str:
    """A line stating the memory the run needs; refuses more workers than memory holds."""
    avail = memory_available_mb()
    need = workers * per_worker_mb
    if need > avail:
        raise PoolError(f"{workers} workers need about {need:,.0f} MB ({per_worker_mb:.0f} MB "
                         f"each) but {avail:,.0f} MB is available: use --workers "
                         f"{max(1, int(avail // per_worker_mb))} or fewer")
    return (f"{workers} worker{'s' if workers > 1 else ''} x about {per_worker_mb:.0f} MB "
            f"({avail:,.0f} MB available)")


def _die_with_parent() -> None:
    """Worker initializer: on Linux, have the kernel kill this worker when the main process
    dies (a SIGKILLed run must not leave workers behind)."""
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
    except (OSError, AttributeError):
        pass


class _Closing:
    """``with make_pool(...) as pool:`` closes the pool at the end."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialPool(_Closing):
    """Everything in this process (``--workers 1``)."""

    name = "serial"
    workers = 1

    def map(self, fn: Callable, calls: Sequence[tuple], progress: Callable | None = None) -> list:
        out = []
        for args in calls:
            try:
                out.append(fn(*args))
            except Exception as e:
                raise WorkerError(e) from e
            if progress is not None:
                progress(1)
        return out

    def close(self) -> None:
        pass


class LocalPool(_Closing):
    """A process pool of ``workers`` processes (spawned, so no state leaks in from the parent).
    A worker that dies takes the pool with it: the calls are run again on a fresh pool, up to
    ``retries`` times."""

    name = "local"

    def __init__(self, workers: int, retries: int = 2):
        self.workers, self.retries = workers, retries
        self._ctx = multiprocessing.get_context("spawn")
        self._pool = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(self.workers, mp_context=self._ctx,
                                             initializer=_die_with_parent)
        return self._pool

    def map(self, fn: Callable, calls: Sequence[tuple], progress: Callable | None = None) -> list:
        for attempt in range(self.retries + 1):
            try:
                futures = [self._executor().submit(fn, *args) for args in calls]
                if progress is not None:
                    for _ in as_completed(futures):
                        progress(1)
                return [f.result() for f in futures]
            except BrokenProcessPool:  # a worker died: a fresh pool evaluates it all again
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
            except Exception as e:
                raise WorkerError(e) from e
        raise WorkerLost(f"a worker process died {self.retries + 1} times in one generation; "
                         f"the run folder is resumable (--resume)")

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskPool(_Closing):
    """Dask distributed: ``scheduler`` is ``tcp://HOST:PORT`` of a running scheduler, or
    ``local`` for a LocalCluster of ``workers`` single-threaded worker processes. A scheduler
    that does not answer within ``connect_timeout`` seconds is a :class:`PoolError`; one lost
    mid-run (no reconnection within that time) a :class:`SchedulerLost`."""

    name = "dask"

    def __init__(self, scheduler: str, workers: int, retries: int = 2,
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S):
        from dask.distributed import Client, LocalCluster
        self._cluster = None
        self.retries, self.scheduler = retries, scheduler
        if scheduler == "local":
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            self.client = Client(self._cluster)
        else:
            # a lost scheduler is reported in one line (SchedulerLost), not by the client's
            # logged tracebacks of its attempts to reconnect
            self._client_log = logging.getLogger("distributed.client")
            self._client_level = self._client_log.level
            self._client_log.setLevel(logging.CRITICAL)
            try:
                self.client = Client(scheduler, timeout=f"{connect_timeout}s")
            except (OSError, TimeoutError, ValueError, TypeError) as e:
                reason = " ".join(str(e).split()) or type(e).__name__
                raise PoolError(
                    f"--scheduler {scheduler}: no Dask scheduler answered within "
                    f"{connect_timeout:g} s ({reason}); start one there (dask scheduler, then "
                    f"dask worker {scheduler}), correct the address (tcp://HOST:PORT), give a "
                    f"longer --connect-timeout, or leave out --scheduler to use local worker "
                    f"processes") from None
            finally:
                if not hasattr(self, "client"):
                    self._client_log.setLevel(self._client_level)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        mismatch = None if scheduler == "local" else numerics_mismatch(
            numerics(), self.client.run(numerics))
        if mismatch:
            print(f"khepera: warning: {mismatch}", file=sys.stderr)

    def map(self, fn: Callable, calls: Sequence[tuple], progress: Callable | None = None) -> list:
        from distributed.scheduler import KilledWorker
        futures = [self.client.submit(fn, *args, pure=False, retries=self.retries)
                   for args in calls]
        try:
            self._wait(futures, progress)
            return self.client.gather(futures)
        except WorkerLost:
            raise
        except KilledWorker as e:
            raise WorkerLost(f"Dask workers kept dying on one task ({e}); the run folder is "
                             f"resumable (--resume)") from None
        except Exception as e:
            if self.client.status != "running" or isinstance(e, CancelledError):
                raise SchedulerLost(f"the Dask scheduler {self.scheduler} was lost mid-"
                                    f"generation; the run folder is resumable (--resume)") from None
            raise WorkerError(e) from e

    def _wait(self, futures, progress: Callable | None) -> None:
        """Until every future is done, telling ``progress`` of each. A local cluster whose
        nannies stopped restarting their dying workers (seen under heavy load: no worker left,
        the tasks queued for ever) is a :class:`WorkerLost` after ``NO_WORKER_S``."""
        from distributed import wait
        pending, since = list(futures), None
        while pending:
            try:
                wait(pending, timeout=2.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                pass
            # one look at each future: one that finished between two looks would go untold
            still = [f for f in pending if not f.done()]
            if progress is not None:
                for _ in range(len(pending) - len(still)):
                    progress(1)
            pending = still
            if self._cluster is None or not pending:
                continue
            if self.client.scheduler_info().get("workers"):
                since = None
            elif since is None:
                since = time.monotonic()
            elif time.monotonic() - since > NO_WORKER_S:
                raise WorkerLost(f"the local Dask cluster has had no worker for {NO_WORKER_S:g} "
                                 f"s: its workers kept dying and were not restarted; the run "
                                 f"folder is resumable (--resume)")

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:  # noqa: BLE001  (a lost scheduler: nothing left to close)
            pass
        if self._cluster is not None:
            self._cluster.close()
        else:
            self._client_log.setLevel(self._client_level)


def make_pool(workers: int | None, scheduler: str | None,
              connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S):
    """The executor a command line asks for: ``--scheduler`` picks Dask, else ``--workers``
    processes (default: one per core; 1 runs in this process)."""
    workers = workers or os.cpu_count() or 1
    if scheduler:
        return DaskPool(scheduler, workers, connect_timeout=connect_timeout)
    return SerialPool() if workers == 1 else LocalPool(workers)


def pool_factory(workers: int | None = None, scheduler: str | None = None,
                 connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S) -> Callable:
    """What a study opens a fresh pool with, for each run and analysis: :func:`make_pool` of
    these options, called with no argument."""
    return functools.partial(make_pool, workers, scheduler, connect_timeout)
