"""The DEM time loop: a validated scene, advanced by fused numba kernels.

The simulation keeps a working copy of the particles sorted by cell (re-sorted at every neighbour
list rebuild for memory locality). The caller's :class:`~dem.state.ParticleState` keeps the caller's
order: it is read at the start of every :meth:`Simulation.step` call (so edits to ``state.x``,
``state.v``, ``state.omega``, ``state.radius`` or ``state.density`` between calls take effect) and
written back at its end. Per-particle inputs (external forces, drag) are given in the caller's order.

A particle whose position was edited between calls is re-validated like an initial condition (inside
the domain, overlaps at most 5 % of a diameter); the explicit step is checked against the stability
bound of a damped contact (dem/stability.py); an energy guard stops runs that gain energy
(dem/integrate.py); :meth:`Simulation.state_dict` / :meth:`Simulation.load_state_dict` are an exact
restart (dem/restart.py).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numba
import numpy as np

from . import restart
from .contact import ContactModel
from .integrate import (
    GUARD_DRAG_POWER,
    GUARD_E_REF,
    GUARD_LAST_E,
    GUARD_ON,
    GUARD_SIZE,
    GUARD_WORK,
    GUARD_WORK_POS,
    STATUS_ENERGY,
    STATUS_NONFINITE,
    compute_forces,
    elastic_energy,
    kinetic_energies,
    run_steps,
)
from .neighbours import JIT, grid_for, rebuild
from .state import ParticleState
from .validation import (
    MAX_INITIAL_OVERLAP,
    check_in_domain,
    check_state_arrays,
    check_time_step,
    check_wall_overlaps,
    edited_particles_ok,
    max_pair_overlap,
    real_number,
    step_count,
)
from .walls import AXIS_NAMES, Domain

__all__ = ["Simulation", "SimulationUnstable"]


class SimulationUnstable(RuntimeError):
    """The run went unstable (non-finite values, a particle running away, or an energy gain)."""

_NO_MASK = np.zeros(0, dtype=np.bool_)


@numba.njit(**JIT)
def _gather(src, ids, dst):
    # dst[k] = src[ids[k]]; returns True when dst changed
    changed = False
    for k in range(ids.shape[0]):
        o = ids[k]
        for c in range(src.shape[1]):
            val = src[o, c]
            if val != dst[k, c]:
                changed = True
                dst[k, c] = val
    return changed


@numba.njit(**JIT)
def _gather_moved(src, ids, dst, moved):
    # dst[k] = src[ids[k]]; moved[k] = True where dst changed; returns True when any did
    changed = False
    for k in range(ids.shape[0]):
        o = ids[k]
        for c in range(src.shape[1]):
            val = src[o, c]
            if val != dst[k, c]:
                changed = True
                moved[k] = True
                dst[k, c] = val
    return changed


@numba.njit(**JIT)
def _scatter(src, ids, dst):
    for k in range(ids.shape[0]):
        o = ids[k]
        for c in range(src.shape[1]):
            dst[o, c] = src[k, c]


def _as_vec3(name: str, a, n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (n, 3))
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) or (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries; allowed: finite values")
    return np.ascontiguousarray(arr)


class Simulation:
    """Soft-sphere DEM of a :class:`ParticleState` in a :class:`Domain`.

    Args:
        state: the particles (updated in place, caller's order kept).
        contact: the contact law.
        domain: box, periodic axes and walls (the walls are shared: toggling one here changes it
            there).
        gravity: gravitational acceleration g (3,) [m/s²].
        dt: time step Δt [s] (any real number type); default t_c / dt_safety. Refused above t_c/5
            and where a damped contact is unstable under the explicit step (dem/stability.py).
        dt_safety: t_c / Δt when dt is None (default 20, at least 5).
        skin: Verlet skin [m]; default 0.1 × the largest diameter.
        sort: sort the working copy by cell at each rebuild (locality; default True).
        energy_guard: stop with SimulationUnstable when the kinetic energy exceeds what gravity, the
            external forces and the drag can have supplied (dem/integrate.py; default True).

    Attributes:
        time: simulated time t [s].
        n_steps: steps done.
        dt: the time step Δt [s].
        contact_time_min: the binary contact time t_c used for the time-step rule [s].
        n_rebuilds: neighbour-list rebuilds so far.
    """

    def __init__(
        self,
        state: ParticleState,
        contact: ContactModel,
        domain: Domain,
        gravity: Sequence[float] = (0.0, -9.81, 0.0),
        dt: float | None = None,
        dt_safety: float = 20.0,
        skin: float | None = None,
        sort: bool = True,
        energy_guard: bool = True,
    ) -> None:
        if not isinstance(state, ParticleState):
            raise TypeError(f"state must be a ParticleState, got {type(state).__name__}")
        if not isinstance(contact, ContactModel):
            raise TypeError(f"contact must be a ContactModel, got {type(contact).__name__}")
        if not isinstance(domain, Domain):
            raise TypeError(f"domain must be a Domain, got {type(domain).__name__}")
        self.state = state
        self.contact = contact
        self.domain = domain
        domain.validate()
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity = {gravity!r} is invalid; allowed: a finite 3-vector [m/s^2]")
        self.gravity = g.copy()
        safety = real_number("dt_safety", dt_safety, "dt_safety >= 5")
        if not (math.isfinite(safety) and safety >= 5.0):
            raise ValueError(f"dt_safety = {dt_safety!r} is invalid; allowed range: dt_safety >= 5 "
                             "(dt = t_c/dt_safety must not exceed t_c/5)")
        self.dt_safety = safety
        self._dt_user = None if dt is None else real_number("dt [s]", dt, "0 < dt <= t_c/5")
        for name, flag in (("sort", sort), ("energy_guard", energy_guard)):
            if not isinstance(flag, bool | np.bool_):
                raise TypeError(f"{name} = {flag!r} is invalid; allowed: True or False")
        self._sort = bool(sort)
        self._energy_guard = bool(energy_guard)
        self._skin_user = None if skin is None else real_number("skin [m]", skin, "0 < skin < inf")
        self.time = 0.0
        self.n_steps = 0
        self.n_rebuilds = 0
        self._cp = contact.kernel_parameters()
        self._n_walls = len(domain.walls)
        self._setup_particles(first=True)

    # ------------------------------------------------------------------ set-up and validation
    def _setup_particles(self, first: bool) -> None:
        st = self.state
        check_state_arrays(st.x, st.v, st.omega, st.radius, st.density)
        n = st.n
        dom = self.domain
        # wrap the periodic axes
        for a in range(3):
            if dom.periodic[a]:
                lo, ln = dom.lower[a], dom.length[a]
                st.x[:, a] = lo + np.mod(st.x[:, a] - lo, ln)
                st.x[:, a] = np.where(st.x[:, a] >= dom.upper[a], lo, st.x[:, a])
        check_in_domain(st.x, dom)
        check_wall_overlaps(st.x, st.radius, dom)

        radius = np.ascontiguousarray(st.radius, dtype=np.float64).copy()
        mass = st.mass.astype(np.float64)
        inertia = st.inertia.astype(np.float64)
        self._radius0 = radius.copy()
        self._density0 = np.array(st.density, dtype=np.float64)

        # time step from the binary contact time
        t_c = self._min_contact_time(mass, radius)
        self.contact_time_min = t_c
        if self._dt_user is None:
            dt = t_c / self.dt_safety
        else:
            dt = self._dt_user
        self._dt = self._checked_time_step(dt, mass, radius, t_c)

        r_max = float(radius.max())
        if self._skin_user is None:
            skin = 0.2 * r_max
        else:
            skin = self._skin_user
            if not (math.isfinite(skin) and skin > 0.0):
                raise ValueError(f"skin = {skin!r} m is invalid; allowed range: 0 < skin < inf")
        self.skin = float(skin)
        cutoff = 2.0 * r_max + self.skin
        for a in range(3):
            if dom.periodic[a] and dom.length[a] < 2.0 * cutoff:
                raise ValueError(
                    f"periodic length along {AXIS_NAMES[a]} = {float(dom.length[a]):.6g} m is too short; "
                    f"allowed range: >= 2 (2 r_max + skin) = {float(2.0 * cutoff):.6g} m"
                )
        self._grid = grid_for(dom.lower, dom.upper, cutoff, n)
        self._lower = dom.lower.copy()
        self._upper = dom.upper.copy()
        self._box_len = dom.length.copy()
        self._periodic = np.array(dom.periodic, dtype=np.bool_)
        self._sync_walls()

        # working copy (caller order until the first sort)
        self._ids = np.arange(n, dtype=np.int64)
        self._x = np.ascontiguousarray(st.x, dtype=np.float64).copy()
        self._v = np.ascontiguousarray(st.v, dtype=np.float64).copy()
        self._w = np.ascontiguousarray(st.omega, dtype=np.float64).copy()
        self._vpr = self._v.copy()
        self._wpr = self._w.copy()
        self._f = np.zeros((n, 3))
        self._t = np.zeros((n, 3))
        self._xref = self._x.copy()
        if first or not hasattr(self, "_fext_user"):
            self._fext_user = np.zeros((n, 3))
            self._text_user = np.zeros((n, 3))
            self._beta_user = np.zeros(n)
            self._udrag_user = np.zeros((n, 3))
            self._has_ext = False
            self._has_drag = False
        self._fext = self._fext_user.copy()
        self._text = self._text_user.copy()
        self._udrag = self._udrag_user.copy()
        self._beta = self._beta_user.copy()
        self._jdrag = np.zeros((n, 3))
        self._rad = radius
        self._mass = mass
        self._inv_m = 1.0 / mass
        self._inv_i = 1.0 / inertia
        self._whist = np.zeros((n, self._n_walls, 3))
        self._start = np.zeros(n + 1, dtype=np.int64)
        self._nbr = np.zeros(0, dtype=np.int32)
        self._hist = np.zeros((0, 3))
        self._wf = np.zeros((self._n_walls, 3))
        self._wf_sum = np.zeros((self._n_walls, 3))
        self._wf_steps = 0
        self._info = np.zeros(5, dtype=np.int64)
        self._moved = np.zeros(n, dtype=np.bool_)
        self._recheck = np.zeros(n, dtype=np.bool_)   # caller order: edits still to validate
        self._guard = np.zeros(GUARD_SIZE)
        self._rebuild()
        self._check_pair_overlaps(_NO_MASK, "initial overlap")
        self._forces(dt_hist=0.0)
        self._set_drag_power()
        self._rebaseline()
        self._export()

    def _check_pair_overlaps(self, mask: np.ndarray, what: str) -> None:
        ratio, i, j = max_pair_overlap(self._x, self._rad, self._start, self._nbr, self._box_len,
                                       self._periodic, mask)
        if ratio > MAX_INITIAL_OVERLAP:
            a, b = sorted((int(self._ids[i]), int(self._ids[j])))
            raise ValueError(
                f"{what} of particles {a} and {b} is {ratio * 100:.3g} % of the smaller "
                f"diameter; allowed range: <= {MAX_INITIAL_OVERLAP * 100:g} %"
            )

    def _checked_time_step(self, dt: Any, mass: np.ndarray, radius: np.ndarray, t_c: float) -> float:
        """The time step as a float, after the t_c/5 rule and the stability bound of a damped contact."""
        value = check_time_step(dt, t_c)
        m_min, r_min = float(mass.min()), float(radius.min())
        modes = self.contact.contact_modes(0.5 * m_min, 0.5 * r_min, wall=False)
        if self._n_walls:
            modes += self.contact.contact_modes(m_min, r_min, wall=True)
        worst = min(modes, key=lambda m: m.max_time_step())
        if worst.stable(value):
            return value
        dt_max = worst.max_time_step()
        e = float(self.contact.restitution)
        how = (f"dt <= {dt_max:.4g} s (dt_safety >= {t_c / dt_max:.4g})" if self._dt_user is None
               else f"dt <= {dt_max:.4g} s")
        e_min = self._min_stable_restitution(value, m_min, r_min)
        alt = (f", or e >= {e_min:.3g} at this dt" if e_min is not None
               else " (no restitution is stable at this dt)")
        raise ValueError(
            f"restitution e = {e:.6g} with dt = {value:.6g} s is outside the stable range of the explicit "
            f"contact step: the {worst.name} mode (omega dt = {worst.omega * value:.4g}, damping ratio "
            f"zeta = {worst.zeta:.4g}) is stable only for omega dt < {worst.omega * dt_max:.4g} (velocity "
            f"Verlet with the dashpot on the predicted velocity, docs/dem.md 'Stability'); allowed: {how}"
            f"{alt}. A dense bed needs a time step about 2.6 times shorter still (measured, docs/dem.md)"
        )

    def _min_stable_restitution(self, dt: float, m_min: float, r_min: float) -> float | None:
        """Smallest e in (0, 1] for which every binary contact mode is stable at dt (bisection)."""

        def stable(e: float) -> bool:
            c = dataclasses.replace(self.contact, restitution=e)
            modes = c.contact_modes(0.5 * m_min, 0.5 * r_min, wall=False)
            if self._n_walls:
                modes += c.contact_modes(m_min, r_min, wall=True)
            return all(m.stable(dt) for m in modes)

        if not stable(1.0):
            return None
        # bisection on log10 e (stability is monotone in e at fixed dt): unstable at 1e-300, stable at 1
        llo, lhi = -300.0, 0.0
        for _ in range(60):
            mid = 0.5 * (llo + lhi)
            if stable(10.0**mid):
                lhi = mid
            else:
                llo = mid
        return 10.0**lhi

    def _set_drag_power(self) -> None:
        # bound on the power the drag can supply: β (u − v)·v ≤ β |u|²/4 (dem/integrate.py)
        u2 = np.einsum("ij,ij->i", self._udrag_user, self._udrag_user)
        self._guard[GUARD_DRAG_POWER] = 0.25 * float(self._beta_user @ u2) if self._has_drag else 0.0

    def _rebaseline(self) -> None:
        """Energy reference E_ref = E_k + E_rot + E_el now, work reset (the guard, dem/integrate.py)."""
        ek, er = kinetic_energies(self._v, self._w, self._mass, self._inv_i)
        g = self._guard
        g[GUARD_E_REF] = float(ek + er) + self.elastic_energy()
        g[GUARD_WORK] = 0.0
        g[GUARD_WORK_POS] = 0.0
        g[GUARD_ON] = 1.0 if self._energy_guard else 0.0

    def _min_contact_time(self, mass: np.ndarray, radius: np.ndarray) -> float:
        c = self.contact
        m_min = float(mass.min())
        r_min = float(radius.min())
        # particle–particle: the lightest pair (m* = m_min/2, R* = r_min/2); walls: m* = m_i, R* = r_i
        t_pp = c.contact_time(0.5 * m_min, 0.5 * r_min, wall=False)
        # every wall counts, active or not (a wall can be switched on later)
        t_pw = c.contact_time(m_min, r_min, wall=True) if self._n_walls else math.inf
        return min(t_pp, t_pw)

    def _sync_walls(self) -> None:
        walls = self.domain.walls
        if len(walls) != self._n_walls:
            raise ValueError("walls cannot be added to or removed from the domain after the "
                             "Simulation is built; use set_wall_active")
        self.domain.validate()
        nw = len(walls)
        self._wall_p = np.array([w.point for w in walls], dtype=np.float64).reshape(nw, 3)
        self._wall_n = np.array([w.normal for w in walls], dtype=np.float64).reshape(nw, 3)
        self._wall_on = np.array([bool(w.active) for w in walls], dtype=np.bool_).reshape(nw)
        self._wall_names = [w.name for w in walls]

    def _rebuild(self) -> None:
        g = self._grid
        self._start, self._nbr, self._hist, self._wp_i, self._wp_w, _ = rebuild(
            (self._x, self._v, self._w, self._vpr, self._wpr, self._f, self._t, self._xref,
             self._fext, self._text, self._udrag, self._jdrag),
            (self._rad, self._mass, self._inv_m, self._inv_i, self._beta),
            self._ids, self._whist, self._start, self._nbr, self._hist,
            self._lower, self._box_len, g.inv_h, g.ncell, self._periodic, self.skin,
            self._wall_p, self._wall_n, self._wall_on, self._sort,
        )
        self._xref[:] = self._x
        self.n_rebuilds += 1

    def _forces(self, dt_hist: float) -> None:
        self._f[:] = 0.0
        self._t[:] = 0.0
        ncont = compute_forces(
            self._x, self._v, self._w, self._f, self._t, self._rad, self._mass,
            self._start, self._nbr, self._hist, self._wp_i, self._wp_w, self._whist,
            self._wall_p, self._wall_n, self._box_len, self._periodic, self._cp, dt_hist, self._wf,
        )
        self._info[3] = ncont

    def _export(self) -> None:
        st = self.state
        _scatter(self._x, self._ids, st.x)
        _scatter(self._v, self._ids, st.v)
        _scatter(self._w, self._ids, st.omega)

    def _import(self) -> None:
        st = self.state
        n = self._x.shape[0]
        for name in ("x", "v", "omega", "radius", "density"):
            a = getattr(st, name)
            want = (n, 3) if name in ("x", "v", "omega") else (n,)
            if not (isinstance(a, np.ndarray) and a.shape == want and a.dtype == np.float64
                    and a.flags.c_contiguous):
                arr = np.ascontiguousarray(a, dtype=np.float64)
                if arr.shape != want:
                    raise ValueError(f"state.{name} must keep shape {want}, got {arr.shape}")
                setattr(st, name, arr.copy())
        if not (np.array_equal(st.radius, self._radius0)
                and np.array_equal(st.density, self._density0)):
            # radii or densities changed: rebuild everything (keeps time and external inputs)
            self._reset_with_user_inputs()
            return
        x_changed = _gather_moved(st.x, self._ids, self._x, self._moved)
        changed = _gather(st.v, self._ids, self._v)
        changed |= _gather(st.omega, self._ids, self._w)
        walls_changed = self._walls_changed()
        if walls_changed:
            self._sync_walls()
            for k, on in enumerate(self._wall_on):
                if not on:
                    self._whist[:, k, :] = 0.0
        if x_changed or changed or walls_changed or self._recheck.any():
            if not np.all(np.isfinite(self._x)):
                raise ValueError("state.x has non-finite entries; allowed: finite values")
            if x_changed:
                self._wrap_moved()
                self._recheck[self._ids[self._moved]] = True
                self._moved[:] = False
            self._rebuild()
            if self._recheck.any():
                self._check_edited()
            self._forces(dt_hist=0.0)
            self._rebaseline()

    def _wrap_moved(self) -> None:
        """Wrap edited positions into [lower, upper) on the periodic axes (as at construction)."""
        for a in range(3):
            if not self._periodic[a]:
                continue
            col = self._x[:, a]
            out = self._moved & ((col < self._lower[a]) | (col >= self._upper[a]))
            if out.any():
                lo, ln = self._lower[a], self._box_len[a]
                w = lo + np.mod(col[out] - lo, ln)
                col[out] = np.where(w >= self._upper[a], lo, w)

    def _check_edited(self) -> None:
        """Validate the particles whose position was edited like an initial condition (O(pairs)).

        Until they pass, every later step() call checks them again (the edit stays pending).
        """
        mask = self._recheck[self._ids]
        slots = np.flatnonzero(mask)
        if not edited_particles_ok(self._x, self._rad, slots, self._lower, self._upper, self._periodic,
                                   self._wall_p, self._wall_n, self._wall_on, MAX_INITIAL_OVERLAP):
            labels = self._ids[slots]
            xs = self._x[slots]
            check_in_domain(xs, self.domain, labels=labels)
            check_wall_overlaps(xs, self._rad[slots], self.domain, labels=labels,
                                what="overlap after an edit of state.x")
        self._check_pair_overlaps(mask, "overlap after an edit of state.x")
        self._recheck[:] = False

    def _reset_with_user_inputs(self) -> None:
        time, n_steps, n_reb = self.time, self.n_steps, self.n_rebuilds
        self._setup_particles(first=False)
        self.time, self.n_steps = time, n_steps
        self.n_rebuilds += n_reb

    def _walls_changed(self) -> bool:
        walls = self.domain.walls
        if len(walls) != self._n_walls:
            return True
        for k, w in enumerate(walls):
            if (bool(w.active) != bool(self._wall_on[k]) or not np.array_equal(w.point,
                                                                              self._wall_p[k])
                    or not np.array_equal(w.normal, self._wall_n[k])):
                return True
        return False

    # ------------------------------------------------------------------ public API
    @property
    def dt(self) -> float:
        """Time step Δt [s]."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        # a new step is validated like the first one (0 < Δt ≤ t_c/5, stable damped contacts)
        user = self._dt_user
        self._dt_user = value
        try:
            self._dt = self._checked_time_step(value, self._mass, self._rad, self.contact_time_min)
        except (TypeError, ValueError):
            self._dt_user = user
            raise
        self._dt_user = self._dt

    def step(self, n: int = 1) -> None:
        """Advance n time steps (one numba call).

        Args:
            n: number of steps, an integer ≥ 0 (int or numpy integer).

        Raises:
            TypeError: n is not an integer (2.7, "10", True).
            ValueError: n < 0; or state.x was edited so that a particle is outside the domain or
                overlaps a particle or a wall by more than 5 % of a diameter (checked before any step;
                the edit stays pending until it is fixed).
            SimulationUnstable: non-finite values, a particle moving more than 0.2 r_i per step, or
                a kinetic energy above what the loads can have supplied (the energy guard); the state
                is written back first (time and n_steps count the steps done).
        """
        n = step_count(n)
        if n == 0:
            return
        self._import()
        self._jdrag[:] = 0.0
        g = self._grid
        info = self._info
        self._start, self._nbr, self._hist, self._wp_i, self._wp_w = run_steps(
            n, self.dt, self.gravity, self._cp,
            self._x, self._v, self._w, self._vpr, self._wpr, self._f, self._t, self._xref,
            self._fext, self._text, self._udrag, self._rad, self._mass, self._inv_m, self._inv_i, self._beta,
            self._ids, self._whist, self._start, self._nbr, self._hist, self._wp_i, self._wp_w,
            self._wall_p, self._wall_n, self._wall_on,
            self._lower, self._upper, self._box_len, g.inv_h, g.ncell, self._periodic,
            self.skin, self._sort, self._has_ext, self._has_drag,
            self._wf, self._wf_sum, info, self._jdrag, self._guard,
        )
        done = int(info[4])
        self.n_steps += done
        self.time += done * self.dt
        self.n_rebuilds += int(info[2])
        self._wf_steps = done
        self._export()
        if info[0] != 0:
            slot = int(info[1])
            pid = int(self._ids[slot]) if slot >= 0 else -1
            vel = self._v[slot] if slot >= 0 else np.full(3, np.nan)
            speed = float(np.linalg.norm(vel))
            if info[0] == STATUS_NONFINITE:
                msg = f"non-finite position or velocity (particle {pid}, v = {vel.tolist()})"
            elif info[0] == STATUS_ENERGY:
                gd = self._guard
                fastest = int(np.argmax(np.einsum("ij,ij->i", self._v, self._v)))
                msg = (f"energy gain: E_k + E_rot = {gd[GUARD_LAST_E]:.4g} J exceeds E_ref + W = "
                       f"{gd[GUARD_E_REF] + gd[GUARD_WORK]:.4g} J (E_ref = {gd[GUARD_E_REF]:.4g} J, the "
                       f"energy at the last reference state; W = {gd[GUARD_WORK]:.4g} J, the work of "
                       "gravity, external forces and drag since) by more than E_ref + W+ = "
                       f"{gd[GUARD_E_REF] + gd[GUARD_WORK_POS]:.4g} J; fastest particle "
                       f"{int(self._ids[fastest])}, |v| = {float(np.linalg.norm(self._v[fastest])):.4g} m/s. "
                       "Passive contacts cannot do this: the explicit step is unstable (a dense bed "
                       "needs a time step about 2.6 times shorter than the bound of one contact, "
                       "ContactModel.stable_time_step; docs/dem.md 'Stability')")
            else:
                r = float(self._rad[slot])
                msg = (f"particle {pid} runs away: |v| = {speed:.4g} m/s moves it "
                       f"{speed * self.dt / r:.3g} radii per step (limit 0.2)")
            raise SimulationUnstable(
                f"simulation unstable at step {self.n_steps} (t = {self.time:.6g} s): {msg}. "
                f"Check the time step (dt = {self.dt:.4g} s, t_c = {self.contact_time_min:.4g} s), "
                "the stiffness and the external forces."
            )

    def set_external(
        self,
        force: np.ndarray | None = None,
        torque: np.ndarray | None = None,
        drag_coefficient: np.ndarray | float | None = None,
        drag_velocity: np.ndarray | None = None,
    ) -> None:
        """Per-particle external inputs, in the caller's order; each is kept until changed.

        ``None`` leaves an input unchanged; pass zeros to clear it (or call :meth:`clear_external`).

        Args:
            force: external force F_i, (N, 3) or (3,) [N].
            torque: external torque T_i, (N, 3) or (3,) [N m].
            drag_coefficient: linear drag coefficient β_i ≥ 0, (N,) or scalar [kg/s]; the drag
                β_i (u_i − v_i) is integrated implicitly (docs/design.md §3).
            drag_velocity: the fluid velocity u_i seen by each particle, (N, 3) or (3,) [m/s].
        """
        n = self._x.shape[0]
        ids = self._ids
        if force is not None:
            self._fext_user = _as_vec3("force", force, n).copy()
            self._fext[:] = self._fext_user[ids]
        if torque is not None:
            self._text_user = _as_vec3("torque", torque, n).copy()
            self._text[:] = self._text_user[ids]
        if drag_coefficient is not None:
            b = np.asarray(drag_coefficient, dtype=np.float64)
            b = np.broadcast_to(b, (n,)) if b.ndim == 0 else b
            if b.shape != (n,):
                raise ValueError(f"drag_coefficient must have shape ({n},) or be a scalar, got "
                                 f"{b.shape}")
            bad = np.flatnonzero(~(b >= 0.0) | ~np.isfinite(b))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"drag_coefficient[{i}] = {float(b[i]):.6g} kg/s is invalid; allowed range: "
                                 "0 <= beta < inf")
            self._beta_user = np.ascontiguousarray(b).copy()
            self._beta[:] = self._beta_user[ids]
        if drag_velocity is not None:
            self._udrag_user = _as_vec3("drag_velocity", drag_velocity, n).copy()
            self._udrag[:] = self._udrag_user[ids]
        self._has_ext = bool(np.any(self._fext_user) or np.any(self._text_user))
        self._has_drag = bool(np.any(self._beta_user))
        self._set_drag_power()

    def drag_impulse(self) -> np.ndarray:
        """Drag impulse J_i = Σ_k h β_i (u_i − v_i^new) applied during the last :meth:`step` call [N s].

        Summed over every implicit half kick, in the caller's order, shape (N, 3): with u_i fixed over
        the call, J_i = β_i n Δt (u_i − v̄_i) defines the particles' mean velocity v̄_i over the call
        (what the coupling projects so that the fluid loses exactly the momentum the grains gain).
        """
        out = np.empty_like(self._jdrag)
        _scatter(self._jdrag, self._ids, out)
        return out

    def clear_external(self) -> None:
        """Remove all external forces, torques and drag."""
        n = self._x.shape[0]
        self.set_external(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.zeros((n, 3)))

    def set_wall_active(self, name: str, active: bool) -> None:
        """Switch a wall on or off (takes effect at the next step; history of the wall cleared)."""
        self.domain.wall(name).active = bool(active)

    def remove_wall(self, name: str) -> None:
        """Remove a wall (e.g. the gate at t = 0): same as ``set_wall_active(name, False)``."""
        self.set_wall_active(name, False)

    def wall_forces(self, mean: bool = False) -> dict[str, np.ndarray]:
        """Force exerted by the particles on each wall [N].

        Args:
            mean: False: at the last step; True: averaged over the steps of the last step() call.
        """
        if mean and self._wf_steps > 0:
            data = self._wf_sum / self._wf_steps
        else:
            data = self._wf
        return {name: data[k].copy() for k, name in enumerate(self._wall_names)}

    def contact_forces(self) -> np.ndarray:
        """Contact force on each particle at the last force evaluation, (N, 3) in caller order [N]."""
        out = np.empty_like(self._f)
        _scatter(self._f, self._ids, out)
        return out

    def contact_torques(self) -> np.ndarray:
        """Contact torque on each particle at the last force evaluation, (N, 3) [N m]."""
        out = np.empty_like(self._t)
        _scatter(self._t, self._ids, out)
        return out

    def contacts(self) -> int:
        """Number of particle–particle contacts (overlap > 0) at the last step."""
        return int(self._info[3])

    def kinetic_energy(self) -> float:
        """Translational kinetic energy ½ Σ m_i |v_i|² [J]."""
        return float(kinetic_energies(self._v, self._w, self._mass, self._inv_i)[0])

    def rotational_energy(self) -> float:
        """Rotational kinetic energy ½ Σ I_i |ω_i|² [J]."""
        return float(kinetic_energies(self._v, self._w, self._mass, self._inv_i)[1])

    def elastic_energy(self) -> float:
        """Energy stored in the contact springs (normal and, linear law, tangential) [J]."""
        return float(elastic_energy(self._x, self._rad, self._start, self._nbr, self._hist,
                                    self._wp_i, self._wp_w, self._whist, self._wall_p,
                                    self._wall_n, self._box_len, self._periodic, self._cp))

    def gravitational_energy(self) -> float:
        """Potential energy −Σ m_i g·x_i [J] (zero at the origin)."""
        return float(-np.sum(self._mass * (self._x @ self.gravity)))

    @property
    def n_particles(self) -> int:
        """Number of particles N."""
        return int(self._x.shape[0])

    @property
    def neighbour_pairs(self) -> int:
        """Pairs in the current Verlet list."""
        return int(self._nbr.shape[0])

    # ------------------------------------------------------------------ restart (dem/restart.py)
    def state_dict(self) -> dict[str, np.ndarray | float | int | str]:
        """The whole state of the run as a flat dict of arrays, floats, ints and strings (npz-storable).

        Positions, velocities, spins, radii, densities (the caller's state as it is now, and the
        cell-sorted working copy), the tangential springs with their pair keys, the neighbour and wall
        lists with their reference positions and cell order, the forces of the last evaluation, the
        walls and gate (as the domain holds them and as the simulation last saw them), the external
        inputs, time, counters, Δt and the energy guard. :meth:`load_state_dict` of it continues the
        run bit for bit.
        """
        return restart.simulation_state(self)

    def load_state_dict(self, d: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` exactly (the next steps are bit-identical to the original's).

        This Simulation must have been built with an equal ContactModel, the same domain box and wall
        names, and the same number of particles; its state arrays are overwritten in place, its walls
        get the saved points, normals and active flags (the gate state), and time, counters, Δt,
        gravity and the external inputs are those of the dict.

        Raises:
            ValueError: a dict of another format, contact law, domain or N (names what differs).
        """
        restart.restore_simulation(self, d)

    @classmethod
    def from_state_dict(cls, d: dict[str, Any]) -> Simulation:
        """A new Simulation rebuilt from a :meth:`state_dict` alone (its own ContactModel, Domain, state)."""
        return restart.new_from_state(cls, d)

    def save(self, path: str | os.PathLike) -> Path:
        """Write :meth:`state_dict` to ``path`` (``.npz``), atomically: a temporary file, then os.replace.

        Returns:
            The path written.
        """
        return restart.write_state(path, self.state_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Simulation:
        """Rebuild a Simulation from a file written by :meth:`save` (exact restart).

        Raises:
            FileNotFoundError: no such file.
            ValueError: the file is not a readable checkpoint (names the file).
        """
        return cls.from_state_dict(restart.read_state(path))
