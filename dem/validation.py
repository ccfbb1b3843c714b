"""Input checks of the DEM, run before any step.

Each error names the parameter, its value and the allowed range.
"""

from __future__ import annotations

import math
import numbers

import numba
import numpy as np

from .neighbours import JIT, pair_distance2
from .walls import AXIS_NAMES, Domain

__all__ = [
    "real_number",
    "step_count",
    "MAX_INITIAL_OVERLAP",
    "DT_LIMIT_FRACTION",
    "check_state_arrays",
    "check_in_domain",
    "check_wall_overlaps",
    "max_pair_overlap",
    "edited_particles_ok",
    "check_time_step",
]

MAX_INITIAL_OVERLAP = 0.05   # fraction of the (smaller) diameter
DT_LIMIT_FRACTION = 0.2      # dt <= t_c / 5


def real_number(name: str, value: object, allowed: str) -> float:
    """``value`` as a float when it is a real number (Python or numpy; not bool, not str).

    Args:
        name: the parameter, as the error names it (e.g. "dt [s]").
        value: what was given.
        allowed: the allowed range, as the error states it (e.g. "0 < dt <= t_c/5 = 1e-5 s").

    Raises:
        TypeError: not a real number (a bool, a str, None, an array...).
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} = {value!r} ({type(value).__name__}) is not a real number; allowed: a "
                        f"real number with {allowed}")
    return float(value)


def step_count(n: object) -> int:
    """The number of steps n as an int: an integer >= 0 (Python or numpy; not bool, not a float or str).

    Raises:
        TypeError: not an integer (2.7, "10", True).
        ValueError: n < 0.
    """
    if isinstance(n, bool | np.bool_) or not isinstance(n, numbers.Integral):
        raise TypeError(f"n = {n!r} ({type(n).__name__}) is not a number of steps; allowed: an integer "
                        "n >= 0 (int or numpy integer)")
    if n < 0:
        raise ValueError(f"n = {int(n)} steps is invalid; allowed range: n >= 0")
    return int(n)


def check_state_arrays(x: np.ndarray, v: np.ndarray, omega: np.ndarray, radius: np.ndarray,
                       density: np.ndarray) -> None:
    """Shapes, finiteness, radius > 0 and density > 0.

    Raises:
        ValueError: naming the first offending particle.
    """
    xs = np.shape(x)
    if len(xs) != 2 or xs[1] != 3 or xs[0] < 1:
        raise ValueError(f"state.x must have shape (N, 3) with N >= 1 particles, got {xs}")
    n = xs[0]
    for name, a in (("radius", radius), ("density", density)):
        if np.shape(a) != (n,):
            got = f"length {np.shape(a)[0]}" if np.ndim(a) == 1 else f"shape {np.shape(a)}"
            raise ValueError(f"state.{name} has {got}; expected length N = {n} (one per particle, "
                             f"N = len(state.x))")
    for name, a, shape in (("x", x, (n, 3)), ("v", v, (n, 3)), ("omega", omega, (n, 3)),
                           ("radius", radius, (n,)), ("density", density, (n,))):
        if np.shape(a) != shape:
            raise ValueError(f"state.{name} must have shape {shape}, got {np.shape(a)}")
        bad = np.flatnonzero(~np.isfinite(np.asarray(a)).reshape(n, -1).all(axis=1))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"state.{name}[{i}] = {np.asarray(a)[i]!r} is not finite; "
                             "allowed: finite values")
    bad = np.flatnonzero(~(radius > 0.0) | ~np.isfinite(radius))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"radius[{i}] = {float(radius[i]):.6g} m is invalid; allowed range: "
                         f"0 < radius < inf ({bad.size} particle(s) affected)")
    bad = np.flatnonzero(~(density > 0.0) | ~np.isfinite(density))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"density[{i}] = {float(density[i]):.6g} kg/m^3 is invalid; allowed range: "
                         f"0 < density < inf ({bad.size} particle(s) affected)")


def check_in_domain(x: np.ndarray, domain: Domain, labels: np.ndarray | None = None) -> None:
    """Check the centres lie inside the box and on the inner side of every active wall.

    Non-periodic axes only: periodic ones are wrapped by the caller beforehand.

    Args:
        x: centres (M, 3) [m].
        domain: the domain.
        labels: the particle number of each row, as the error names it (default: the row).

    Raises:
        ValueError: naming the particle, its coordinate and the allowed range.
    """
    for a in range(3):
        if domain.periodic[a]:
            continue
        lo, hi = domain.lower[a], domain.upper[a]
        bad = np.flatnonzero((x[:, a] < lo) | (x[:, a] > hi))
        if bad.size:
            i = int(bad[0])
            p = i if labels is None else int(labels[i])
            raise ValueError(
                f"particle {p} is outside the domain: x[{p}, {a}] ({AXIS_NAMES[a]}) = "
                f"{float(x[i, a]):.6g} m; allowed range: {float(lo):.6g} <= {AXIS_NAMES[a]} <= "
                f"{float(hi):.6g} ({bad.size} particle(s) outside)"
            )
    for w in domain.walls:
        if not w.active:
            continue
        dist = w.signed_distance(x)
        bad = np.flatnonzero(dist < 0.0)
        if bad.size:
            i = int(bad[0])
            p = i if labels is None else int(labels[i])
            raise ValueError(
                f"particle {p} is outside the domain, behind wall {w.name!r}: signed distance "
                f"{float(dist[i]):.6g} m; allowed range: >= 0 (centre on the side the normal points to)"
            )


def check_wall_overlaps(x: np.ndarray, radius: np.ndarray, domain: Domain,
                        labels: np.ndarray | None = None, what: str = "initial overlap") -> None:
    """Initial particle–wall overlap at most 5 % of the diameter.

    Args:
        x: centres (M, 3) [m].
        radius: radii (M,) [m].
        domain: the domain.
        labels: the particle number of each row, as the error names it (default: the row).
        what: how the error names the overlap.

    Raises:
        ValueError: naming the particle, the wall and the overlap.
    """
    for w in domain.walls:
        if not w.active:
            continue
        if x.shape[0] == 0:
            return
        ratio = (radius - w.signed_distance(x)) / (2.0 * radius)
        i = int(np.argmax(ratio))
        if ratio[i] > MAX_INITIAL_OVERLAP:
            p = i if labels is None else int(labels[i])
            raise ValueError(
                f"{what} of particle {p} with wall {w.name!r} is {ratio[i] * 100:.3g} % of "
                f"its diameter; allowed range: <= {MAX_INITIAL_OVERLAP * 100:g} %"
            )


@numba.njit(**JIT)
def max_pair_overlap(x, rad, start, nbr, box_len, periodic, mask):
    """Largest δ / (2 min(r_i, r_j)) over the listed pairs with mask[i] or mask[j]; returns (ratio, i, j).

    mask: (N,) bool, or an empty array for every pair.
    """
    best = 0.0
    bi = -1
    bj = -1
    every = mask.shape[0] == 0
    for i in range(x.shape[0]):
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            if not (every or mask[i] or mask[j]):
                continue
            dd = pair_distance2(x, i, j, box_len, periodic)
            delta = rad[i] + rad[j] - math.sqrt(dd)
            if delta > 0.0:
                r = delta / (2.0 * min(rad[i], rad[j]))
                if r > best:
                    best = r
                    bi = i
                    bj = j
    return best, bi, bj


@numba.njit(**JIT)
def edited_particles_ok(x, rad, slots, lower, upper, periodic, wall_p, wall_n, wall_on, max_overlap):
    """Whether the particles in ``slots`` are inside the box, in front of every active wall, overlapping none.

    The fast path of the re-check after an edit of state.x: non-periodic axes within [lower, upper],
    signed distance to every active wall ≥ 0 and wall overlap ≤ ``max_overlap`` of the diameter. The
    messages come from :func:`check_in_domain` and :func:`check_wall_overlaps` when this is False.
    """
    for q in range(slots.shape[0]):
        i = slots[q]
        for a in range(3):
            if not periodic[a] and (x[i, a] < lower[a] or x[i, a] > upper[a]):
                return False
        for w in range(wall_p.shape[0]):
            if not wall_on[w]:
                continue
            dist = ((x[i, 0] - wall_p[w, 0]) * wall_n[w, 0] + (x[i, 1] - wall_p[w, 1]) * wall_n[w, 1]
                    + (x[i, 2] - wall_p[w, 2]) * wall_n[w, 2])
            if dist < 0.0 or (rad[i] - dist) / (2.0 * rad[i]) > max_overlap:
                return False
    return True


def check_time_step(dt: object, t_c: float) -> float:
    """Check the time step: a real number with 0 < dt ≤ t_c/5; returns it as a float.

    Raises:
        TypeError: dt is not a real number (a str, a bool...).
        ValueError: naming dt, t_c and the limit.
    """
    limit = DT_LIMIT_FRACTION * t_c
    allowed = f"0 < dt <= t_c/5 = {limit:.6g} s"
    value = real_number("dt [s]", dt, allowed)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"dt = {dt!r} s is invalid; allowed range: {allowed}")
    if value > limit * (1.0 + 1e-12):
        raise ValueError(
            f"dt = {value:.6g} s exceeds the stability limit; allowed range: 0 < dt <= t_c/5 = "
            f"{limit:.6g} s (binary contact time t_c = {t_c:.6g} s; default dt = t_c/20)"
        )
    return value
