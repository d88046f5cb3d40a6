"""Campaign specifications: faults x severity steps x runs x defenses, checked before any work.

``protocol="paper"``: the paper's section 4 experiment: E1-E9 at 10 severity steps and E10-E14
at 4, 10 runs each (1,100 tests per defense); normal operation for a random 120-540 s, then the
fault, detected by the paper's rule within 60 s. ``protocol="quick"``: the same rules with 3
severity steps per fault, 2 runs and faults starting at 120-150 s (a few minutes on 2 cores).
Every defense sees the same scenes, seeds, targets and fault schedules; each run also holds one
fault-free test for the false-alarm rate.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

import numpy as np

import attacks
from conclave_env.config import ScenarioConfig
from conclave_env.defense import DEFENSES
from conclave_env.errors import ConfigError
from eval.detection import PAPER_RATIO, PAPER_WINDOW_S

NO_FAULT = "none"
LEARNED = "learned"  # the pseudo-fault of a learned attacker (``attacker=<model path>``)
#: the scenario keywords a campaign may set: they change the sensing and the registry, not the
#: traffic, so every campaign replays the same default scene bank
SCENARIO_KEYS = ("preset", "sensing")
PROTOCOLS = {
    "paper": {"runs": 10, "start_range": (120, 540), "steps": None},
    "quick": {"runs": 2, "start_range": (120, 150), "steps": 3},
}


@dataclass(frozen=True)
class TestSpec:
    """One test: a defense facing one fault at one severity in one run."""

    test_id: str
    defense: str
    fault: str  # a fault id, or "none" for a fault-free test
    severity: float
    run: int
    seed: int  # the run's episode seed (same for every defense and fault of the run)
    start: float  # fault start, simulated seconds
    targets: tuple[str, ...]


@dataclass(frozen=True)
class CampaignSpec:
    """What to run. Build with ``CampaignSpec.create``, which validates everything."""

    protocol: str
    faults: tuple[str, ...]
    severities: dict[str, tuple[float, ...]]
    runs: int
    defenses: tuple[str, ...]
    seed: int
    start_range: tuple[int, int]
    window_s: float = PAPER_WINDOW_S
    ratio: float = PAPER_RATIO
    attacker: str | None = None  # a scripted attacker from agents/ replacing the fault
    extra: dict = field(default_factory=dict)
    #: ScenarioConfig keywords of every test's environment (``SCENARIO_KEYS``): the paper rig's
    #: constants (``preset="paper"``) or the exact registered sensors (``sensing="ideal"``)
    scenario: dict = field(default_factory=dict)
    #: per fault, options of the fault (``attacks.make``'s keywords): E5's ``per``, E14's ``n``
    fault_options: dict = field(default_factory=dict)

    @staticmethod
    def create(
        protocol: str = "quick",
        faults: list[str] | None = None,
        defenses: list[str] | None = None,
        runs: int | None = None,
        seed: int = 0,
        severities: dict[str, list[float]] | None = None,
        start_range: tuple[int, int] | None = None,
        attacker: str | None = None,
        scenario: dict[str, str] | None = None,
        fault_options: dict[str, dict] | None = None,
    ) -> CampaignSpec:
        """A validated spec; ConfigError names the first problem.

        ``start_range`` overrides the protocol's fault start window (seconds), e.g. for smoke
        tests on a short bank; scores need a warm-up of about 100 frames to exist.
        ``scenario``: ScenarioConfig keywords among ``SCENARIO_KEYS`` (defaults left out).
        ``fault_options``: per fault, its options (``{"E14": {"n": "metres"}}``); a fault's
        severity steps, range and targets are those of its reading under them.
        """
        if protocol not in PROTOCOLS:
            raise ConfigError("protocol", f"must be one of {sorted(PROTOCOLS)}, got {protocol!r}")
        proto = PROTOCOLS[protocol]
        catalogue = {e.fault_id: e for e in attacks.catalogue()}
        faults = list(faults) if faults is not None else list(catalogue)
        if not faults:
            raise ConfigError("faults", "no faults given")
        for f in faults:
            if f not in catalogue:
                raise ConfigError("faults", f"unknown fault {f!r} (known: {', '.join(catalogue)})")
        if len(set(faults)) != len(faults):
            raise ConfigError("faults", "a fault is listed twice")
        defenses = list(defenses) if defenses is not None else ["conclave", "trupercept", "none"]
        if not defenses:
            raise ConfigError("defenses", "no defenses given")
        for d in defenses:
            if d not in DEFENSES:
                raise ConfigError("defenses", f"unknown defense {d!r} (known: {sorted(DEFENSES)})")
        runs = proto["runs"] if runs is None else runs
        if not isinstance(runs, int) or runs < 1:
            raise ConfigError("runs", f"must be a positive integer, got {runs!r}")
        fault_options = {f: dict(o) for f, o in (fault_options or {}).items()}
        for f, opts in fault_options.items():
            if f not in faults:
                raise ConfigError("fault_options", f"{f} is not among the campaign's faults")
            for k, v in opts.items():
                if not isinstance(k, str) or not isinstance(v, str | int | float | bool):
                    raise ConfigError(
                        "fault_options", f"{f}: options are name=value, got {k!r}={v!r}"
                    )
            try:  # the options themselves: the fault built once, errors naming the option
                catalogue[f] = attacks.FAULTS[f].reading(opts)
                attacks.make(f, "cav_1", catalogue[f].steps[0], **dict(opts))
            except ConfigError as exc:
                raise ConfigError("fault_options", f"{f}: {exc}") from None
        fault_options = {f: o for f, o in fault_options.items() if o}
        steps: dict[str, tuple[float, ...]] = {}
        for f in faults:
            entry = catalogue[f]
            all_steps = entry.steps
            if proto["steps"] is not None:
                idx = np.linspace(0, len(all_steps) - 1, proto["steps"]).round().astype(int)
                all_steps = tuple(all_steps[i] for i in sorted(set(idx.tolist())))
            steps[f] = tuple(float(s) for s in all_steps)
        for f, values in (severities or {}).items():
            if f not in steps:
                raise ConfigError("severities", f"{f} is not among the campaign's faults")
            lo, hi = catalogue[f].severity_range
            if not values:
                raise ConfigError("severities", f"{f}: no severities given")
            for v in values:
                if not (lo <= float(v) <= hi):
                    raise ConfigError(
                        "severities", f"{f}: {v} is outside {lo:g}..{hi:g} {catalogue[f].unit}"
                    )
            steps[f] = tuple(float(v) for v in values)
        if attacker not in (None, "scripted"):
            from pathlib import Path

            if not (Path(attacker).exists() or Path(attacker + ".zip").exists()):
                raise ConfigError(
                    "attacker", f"'scripted' or a trained model file, got {attacker!r}"
                )
            from agents.linear import LinearAttack

            if LinearAttack.is_model(attacker) and len(LinearAttack.load(attacker).attackers) > 1:
                raise ConfigError(
                    "attacker", f"{attacker} plays several attackers; a campaign plays one"
                )
        if start_range is None:
            start_range = proto["start_range"]
        # a fault starting at 1 s would act on round 0, which reset senses before a campaign
        # can set a test's fault on its copy of the warm-up (eval/runner.py _warm_up)
        if len(start_range) != 2 or not 2 <= start_range[0] <= start_range[1]:
            raise ConfigError(
                "start_range", f"must be (lo, hi) with 2 <= lo <= hi, got {start_range}"
            )
        scenario = dict(scenario or {})
        for key in scenario:
            if key not in SCENARIO_KEYS:
                raise ConfigError(
                    "scenario", f"unknown key {key!r} (known: {', '.join(SCENARIO_KEYS)})"
                )
        ScenarioConfig.create(**scenario)  # its own checks: ConfigError naming the field
        # the defaults are left out, so a spec reads (and fingerprints) as before
        default = ScenarioConfig()
        scenario = {k: v for k, v in scenario.items() if v != getattr(default, k)}
        return CampaignSpec(
            protocol,
            tuple(faults),
            steps,
            runs,
            tuple(defenses),
            int(seed),
            (int(start_range[0]), int(start_range[1])),
            attacker=attacker,
            scenario=scenario,
            fault_options=fault_options,
        )

    def to_json(self) -> dict:
        d = asdict(self)
        d["severities"] = {k: list(v) for k, v in self.severities.items()}
        if not d["scenario"]:  # the default scenario: the JSON (and fingerprint) of before
            del d["scenario"]
        if not d["fault_options"]:  # every fault's default reading: the JSON of before
            del d["fault_options"]
        return d

    def entry(self, fault: str) -> attacks.FaultEntry:
        """The catalogue row of ``fault`` under this campaign's options for it."""
        return attacks.FAULTS[fault].reading(self.fault_options.get(fault, {}))

    def fingerprint(self) -> str:
        """Identifies the campaign: a folder resumes only the campaign it was started with."""
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()[:16]

    def run_plan(self, run: int, n_cavs: int = 4) -> tuple[int, float, tuple[str, ...]]:
        """The run's episode seed, fault start and target order: the same for every defense."""
        rng = np.random.default_rng([self.seed, run])
        episode_seed = int(rng.integers(2**31 - 1))
        lo, hi = self.start_range
        start = float(rng.integers(lo, hi + 1))
        order = tuple(f"cav_{i}" for i in rng.permutation(n_cavs))
        return episode_seed, start, order

    def tests(self, n_cavs: int = 4) -> list[TestSpec]:
        """Every test of the campaign, in a stable order."""
        count_of = {f: self.entry(f).severity_is_count for f in self.faults}
        out = []
        for defense in self.defenses:
            for run in range(self.runs):
                seed, start, order = self.run_plan(run, n_cavs)
                out.append(
                    TestSpec(
                        f"{defense}/none/0/{run}", defense, NO_FAULT, 0.0, run, seed, start, ()
                    )
                )
                for fault in self.faults:
                    for sev in self.severities[fault]:
                        count = int(sev) if count_of[fault] else 1
                        targets = order[: max(1, min(count, n_cavs))]
                        tid = f"{defense}/{fault}/{sev:g}/{run}"
                        out.append(TestSpec(tid, defense, fault, sev, run, seed, start, targets))
                if self.attacker not in (None, "scripted"):
                    tid = f"{defense}/{LEARNED}/0/{run}"
                    out.append(TestSpec(tid, defense, LEARNED, 0.0, run, seed, start, order[:1]))
        return out
