"""The PettingZoo game: one step is one consensus round of CONClave's pipeline."""

from __future__ import annotations

import copy
import functools
from pathlib import Path

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from conclave_env.config import ScenarioConfig
from conclave_env.defense import Defense, RoundInput, make_defense
from conclave_env.env.actions import ACTION_SIZE, apply_action, is_honest, validate_action
from conclave_env.env.observation import build_observations, observation_space
from conclave_env.env.outcome import (
    NO_DAMAGE,
    RewardWeights,
    attacker_rewards,
    counterfactual_damage,
    no_reward_info,
    picture_error,
)
from conclave_env.env.record import RoundRecord
from conclave_env.errors import ConfigError
from conclave_env.scene.bank import BankScene, BankSpec, SceneBank
from conclave_env.scene.highway import INTERSECTION_CENTER, INTERSECTION_RADIUS, LiveScene
from conclave_env.scene.truth import TruthWindow
from conclave_env.sensing.pipeline import RoundSensing, SensingPipeline
from conclave_env.stages import Fault, ReportContext, Stage

LIVE_SEED_SPACE = 2**31 - 1


def _number(value: float) -> float | None:
    """A float for infos; None where the defense has no value (JSON-safe, comparable)."""
    value = float(value)
    return value if np.isfinite(value) else None


class ConclaveParallelEnv(ParallelEnv):
    """CAVs and CISs sense highway-env traffic, report, and face the configured defense.

    Arguments: ``defense`` ("none", "conclave", "trupercept" or a Defense), ``faults`` (faults
    from ``attacks.make``), ``scene`` ("bank" or "live"), ``max_rounds``, ``render_mode``
    (None or "rgb_array"), ``bank`` (a bank folder; default: the cached default bank), and any
    ScenarioConfig field as a keyword (``preset="paper"`` for the paper's constants).
    ``reward_weights`` (a RewardWeights or a mapping of its fields) weighs the counterfactual
    reward (conclave_env/env/outcome.py); ``agent_index=True`` appends a one-hot agent index
    to every observation (for one policy shared by several attackers).
    """

    metadata = {
        "name": "conclave_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 1,
    }

    def __init__(
        self,
        defense: str | Defense = "none",
        faults: list[Fault] | tuple[Fault, ...] = (),
        scene: str = "bank",
        max_rounds: int = 600,
        render_mode: str | None = None,
        bank: str | Path | SceneBank | None = None,
        reward_weights: RewardWeights | dict | None = None,
        agent_index: bool = False,
        **config,
    ) -> None:
        self.config = ScenarioConfig.create(**config)
        self.reward_weights = RewardWeights.create(reward_weights)
        if not isinstance(agent_index, bool):
            raise ConfigError("agent_index", f"must be True or False, got {agent_index!r}")
        self.agent_index = agent_index
        if scene not in ("bank", "live"):
            raise ConfigError("scene", f"must be 'bank' or 'live', got {scene!r}")
        if not isinstance(max_rounds, int) or isinstance(max_rounds, bool) or max_rounds < 1:
            raise ConfigError("max_rounds", f"must be a positive integer, got {max_rounds!r}")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError("render_mode", f"must be None or 'rgb_array', got {render_mode!r}")
        self.defense = make_defense(defense, self.config)
        self.possible_agents = list(self.config.agent_names)
        self.faults = tuple(self._check_faults(faults))
        self.scene_kind = scene
        self.max_rounds = max_rounds
        self.render_mode = render_mode
        self.bank_spec = BankSpec(
            n_cavs=self.config.n_cavs,
            frame_hz=self.config.frame_hz,
            max_vehicles=self.config.max_vehicles,
        )
        self._bank_arg = bank
        self._scene: LiveScene | BankScene | None = None
        self._renderer = None
        self.np_random: np.random.Generator | None = None
        self.agents: list[str] = []
        self._pending: RoundSensing | None = None  # sensed and observed, judged at next step
        self._record: RoundRecord | None = None  # the last judged round
        episode_s = max_rounds * self.config.round_s
        if scene == "bank":
            spec = self._bank().spec
            if episode_s > spec.duration_s - 1:
                raise ConfigError(
                    "max_rounds",
                    f"{max_rounds} rounds need {episode_s:g} s; the bank has {spec.duration_s:g} s",
                )

    # ------------------------------------------------------------------ spaces
    @functools.cache  # noqa: B019 - one space object per agent, as PettingZoo asks
    def observation_space(self, agent: str) -> spaces.Box:
        return observation_space(
            len(self.possible_agents), self.config.observed_tracks, self.agent_index
        )

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(ACTION_SIZE,), dtype=np.float32)

    # ------------------------------------------------------------------ setup
    def _check_faults(self, faults) -> list[Fault]:
        out = []
        for i, fault in enumerate(faults):
            if not isinstance(fault, Fault):
                raise ConfigError(f"faults[{i}]", f"not a Fault (use attacks.make), got {fault!r}")
            unknown = [t for t in fault.target if t not in self.possible_agents]
            if unknown:
                raise ConfigError(f"faults[{i}].target", f"unknown participants {unknown}")
            out.append(fault)
        return out

    def _bank(self) -> SceneBank:
        if isinstance(self._bank_arg, SceneBank):
            return self._bank_arg
        if self._bank_arg is not None:
            self._bank_arg = SceneBank(Path(self._bank_arg))
            return self._bank_arg
        self._bank_arg = SceneBank.default(self.bank_spec)
        return self._bank_arg

    def _make_scene(self):
        if self.scene_kind == "live":
            return LiveScene(self.config.n_cavs, self.config.frame_hz, self.config.max_vehicles)
        bank = self._bank()
        spec = bank.spec
        if (spec.n_cavs, spec.frame_hz) != (self.config.n_cavs, self.config.frame_hz):
            raise ConfigError("bank", "the bank was recorded for another n_cavs or frame_hz")
        return BankScene(bank)

    # ------------------------------------------------------------------ PettingZoo API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"scene_index": k}`` picks the scene (bank = live).

        Other option keys are ignored, as PettingZoo's API test expects of any environment.
        """
        options = options or {}
        if seed is not None or getattr(self, "np_random", None) is None:
            self.np_random = np.random.default_rng(seed)
        # else: reset() without a seed continues the stream of the last seeded reset (Gymnasium)
        if self._scene is None:
            self._scene = self._make_scene()
        if "scene_index" in options:
            index = options["scene_index"]
            if not isinstance(index, int | np.integer) or index < 0:
                raise ConfigError(
                    "options.scene_index", f"must be a non-negative integer, got {index!r}"
                )
            index = int(index)
        elif self.scene_kind == "bank":
            index = int(self.np_random.integers(self._scene.bank.spec.scenes))
        else:
            index = int(self.np_random.integers(LIVE_SEED_SPACE))
        if self.scene_kind == "live":
            self._scene.reset(self.bank_spec.scene_seed(index))
        else:
            self._scene.reset(index)
        self.scene_index = index
        self.round = 0
        self.agents = list(self.possible_agents)
        self.defense.reset(self.config.participants(), self.np_random.spawn(1)[0])
        self._sensing = SensingPipeline(self.config)
        self._record = None
        self._pending = self._sense_round()
        self._attackers: set[str] = set()  # agents that sent a non-honest action this episode
        self._reward_info = {a: no_reward_info() for a in self.possible_agents}
        obs = build_observations(
            self.config.agent_names,
            self._pending.reports,
            None,
            0.0,
            self.config.observed_tracks,
            agent_index=self.agent_index,
        )
        self._observations = obs
        infos = {a: self._info(a) for a in self.agents}
        return obs, infos

    def _sense_round(self) -> RoundSensing:
        table = self._scene.advance(self.config.frames_per_round)
        window = TruthWindow.from_table(table)
        return self._sensing.run(self.round, window, self.np_random, self.faults)

    def step(self, actions: dict):
        """Apply each agent's report action, run the defense on the round, then sense the next."""
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ConfigError(
                "actions", f"actions for unknown or finished agents {sorted(unknown)}"
            )
        checked = {a: validate_action(a, actions[a]) for a in self.agents if a in actions}
        sensing = self._pending
        time = float(sensing.window.times[-1])
        # what each participant sent last round (overheard; replay uses it)
        previous = self._record.sent if self._record is not None else {}
        reports, honest = {}, {}
        for p, name in enumerate(self.config.agent_names):
            report = sensing.reports[name]
            if not sensing.present[p]:
                continue
            context = ReportContext(INTERSECTION_CENTER, INTERSECTION_RADIUS, sensing.true_pose[p])
            for fault in self.faults:
                if fault.stage == Stage.REPORT and fault.active(name, time):
                    report = fault.tamper_report(report, self.np_random, context)
            honest[name] = report
            if name in checked:
                report = apply_action(
                    report, checked[name], self.config, INTERSECTION_CENTER, previous
                )
            reports[name] = report
        transmit = tuple(f for f in self.faults if f.stage == Stage.TRANSMIT and time >= f.start)
        acting = {a for a, act in checked.items() if not is_honest(act) and a in reports}
        self._attackers |= acting
        # the counterfactual: the same defense state, the acting agents' reports honest
        twin = copy.deepcopy(self.defense) if acting else None
        verdict = self.defense.run_round(RoundInput(self.round, time, reports, transmit))
        window = sensing.window
        seen = sensing.detections.detected.any(axis=(0, 1)) & window.valid[-1]
        error = picture_error(verdict.fused, window.position[-1], seen)
        self._record = RoundRecord(self.round, time, sensing, reports, verdict, error, seen)
        damage = NO_DAMAGE
        if twin is not None:
            honest_verdict = twin.run_round(RoundInput(self.round, time, honest, transmit))
            damage = counterfactual_damage(
                verdict.fused, honest_verdict.fused, window.position[-1], seen
            )
        caught = {
            a: bool(verdict.participants[a].flagged or verdict.participants[a].status != "trusted")
            for a in self.agents
        }
        rewards, self._reward_info = attacker_rewards(
            self.agents, self._attackers, damage, caught, self.reward_weights
        )
        infos = {a: self._info(a) for a in self.agents}
        self.round += 1
        truncated = self.round >= self.max_rounds
        obs_reports = dict(sensing.reports)
        if not truncated:
            self._pending = self._sense_round()
            obs_reports = self._pending.reports
        obs = build_observations(
            self.config.agent_names,
            obs_reports,
            verdict,
            self.round / self.max_rounds,
            self.config.observed_tracks,
            actions=checked,
            agent_index=self.agent_index,
        )
        self._observations = obs
        terminations = {a: False for a in self.agents}
        truncations = {a: truncated for a in self.agents}
        if truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _info(self, agent: str) -> dict:
        record = self._record
        sensing = self._pending if record is None else record.sensing
        p = self.possible_agents.index(agent)
        time = float(sensing.window.times[-1])
        verdict = record.verdict if record is not None else None
        v = verdict.participants[agent] if verdict is not None else None
        faults = [f.fault_id for f in self.faults if agent in f.target]
        active = [f.fault_id for f in self.faults if f.active(agent, time)]
        info = {
            "round": self.round,
            "time": time,
            "trust": _number(v.trust) if v else None,
            "flagged": bool(v.flagged) if v else False,
            "status": v.status if v else "trusted",
            "reason": v.reason if v else None,
            "truth": {
                "faulty": bool(faults),
                "faults": faults,
                "active_faults": active,
                "true_pose": sensing.true_pose[p].tolist(),
            },
        }
        info.update(self._reward_info[agent])  # reward components (conclave_env/env/outcome.py)
        if record is not None:
            info["picture"] = {
                "rmse_m": _number(record.error.rmse_m),
                "ghosts": record.error.ghosts,
                "missed": record.error.missed,
            }
            fused = record.verdict.fused  # the same arrays for every agent: no copies
            info["fused"] = {
                "position": fused.position,
                "covariance": fused.covariance,
                "velocity": fused.velocity,
            }
        return info

    # ------------------------------------------------------------------ extras
    def observe(self) -> dict[str, np.ndarray]:
        """The observations the last reset or step returned."""
        return dict(self._observations)

    def set_faults(self, faults: list[Fault] | tuple[Fault, ...]) -> None:
        """Replace the fault schedule mid-episode (campaigns inject after a shared warm-up)."""
        self.faults = tuple(self._check_faults(faults))

    @property
    def last_round(self) -> RoundRecord | None:
        """The public record of the last judged round; None after reset() until the first step."""
        return self._record

    @property
    def pending_round(self) -> RoundSensing | None:
        """What was sensed for the round the next step() judges (observations come from it).

        None before the first reset() and once the episode has ended.
        """
        return self._pending if self.agents else None

    def transcript(self) -> list[tuple[int, str, str, bytes]]:
        """The last round's wire log: (round, sender, receiver, bytes) tuples."""
        return list(self._record.transcript) if self._record is not None else []

    def render(self):
        if self.render_mode is None:
            return None
        from conclave_env.render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.config)
        record = self._record
        if record is None:  # before the first step: the sensed reports, no verdict
            return self._renderer.frame(self._pending, self._pending.reports, None)
        return self._renderer.frame(record.sensing, record.sent, record.verdict)

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
