"""Shared fixtures: scenes are built once per test session (they are cached per process)."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
