"""Running tests: one warm-up per (defense, run), shared by every test of that run.

Tests of one run differ only after the fault starts, so the fault-free warm-up up to the fault
start is simulated once and the environment is copied for each test
(``ConclaveParallelEnv.copy``: the defense forked and the scene bank shared); where a defense
cannot be copied, the warm-up is simulated again (same seed, same result).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import attacks
import conclave_env
from agents.scripted import SCRIPTED, make_scripted
from conclave_env.defense.history import TrustMemo
from conclave_env.defense.minimums import REASONS
from conclave_env.defense.trust_base import NoTrust
from conclave_env.scene.bank import SceneBank
from conclave_env.sensing.memo import SensingMemo
from eval.detection import detect
from eval.shadow import Shadow, ShadowCache
from eval.spec import LEARNED, NO_FAULT, CampaignSpec, TestSpec

MINIMUM_REASONS = frozenset(REASONS.values())


def fault_class(fault_id: str) -> str:
    """The class of fault ``fault_id`` in the catalogue as it is now (a plug-in registered after
    this module was imported included); "learned" for a learned attacker, "none" otherwise."""
    if fault_id == LEARNED:
        return "learned"
    entry = attacks.CATALOGUE.get(fault_id)
    return entry.fault_class if entry is not None else "none"


@dataclass
class Trace:
    """Per-round records of one episode."""

    times: list[float]
    scores: dict[str, list[float]]
    rejected: dict[str, list[bool]]
    rmse: list[float]
    ghosts: list[int]
    missed: list[int]
    #: the same agreed reports fused without trust (NoTrust), for "RMSE without trust"
    rmse_no_trust: list[float] = field(default_factory=list)
    #: rounds the trust stage's minimums left the participant out (``detected_by="minimums"``)
    excluded: dict[str, list[bool]] = field(default_factory=dict)
    shadow: Shadow | None = None

    @staticmethod
    def empty(
        agents: list[str], participants=(), shadow: bool = True, cache: ShadowCache | None = None
    ) -> Trace:
        """A trace with nothing recorded; ``shadow``: with a no-trust fusion reading ``cache``."""
        trace = Trace([], {a: [] for a in agents}, {a: [] for a in agents}, [], [], [])
        if shadow:
            trace.shadow = Shadow(cache if cache is not None else ShadowCache(), participants)
        return trace

    def record_no_trust(self, env) -> None:
        """Fuse this round's agreed reports without trust and score that picture too."""
        if self.shadow is None:  # the defense fuses without trust itself: its picture is it
            self.rmse_no_trust.append(self.rmse[-1])
            return
        r = env.unwrapped.last_round
        history = env.defense.history  # the defense's digest of the same rounds, if it keeps one
        self.rmse_no_trust.append(
            self.shadow.rmse(r.round, r.time, r.agreed, r.truth.position[-1], r.seen, history)
        )

    def record(self, infos: dict) -> None:
        first = next(iter(infos.values()))
        self.times.append(first["time"])
        for a, info in infos.items():
            self.scores[a].append(np.nan if info["trust"] is None else info["trust"])
            # the defense's own verdicts that need no score: the protocol's rejection, and
            # CONClave's minimums (reported error above the registered sensors', or the floor)
            self.rejected[a].append(info["status"] == "rejected")
            self.excluded.setdefault(a, []).append(info["reason"] in MINIMUM_REASONS)
        pic = first.get("picture", {})
        self.rmse.append(np.nan if pic.get("rmse_m") is None else pic["rmse_m"])
        self.ghosts.append(pic.get("ghosts", 0))
        self.missed.append(pic.get("missed", 0))

    def copy(self) -> Trace:
        """An independent copy: new lists (their items are immutable) and a copied shadow."""
        return Trace(
            list(self.times),
            {a: list(v) for a, v in self.scores.items()},
            {a: list(v) for a, v in self.rejected.items()},
            list(self.rmse),
            list(self.ghosts),
            list(self.missed),
            list(self.rmse_no_trust),
            {a: list(v) for a, v in self.excluded.items()},
            None if self.shadow is None else self.shadow.fork(),
        )


def _step(env, trace: Trace, zeros: dict, policies: dict | None = None, start: float = 0.0) -> None:
    actions = zeros
    if policies and float(env.unwrapped.pending_round.window.times[-1]) >= start:
        obs = env.observe()
        actions = dict(zeros)
        for agent, policy in policies.items():
            actions[agent] = policy(obs[agent])
    _, _, _, infos = env.advance(actions)  # observations only where a policy reads them
    trace.record(infos)
    trace.record_no_trust(env)


def _policies(spec: CampaignSpec, test: TestSpec) -> dict | None:
    """Attackers that play the test's fault through actions instead of the fault's hook."""
    if test.fault == LEARNED:
        from agents.learned import LearnedPolicy
        from training.evaluation import saved_algorithm

        # the model's own algorithm (training.json beside it; a .json model is a CEM attack)
        algorithm = saved_algorithm(Path(spec.attacker))
        return {test.targets[0]: LearnedPolicy(spec.attacker, algorithm)}
    if spec.attacker == "scripted" and test.fault in SCRIPTED:
        return {
            t: make_scripted(
                test.fault, test.severity, test.seed + i, **spec.fault_options.get(test.fault, {})
            )
            for i, t in enumerate(test.targets)
        }
    return None


def _warm_up(
    spec: CampaignSpec,
    defense: str,
    seed: int,
    start: float,
    bank,
    max_rounds: int,
    cache: ShadowCache | None = None,
    trust_memo: TrustMemo | None = None,
    sense_memo: SensingMemo | None = None,
):
    env = conclave_env.parallel_env(
        defense=defense, bank=bank, max_rounds=max_rounds, info_level="full", **spec.scenario
    )
    # tests of one run are copies of one episode: their trust outcomes are shared where their
    # agreed reports are (conclave_env/defense/history.py), and their sensed rounds where every
    # sensing input is the same (a test under each defense; conclave_env/sensing/memo.py)
    env.defense.share_trust(trust_memo)
    env.unwrapped.share_sensing(sense_memo)
    env.reset(seed=seed)
    zeros = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
    # a defense whose trust stage is NoTrust ("none") already fuses without trust: no second
    # no-trust fusion alongside it
    shadow = type(getattr(env.defense, "trust", None)) is not NoTrust
    trace = Trace.empty(env.possible_agents, env.config.participants(), shadow, cache)
    round_s = env.config.round_s
    # rounds ending before the fault start are fault-free for every test of the run; stepping
    # a round senses the next one, so the warm-up stops while the round it has sensed (the
    # next to be judged) still ends before the start: each test sets its fault in time for
    # the sensing of the round ending at the start (eval/detection.py), as a fault given to
    # the environment from the start would act (tests/eval/test_campaign_reference.py)
    while (env.round + 2) * round_s < start:
        _step(env, trace, zeros)
    return env, trace, zeros


def _evaluate(spec: CampaignSpec, test: TestSpec, env, trace: Trace, higher_is_worse: bool) -> dict:
    times = np.array(trace.times)
    round_s = env.config.round_s
    results = {}
    for a in env.possible_agents:
        results[a] = detect(
            times,
            np.array(trace.scores[a]),
            np.array(trace.rejected[a]),
            test.start,
            higher_is_worse,
            round_s,
            spec.ratio,
            spec.window_s,
            excluded=np.array(trace.excluded.get(a, [False] * len(times))),
        )
    targets = test.targets
    honest = [a for a in env.possible_agents if a not in targets]
    post = times >= test.start
    rmse = np.array(trace.rmse)[post]
    nt = np.array(trace.rmse_no_trust, float)[post]
    if targets:
        hit = [results[t] for t in targets]
        detected = all(r.detected for r in hit)
        ttd = max(r.ttd_s for r in hit) if detected else None
        by = ",".join(sorted({r.by for r in hit if r.by})) if detected else ""
        peak = min(r.peak_ratio for r in hit)
    else:
        detected, ttd, by, peak = False, None, "", float("nan")
    honest_peaks = [results[a].peak_ratio for a in honest]
    finite = [p for p in honest_peaks if p == p]
    return {
        "test_id": test.test_id,
        "defense": test.defense,
        "fault": test.fault,
        "fault_class": fault_class(test.fault),
        "severity": test.severity,
        "run": test.run,
        "seed": test.seed,
        "start_s": test.start,
        "targets": " ".join(targets),
        "detected": int(detected),
        "ttd_s": "" if ttd is None else round(ttd, 6),
        "detected_by": by,
        "peak_ratio": peak,
        "rmse_m": float(np.nanmean(rmse)) if np.isfinite(rmse).any() else "",
        "rmse_no_trust_m": float(np.nanmean(nt)) if np.isfinite(nt).any() else "",
        "ghosts": float(np.mean(np.array(trace.ghosts)[post])) if post.any() else "",
        "missed": float(np.mean(np.array(trace.missed)[post])) if post.any() else "",
        "honest": len(honest),
        "false_alarms": sum(results[a].detected for a in honest),
        "honest_peak_ratio": max(finite) if finite else float("nan"),
        # every honest participant's peak: false alarms per participant-test in the sweep
        "honest_peaks": " ".join(repr(float(p)) for p in honest_peaks),
    }


def run_group(
    spec: CampaignSpec, tests: list[TestSpec], bank=None, sink=None
) -> list[tuple[dict, dict | None]]:
    """Run tests that share (defense, run); returns (row, trace-or-None) per test, in order.

    ``sink`` (a queue, or anything with ``put``) receives each result as soon as its test ends,
    so the campaign can record it before the rest of the group finishes.
    """
    out = []
    for item in iter_group(spec, tests, bank):
        out.append(item)
        if sink is not None:
            sink.put(item)
    return out


def iter_group(spec: CampaignSpec, tests: list[TestSpec], bank=None):
    """Run a unit's tests, yielding (row, trace-or-None) as each one ends.

    Tests of one (defense, run) share one warm-up; a unit holding several defenses of a run
    takes their tests in turn (the first test under each defense, then the second, ...), with
    one ShadowCache, so the no-trust fusion of rounds another test already fused is read, not
    repeated (eval/shadow.py), and one SensingMemo, so each test's rounds are sensed once for
    all defenses (sensing does not read the defense). Each result is the one the test gives
    alone.
    """
    if bank is not None and not isinstance(bank, SceneBank):
        bank = SceneBank(Path(bank))  # one loaded bank, shared by every copy below
    cache = ShadowCache()
    sensed = SensingMemo()
    by_defense: dict[tuple[str, int], list[TestSpec]] = {}
    for t in tests:
        by_defense.setdefault((t.defense, t.run), []).append(t)
    runs = [_iter_defense(spec, group, bank, cache, sensed) for group in by_defense.values()]
    while runs:  # round robin: a test's rounds are still in the memo when the next defense plays
        for run in list(runs):
            item = next(run, None)
            if item is None:
                runs.remove(run)
            else:
                yield item


def _iter_defense(
    spec: CampaignSpec, tests: list[TestSpec], bank, cache: ShadowCache, sensed: SensingMemo
):
    """Tests of one (defense, run): one warm-up, copied for each test."""
    first = tests[0]
    end = first.start - 1.0 + spec.window_s
    max_rounds = int(np.ceil(end)) + 1
    memo = TrustMemo()  # one episode's: this (defense, run)
    base_env, base_trace, zeros = _warm_up(
        spec, first.defense, first.seed, first.start, bank, max_rounds, cache, memo, sensed
    )
    higher_is_worse = base_env.defense.higher_is_worse  # from its score_direction
    can_copy = True
    for test in tests:
        t0 = time.perf_counter()
        env = trace = None
        if can_copy:
            try:
                env, trace = base_env.copy(), base_trace.copy()
            except TypeError:
                can_copy = False
        if env is None:
            env, trace, _ = _warm_up(
                spec, test.defense, test.seed, test.start, bank, max_rounds, cache, memo, sensed
            )
        policies = _policies(spec, test)
        if test.fault != NO_FAULT and policies is None:
            options = spec.fault_options.get(test.fault, {})
            fault = attacks.make(test.fault, test.targets, test.severity, test.start, **options)
            env.set_faults([fault])
        while env.agents and (not trace.times or trace.times[-1] < end):
            _step(env, trace, zeros, policies, test.start)
        row = _evaluate(spec, test, env, trace, higher_is_worse)
        row["wall_s"] = round(time.perf_counter() - t0, 4)
        keep = (
            test.run == 0
            and test.fault != NO_FAULT
            and test.severity == max(spec.severities.get(test.fault, (test.severity,)))
        )
        env.close()
        yield row, (_trace_record(test, trace) if keep else None)
    base_env.close()


def _trace_record(test: TestSpec, trace: Trace) -> dict:
    return {
        "test_id": test.test_id,
        "defense": test.defense,
        "fault": test.fault,
        "severity": test.severity,
        "start_s": test.start,
        "targets": list(test.targets),
        "times": trace.times,
        "scores": {a: [None if v != v else v for v in s] for a, s in trace.scores.items()},
        "rejected": trace.rejected,
        "excluded": trace.excluded,
    }
