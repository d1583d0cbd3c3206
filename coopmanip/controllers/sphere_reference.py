"""The paper's bimanual sphere equations (4)-(11), corrected: a reference for the tests.

The paper models the held object as a sphere whose diameter joins the two tool-centre points
x1 and x2 (world frame). Its printed equations have typos (``shared/PAPER_NOTES.md``):

- (5) the diameter is ``|x1 - x2|`` (printed: the norm of ``x1 + x2``);
- (6)-(8) yaw and roll of the diameter line are its azimuth and elevation, written here with
  ``atan2`` (printed: ``asin`` and an ``atan`` of a ratio whose denominator already holds dz);
- (10)-(11) the printed map is not a spherical-coordinate map and drops the centre; the intent
  (Figures 7-8) is ``x1,2 = S_t +- (D / 2) u(yaw, roll)``, the EEs diametrically opposite on a
  sphere of fixed diameter about the commanded centre.

Conventions (right-handed, world frame): yaw is the azimuth of ``x1 - x2`` about +z measured
from +x; roll is its elevation above the horizontal plane, so a positive roll raises x1. Pitch
turns the sphere about its diameter: it changes the EEs' orientations, never their positions,
so it does not appear here. :mod:`coopmanip.controllers.coupling` does the same job exactly in
SE(3) (each EE target is ``T_WO @ T_OE_i``); the tests check that both give the same positions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coopmanip.errors import InvalidState


@dataclass(frozen=True)
class Sphere:
    """The sphere of the bimanual mode.

    Attributes:
        centre: S, shape (3,), world frame [m].
        diameter: D = |x1 - x2| [m].
        yaw: azimuth of x1 - x2 about +z from +x [rad].
        roll: elevation of x1 - x2 above the horizontal [rad].
    """

    centre: np.ndarray
    diameter: float
    yaw: float
    roll: float


def _point(x: object, field: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InvalidState(f"{field} must be a finite array of shape (3,), got {x!r}")
    return a


def sphere_from_ees(x1: np.ndarray, x2: np.ndarray) -> Sphere:
    """Equations (4)-(8), corrected: the sphere through two EE positions (shape (3,) [m])."""
    x1 = _point(x1, "x1")
    x2 = _point(x2, "x2")
    d = x1 - x2
    diameter = float(np.linalg.norm(d))  # (5): the norm of the difference
    if diameter < 1e-9:
        raise InvalidState("x1 and x2 coincide; the sphere needs two distinct EE positions")
    return Sphere(
        centre=(x1 + x2) / 2.0,  # (4)
        diameter=diameter,
        yaw=math.atan2(d[1], d[0]),  # (6)
        roll=math.atan2(d[2], math.hypot(d[0], d[1])),  # (7)-(8)
    )


def sphere_command(sphere: Sphere, d_centre: np.ndarray, d_yaw: float, d_roll: float) -> Sphere:
    """Equation (9): the commanded sphere, ``S_t = S_0 + integral of the command``.

    Args:
        d_centre: integrated translation of the centre, shape (3,) [m].
        d_yaw, d_roll: integrated yaw and roll [rad].
    """
    return Sphere(
        centre=sphere.centre + _point(d_centre, "d_centre"),
        diameter=sphere.diameter,
        yaw=sphere.yaw + float(d_yaw),
        roll=sphere.roll + float(d_roll),
    )


def sphere_direction(yaw: float, roll: float) -> np.ndarray:
    """Unit vector of azimuth ``yaw`` and elevation ``roll`` [rad], shape (3,)."""
    return np.array(
        [math.cos(roll) * math.cos(yaw), math.cos(roll) * math.sin(yaw), math.sin(roll)]
    )


def sphere_ees(sphere: Sphere) -> tuple[np.ndarray, np.ndarray]:
    """Equations (10)-(11), corrected: the two EE positions on the sphere, shape (3,) each [m]."""
    half = 0.5 * sphere.diameter * sphere_direction(sphere.yaw, sphere.roll)
    return sphere.centre + half, sphere.centre - half


__all__ = ["Sphere", "sphere_command", "sphere_direction", "sphere_ees", "sphere_from_ees"]
