"""The PettingZoo game: one step is one consensus round of CONClave's pipeline."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from conclave_env.config import ScenarioConfig
from conclave_env.defense import Defense, FusedTracks, RoundInput, make_defense
from conclave_env.env.actions import ACTION_SIZE, apply_action, is_honest, validate_action
from conclave_env.env.observation import build_observations, observation_space
from conclave_env.env.outcome import (
    NO_DAMAGE,
    OTHER_REASON,
    OTHER_STATUS,
    REASON_CODES,
    STATUS_CODES,
    RewardWeights,
    attacker_rewards,
    counterfactual_damage,
    no_reward_info,
    picture_error,
)
from conclave_env.env.record import RoundRecord
from conclave_env.errors import ConfigError, EpisodeError
from conclave_env.scene import Scene, make_scene
from conclave_env.scene.bank import BankSpec, SceneBank
from conclave_env.scene.truth import TruthWindow
from conclave_env.sensing.memo import SensingMemo
from conclave_env.sensing.pipeline import RoundSensing, SensingPipeline
from conclave_env.stages import Fault, ReportContext, Stage

RENDER_MODES = ("human", "rgb_array")
INFO_LEVELS = ("full", "numeric")
DEFAULT_ROUNDS = 600  # the paper's longest test, 600 s


def _pristine(faults: tuple[Fault, ...]) -> tuple[Fault, ...]:
    """Unused copies of ``faults`` (a fault that cannot be copied is shared as it is)."""
    try:
        return copy.deepcopy(faults)
    except TypeError:
        return faults


def _number(value: float) -> float | None:
    """A float for infos; None where the defense has no value (JSON-safe, comparable)."""
    value = float(value)
    return value if np.isfinite(value) else None


#: The fused picture before the first round: no tracks.
_NO_TRACKS = FusedTracks(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros((0, 2)))


class ConclaveParallelEnv(ParallelEnv):
    """CAVs and CISs sense highway-env traffic, report, and face the configured defense.

    Arguments: ``defense`` ("none", "conclave", "trupercept" or a Defense), ``faults`` (faults
    from ``attacks.make``), ``scene`` ("bank" or "live"), ``max_rounds`` (``max_cycles`` is
    accepted as another name, as PettingZoo's own environments call it), ``render_mode`` (None,
    "rgb_array" or "human"), ``bank`` (a bank folder; default: the cached default bank),
    ``info_level`` ("numeric", the default: flat, fixed-shape numbers with no NaN, which
    TorchRL, vectorized collectors and the Gymnasium/PettingZoo checkers take as they are;
    "full": statuses and reasons as strings, nested picture, fused tracks and truth), and any
    ScenarioConfig field as a keyword (``preset="paper"`` for the paper's constants).
    ``reward_weights`` (a RewardWeights or a mapping of its fields) weighs the counterfactual
    reward (conclave_env/env/outcome.py); ``agent_index=True`` appends a one-hot agent index
    to every observation (for one policy shared by several attackers).

    Two options shape the attacker's game (both off by default):
    ``warmup_rounds=N`` plays N rounds with every participant honest inside ``reset`` (faults
    still act on their schedule), so the first round an agent acts in meets a defense that has
    built its scores (TruPercept scores nobody in its first 25 s); ``max_rounds`` counts the
    rounds after it, and the observation's round fraction runs from 0 at the first of them.
    ``end_on_caught=True`` ends the episode (``terminations`` true for every agent) at the first
    round the defense flags or rejects an agent that has attacked: an attacker's return is then
    the damage it did before its first detection, less that round's penalty.
    """

    metadata = {
        "name": "conclave_v1",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
        "render_fps": 1,
    }

    def __init__(
        self,
        defense: str | Defense = "none",
        faults: list[Fault] | tuple[Fault, ...] = (),
        scene: str = "bank",
        max_rounds: int | None = None,
        render_mode: str | None = None,
        bank: str | Path | SceneBank | None = None,
        info_level: str = "numeric",
        max_cycles: int | None = None,
        reward_weights: RewardWeights | dict | None = None,
        agent_index: bool = False,
        warmup_rounds: int = 0,
        end_on_caught: bool = False,
        **config,
    ) -> None:
        self.config = ScenarioConfig.create(**config)
        self.reward_weights = RewardWeights.create(reward_weights)
        if not isinstance(agent_index, bool):
            raise ConfigError("agent_index", f"must be True or False, got {agent_index!r}")
        self.agent_index = agent_index
        if (
            not isinstance(warmup_rounds, int)
            or isinstance(warmup_rounds, bool)
            or warmup_rounds < 0
        ):
            raise ConfigError(
                "warmup_rounds", f"must be a non-negative integer, got {warmup_rounds!r}"
            )
        self.warmup_rounds = warmup_rounds
        if not isinstance(end_on_caught, bool):
            raise ConfigError("end_on_caught", f"must be True or False, got {end_on_caught!r}")
        self.end_on_caught = end_on_caught
        if not isinstance(scene, str):
            raise ConfigError("scene", f"must be a registered scene name, got {scene!r}")
        if max_cycles is not None and max_rounds is not None and max_cycles != max_rounds:
            raise ConfigError("max_cycles", f"{max_cycles!r} contradicts max_rounds={max_rounds!r}")
        max_rounds = next((m for m in (max_rounds, max_cycles) if m is not None), DEFAULT_ROUNDS)
        if not isinstance(max_rounds, int) or isinstance(max_rounds, bool) or max_rounds < 1:
            raise ConfigError("max_rounds", f"must be a positive integer, got {max_rounds!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(
                "render_mode", f"must be None, 'rgb_array' or 'human', got {render_mode!r}"
            )
        if info_level not in INFO_LEVELS:
            raise ConfigError("info_level", f"must be 'full' or 'numeric', got {info_level!r}")
        self.info_level = info_level
        self.defense = make_defense(defense, self.config)
        self.possible_agents = list(self.config.agent_names)
        self.faults = tuple(self._check_faults(faults))
        self._fault_schedule = _pristine(self.faults)
        self._sense_memo: SensingMemo | None = None
        self.scene_kind = scene
        self.max_rounds = max_rounds
        self.render_mode = render_mode
        self.bank_spec = BankSpec.for_config(self.config)
        self._bank_arg = bank
        self._scene: Scene | None = self._make_scene()
        self._renderer = None
        self.np_random: np.random.Generator | None = None
        self.agents: list[str] = []
        space = observation_space(
            len(self.possible_agents), self.config.observed_tracks, self.agent_index
        )
        self.observation_spaces = {a: space for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, shape=(ACTION_SIZE,), dtype=np.float32)
            for a in self.possible_agents
        }
        self.state_space = spaces.Box(
            float(space.low.min()),
            float(space.high.max()),
            shape=(len(self.possible_agents) * space.shape[0],),
            dtype=np.float32,
        )
        self._observations: dict[str, np.ndarray] = {}
        #: the inputs of the observations not built yet (``advance`` defers them)
        self._observation_args: tuple | None = None
        self._pending: RoundSensing | None = None  # sensed and observed, judged at next step
        self._first_round_end: float | None = None  # set by reset (``first_round_end``)
        self._record: RoundRecord | None = None  # the last judged round
        #: the game round at which the episode is truncated (warm-up rounds included)
        self._last_round = warmup_rounds + max_rounds
        episode_s = self._last_round * self.config.round_s
        held = self._scene.duration_s
        if episode_s > held - 1:
            field = "max_rounds" if not warmup_rounds else "warmup_rounds"
            raise ConfigError(
                field,
                f"{warmup_rounds} + {max_rounds} rounds need {episode_s:g} s; "
                f"the scene has {held:g} s",
            )

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Box:
        """The agent's observation space (the same object at every call)."""
        return self.observation_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        """The agent's action space (the same object at every call)."""
        return self.action_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self.observation_spaces:
            raise ConfigError("agent", f"unknown agent {agent!r} (known: {self.possible_agents})")
        return agent

    def state(self) -> np.ndarray:
        """The global state for centralized critics: every agent's observation, concatenated.

        In ``possible_agents`` order, each the vector ``step()``/``reset()`` returned last (see
        conclave_env/env/observation.py); no ground truth. Shape ``state_space.shape``.
        """
        obs = self._current_observations()
        if not obs:
            raise RuntimeError("state() before reset(): call reset() first")
        return np.concatenate([obs[a] for a in self.possible_agents])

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

    def _make_scene(self) -> Scene:
        scene = make_scene(self.scene_kind, self.config, self._bank)
        if (scene.n_cavs, scene.frame_hz) != (self.config.n_cavs, self.config.frame_hz):
            raise ConfigError("scene", f"{self.scene_kind!r} gives another n_cavs or frame_hz")
        return scene

    @property
    def scene(self) -> Scene:
        """The scene giving this environment its ground truth (and the junction's geometry)."""
        if self._scene is None:  # closed: a new one, as reset() would build
            self._scene = self._make_scene()
        return self._scene

    # ------------------------------------------------------------------ PettingZoo API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"scene_index": k}`` picks the scene (bank = live).

        Other option keys are ignored, as PettingZoo's API test expects of any environment.
        """
        options = options or {}
        scene = self.scene
        index = None
        if "scene_index" in options:  # checked first: a refused reset changes nothing
            try:
                index = scene.check_index(options["scene_index"])
            except ConfigError as exc:
                raise ConfigError("options.scene_index", exc.message) from None
        if seed is not None or getattr(self, "np_random", None) is None:
            self.np_random = np.random.default_rng(seed)
        # else: reset() without a seed continues the stream of the last seeded reset (Gymnasium)
        if index is None:
            index = int(self.np_random.integers(scene.scenes))
        scene.reset(index)
        self.scene_index = index
        self.round = 0
        self.agents = list(self.possible_agents)
        # faults may keep per-episode state (E14 draws its direction at its first round): every
        # episode starts from unused copies, so the same seed gives the same episode every time
        self.faults = _pristine(self._fault_schedule)
        self.defense.reset(self.config.participants(), self.np_random.spawn(1)[0])
        self._sensing = SensingPipeline(self.config, scene.geometry.center)
        self._record = None
        self._pending = self._sense_round()
        #: when round 0's last frame was taken (the scene's clock, s): faults scheduled relative
        #: to the episode's start read it (``first_round_end``)
        self._first_round_end = float(self._pending.window.times[-1])
        self._attackers: set[str] = set()  # agents that sent a non-honest action this episode
        self._reward_info = {a: no_reward_info() for a in self.possible_agents}
        self._defer_observations(self._pending.reports, None, 0.0, None)
        for _ in range(self.warmup_rounds):  # every participant honest, nothing rewarded
            self.advance({})  # nobody observes a warm-up round: its observations are not built
        self._reward_info = {a: no_reward_info() for a in self.possible_agents}
        infos = self._infos()
        if self.render_mode == "human":
            self.render()
        return self._current_observations(), infos

    def _sense_round(self) -> RoundSensing:
        table = self._scene.advance(self.config.frames_per_round)
        window = TruthWindow.from_table(table)
        geometry = self.scene.geometry
        intersection = (np.asarray(geometry.center_xy, float), float(geometry.radius))
        return self._sensing.run(
            self.round, window, self.np_random, self.faults, intersection, self._sense_memo
        )

    def share_sensing(self, memo: SensingMemo | None) -> None:
        """Share sensed rounds with copies of this episode through ``memo`` (a
        ``conclave_env.sensing.memo.SensingMemo``; copies of the env keep the same one): a round
        whose every sensing input a copy already sensed is read, not computed again, with the
        same result and random stream. Campaigns use it across their defenses' copies of a
        test; None (the default) senses every round."""
        self._sense_memo = memo

    def step(self, actions: dict):
        """Apply each agent's report action, run the defense on the round, then sense the next."""
        rewards, terminations, truncations, infos = self.advance(actions)
        return self._current_observations(), rewards, terminations, truncations, infos

    def advance(self, actions: dict):
        """``step`` without its observations: (rewards, terminations, truncations, infos).

        For callers that read no observation of some rounds (campaigns, warm-ups): the round is
        the same, and ``observe()`` builds the observations ``step`` would have returned, from
        the same inputs, when asked.
        """
        if not self.agents:
            raise EpisodeError("step() after the episode ended: call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ConfigError(
                "actions", f"actions for unknown or finished agents {sorted(unknown)}"
            )
        checked = {a: validate_action(a, actions[a]) for a in self.agents if a in actions}
        sensing = self._pending
        time = float(sensing.window.times[-1])
        geometry = self.scene.geometry
        center = geometry.center_xy
        # what each participant sent last round (overheard; replay uses it)
        previous = self._record.sent if self._record is not None else {}
        reports, honest = {}, {}
        tampering = [f for f in self.faults if f.stage == Stage.REPORT]
        for p, name in enumerate(self.config.agent_names):
            report = sensing.reports[name]
            if not sensing.present[p]:
                continue
            if tampering:
                context = ReportContext(center, geometry.radius, sensing.true_pose[p])
                for fault in tampering:
                    if fault.active(name, time):
                        report = fault.tamper_report(report, self.np_random, context)
            honest[name] = report
            if name in checked:
                report = apply_action(report, checked[name], self.config, center, previous)
            reports[name] = report
        transmit = tuple(f for f in self.faults if f.stage == Stage.TRANSMIT and time >= f.start)
        acting = {a for a, act in checked.items() if not is_honest(act) and a in reports}
        self._attackers |= acting
        # the counterfactual: the same defense state, the acting agents' reports honest
        twin = self.defense.fork() if acting else None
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
        infos = self._infos()
        self.round += 1
        truncated = self.round >= self._last_round
        obs_reports = dict(sensing.reports)
        if not truncated:
            self._pending = self._sense_round()
            obs_reports = self._pending.reports
        self._defer_observations(
            obs_reports, verdict, (self.round - self.warmup_rounds) / self.max_rounds, checked
        )
        ended = self.end_on_caught and any(caught[a] for a in self._attackers if a in caught)
        terminations = {a: ended for a in self.agents}
        truncations = {a: truncated and not ended for a in self.agents}
        if truncated or ended:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return rewards, terminations, truncations, infos

    def _defer_observations(self, reports, verdict, progress: float, actions) -> None:
        """Keep what the observations of this round are built from (``_current_observations``)."""
        self._observation_args = (reports, verdict, progress, actions)
        self._observations = {}

    def _current_observations(self) -> dict[str, np.ndarray]:
        """The observations of the last reset or step, built at the first call."""
        args = self._observation_args
        if args is not None:
            reports, verdict, progress, actions = args
            self._observations = build_observations(
                self.config.agent_names,
                reports,
                verdict,
                progress,
                self.config.observed_tracks,
                actions=actions,
                agent_index=self.agent_index,
            )
            self._observation_args = None
        return self._observations

    def _infos(self) -> dict[str, dict]:
        """Every live agent's infos: the same keys at reset and at every step (docs/environment.md).

        What all agents share (the round, its time, the picture's error, the fused tracks) is
        computed once; each agent's dict is its own.
        """
        record = self._record
        sensing = self._pending if record is None else record.sensing
        time = float(sensing.window.times[-1])
        error = record.error if record is not None else None
        rmse = error.rmse_m if error is not None else float("nan")
        ghosts = error.ghosts if error is not None else 0
        missed = error.missed if error is not None else 0
        # the protocol's outcome (always "agreed" without one): "disagreed" is explicit
        agreement = record.verdict.agreement if record is not None else "agreed"
        numeric = self.info_level == "numeric"
        if not numeric:
            # the same arrays for every agent: no copies
            fused = record.verdict.fused if record is not None else _NO_TRACKS
            picture = {"rmse_m": _number(rmse), "ghosts": ghosts, "missed": missed}
        index = {a: p for p, a in enumerate(self.possible_agents)}
        infos = {}
        for agent in self.agents:
            p = index[agent]
            v = record.verdict.participants[agent] if record is not None else None
            trust = float(v.trust) if v is not None else float("nan")
            flagged = bool(v.flagged) if v is not None else False
            status = v.status if v is not None else "trusted"
            reason = v.reason if v is not None else None
            faults = [f.fault_id for f in self.faults if agent in f.target]
            active = [f.fault_id for f in self.faults if f.active(agent, time)]
            if numeric:
                info = {
                    "round": self.round,
                    "time": time,
                    # no NaN: Gymnasium's and PettingZoo's determinism checks compare infos with
                    # ==, and NaN != NaN; a missing value is 0.0 with its *_valid flag False
                    "trust": trust if trust == trust else 0.0,
                    "trust_valid": trust == trust,
                    "flagged": flagged,
                    "status": STATUS_CODES.get(status, OTHER_STATUS),
                    "reason": REASON_CODES.get(reason, OTHER_REASON),
                    "rmse_m": float(rmse) if rmse == rmse else 0.0,
                    "rmse_valid": bool(rmse == rmse),
                    "ghosts": ghosts,
                    "missed": missed,
                    "agreement_failed": agreement != "agreed",
                    "truth_faulty": bool(faults),
                    "truth_active": bool(active),
                    "truth_pose": sensing.true_pose[p].copy(),
                }
                info.update(self._reward_info[agent])  # reward components (numbers)
                infos[agent] = info
                continue
            info = {
                "round": self.round,
                "time": time,
                "trust": _number(trust),
                "flagged": flagged,
                "status": status,
                "reason": reason,
                "picture": dict(picture),
                "agreement": agreement,
                "fused": {
                    "position": fused.position,
                    "covariance": fused.covariance,
                    "velocity": fused.velocity,
                },
                "truth": {
                    "faulty": bool(faults),
                    "faults": faults,
                    "active_faults": active,
                    "true_pose": sensing.true_pose[p].tolist(),
                },
            }
            info.update(self._reward_info[agent])  # reward components (outcome.py)
            infos[agent] = info
        return infos

    # ------------------------------------------------------------------ extras
    def observe(self) -> dict[str, np.ndarray]:
        """The observations the last reset or step returned (or, after ``advance``, would have)."""
        return dict(self._current_observations())

    def copy_memo(self) -> dict:
        """A ``copy.deepcopy`` memo for a copy of this environment (or of something holding it):
        its defense forked (``Defense.fork_memo``: the verdicts of a deep copy, its
        never-mutated parts shared) and its loaded scene bank (read-only recorded traffic)
        shared. A fresh memo per copy."""
        memo = self.defense.fork_memo()
        bank = self._bank_arg
        if isinstance(bank, SceneBank):
            memo[id(bank)] = bank
            memo[id(memo)].append(bank)
        return memo

    def copy(self) -> ConclaveParallelEnv:
        """An independent copy of this environment as it stands: stepping it gives what
        stepping this one would (a deep copy), at a fork's cost (``copy_memo``). Campaigns copy
        a shared warm-up this way; a policy search copies an episode's start."""
        return copy.deepcopy(self, self.copy_memo())

    def set_faults(self, faults: list[Fault] | tuple[Fault, ...]) -> None:
        """Replace the fault schedule mid-episode (campaigns inject after a shared warm-up).

        The given faults act for the rest of this episode; later episodes start from unused
        copies of them, as from the constructor's.
        """
        self.faults = tuple(self._check_faults(faults))
        self._fault_schedule = _pristine(self.faults)

    @property
    def last_round(self) -> RoundRecord | None:
        """The public record of the last judged round; None after reset() until the first step."""
        return self._record

    @property
    def first_round_end(self) -> float:
        """The time of round 0's last frame on the scene's clock (s), also after a warm-up
        played inside ``reset``: fault starts relative to the episode's start are taken from it
        (round r's last frame is taken about ``r * config.round_s`` later)."""
        if self._first_round_end is None:
            raise EpisodeError("first_round_end before the first reset()")
        return self._first_round_end

    @property
    def pending_round(self) -> RoundSensing | None:
        """What was sensed for the round the next step() judges (observations come from it).

        None before the first reset() and once the episode has ended.
        """
        return self._pending if self.agents else None

    def transcript(self) -> list[tuple[int, str, str, bytes]]:
        """The last round's wire log: (round, sender, receiver, bytes) tuples."""
        return list(self._record.transcript) if self._record is not None else []

    def render(self) -> np.ndarray | None:
        """The last round drawn: an (H, W, 3) uint8 array ("rgb_array"), or shown ("human").

        "human" opens a pygame window and returns None; where no display is available, it
        warns once and draws offscreen (docs/environment.md). Before reset(): RuntimeError.
        """
        if self.render_mode is None:
            return None
        if self._pending is None:
            raise RuntimeError("render() before reset(): there is no round to draw yet")
        from conclave_env.render import Renderer

        if self._renderer is None:
            scene = self.scene
            self._renderer = Renderer(
                self.config, scene.geometry, scene.road(), human=self.render_mode == "human"
            )
        frame = self._renderer.draw(self)  # before the first step: what was sensed, no verdict
        if self.render_mode == "human":
            self._renderer.show()
            return None
        return frame

    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
