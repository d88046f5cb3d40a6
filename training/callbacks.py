"""Training callbacks: the run's record, progress bar, checkpoints, TensorBoard scalars and the
best model by periodic evaluation.

The callback class, TrainingRecorder, is in training/sb3/callbacks.py (it subclasses SB3's
BaseCallback); ``recorder`` imports it when a run needs it, so importing this module needs no
SB3. The progress bar's format is here for the policy search too."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

#: tqdm's line with the time left spelled out: ``PPO cav_1 vs conclave: 40%|... 8192/20000 steps
#: [01:40 elapsed, 02:24 left, 81.2 steps/s, reward=0.12]``
BAR_FORMAT = (
    "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {unit}s "
    "[{elapsed} elapsed, {remaining} left, {rate_fmt}{postfix}]"
)


def progress_label(config: dict) -> str:
    """The progress bar's label: what is trained against what (``PPO cav_1 vs conclave``)."""
    return f"{config['algorithm']} {config['attacker']} vs {config['defense']}"


def recorder(
    out: Path,
    record: dict,
    checkpoint_every: int,
    progress: bool,
    evaluate: Callable[[Any], float] | None = None,
    eval_every: int = 0,
):
    """The callback of a run, a TrainingRecorder (training/sb3/callbacks.py: needs SB3)."""
    from training.sb3.callbacks import TrainingRecorder

    return TrainingRecorder(out, record, checkpoint_every, progress, evaluate, eval_every)
