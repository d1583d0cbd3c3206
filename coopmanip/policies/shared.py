"""Shared control: a policy drives the team and a person can take over at any moment.

:class:`SharedControl` is an :class:`~coopmanip.policies.operator.Operator` made of two: a
``policy`` (a learned or scripted operator that reads the observation) and a ``person`` (a
gamepad or keyboard operator). Every step both are asked; any stick or button input from the
person overrides the policy for that step, and the policy drives again once the person has given
no input for ``release_steps`` control steps.

No jump at a hand-over: while the policy drives, the person's device is kept in the policy's
mode and grip, so a takeover continues in the mode in force (the coupling keeps its captured
state and the EE targets move only by the person's command); a hand-back keeps the person's
last mode and grip until the policy sends a command of its own.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coopmanip.errors import ConfigError
from coopmanip.policies.operator import Command


class SharedControl:
    """A policy that drives and a person who can take over (see the module docstring).

    Args:
        policy: any operator that reads the observation (``act(obs) -> Command``).
        person: a :class:`~coopmanip.policies.devices.GamepadOperator` or
            :class:`~coopmanip.policies.devices.KeyboardOperator` (its ``state`` is the mode
            and grip it holds).
        release_steps: control steps without input after which the policy drives again (>= 1).

    Attributes:
        driver: ``'policy'`` or ``'person'``, who sent the last command.
    """

    def __init__(self, policy: Any, person: Any, release_steps: int = 10) -> None:
        if not hasattr(person, "state"):
            raise ConfigError("SharedControl's person must be a gamepad or keyboard operator "
                              f"(it holds a mode and a grip), got {type(person).__name__}")
        if isinstance(release_steps, bool) or not isinstance(release_steps, int) \
                or release_steps < 1:
            raise ConfigError(f"release_steps must be an integer >= 1, got {release_steps!r}")
        self.policy = policy
        self.person = person
        self.release_steps = release_steps
        self.driver = "policy"
        self._quiet = 0
        self._last: dict[str, Any] | None = None

    def reset(self, obs: dict[str, Any], info: dict[str, Any] | None = None) -> None:
        self.policy.reset(obs, info)
        self.person.reset(obs, info)
        self.driver = "policy"
        self._quiet = 0
        self._last = None

    def _follow(self, action: dict[str, Any]) -> None:
        """Keep the person's device in the mode and grip of the command in force."""
        state = self.person.state
        state.mode = state.modes[int(action["mode"])]
        state.grip = np.asarray(action["grip"], np.int8).copy()

    def act(self, obs: dict[str, Any] | None = None) -> Command:
        if obs is None:
            raise ConfigError("SharedControl.act needs the observation (its policy reads it)")
        proposal = self.policy.act(obs)
        if self.driver == "policy" and self._last is not None:
            self._follow(self._last)
        own = self.person.act(obs)
        raw_axes = np.asarray(getattr(self.person, "axes", own.action["axes"]), float)
        touched = bool(np.any(raw_axes != 0.0)) or bool(own.events)
        events: list[str] = []
        if touched:
            if self.driver == "policy":
                events.append("takeover")
            self.driver, self._quiet = "person", 0
        elif self.driver == "person":
            self._quiet += 1
            if self._quiet >= self.release_steps:
                self.driver = "policy"
                events.append("handback")
        if self.driver == "person" or "handback" in events:
            cmd = Command(own.action, tuple(own.events) + tuple(events))
        else:
            cmd = Command(proposal.action, tuple(proposal.events) + tuple(events))
        self._last = cmd.action
        return cmd

    def close(self) -> None:
        self.policy.close()
        self.person.close()


__all__ = ["SharedControl"]
