"""One interface for every operator: a person's device, a replayed script, a learned policy and
a scripted policy all send the team the same :class:`Command`.

A loop that drives an env with any operator (teleop, replay, evaluation, recording) is::

    obs, info = env.reset(seed=s)
    operator.reset(obs, info)
    while True:
        cmd = operator.act(obs)
        if "quit" in cmd.events: break
        obs, reward, terminated, truncated, info = env.step(cmd.action)
        if terminated or truncated: break
    operator.close()
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable


@dataclass(frozen=True)
class Command:
    """One control step's output of an operator.

    Attributes:
        action: the env action, ``{"mode": int, "axes": float32 (6,), "grip": int8 (n,)}``.
        events: what happened this step besides the action: ``'reset'`` and ``'quit'`` (a
            person asks for them), ``'mode'`` (the mode changed), ``'grip'`` (the grip
            changed).
    """

    action: dict[str, Any]
    events: tuple[str, ...] = ()


@runtime_checkable
class Operator(Protocol):
    """What every operator offers: a fresh episode, one command per control step, and an end."""

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        """A new episode begins with observation ``obs`` (and the env's ``info``)."""

    def act(self, obs: dict[str, Any] | None = None) -> Command:
        """The command for the control step whose observation is ``obs`` (devices and scripts
        may ignore it)."""
        ...

    def close(self) -> None:
        """Release what the operator holds (a device, a window)."""


class PolicyOperator:
    """Base of the operators whose action is a function of the observation (learned policies,
    scripted rules): a subclass defines :meth:`action`; ``reset`` and ``close`` do nothing unless
    overridden."""

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        """Nothing to reset."""

    def action(self, obs: dict[str, Any]) -> dict[str, Any]:
        raise NotImplementedError

    def act(self, obs: dict[str, Any] | None = None) -> Command:
        if obs is None:
            from coopmanip.errors import ConfigError

            raise ConfigError(f"{type(self).__name__}.act needs the observation: "
                              "act(obs) -> Command")
        return Command(self.action(obs))

    def close(self) -> None:
        """Nothing to release."""


__all__ = ["Command", "Operator", "PolicyOperator"]
