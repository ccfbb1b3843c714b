"""Upscaling IBM/DEM fields into mesoscale closures (seed §3.1 and Appendix A). Pure numpy.

Averaging (seed §3.1): a Gaussian weight in the (x, y) plane, invariant in z, standard deviation
s = d and cut off at 3s,

    w(x; X) = exp(−|x_xy − X|² / (2 s²))  for |x_xy − X| < 3s, else 0,

applied to nodal samples with quadrature weights (the P1 lumped volumes M_v of the mesh, or any
positive weights that integrate exactly enough):

    φ(X)      = Σ_v w M_v α_v / Σ_v w M_v,
    ⟨u⟩_f(X)  = Σ_v w M_v (1 − α_v) u_v / Σ_v w M_v (1 − α_v),
    ⟨v⟩_p(X)  = Σ_j w(x_j) V_j v_j / Σ_j w(x_j) V_j          (grain centres, grain volumes),
    n F_D(X)  = Σ_j w(x_j) F_j^D / Σ_v w M_v                  (force per unit volume on the grains),

with F_j^D = −∫ f_j dV the immersed-forcing part of (1.4) (vansfem.ibm.fluid), and the drag of (3.6)
projected on the slip Δ = ⟨v⟩_p − ⟨u⟩_f as a coefficient,

    β(X) = −(n F_D · Δ) / |Δ|²      [kg m⁻³ s⁻¹]     (n F_D = −β Δ on the grains),

made dimensionless as β d²/η for comparison with (3.1): 18 φ (1 − φ)^(−ξ). (The ε factor that (3.6)
writes in front is a choice of normalisation of ⟨·⟩_p in the seed; with the definitions above β is
the coefficient of the VANS drag term β(⟨v⟩_p − u) directly.)

Appendix A: the mean of scattered samples y(φ) by a Gaussian sliding window over φ,
ȳ(φ_c) = Σ_k g_k y_k / Σ_k g_k, g_k = exp(−(φ_k − φ_c)²/(2 b²)), with the standard error from the
effective sample size (Σg)²/Σg².

Fits, by linear least squares with standard errors from the residuals:
ξ in (3.1): ln(β d²/(18 η φ)) = −ξ ln(1 − φ);  ζ in (3.2): η_eff/η − 1 − 5/2 φ − 7.6 φ² = ζ φ³.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Fit",
    "NodalSamples",
    "StressAverages",
    "carman_kozeny_gradient",
    "compare_closure",
    "deviatoric",
    "drag_without_pressure_gradient",
    "effective_viscosity",
    "samples_from_flow",
    "seed_drag_from_normalised_force",
    "stress_averages",
    "tensor_norm",
    "van_der_hoef_drag",
    "drag_coefficient",
    "fit_xi",
    "fit_zeta",
    "gaussian_average_fields",
    "gaussian_weight",
    "sliding_window",
]


def gaussian_weight(points: np.ndarray, centre: np.ndarray, std: float, cutoff: float = 3.0,
                    period: np.ndarray | None = None) -> np.ndarray:
    """W(x; X) of the module docstring for points (n, ≥2) and a centre X (2,) in the (x, y) plane.

    Args:
        points: (n, ≥2) coordinates [m].
        centre: (2,) centre X [m].
        std: standard deviation s [m].
        cutoff: cut-off in units of s.
        period: None, or the (2,) periods (L_x, L_y) [m] of a box periodic in x and y (np.inf for an
            axis that is not periodic): the weight is
            then the sum over every periodic image of X within the cut-off (a periodic window; where
            3s exceeds half the period a point is counted through several images).
    """
    if not std > 0:
        raise ValueError(f"std = {std!r} is out of range: allowed > 0 m")
    if not cutoff > 0:
        raise ValueError(f"cutoff = {cutoff!r} is out of range: allowed > 0 (in standard deviations)")
    p = np.asarray(points, dtype=float)[:, :2]
    c = np.asarray(centre, dtype=float)[:2]
    if period is None:
        shifts = np.zeros((1, 2))
    else:
        L = np.asarray(period, dtype=float).reshape(2)
        if not np.all(L > 0):
            raise ValueError(f"period = {period!r} is out of range: allowed two lengths > 0 m (inf: "
                             "not periodic on that axis)")
        finite = np.isfinite(L)
        k = np.where(finite, np.ceil(cutoff * std / np.where(finite, L, 1.0)) + 1, 0).astype(int)
        L = np.where(finite, L, 0.0)
        i, j = np.meshgrid(np.arange(-k[0], k[0] + 1), np.arange(-k[1], k[1] + 1), indexing="ij")
        shifts = np.column_stack([i.ravel() * L[0], j.ravel() * L[1]])
    w = np.zeros(p.shape[0])
    for s in shifts:
        r2 = np.sum((p - (c + s)) ** 2, axis=1)
        w += np.where(r2 < (cutoff * std) ** 2, np.exp(-0.5 * r2 / std**2), 0.0)
    return w


@dataclass
class AveragedFields:
    """Gaussian averages at the centres X (each array has one row per centre).

    Attributes:
        centres: (m, 2) [m].
        phi: solid fraction [-].
        u_f: ⟨u⟩_f (m, 3) [m/s].
        v_p: ⟨v⟩_p (m, 3) [m/s] (NaN where no grain is within the cut-off).
        drag_density: n F_D (m, 3) [N/m³].
        weight: Σ_v w M_v (m,) [m³], the effective averaging volume.
        phi_grains: Σ_j w(x_j) V_j / Σ_v w M_v, the solid fraction counted by grain centres with the
            grain volumes given (πd³/6: the nominal φ of the spheres, not that of the diffuse α).
    """

    centres: np.ndarray
    phi: np.ndarray
    u_f: np.ndarray
    v_p: np.ndarray
    drag_density: np.ndarray
    weight: np.ndarray
    phi_grains: np.ndarray | None = None


def gaussian_average_fields(centres: np.ndarray, nodes: np.ndarray, volumes: np.ndarray,
                            alpha: np.ndarray, u: np.ndarray, grain_x: np.ndarray,
                            grain_volume: np.ndarray, grain_v: np.ndarray, grain_drag: np.ndarray,
                            std: float, cutoff: float = 3.0, period: np.ndarray | None = None
                            ) -> AveragedFields:
    """φ, ⟨u⟩_f, ⟨v⟩_p and n F_D at each centre (module docstring).

    Args:
        centres: (m, 2) averaging centres X [m].
        nodes: (n, 3) node coordinates [m].
        volumes: (n,) quadrature weights M_v [m³].
        alpha: (n,) indicator.
        u: (n, 3) fluid velocity at the nodes [m/s].
        grain_x: (N, 3) grain centres [m].
        grain_volume: (N,) grain volumes [m³].
        grain_v: (N, 3) grain velocities [m/s].
        grain_drag: (N, 3) F_j^D = −∫ f_j dV [N].
        std: Gaussian standard deviation s [m] (the seed: d).
        cutoff: cut-off in units of s (the seed: 3).
        period: (L_x, L_y) of a box periodic in x and y, or None (see `gaussian_weight`).
    """
    centres = np.atleast_2d(np.asarray(centres, dtype=float))
    m = centres.shape[0]
    phi = np.empty(m)
    uf = np.empty((m, 3))
    vp = np.full((m, 3), np.nan)
    drag = np.empty((m, 3))
    wsum = np.empty(m)
    phig = np.empty(m)
    for k in range(m):  # one vectorised pass over the nodes per centre (a handful of centres)
        w = gaussian_weight(nodes, centres[k], std, cutoff, period) * volumes
        W = w.sum()
        if W <= 0:
            raise ValueError(f"centre {centres[k]} has no node within the cut-off {cutoff} × {std} m")
        wf = w * (1.0 - alpha)
        wsum[k] = W
        phi[k] = float(w @ alpha) / W
        uf[k] = (wf @ u) / max(wf.sum(), 1e-300)
        wg = gaussian_weight(grain_x, centres[k], std, cutoff, period)
        if wg.sum() > 0:
            vp[k] = ((wg * grain_volume) @ grain_v) / (wg @ grain_volume)
        drag[k] = (wg @ grain_drag) / W
        phig[k] = float(wg @ grain_volume) / W
    return AveragedFields(centres, phi, uf, vp, drag, wsum, phig)


def drag_coefficient(avg: AveragedFields) -> np.ndarray:
    """β = −(n F_D · Δ)/|Δ|², Δ = ⟨v⟩_p − ⟨u⟩_f, at each centre [kg m⁻³ s⁻¹]."""
    slip = avg.v_p - avg.u_f
    s2 = np.sum(slip**2, axis=1)
    return -np.sum(avg.drag_density * slip, axis=1) / np.where(s2 > 0, s2, np.nan)


def sliding_window(phi: np.ndarray, y: np.ndarray, centres: np.ndarray, width: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian sliding-window mean of y over φ (Appendix A): mean, standard error, effective count."""
    if not width > 0:
        raise ValueError(f"width = {width!r} is out of range: allowed > 0")
    phi = np.asarray(phi, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(phi) & np.isfinite(y)
    phi, y = phi[ok], y[ok]
    c = np.asarray(centres, dtype=float)
    g = np.exp(-0.5 * ((phi[None, :] - c[:, None]) / width) ** 2)
    G = g.sum(axis=1)
    mean = (g @ y) / np.where(G > 0, G, np.nan)
    var = (g @ y**2) / np.where(G > 0, G, np.nan) - mean**2
    n_eff = G**2 / np.maximum((g**2).sum(axis=1), 1e-300)
    err = np.sqrt(np.maximum(var, 0.0) / np.maximum(n_eff - 1.0, 1e-300))
    return mean, err, n_eff


@dataclass(frozen=True)
class Fit:
    """A one-parameter least-squares fit: value, standard error, number of points, rms residual."""

    value: float
    error: float
    n: int
    rms: float


def _through_origin(x: np.ndarray, y: np.ndarray) -> Fit:
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if x.size < 2:
        raise ValueError(f"a fit needs at least 2 finite points, got {x.size}")
    c = float(x @ y / (x @ x))
    res = y - c * x
    s2 = float(res @ res) / (x.size - 1)
    return Fit(c, float(np.sqrt(s2 / (x @ x))), int(x.size), float(np.sqrt(np.mean(res**2))))


def fit_xi(phi: np.ndarray, beta_dimensionless: np.ndarray) -> Fit:
    """ξ of (3.1) (Re_p → 0) from β d²/η samples: ln(β d²/(18 η φ)) = −ξ ln(1 − φ)."""
    phi = np.asarray(phi, dtype=float)
    b = np.asarray(beta_dimensionless, dtype=float)
    if np.any((phi <= 0) | (phi >= 1)):
        raise ValueError("phi must lie in (0, 1) for the fit of xi")
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.log(b / (18.0 * phi))
    return _through_origin(-np.log(1.0 - phi), y)


def fit_zeta(phi: np.ndarray, viscosity_ratio: np.ndarray) -> Fit:
    """ζ of (3.2) from η_eff/η samples: η_eff/η − 1 − 5/2 φ − 7.6 φ² = ζ φ³."""
    phi = np.asarray(phi, dtype=float)
    r = np.asarray(viscosity_ratio, dtype=float)
    return _through_origin(phi**3, r - 1.0 - 2.5 * phi - 7.6 * phi**2)


def compare_closure(phi: np.ndarray, data: np.ndarray, closure: Callable[..., np.ndarray],
                    label: str = "closure", **params: float) -> dict[str, np.ndarray | float | str]:
    """Put a closure next to extracted data in one call.

    Args:
        phi: (k,) solid fractions of the data.
        data: (k,) extracted values (e.g. β d²/η or η_eff/η).
        closure: a law of `vansfem.vans.closures` called as ``closure(phi, **params)``, in the
            normalisation of the data: ``compare_closure(phi, b, closures.drag_lacaze, eta=1.0, d=1.0,
            xi=2.0)`` (β d²/η: η = d = 1), ``compare_closure(phi, r, closures.viscosity_ratio_series,
            order=2)``, ``compare_closure(phi, b, closures.DragLaw("lacaze", 3.0), eta=1.0, d=1.0)``,
            or any callable φ → value (``params`` empty).
        label: a name for tables and plots.
        **params: keyword arguments of the closure other than φ.

    Returns:
        dict with phi, data, model, relative deviation (data/model − 1), its rms and the label.
    """
    phi = np.asarray(phi, dtype=float)
    data = np.asarray(data, dtype=float)
    model = np.asarray(closure(phi, **params), dtype=float)
    dev = data / model - 1.0
    return {"label": label, "phi": phi, "data": data, "model": model, "deviation": dev,
            "rms_deviation": float(np.sqrt(np.nanmean(dev**2)))}


# ----------------------------------------------------------------------------------------------------
# Drag normalisations: the seed's (3.6) and van der Hoef, Beetstra & Kuipers (2005)
# ----------------------------------------------------------------------------------------------------
def van_der_hoef_drag(phi: np.ndarray) -> np.ndarray:
    """F(φ) = 10φ/(1 − φ)² + (1 − φ)²(1 + 1.5√φ), random arrays of spheres, Re = 0.

    Source: van der Hoef, Beetstra & Kuipers, J. Fluid Mech. 528, 233 (2005), lattice-Boltzmann fit.
    Normalisation: F = F_d/(3πηdU_s), F_d the drag on one sphere *without* the mean-pressure-gradient
    force −V_p∇⟨p⟩ (F_d = (1 − φ) × the total fluid force in a fixed bed), U_s the superficial velocity.
    """
    phi = np.asarray(phi, dtype=float)
    if np.any((phi < 0) | (phi >= 1)):
        raise ValueError(f"phi = {phi!r} is out of range: allowed [0, 1)")
    return 10.0 * phi / (1.0 - phi) ** 2 + (1.0 - phi) ** 2 * (1.0 + 1.5 * np.sqrt(phi))


def carman_kozeny_gradient(phi: np.ndarray, eta: float, d: float, superficial: np.ndarray) -> np.ndarray:
    """−∇p = 180 η φ² U_s/(d²(1 − φ)³) (Carman–Kozeny) [Pa/m]."""
    phi = np.asarray(phi, dtype=float)
    return 180.0 * eta * phi**2 * np.asarray(superficial, dtype=float) / (d**2 * (1.0 - phi) ** 3)


def seed_drag_from_normalised_force(phi: np.ndarray, F: np.ndarray) -> np.ndarray:
    """|n F_d| d²/(η|Δ|) = 18 φ (1 − φ) F, F = F_d/(3πηdU_s), Δ the interstitial slip (docs/ibm.md §7).

    n = 6φ/(πd³) and U_s = (1 − φ)|Δ|: n F_d d²/(η|Δ|) = (6φ/(πd³)) 3πηd (1 − φ)|Δ| F d²/(η|Δ|).
    """
    phi = np.asarray(phi, dtype=float)
    return 18.0 * phi * (1.0 - phi) * np.asarray(F, dtype=float)


def drag_without_pressure_gradient(drag_density: np.ndarray, phi: np.ndarray,
                                   pressure_gradient: np.ndarray) -> np.ndarray:
    """The drag density n F_d = n F_D − φ G: the force density on the grains less the ∇⟨p⟩ part.

    F_D = −∫ f_j dV of (3.6) balances, in a fixed bed driven by G = −∇⟨p⟩, the whole force of the fluid
    on the grains, which includes the force −V_p∇⟨p⟩ = V_p G on each (Σ_j F_D,j = G|Ω| exactly); the
    drag that (3.1) and van der Hoef et al. model excludes it (model A's −φ∇p term).

    Args:
        drag_density: (m, 3) n F_D [N/m³].
        phi: (m,) solid fraction [-].
        pressure_gradient: (3,) G [Pa/m].
    """
    G = np.zeros(3)
    g = np.asarray(pressure_gradient, dtype=float).reshape(-1)
    G[: g.shape[0]] = g
    return np.asarray(drag_density, dtype=float) - np.asarray(phi, dtype=float)[:, None] * G[None, :]


# ----------------------------------------------------------------------------------------------------
# Stresses (3.4)–(3.5) and the effective viscosity (3.7)
# ----------------------------------------------------------------------------------------------------
@dataclass
class NodalSamples:
    """Nodal samples of an IBM solution for the averages of (3.3)–(3.5) (3D arrays; 2D padded with 0).

    Attributes:
        nodes: (n, 3) node coordinates [m].
        volumes: (n,) quadrature weights M_v [m³].
        alpha: (n,) indicator α.
        u: (n, 3) velocity [m/s].
        grad_u: (n, 3, 3) ∇u, grad_u[v, i, k] = ∂u_i/∂x_k [1/s].
        p: (n,) pressure [Pa].
        accel: (n, 3) Du/Dt [m/s²] (zero for a steady solve).
        entry_point, entry_grain: (e,) the node and grain of each (node, grain) pair of the forcing.
        entry_r: (e, 3) x_v − x_j (minimum image) [m].
        entry_alpha: (e,) the share a_j(v) of α at that node that belongs to grain j.
        entry_force: (e, 3) M_v f_j(x_v), the nodal share of ∫ f_j dV (Σ over entries = ∫ f_j) [N].
        grain_x: (N, 3) centres [m]; grain_volume: (N,) [m³]; grain_v: (N, 3) [m/s];
        grain_drag: (N, 3) F_D,j = −∫ f_j dV [N].
        rho, eta: fluid density [kg/m³] and viscosity [Pa s].
        entry_moment: (e, 3, 3) or None: ∫ φ_v (x − x_j) ⊗ f_j dV, the exact first moment of each
            nodal share (`samples_from_flow` assembles it; the penalty force is large and concentrated, and
            the nodal product (x_v − x_j) ⊗ M_v f_j(x_v) misses O(Δx) × that force — a spurious
            antisymmetric stress of order one). None: the nodal product is used.
    """

    nodes: np.ndarray
    volumes: np.ndarray
    alpha: np.ndarray
    u: np.ndarray
    grad_u: np.ndarray
    p: np.ndarray
    accel: np.ndarray
    entry_point: np.ndarray
    entry_grain: np.ndarray
    entry_r: np.ndarray
    entry_alpha: np.ndarray
    entry_force: np.ndarray
    grain_x: np.ndarray
    grain_volume: np.ndarray
    grain_v: np.ndarray
    grain_drag: np.ndarray
    rho: float
    eta: float
    entry_moment: np.ndarray | None = None


@dataclass
class StressAverages:
    """Gaussian averages of (3.4)–(3.5) at the centres (one row per centre).

    Attributes:
        S_f: (m, 3, 3) ⟨S⟩_f of (3.5a) [Pa]; S_p: (m, 3, 3) ⟨S⟩_p of (3.5b) [Pa]; S = S_f + S_p (3.4).
        grad_u: (m, 3, 3) ∇⟨u⟩, the weighted average of the nodal ∇u (for a translation-invariant window
            the gradient of the average) [1/s].
        u_f: (m, 3) ⟨u⟩_f [m/s]; weight: (m,) Σ_v w M_v [m³].
    """

    S_f: np.ndarray
    S_p: np.ndarray
    grad_u: np.ndarray
    u_f: np.ndarray
    weight: np.ndarray

    @property
    def S(self) -> np.ndarray:
        """S = ⟨S⟩_f + ⟨S⟩_p (3.4)."""
        return self.S_f + self.S_p


def stress_averages(samples: NodalSamples, centres: np.ndarray, std: float, cutoff: float = 3.0,
                    period: np.ndarray | None = None) -> StressAverages:
    """⟨S⟩_f and ⟨S⟩_p of (3.5) with the Gaussian window w (std s, cut-off, z-invariant).

    With w_v = w(x_v; X) M_v and W = Σ_v w_v (the seed's 𝒱):

        ⟨S⟩_f = (1/W) Σ_v w_v (1 − α_v) [σ_v − ρ (u_v − ⟨u⟩_f) ⊗ (u_v − ⟨u⟩_f)],
        σ_v = −p_v I + η (∇u_v + ∇u_vᵀ),
        ⟨S⟩_p = (1/W) Σ_j Σ_v w(x_v; X) [ρ a_j(v) M_v (x_v − x_j) ⊗ Du/Dt_v − ∫ φ_v (x − x_j) ⊗ f_j dV],

    f_j the force density of grain j on the fluid (N/m³; the seed's f_j^ibm per unit mass times ρ); the
    last moment is ``samples.entry_moment`` when given, else (x_v − x_j) ⊗ M_v f_j(x_v). The window is
    evaluated at the node (w varies on the scale s ≫ Δx).
    """
    centres = np.atleast_2d(np.asarray(centres, dtype=float))
    m = centres.shape[0]
    S_f = np.empty((m, 3, 3))
    S_p = np.empty((m, 3, 3))
    G = np.empty((m, 3, 3))
    uf = np.empty((m, 3))
    Wk = np.empty(m)
    sm = samples
    eye = np.eye(3)
    sym = sm.grad_u + np.transpose(sm.grad_u, (0, 2, 1))
    sigma = -sm.p[:, None, None] * eye[None] + sm.eta * sym
    ep = sm.entry_point
    acc = sm.rho * sm.entry_alpha[:, None] * sm.volumes[ep][:, None] * sm.accel[ep]
    if sm.entry_moment is None:
        mom = np.einsum("ei,ek->eik", sm.entry_r, acc - sm.entry_force)
    else:
        mom = np.einsum("ei,ek->eik", sm.entry_r, acc) - sm.entry_moment
    for k in range(m):
        wn = gaussian_weight(sm.nodes, centres[k], std, cutoff, period)
        w = wn * sm.volumes
        W = w.sum()
        if W <= 0:
            raise ValueError(f"centre {centres[k]} has no node within the cut-off {cutoff} × {std} m")
        wf = w * (1.0 - sm.alpha)
        uf[k] = (wf @ sm.u) / max(wf.sum(), 1e-300)
        du = sm.u - uf[k]
        S_f[k] = (np.einsum("v,vik->ik", wf, sigma)
                  - sm.rho * np.einsum("v,vi,vk->ik", wf, du, du)) / W
        S_p[k] = np.einsum("e,eik->ik", wn[ep], mom) / W
        G[k] = np.einsum("v,vik->ik", w, sm.grad_u) / W
        Wk[k] = W
    return StressAverages(S_f, S_p, G, uf, Wk)


def tensor_norm(A: np.ndarray) -> np.ndarray:
    """‖A‖ = sqrt(½ A:A) (the second invariant norm; for A = 2E, ‖A‖ = the shear rate of simple shear)."""
    A = np.asarray(A, dtype=float)
    return np.sqrt(0.5 * np.einsum("...ik,...ik->...", A, A))


def deviatoric(S: np.ndarray) -> np.ndarray:
    """τ = S − ⅓ tr(S) I."""
    S = np.asarray(S, dtype=float)
    tr = np.einsum("...ii->...", S)
    return S - (tr / 3.0)[..., None, None] * np.eye(3)


def effective_viscosity(S: np.ndarray, grad_u: np.ndarray) -> np.ndarray:
    """η_eff = ‖τ‖ / ‖∇⟨u⟩ + ∇⟨u⟩ᵀ‖ of (3.7), τ = dev(S), ‖A‖ = sqrt(½ A:A) for both.

    A Newtonian fluid, S = −pI + η(∇u + ∇uᵀ) with ∇·u = 0, gives η exactly. NaN where the strain rate
    vanishes.
    """
    g = np.asarray(grad_u, dtype=float)
    den = tensor_norm(g + np.swapaxes(g, -1, -2))
    num = tensor_norm(deviatoric(S))
    return num / np.where(den > 0, den, np.nan)


def samples_from_flow(flow, accel: np.ndarray | None = None, grain_volume: np.ndarray | None = None
                      ) -> NodalSamples:
    """Nodal samples of an `vansfem.ibm.fluid.IBMFlow` after a solve (gathered on every rank).

    u, ∇u and p at node v are the lumped L2 projections ∫ φ_v u dV / M_v (so that Σ_v M_v u_v = ∫ u
    exactly), M_v = ∫ φ_v dV; the forcing shares are those of `IBMFlow` (a_j(v) = c α_j, nodal force
    (ρ/τ) a_j(v) [M_v V_j(x_v) − ∫ φ_v u], whose sum over v is ∫ f_j exactly); the grain velocities
    are the indicator's (those of the last `set_grains`).

    Args:
        flow: the solved IBMFlow.
        accel: optional (n_owned, gdim) Du/Dt at this rank's owned P1 nodes (default 0: steady).
        grain_volume: (N,) grain volumes [m³] for ⟨v⟩_p (default the α volumes V_j^α).
    """
    import dolfinx_solver  # noqa: F401
    import ufl
    from dolfinx import fem, la

    comm = flow.comm
    gdim = flow.gdim
    S1, V1 = flow.S1, flow.V1
    n1 = S1.dofmap.index_map.size_local
    T1 = fem.functionspace(flow.msh, ("Lagrange", 1, (gdim, gdim)))
    if not np.array_equal(S1.tabulate_dof_coordinates(), T1.tabulate_dof_coordinates()):
        raise RuntimeError("scalar and tensor P1 spaces do not share their node numbering")

    def vec(form, bs):
        b = fem.assemble_vector(fem.form(form))
        b.scatter_reverse(la.InsertMode.add)
        return b.array[: n1 * bs].reshape(n1, bs).copy() if bs > 1 else b.array[:n1].copy()

    uh = flow.w.sub(0)
    ph = flow.w.sub(1)
    s1, v1, t1 = ufl.TestFunction(S1), ufl.TestFunction(V1), ufl.TestFunction(T1)
    M = vec(s1 * ufl.dx, 1)
    g = vec(ufl.inner(uh, v1) * ufl.dx, gdim)
    gu = vec(ufl.inner(ufl.grad(uh), t1) * ufl.dx, gdim * gdim).reshape(n1, gdim, gdim)
    pv = vec(ph * s1 * ufl.dx, 1)
    x = ufl.SpatialCoordinate(flow.msh)
    Xv = vec(ufl.inner(x, v1) * ufl.dx, gdim)
    Kv = vec(ufl.inner(ufl.outer(x, uh), t1) * ufl.dx, gdim * gdim).reshape(n1, gdim, gdim)
    u3 = np.zeros((n1, 3))
    u3[:, :gdim] = g / M[:, None]
    G3 = np.zeros((n1, 3, 3))
    G3[:, :gdim, :gdim] = gu / M[:, None, None]
    a3 = np.zeros((n1, 3))
    if accel is not None:
        a3[:, :gdim] = np.asarray(accel, float).reshape(n1, -1)[:, :gdim]
    ind = flow.indicator
    keep = ind.entries_point < n1
    ep = ind.entries_point[keep]
    eg = ind.entries_grain[keep]
    er = ind.entries_r[keep]
    a = (ind.alpha[ind.entries_point] * ind.entries_weight)[keep]
    vgr = _grain_velocities(flow)
    Vj = vgr[0][eg] + np.cross(vgr[1][eg], er)
    lam = flow.rho / flow.tau
    force = lam * a[:, None] * (M[ep][:, None] * Vj - u3[ep] * M[ep][:, None])
    # exact first moments of f_j = λ Σ_v φ_v a_j(v) (V_j(x_v) − u) (the force of ibm_flow):
    # ∫ r ⊗ f_j over node v's share = λ a_j(v) [R1 ⊗ V_j(x_v) − K], R1 = ∫ φ_v r, K = ∫ φ_v r ⊗ u,
    # r = x − c (c the image centre)
    c = flow.points1()[:n1][ep] - er
    X3 = np.zeros((ep.shape[0], 3))
    X3[:, :gdim] = Xv[ep]
    K3 = np.zeros((ep.shape[0], 3, 3))
    K3[:, :gdim, :gdim] = Kv[ep]
    R1 = X3 - c * M[ep][:, None]
    Kr = K3 - np.einsum("ei,ek->eik", c, u3[ep] * M[ep][:, None])
    moment = lam * a[:, None, None] * (np.einsum("ei,ek->eik", R1, Vj) - Kr)
    n = flow.x_grains.shape[0]
    Fd = np.zeros((n, 3))
    np.add.at(Fd, eg, -force)
    vol = np.zeros(n)
    np.add.at(vol, eg, a * M[ep])
    Fd = comm.allreduce(Fd)
    vol = comm.allreduce(vol)
    # gather the owned nodes and their entries on every rank (renumber the entries' nodes)
    counts = comm.allgather(n1)
    offset = int(np.sum(counts[: comm.rank]))
    cat = (lambda x: np.concatenate(comm.allgather(x))) if comm.size > 1 else (lambda x: x)
    pts = flow.points1()[:n1]
    return NodalSamples(
        nodes=cat(pts), volumes=cat(M), alpha=cat(flow.alpha.x.array[:n1].copy()), u=cat(u3),
        grad_u=cat(G3), p=cat(pv / M), accel=cat(a3), entry_point=cat(ep + offset), entry_grain=cat(eg),
        entry_r=cat(er), entry_alpha=cat(a), entry_force=cat(force), grain_x=flow.x_grains.copy(),
        grain_volume=vol if grain_volume is None else np.asarray(grain_volume, float),
        grain_v=vgr[0], grain_drag=Fd, rho=flow.rho, eta=flow.eta, entry_moment=cat(moment))


def _grain_velocities(flow) -> tuple[np.ndarray, np.ndarray]:
    """(v_j, ω_j), (N, 3) each, as given to the last `set_grains`."""
    # IBMFlow keeps them only as private attributes; read them without changing ibm_flow.py
    n = flow.x_grains.shape[0]
    v = getattr(flow, "_v_grains", np.zeros((n, 3)))
    o = getattr(flow, "_o_grains", np.zeros((n, 3)))
    return np.asarray(v, float).reshape(n, 3), np.asarray(o, float).reshape(n, 3)
