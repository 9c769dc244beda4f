"""What the commands share: the usage error, what a command says, number options, output
file names."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, as for every other bad input
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def say(args, *lines, file=None) -> None:
    """What a command reports: hidden only by --quiet --quiet (or --silent)."""
    if getattr(args, "quiet", 0) < 2:
        for line in lines:
            print(line, file=file or sys.stdout, flush=file is sys.stderr)


def at_least(low, kind=int):
    """An argparse type: a number >= ``low``."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not value >= low:
            raise argparse.ArgumentTypeError(
                f"{text!r}: expected {'an integer' if kind is int else 'a number'} >= {low:g}")
        return value
    parse.__name__ = kind.__name__
    return parse


POSITIVE, NONNEGATIVE = at_least(1), at_least(0)


def check_out(path: str | None, suffix: str, option: str) -> None:
    """An output file's name: the extension of what is written there, in a folder that is."""
    if path is None:
        return
    if Path(path).suffix.lower() != suffix:
        raise UsageError(f"{option} {path}: this writes a {suffix} file; give a name ending in "
                         f"{suffix}")
    if not Path(path).resolve().parent.is_dir():
        raise UsageError(f"{path}: folder {Path(path).parent} does not exist")
