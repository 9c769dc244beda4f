"""Run the real `khepera` command line in a subprocess, as a user would."""
import os
import subprocess
import sys


def khepera(*args, check=True, env=None, timeout=300):
    """`python -m evolve.cli ARGS...`; with check, fail the test on a non-zero exit."""
    r = subprocess.run([sys.executable, "-m", "evolve.cli", *map(str, args)],
                       capture_output=True, text=True, env=dict(os.environ, **(env or {})),
                       timeout=timeout)
    if check:
        assert r.returncode == 0, r.stderr[-3000:]
    return r
