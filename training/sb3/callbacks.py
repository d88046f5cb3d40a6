"""TrainingRecorder: the SB3 callback that records a run (training/callbacks.py builds it)."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from training.callbacks import BAR_FORMAT, progress_label
from training.files import (
    BEST_JSON,
    BEST_MODEL_FILE,
    CHECKPOINT_DIR,
    CONFIG_JSON,
    TRAINING_JSON,
    save_model_atomic,
    write_json_atomic,
)


class TrainingRecorder(BaseCallback):
    """Episode-reward curve, tqdm progress bar, atomic checkpoints, training.json, steps/s
    and attack statistics in TensorBoard, and every ``eval_every`` timesteps a
    deterministic evaluation (``evaluate(model) -> mean episode reward``) that keeps the
    best model as best_model.zip, with best_model.json and config.json beside it.

    ``record`` is the run's training.json as a dict (its ``config`` written as config.json
    at the start); the callback appends to its lists and rewrites it at every checkpoint."""

    def __init__(
        self,
        out: Path,
        record: dict,
        checkpoint_every: int,
        progress: bool,
        evaluate: Callable[[Any], float] | None = None,
        eval_every: int = 0,
    ) -> None:
        super().__init__(verbose=0)
        self.out = out
        self.record = record  # the run's training.json, updated in place
        self.checkpoint_every = checkpoint_every
        self.progress = progress
        self.evaluate = evaluate
        self.eval_every = eval_every
        self.bar = None
        self.start = time.perf_counter()
        self.last_checkpoint = 0
        self.last_eval = 0
        self.eval_s = 0.0  # wall time of periodic evaluations, left out of steps/s
        self.start_steps = 0
        self.best = -np.inf

    def _on_training_start(self) -> None:
        self.start = time.perf_counter()
        # a resumed run starts past 0: rates and periods count from here
        self.start_steps = self.last_checkpoint = self.last_eval = int(self.num_timesteps)
        write_json_atomic(self.record["config"], self.out / CONFIG_JSON)
        if self.progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(
                total=self.record["config"]["timesteps"],
                unit="step",
                desc=progress_label(self.record["config"]),
                bar_format=BAR_FORMAT,
                dynamic_ncols=True,
            )

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", []):
            ep = info.get("episode")
            if ep is None:
                continue
            row = {
                "timesteps": int(self.num_timesteps),
                "episode": len(self.record["episodes"]),
                "reward": float(ep["r"]),
                "length": int(ep["l"]),
                "wall_s": round(time.perf_counter() - self.start, 3),
            }
            row.update(info.get("attack", {}))
            self.record["episodes"].append(row)
            for key in ("caught_fraction", "mean_damage", "damage_before_detection"):
                if key in row:
                    self.logger.record_mean(f"attack/{key}", row[key])
        wall = time.perf_counter() - self.start - self.eval_s
        if wall > 0:
            steps = self.num_timesteps - self.start_steps
            self.logger.record("time/env_steps_per_s", steps / wall)
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
            if self.record["episodes"]:
                recent = [e["reward"] for e in self.record["episodes"][-10:]]
                self.bar.set_postfix(reward=f"{np.mean(recent):.2f}", refresh=False)
        if self.num_timesteps - self.last_checkpoint >= self.checkpoint_every:
            self.last_checkpoint = self.num_timesteps
            self.save_checkpoint()
        if self.evaluate is not None and self.num_timesteps - self.last_eval >= self.eval_every:
            self.last_eval = self.num_timesteps
            self.run_evaluation()
        return True

    def run_evaluation(self) -> None:
        """Evaluate the model now; keep it as best_model.zip when it scores best so far."""
        t0 = time.perf_counter()
        score = float(self.evaluate(self.model))
        self.eval_s += time.perf_counter() - t0
        row = {"timesteps": int(self.num_timesteps), "mean_reward": score}
        self.record["evaluations"].append(row)
        self.logger.record("eval/mean_reward", score)
        if score > self.best:
            self.best = score
            save_model_atomic(self.model, self.out / BEST_MODEL_FILE)
            write_json_atomic({**row, "config": CONFIG_JSON}, self.out / BEST_JSON)
            self.record["best"] = row
        self.write(status="running")

    def save_checkpoint(self) -> None:
        """Save the model under checkpoints/ and rewrite training.json."""
        folder = self.out / CHECKPOINT_DIR
        folder.mkdir(exist_ok=True)
        path = save_model_atomic(self.model, folder / f"model_{self.num_timesteps}_steps.zip")
        self.record["checkpoints"].append(
            {"timesteps": int(self.num_timesteps), "path": str(path.relative_to(self.out))}
        )
        self.write(status="running")

    def write(self, status: str) -> None:
        """Rewrite training.json with ``status`` and the run's counts and rates so far."""
        wall = time.perf_counter() - self.start
        train_s = wall - self.eval_s
        self.record.update(
            status=status,
            timesteps_done=int(self.num_timesteps),
            wall_s=round(wall, 3),
            eval_s=round(self.eval_s, 3),
            steps_per_s=(
                round((self.num_timesteps - self.start_steps) / train_s, 2) if train_s > 0 else None
            ),
        )
        write_json_atomic(self.record, self.out / TRAINING_JSON)

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
