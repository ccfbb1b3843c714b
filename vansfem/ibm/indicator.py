"""The IBM indicator α(x) of the grains and the grain-wise sums of the immersed forcing.

No dolfinx here: this module works on arrays of points (the P1 and P2 dof
coordinates of a mesh) so that it can be tested and timed without a mesh; `vansfem.ibm.fluid` joins it
to the fluid.

The radial profile (seed §1.2, written out in docs/ibm.md). For grain j of radius R_j = d_j/2 with the
interface model (σ, l_c), let r = |x − x_j| (minimum image on periodic axes) and
r_½ = R_j + l_c − σ. Then

    α_j(r) = 1                                   for r ≤ r_½ − σ,
    α_j(r) = ½ (1 − sin(π (r − r_½) / (2σ)))     for |r − r_½| < σ,
    α_j(r) = 0                                   for r ≥ r_½ + σ = R_j + l_c,

so α_j(r_½) = ½, the transition is exactly 2σ wide, α is C¹ (its slope vanishes at both ends) and its
support is compact: a grain touches only the points within R_j + l_c of its centre.
R_o: l_c = σ (α = ½ on the contact sphere r = R_j); R_i: l_c = 0 (α = 0 on the contact sphere).

Its volume (used by (2.1) and by the tests) is, exactly,

    V_solid = ∫ α_j dV = 4π/3 r_½³ + 4π r_½ σ² (1 − 8/π²)    (a disc in 2D: π r_½² + σ² (π − 8/π)).

Combination of near-contact grains (the α of two grains overlap by up to 2 l_c at contact):
``combine="sum"`` (default) α = min(1, Σ_j α_j) — a volume fraction, additive where the grains'
diffuse shells overlap partially and capped where they would exceed 1 — or ``combine="union"``
α = 1 − Π_j (1 − α_j). In both, the rigid velocity is the α-weighted mean
ū(x) = Σ_j α_j (v_j + ω_j × r_j) / Σ_j α_j, and the share of grain j in the forcing at x is
w_j(x) = α_j / Σ_k α_k, so that Σ_j w_j = 1 wherever α > 0 and the grain-wise forces sum to the
force on the fluid exactly.

Note on (1.3): the seed writes v_j + r × ω_j; the rigid-body velocity is v_j + ω_j × r (r = x − x_j),
which is what is implemented.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from dem.binning import bin_points

__all__ = [
    "GrainIndicator",
    "InterfaceModel",
    "alpha_profile",
    "solid_fraction_ratio",
    "solid_volume",
]


# ----------------------------------------------------------------------------------------------------
# The profile
# ----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class InterfaceModel:
    """The diffuse fluid–solid interface of a grain (seed §1.2).

    Attributes:
        sigma: σ [m], half the width of the transition of α from 1 to 0, > 0.
        contact_length: l_c [m], 0 ≤ l_c ≤ σ: R_o has l_c = σ, R_i has l_c = 0.
    """

    sigma: float
    contact_length: float

    def __post_init__(self) -> None:
        if not (self.sigma > 0 and math.isfinite(self.sigma)):
            raise ValueError(f"sigma = {self.sigma!r} is out of range: allowed (0, inf) m")
        if not (0 <= self.contact_length <= self.sigma):
            raise ValueError(f"contact_length = {self.contact_length!r} is out of range: allowed "
                             f"[0, sigma = {self.sigma}] m (R_i: 0, R_o: sigma)")

    @classmethod
    def ro(cls, sigma: float) -> InterfaceModel:
        """R_o: l_c = σ, α = ½ on the contact sphere."""
        return cls(sigma, sigma)

    @classmethod
    def ri(cls, sigma: float) -> InterfaceModel:
        """R_i: l_c = 0, α = 0 on the contact sphere."""
        return cls(sigma, 0.0)

    @classmethod
    def named(cls, name: str, sigma: float) -> InterfaceModel:
        """``"Ro"`` or ``"Ri"`` (case-insensitive) with σ [m]."""
        key = name.lower().replace("_", "")
        if key == "ro":
            return cls.ro(sigma)
        if key == "ri":
            return cls.ri(sigma)
        raise ValueError(f"interface name = {name!r} is not known: allowed 'Ro' or 'Ri'")

    def r_half(self, radius: float | np.ndarray) -> float | np.ndarray:
        """r_½ = R + l_c − σ [m], where α = ½."""
        return radius + self.contact_length - self.sigma

    def support(self, radius: float | np.ndarray) -> float | np.ndarray:
        """R + l_c [m]: α = 0 beyond."""
        return radius + self.contact_length

    def check_radius(self, radius: np.ndarray) -> None:
        """Raise ValueError unless every r_½ − σ ≥ 0 (the profile must reach 1 at the centre)."""
        radius = np.asarray(radius, dtype=float)
        bad = radius + self.contact_length - 2 * self.sigma < 0
        if np.any(bad) or np.any(~np.isfinite(radius)):
            r = float(radius[np.argmax(bad)]) if np.any(bad) else float("nan")
            raise ValueError(f"radius = {r!r} is out of range: allowed >= 2 sigma - l_c = "
                             f"{2 * self.sigma - self.contact_length:g} m")


def alpha_profile(r: np.ndarray, r_half: float, sigma: float) -> np.ndarray:
    """α(r) of one grain (module docstring), vectorised over the distances r [m]."""
    r = np.asarray(r, dtype=float)
    s = np.clip((r - r_half) / sigma, -1.0, 1.0)
    return 0.5 * (1.0 - np.sin(0.5 * np.pi * s))


def solid_volume(radius: float | np.ndarray, model: InterfaceModel, dim: int = 3) -> float | np.ndarray:
    """V_solid = ∫ α_j dV [m³] of one isolated grain, exactly (module docstring).

    ``dim=2``: the area [m²] of a disc grain, ∫ α_j dA = π r_½² + σ² (π − 8/π).
    """
    rh = model.r_half(np.asarray(radius, dtype=float))
    s = model.sigma
    if dim == 3:
        out = 4.0 * np.pi / 3.0 * rh**3 + 4.0 * np.pi * rh * s**2 * (1.0 - 8.0 / np.pi**2)
    elif dim == 2:
        out = np.pi * rh**2 + s**2 * (np.pi - 8.0 / np.pi)
    else:
        raise ValueError(f"dim = {dim!r} is out of range: allowed 2 or 3")
    return float(out) if np.ndim(out) == 0 else out


def solid_fraction_ratio(sigma_over_d: float | np.ndarray, contact_over_sigma: float) -> np.ndarray:
    """φ_solid|i/φ_i of (2.1) for monodisperse grains: V_solid/(π d³/6), as a function of σ/d.

    Args:
        sigma_over_d: σ/d (array).
        contact_over_sigma: l_c/σ: 1 for R_o, 0 for R_i.
    """
    s = np.asarray(sigma_over_d, dtype=float)
    rh = 0.5 + (contact_over_sigma - 1.0) * s           # r_½/d
    return (4.0 / 3.0 * rh**3 + 4.0 * rh * s**2 * (1.0 - 8.0 / np.pi**2)) * 6.0


# ----------------------------------------------------------------------------------------------------
# numba kernels
# ----------------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _count_pass(points, start, order, origin, inv_h, ncell, centres, support):
    """Number of points within `support` of each centre (an image of a grain)."""
    m = centres.shape[0]
    counts = np.zeros(m, dtype=np.int64)
    for j in range(m):
        rs = support[j]
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for k in range(3):
            # the cell formula of dem.binning (⌊(x − o)·inv_h⌋), so that no point within rs is missed
            lo[k] = max(int(math.floor((centres[j, k] - rs - origin[k]) * inv_h[k])), 0)
            hi[k] = min(int(math.floor((centres[j, k] + rs - origin[k]) * inv_h[k])), ncell[k] - 1)
        for a in range(lo[0], hi[0] + 1):
            for b in range(lo[1], hi[1] + 1):
                for c in range(lo[2], hi[2] + 1):
                    cid = (c * ncell[1] + b) * ncell[0] + a       # x fastest (dem.binning)
                    for q in range(start[cid], start[cid + 1]):
                        i = order[q]
                        dx = points[i, 0] - centres[j, 0]
                        dy = points[i, 1] - centres[j, 1]
                        dz = points[i, 2] - centres[j, 2]
                        if dx * dx + dy * dy + dz * dz < rs * rs:
                            counts[j] += 1
    return counts


@numba.njit(cache=True)
def _fill_pass(points, start, order, origin, inv_h, ncell, centres, support, r_half, sigma, offsets,
               ent_point, ent_alpha):
    """Fill the (point, α_j) entries of each image (CSR by image, offsets from `_count_pass`)."""
    m = centres.shape[0]
    for j in range(m):
        rs = support[j]
        pos = offsets[j]
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for k in range(3):
            # the cell formula of dem.binning (⌊(x − o)·inv_h⌋), so that no point within rs is missed
            lo[k] = max(int(math.floor((centres[j, k] - rs - origin[k]) * inv_h[k])), 0)
            hi[k] = min(int(math.floor((centres[j, k] + rs - origin[k]) * inv_h[k])), ncell[k] - 1)
        for a in range(lo[0], hi[0] + 1):
            for b in range(lo[1], hi[1] + 1):
                for c in range(lo[2], hi[2] + 1):
                    cid = (c * ncell[1] + b) * ncell[0] + a       # x fastest (dem.binning)
                    for q in range(start[cid], start[cid + 1]):
                        i = order[q]
                        dx = points[i, 0] - centres[j, 0]
                        dy = points[i, 1] - centres[j, 1]
                        dz = points[i, 2] - centres[j, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < rs * rs:
                            s = (math.sqrt(d2) - r_half[j]) / sigma
                            if s <= -1.0:
                                al = 1.0
                            else:
                                al = 0.5 * (1.0 - math.sin(0.5 * math.pi * s))
                            ent_point[pos] = i
                            ent_alpha[pos] = al
                            pos += 1


@numba.njit(cache=True)
def _combine(points, ent_point, ent_alpha, ent_image, image_grain, centres, vel, omega, union,
             alpha, ubar, touched_prev, mark, suma, prod, weight, rvec):
    """Reset the points touched last time, then α = combine(α_j), ū = Σ α_j V_j / Σ α_j, w_j.

    `suma`, `prod`, `mark` are persistent scratch arrays (0, 1, 0 everywhere on entry and on exit);
    only the touched points are visited. Returns the touched points.
    """
    for q in range(touched_prev.shape[0]):
        i = touched_prev[q]
        alpha[i] = 0.0
        ubar[i, 0] = 0.0
        ubar[i, 1] = 0.0
        ubar[i, 2] = 0.0
    ne = ent_point.shape[0]
    ntouch = 0
    touched = np.empty(ne, dtype=np.int64)
    for e in range(ne):
        i = ent_point[e]
        a = ent_alpha[e]
        img = ent_image[e]
        g = image_grain[img]
        rx = points[i, 0] - centres[img, 0]
        ry = points[i, 1] - centres[img, 1]
        rz = points[i, 2] - centres[img, 2]
        rvec[e, 0] = rx
        rvec[e, 1] = ry
        rvec[e, 2] = rz
        if mark[i] == 0:
            mark[i] = 1
            touched[ntouch] = i
            ntouch += 1
        suma[i] += a
        prod[i] *= 1.0 - a
        # rigid-body velocity v_g + ω_g × r
        ubar[i, 0] += a * (vel[g, 0] + omega[g, 1] * rz - omega[g, 2] * ry)
        ubar[i, 1] += a * (vel[g, 1] + omega[g, 2] * rx - omega[g, 0] * rz)
        ubar[i, 2] += a * (vel[g, 2] + omega[g, 0] * ry - omega[g, 1] * rx)
    for e in range(ne):
        s = suma[ent_point[e]]
        weight[e] = ent_alpha[e] / s if s > 0.0 else 0.0
    for q in range(ntouch):
        i = touched[q]
        s = suma[i]
        if s > 0.0:
            ubar[i, 0] /= s
            ubar[i, 1] /= s
            ubar[i, 2] /= s
        alpha[i] = 1.0 - prod[i] if union else min(1.0, s)
        suma[i] = 0.0
        prod[i] = 1.0
        mark[i] = 0
    return touched[:ntouch]


class GrainIndicator:
    """α(x), the rigid velocity ū(x) and the grain weights w_j(x) on a fixed set of points.

    The points (P1 or P2 dof coordinates, owned and ghost) are bucketed once on a background grid;
    `update` then touches only the points within R_j + l_c of each grain (and of its periodic images),
    and resets only the points touched by the previous update.

    Args:
        points: (n, 3) coordinates [m] (2D meshes: z = 0).
        model: the interface (σ, l_c).
        lower, upper: (3,) corners of the periodic box [m] (used for images on periodic axes only).
        periodic: which axes are periodic.
        combine: ``"sum"`` (α = min(1, Σ α_j)) or ``"union"`` (α = 1 − Π(1 − α_j)).
        cell_size: background grid spacing [m]; default: about two point spacings, at least σ.
    """

    def __init__(self, points: np.ndarray, model: InterfaceModel, lower=(0.0, 0.0, 0.0),
                 upper=(1.0, 1.0, 1.0), periodic=(False, False, False), combine: str = "sum",
                 cell_size: float | None = None) -> None:
        pts = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        if combine not in ("sum", "union"):
            raise ValueError(f"combine = {combine!r} is not known: allowed 'sum' or 'union'")
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        if any(periodic) and np.any(upper[list(periodic)] <= lower[list(periodic)]):
            raise ValueError(f"upper = {upper} must exceed lower = {lower} on periodic axes")
        self.points = pts
        self.model = model
        self.lower, self.upper = lower, upper
        self.periodic = tuple(bool(p) for p in periodic)
        self.union = combine == "union"
        n = pts.shape[0]
        if n:
            pmin, pmax = pts.min(axis=0), pts.max(axis=0)
        else:
            pmin = pmax = np.zeros(3)
        ext = max(float(np.max(pmax - pmin)), 1e-300)
        if cell_size is None:
            dim = max(int(np.sum(pmax - pmin > 1e-12 * ext)), 1)
            spacing = ext / max(n, 1) ** (1.0 / dim)
            cell_size = max(2.0 * spacing, model.sigma)
        if not cell_size > 0:
            raise ValueError(f"cell_size = {cell_size!r} is out of range: allowed > 0 m")
        ncell = np.maximum(np.ceil((pmax - pmin) / cell_size).astype(np.int64), 1)
        # cap the grid at ~4 cells per point so that memory stays O(n)
        while np.prod(ncell) > 4 * max(n, 1) + 64:
            cell_size *= 1.25
            ncell = np.maximum(np.ceil((pmax - pmin) / cell_size).astype(np.int64), 1)
        self._origin = pmin.astype(float)
        self._h = float(cell_size)
        self._inv_h = np.full(3, 1.0 / self._h)
        self._ncell = ncell
        # the background grid: the points sorted by cell (CSR start/order), the shared DEM kernel
        _, self._start, self._order = bin_points(pts, self._origin, self._inv_h, self._ncell)
        self.alpha = np.zeros(n)
        self.velocity = np.zeros((n, 3))
        self._touched = np.zeros(0, dtype=np.int64)
        self._mark = np.zeros(n, dtype=np.int8)
        self._suma = np.zeros(n)
        self._prod = np.ones(n)
        self.entries_alpha = np.zeros(0)
        self.entries_point = np.zeros(0, dtype=np.int64)
        self.entries_grain = np.zeros(0, dtype=np.int64)
        self.entries_weight = np.zeros(0)
        self.entries_r = np.zeros((0, 3))
        self.n_grains = 0

    # -- images on periodic axes ---------------------------------------------------------------------
    def _images(self, x: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        centres = [x]
        grains = [np.arange(x.shape[0])]
        for k in range(3):
            if not self.periodic[k]:
                continue
            length = self.upper[k] - self.lower[k]
            if np.any(reach >= length):
                raise ValueError(f"grain support R + l_c = {float(reach.max()):g} m is out of range: "
                                 f"allowed < the periodic length {length:g} m on axis {k}")
            new_c, new_g = [], []
            for c, g in zip(centres, grains, strict=True):
                near_lo = c[:, k] - reach[g] < self.lower[k]
                near_hi = c[:, k] + reach[g] > self.upper[k]
                for sel, shift in ((near_lo, length), (near_hi, -length)):
                    if np.any(sel):
                        cc = c[sel].copy()
                        cc[:, k] += shift
                        new_c.append(cc)
                        new_g.append(g[sel])
            centres += new_c
            grains += new_g
        return np.ascontiguousarray(np.concatenate(centres)), np.concatenate(grains)

    def update(self, x: np.ndarray, radius: np.ndarray, v: np.ndarray | None = None,
               omega: np.ndarray | None = None) -> None:
        """Rebuild α, ū and the weights for grains at x [m] with radii [m], velocities v [m/s], ω [1/s].

        Positions on periodic axes are wrapped into [lower, upper) first.
        """
        x = np.array(x, dtype=float).reshape(-1, 3)
        n_g = x.shape[0]
        radius = np.asarray(radius, dtype=float).reshape(-1)
        if radius.shape[0] != n_g:
            raise ValueError(f"radius has {radius.shape[0]} entries, x has {n_g} grains")
        self.model.check_radius(radius)
        v = np.zeros((n_g, 3)) if v is None else np.ascontiguousarray(np.asarray(v, float).reshape(-1, 3))
        omega = (np.zeros((n_g, 3)) if omega is None
                 else np.ascontiguousarray(np.asarray(omega, float).reshape(-1, 3)))
        if v.shape[0] != n_g or omega.shape[0] != n_g:
            raise ValueError(f"v has {v.shape[0]} and omega {omega.shape[0]} rows, x has {n_g} grains")
        for k in range(3):
            if self.periodic[k]:
                length = self.upper[k] - self.lower[k]
                x[:, k] = self.lower[k] + np.mod(x[:, k] - self.lower[k], length)
        reach = np.asarray(self.model.support(radius), dtype=float)
        centres, image_grain = self._images(x, reach)
        sup = reach[image_grain]
        rh = np.asarray(self.model.r_half(radius), dtype=float)[image_grain]
        counts = _count_pass(self.points, self._start, self._order, self._origin, self._inv_h, self._ncell,
                             centres, sup)
        offsets = np.zeros(centres.shape[0] + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        ne = int(offsets[-1])
        ent_point = np.empty(ne, dtype=np.int64)
        ent_alpha = np.empty(ne)
        _fill_pass(self.points, self._start, self._order, self._origin, self._inv_h, self._ncell, centres,
                   sup, rh, self.model.sigma, offsets, ent_point, ent_alpha)
        ent_image = np.repeat(np.arange(centres.shape[0]), counts)
        weight = np.empty(ne)
        rvec = np.empty((ne, 3))
        self._touched = _combine(self.points, ent_point, ent_alpha, ent_image, image_grain, centres, v,
                                 omega, self.union, self.alpha, self.velocity, self._touched,
                                 self._mark, self._suma, self._prod, weight, rvec)
        self.entries_point = ent_point
        self.entries_grain = image_grain[ent_image]
        self.entries_alpha = ent_alpha
        self.entries_weight = weight
        self.entries_r = rvec
        self.n_grains = n_g

    # -- grain-wise sums -------------------------------------------------------------------------------
    def grain_sum(self, values: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Σ_i w_j(x_i) values_i for each grain j (local; allreduce across ranks yourself).

        Args:
            values: (n,) or (n, k) nodal values (e.g. entries of an assembled load vector).
            mask: (n,) bool, the points this rank owns (so that ghosts are not counted twice).
        """
        vals = np.asarray(values, dtype=float)
        vals2 = vals.reshape(vals.shape[0], -1)
        w = self.entries_weight.copy()
        if mask is not None:
            w *= mask[self.entries_point]
        out = np.zeros((self.n_grains, vals2.shape[1]))
        np.add.at(out, self.entries_grain, w[:, None] * vals2[self.entries_point])
        return out.reshape((self.n_grains,) + vals.shape[1:])

    def grain_moment(self, values: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Σ_i w_j(x_i) r_ij × values_i (r_ij = x_i − x_j, minimum image) for each grain j, (N, 3)."""
        vals = np.asarray(values, dtype=float).reshape(-1, 3)
        w = self.entries_weight.copy()
        if mask is not None:
            w *= mask[self.entries_point]
        mom = np.cross(self.entries_r, vals[self.entries_point]) * w[:, None]
        out = np.zeros((self.n_grains, 3))
        np.add.at(out, self.entries_grain, mom)
        return out
