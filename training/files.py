"""Training's files: models, JSON records and the learning-curve PNG, each written atomically.

Every writer goes through ``conclave_env.io`` (a temporary file beside the target, then
``os.replace``), so a killed run leaves the previous file or the new one, never a torn one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from conclave_env.io import atomic_write, atomic_write_json

MODEL_FILE = "model.zip"
BEST_MODEL_FILE = "best_model.zip"
BEST_JSON = "best_model.json"
CONFIG_JSON = "config.json"
TRAINING_JSON = "training.json"
REWARD_PLOT = "reward.png"
CHECKPOINT_DIR = "checkpoints"
TENSORBOARD_DIR = "tensorboard"


def save_model_atomic(model: Any, path: Path) -> Path:
    """``model.save`` into a temporary file beside ``path``, then rename it into place."""
    return atomic_write(path, model.save)


def write_json_atomic(data: Any, path: Path) -> Path:
    """JSON (non-JSON values as their repr) written to a temporary file, then renamed."""
    return atomic_write_json(path, data, indent=2, default=repr, allow_nan=False)


def plot_rewards(
    episodes: list[dict], path: Path, title: str = "", evaluations: list[dict] | None = None
) -> Path:
    """PNG of episode reward against training timesteps, with periodic evaluations if any."""
    fig, ax = _figure()
    if episodes:
        x = np.array([e["timesteps"] for e in episodes])
        y = np.array([e["reward"] for e in episodes])
        ax.plot(x, y, ".", alpha=0.4, label="episode reward")
        w = max(1, min(20, len(y) // 5))
        if w > 1:
            smooth = np.convolve(y, np.ones(w) / w, mode="valid")
            ax.plot(x[w - 1 :], smooth, "-", label=f"mean of {w} episodes")
    if evaluations:
        ax.plot(
            [e["timesteps"] for e in evaluations],
            [e["mean_reward"] for e in evaluations],
            "s-",
            label="evaluation (deterministic)",
        )
    if episodes or evaluations:
        ax.axhline(0.0, color="grey", lw=0.8, ls="--", label="honest policy (0)")
        ax.legend(loc="best")
    else:
        ax.text(0.5, 0.5, "no episode finished", ha="center", va="center", transform=ax.transAxes)
    return _save(fig, ax, path, "training timesteps (rounds)", "episode reward", title)


def plot_search(curve: list[dict], path: Path, title: str = "") -> Path:
    """PNG of a policy search's curve (training.json's ``iterations``, training/search.py):
    the mean policy's score, the elite's and the population's, against rounds played."""
    fig, ax = _figure()
    x = [c["timesteps"] for c in curve]
    for key, label, style in (
        ("mean_policy_score", "the search's mean policy", "s-"),
        ("elite_score", "elite (mean of the best candidates)", "^--"),
        ("population_score", "population (mean of all candidates)", ".:"),
    ):
        ax.plot(x, [c[key] for c in curve], style, label=label)
    ax.axhline(0.0, color="grey", lw=0.8, ls="--", label="honest policy (0)")
    ax.legend(loc="best")
    return _save(
        fig, ax, path, "rounds played (all candidates)", "score: mean episode return", title
    )


def _figure():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _save(fig, ax, path: Path, xlabel: str, ylabel: str, title: str) -> Path:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return atomic_write(path, lambda fh: fig.savefig(fh, format="png"))
