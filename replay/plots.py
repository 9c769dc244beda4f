"""Figures drawn with matplotlib (Agg, no screen), each written atomically as PNG."""
from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from khepera_mj.files import atomic_write_bytes  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_fitness(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Best and mean fitness per generation."""
    gens = [r["generation"] for r in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(gens, [r["best"] for r in history], label="best", color="tab:red")
    ax.plot(gens, [r["mean"] for r in history], label="mean", color="tab:blue")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return save_figure(fig, path)
