"""The ``khepera`` command line: the top layer, over the Python API of ``evolve``, ``replay``
and ``khepera_mj``. Each subcommand is a small function that turns options into API calls; bad
input (a config, controller file, log, maze or option) ends in one line on stderr naming the
problem and the fix, and exit status 2, with nothing written (set KHEPERA_DEBUG=1 for the
traceback). A run stopped by its workers or scheduler says so in one line, exit 1, and stays
resumable; anything else is a bug: its traceback, exit 1."""
# The package: parser.py (the commands and their options), runs.py (maze, demo, evolve,
# reproduce, beyond, bench, runs), analyze.py, trials.py (render, view, replay), common.py (what
# they share); here, main: the errors and their exit statuses.
from __future__ import annotations

import errno
import os
import sys
import traceback

# Off-screen rendering needs a GL back end chosen before mujoco is imported; EGL works headless
# (set MUJOCO_GL=osmesa, or glfw on a desktop, to choose another).
os.environ.setdefault("MUJOCO_GL", "egl")

from khepera_mj import maze  # noqa: E402
from khepera_mj.controller import ControllerFileError  # noqa: E402
from khepera_mj.registry import RegistryError  # noqa: E402
from replay.log import LogError  # noqa: E402
from replay.video import RenderError  # noqa: E402
from replay.viewer import NoDisplayError  # noqa: E402
from evolve import config as config_mod  # noqa: E402
from evolve.cli.common import UsageError  # noqa: E402
from evolve.cli.parser import build_parser  # noqa: E402
from evolve.pool import PoolError, WorkerError, WorkerLost  # noqa: E402
from evolve.records import RecordsError  # noqa: E402
from evolve.run import RunError  # noqa: E402

__all__ = ["main", "build_parser", "UsageError"]

NEGATIVE_VALUED = ("--range", "--gamma")  # take values such as -10,10 that look like options


def _join_negative_values(argv: list[str]) -> list[str]:
    out, i = [], 0
    while i < len(argv):
        if argv[i] in NEGATIVE_VALUED and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


# The project's own input errors: one line, exit 2 (a config, controller file, log, maze,
# option, run folder or database, an executor that cannot be had).
# A machine without what a command needs (no GL back end, no display) is refused the same way.
INPUT_ERRORS = (UsageError, config_mod.ConfigError, RunError, maze.MazeError, ControllerFileError,
                LogError, RegistryError, PoolError, RecordsError, NoDisplayError, RenderError)
# A file named on the command line that cannot be used (exit 2), or a full disk (exit 1).
_FILE_ERRNOS = {errno.ENOENT: 2, errno.EACCES: 2, errno.EPERM: 2, errno.EISDIR: 2,
                errno.ENOTDIR: 2, errno.EROFS: 2, errno.ENOSPC: 1, errno.EDQUOT: 1}
BUG = ("khepera: this is a bug in khepera-mj, not a problem with your input: please report it, "
       "with the traceback above and the command line")


def main(argv: list[str] | None = None) -> int:
    try:
        code = _run(argv)
        sys.stdout.flush()  # a reader that went away shows here rather than at exit
        return code
    except BrokenPipeError:  # khepera ... | head: stop quietly, as Unix tools do
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # no second error when Python flushes at exit
        return 128 + 13  # the status of a process that SIGPIPE ended


def _run(argv: list[str] | None) -> int:
    try:
        argv = _join_negative_values(sys.argv[1:] if argv is None else list(argv))
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as e:  # --help, --version
            return e.code if isinstance(e.code, int) else 0
        return args.func(args)
    except BrokenPipeError:
        raise
    except WorkerError as e:  # a bug or a fault in a worker: its traceback, exit 1
        print(f"error: {e}", file=sys.stderr)
        return 1
    except INPUT_ERRORS as e:
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except WorkerLost as e:  # stopped from outside (workers, scheduler): one line, resumable
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        print(f"error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except OSError as e:
        if os.environ.get("KHEPERA_DEBUG"):
            raise
        if e.errno not in _FILE_ERRNOS or not e.filename:
            traceback.print_exc()
            print(BUG, file=sys.stderr)
            return 1
        print(f"error: {e.filename}: {e.strerror}", file=sys.stderr)
        return _FILE_ERRNOS[e.errno]
    except KeyboardInterrupt:
        print("interrupted: a run folder stays resumable (khepera evolve --out DIR --resume)",
              file=sys.stderr)
        return 130
    except Exception:  # noqa: BLE001  (anything else is ours to fix)
        traceback.print_exc()
        print(BUG, file=sys.stderr)
        return 1


