"""A simulated network between participants and the RSU: per-link delay and loss, phases.

Synchronous within a bound: each phase has a deadline; a packet counts only if it arrives
before it. Every phase's deadline is at least ``delay_bound_s``, the bound the agreement assumes
for every link; a link whose worst arrival (``worst_arrival_s``) exceeds it is beyond the model.
All draws come from the numpy Generator given, one vectorized draw per phase, so a run is
reproducible from the seed. Defaults are loss-free with small delays, so an honest
run never loses a message.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from conclave_env.errors import ConfigError


@dataclass(frozen=True)
class ChannelConfig:
    """Link and phase timing (seconds). ``links`` overrides (delay, loss) per (sender, receiver)."""

    delay_s: float = 0.002
    jitter_s: float = 0.001
    loss: float = 0.0
    sensing_timeout_s: float = 0.05
    echo_timeout_s: float = 0.05
    vote_timeout_s: float = 0.05
    ba_step_timeout_s: float = 0.05
    links: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)
    # retransmission: a frame is re-sent every ``retry_s`` until acknowledged, at most
    # ``attempts`` copies; the receiver uses the first copy that arrives (by the deadline)
    retry_s: float = 0.003
    attempts: int = 8

    def __post_init__(self) -> None:
        for name in (
            "delay_s",
            "jitter_s",
            "sensing_timeout_s",
            "echo_timeout_s",
            "vote_timeout_s",
            "ba_step_timeout_s",
            "retry_s",
        ):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ConfigError(f"channel_config.{name}", f"must be finite and >= 0, got {v!r}")
        if not isinstance(self.attempts, int) or isinstance(self.attempts, bool):
            raise ConfigError(
                "channel_config.attempts", f"must be an integer, got {self.attempts!r}"
            )
        if not 1 <= self.attempts <= 64:
            raise ConfigError("channel_config.attempts", f"must be in 1..64, got {self.attempts}")
        if not 0.0 <= self.loss <= 1.0:
            raise ConfigError("channel_config.loss", f"must be in [0, 1], got {self.loss!r}")
        for key, (d, p) in self.links.items():
            if not (np.isfinite(d) and d >= 0 and 0.0 <= p <= 1.0):
                raise ConfigError("channel_config.links", f"bad (delay, loss) for {key}")

    @property
    def delay_bound_s(self) -> float:
        """The delay bound the round's deadlines assume: the shortest phase deadline."""
        return min(
            self.sensing_timeout_s,
            self.echo_timeout_s,
            self.vote_timeout_s,
            self.ba_step_timeout_s,
        )

    def worst_arrival_s(self, delay: float, loss: float) -> float:
        """When the last useful copy of a frame on a link of ``delay`` and ``loss`` arrives:
        delay plus jitter, plus every retransmission's offset on a lossy link."""
        resend = self.retry_s * (self.attempts - 1) if loss > 0 else 0.0
        return delay + self.jitter_s + resend

    def within_bound(self, nodes: tuple[str, ...]) -> bool:
        """Whether every link among ``nodes`` delivers by ``delay_bound_s`` (its last copy
        included) and a lossy link retransmits (``attempts`` > 1)."""
        bound = self.delay_bound_s
        links = {(a, b): (self.delay_s, self.loss) for a in nodes for b in nodes if a != b}
        links.update({k: v for k, v in self.links.items() if k[0] in nodes and k[1] in nodes})
        return all(
            self.worst_arrival_s(d, p) <= bound and (p == 0 or self.attempts > 1)
            for d, p in links.values()
        )


class Channel:
    """Delivers packets along links; returns arrival times (inf = lost)."""

    def __init__(self, config: ChannelConfig, nodes: tuple[str, ...]) -> None:
        self.config = config
        self.nodes = nodes
        self.index = {n: i for i, n in enumerate(nodes)}
        m = len(nodes)
        self.base_delay = np.full((m, m), config.delay_s)
        self.base_loss = np.full((m, m), config.loss)
        for (a, b), (d, p) in config.links.items():
            if a in self.index and b in self.index:
                self.base_delay[self.index[a], self.index[b]] = d
                self.base_loss[self.index[a], self.index[b]] = p
        self.lossy = bool((self.base_loss > 0).any())
        self.offsets = config.retry_s * np.arange(config.attempts)[:, None, None]

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """Per-link arrival delay of one phase's frame ((m, m), inf where every copy is lost).

        Loss-free links take one draw (one copy arrives). On lossy ones each of the
        ``attempts`` copies has its own delay and loss; the first copy to arrive counts."""
        m = len(self.nodes)
        if not self.lossy:
            u = rng.random((2, m, m))
            return self.base_delay + self.config.jitter_s * u[0]
        k = self.config.attempts
        u = rng.random((2, k, m, m))
        arrive = self.offsets + self.base_delay + self.config.jitter_s * u[0]
        return np.where(u[1] < self.base_loss, np.inf, arrive).min(axis=0)
