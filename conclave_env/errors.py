"""Typed errors of conclave-env: each names the field or input at fault."""

from __future__ import annotations


class ConclaveError(Exception):
    """Base class of every error conclave-env raises on purpose."""


class ConfigError(ConclaveError, ValueError):
    """Bad configuration, raised at construction; ``field`` names the offending key."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")

    def __reduce__(self):  # picklable across worker processes
        return (type(self), (self.field, self.message))


class ActionError(ConclaveError, ValueError):
    """A malformed action (wrong shape, non-finite values) for the named agent."""

    def __init__(self, agent: str, message: str) -> None:
        self.agent = agent
        self.message = message
        super().__init__(f"action for {agent!r}: {message}")

    def __reduce__(self):
        return (type(self), (self.agent, self.message))


class SceneError(ConclaveError, RuntimeError):
    """A scene bank that is missing, corrupt or incompatible with the configuration."""


class EpisodeError(ConclaveError, RuntimeError):
    """A call out of order in the episode's life, e.g. ``step()`` after the episode ended."""
