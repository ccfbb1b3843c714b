"""Boundary conditions of the VANS solver, given by facet tag (an integer or a facet-group name).

* ``NoSlip(tag)``: u = 0.
* ``FreeSlip(tag)``: u·n = 0, zero tangential viscous traction. Only on planes normal to a coordinate
  axis (the normal component is then one Cartesian component, imposed strongly).
* ``Velocity(tag, value)``: u = value, a constant vector, a callable ``f(x)`` or ``f(x, t)`` returning
  an array of shape (gdim, n) (re-interpolated at every time level when it takes t), or a dolfinx
  Function on the velocity space (the caller may update it between steps).
* ``Pressure(tag, value=0.0)``: "do-nothing" outflow/inflow with the pressure level p₀ imposed weakly
  (see :mod:`vansfem.vans.forms`); ``value`` is a float or a callable of the UFL spatial coordinate
  returning a UFL scalar (e.g. the hydrostatic ``lambda x: rho*g*(L_y - x[1])``).

A domain without any ``Pressure`` boundary is closed: the pressure is defined up to a constant, which
the solver removes (null space) and fixes by the mean value ``pressure_mean``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["NoSlip", "FreeSlip", "Velocity", "Pressure", "BoundaryCondition"]


@dataclass(frozen=True)
class NoSlip:
    """u = 0 on the facets of ``tag``."""

    tag: int | str


@dataclass(frozen=True)
class FreeSlip:
    """u·n = 0 (and zero tangential traction) on an axis-aligned plane ``tag``."""

    tag: int | str


@dataclass(frozen=True)
class Velocity:
    """u = value on the facets of ``tag`` (constant vector, callable f(x) / f(x, t), or Function)."""

    tag: int | str
    value: Sequence[float] | Callable[..., Any] | Any


@dataclass(frozen=True)
class Pressure:
    """Prescribed pressure level p₀ (weak, do-nothing type) on the facets of ``tag``."""

    tag: int | str
    value: float | Callable[[Any], Any] = 0.0


BoundaryCondition = NoSlip | FreeSlip | Velocity | Pressure
