"""Shared fixtures: scenes are built once per test session (they are cached per process)."""
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions (replay.plots) save, kept to inspect."""
    from replay import plots
    kept = []
    save = plots.save_figure

    def keep(fig, path, dpi=110):
        kept.append(fig)
        return save(fig, path, dpi=40)  # small PNGs: fast

    monkeypatch.setattr(plots, "save_figure", keep)
    return kept
