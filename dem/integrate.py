"""Numba kernels of one DEM step: contact forces and the velocity-Verlet update, fused.

Time integration (docs/dem.md, "Integrator"): velocity Verlet (kick–drift–kick), symplectic and
second order; forces at t_{n+1} use x_{n+1} and the half-step velocity v_{n+1/2}. The second half
kick of step n and the first of step n+1 are fused into one pass over the particles. Each half kick
is implicit in the linear drag (docs/design.md §3) with h = Δt/2:

    v ← (v + h (F/m + g + β u / m)) / (1 + h β / m),

an implicit Euler step: unconditionally stable and monotone (L-stable) for any relaxation time
τ = m/β, first order in Δt/τ where the drag is resolved (τ ≫ Δt), exact at the fixed point.

Dashpots and tangential springs see the predicted full-step velocities
v_{n+1}^* = v_{n+1/2} + (Δt/2) a_n, which makes velocity-dependent forces second order in Δt.

Energy guard (docs/dem.md, "Stability"): contacts are passive (springs store, dashpots and friction
dissipate), so the kinetic energy can never exceed what the run has been given,

    E_k + E_rot ≤ E_ref + W,    W = Σ_steps Δt Σ_i [(m_i g + F_i^ext)·v_i + T_i^ext·ω_i] + t Σ_i β_i |u_i|²/4,

with E_ref = E_k + E_rot + E_el at the reference state (construction or the last edit of the state), W
the work of gravity and of the external forces along the discrete path (v at the half step, so that
Δt v = Δx exactly) plus a bound on the work of the drag (β(u − v)·v ≤ β |u|²/4). The guard stops a
run whose E_k + E_rot (full-step velocities) exceeds E_ref + W by more than E_ref + W⁺ (W⁺ the
positive part of the work, summed step by step): an energy gain no integration error of a stable run
comes near (a stable run's error is ≤ 10⁻³ of the energy, see docs/dem.md).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .neighbours import JIT, pair_distance2, rebuild

__all__ = ["compute_forces", "run_steps", "kinetic_energies", "elastic_energy"]

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_RUNAWAY = 2
STATUS_ENERGY = 3

# the guard array shared with the Simulation (float64):
GUARD_E_REF = 0      # E_ref: E_k + E_rot + E_el at the reference state [J]
GUARD_WORK = 1       # W: work of gravity, external forces and the drag bound since then [J]
GUARD_WORK_POS = 2   # W⁺: positive part of the work, summed step by step [J]
GUARD_DRAG_POWER = 3  # Σ β |u|²/4: bound on the power the drag can supply [W]
GUARD_ON = 4         # 1.0: check, 0.0: off
GUARD_LAST_E = 5     # E_k + E_rot at the last check [J]
GUARD_SIZE = 6

# a particle moving more than this fraction of its radius in one step is "running away"
RUNAWAY_FRACTION = 0.2


@numba.njit(inline="always")
def _coeffs(law, delta, meff, reff, kn, kt, an, at, estar, gstar):
    """(F_el, c_n, k_t, c_t) of the contact law at overlap δ."""
    if law == 0:
        sm = math.sqrt(meff)
        return kn * delta, an * sm, kt, at * sm
    s = math.sqrt(reff * delta)
    sn = 2.0 * estar * s
    st = 8.0 * gstar * s
    return (2.0 / 3.0) * sn * delta, an * math.sqrt(sn * meff), st, at * math.sqrt(st * meff)


@numba.njit(inline="always")
def _tangential(h0, h1, h2, n0, n1, n2, vt0, vt1, vt2, dt_hist, kt, ct, fn, mu):
    """Incremental tangential spring with Coulomb cap; returns (F_t, new ξ)."""
    # rotate the stored spring into the current tangent plane, keeping its length
    hh = h0 * h0 + h1 * h1 + h2 * h2
    if hh > 0.0:
        hn = h0 * n0 + h1 * n1 + h2 * n2
        h0 -= hn * n0
        h1 -= hn * n1
        h2 -= hn * n2
        hp = h0 * h0 + h1 * h1 + h2 * h2
        if hp > 0.0:
            s = math.sqrt(hh / hp)
            h0 *= s
            h1 *= s
            h2 *= s
    h0 += vt0 * dt_hist
    h1 += vt1 * dt_hist
    h2 += vt2 * dt_hist
    ft0 = -kt * h0 - ct * vt0
    ft1 = -kt * h1 - ct * vt1
    ft2 = -kt * h2 - ct * vt2
    lim = mu * fn if fn > 0.0 else 0.0
    ft2m = ft0 * ft0 + ft1 * ft1 + ft2 * ft2
    if ft2m > lim * lim:
        if ft2m > 0.0:
            s = lim / math.sqrt(ft2m)
        else:
            s = 0.0
        ft0 *= s
        ft1 *= s
        ft2 *= s
        if kt > 0.0:
            ikt = 1.0 / kt
            h0 = -(ft0 + ct * vt0) * ikt
            h1 = -(ft1 + ct * vt1) * ikt
            h2 = -(ft2 + ct * vt2) * ikt
        else:
            h0 = 0.0
            h1 = 0.0
            h2 = 0.0
    return ft0, ft1, ft2, h0, h1, h2


@numba.njit(**JIT)
def compute_forces(
    x, v, w, f, tq, rad, mass,
    start, nbr, hist,
    wp_i, wp_w, whist, wall_p, wall_n,
    box_len, periodic, cp, dt_hist, wf,
):
    """Accumulate the contact forces f and torques tq (must be zero on entry).

    Particle arrays are in the working (cell-sorted) order; v, w are the velocities the dashpots
    and springs see. start/nbr/hist: the half list (CSR) and its tangential springs; wp_i/wp_w:
    the particle–wall list, whist its springs; cp: ContactModel.kernel_parameters(); dt_hist: time
    increment of the tangential springs (0 to re-evaluate at the same time); wf: (W, 3) output,
    the force exerted by the particles on each wall [N].

    Returns:
        The number of particle–particle contacts (overlap > 0).
    """
    n = x.shape[0]
    law = int(cp[0])
    kn = cp[1]
    kt = cp[2]
    an = cp[3]
    at = cp[4]
    mu = cp[5]
    es_pp = cp[6]
    gs_pp = cp[7]
    es_pw = cp[8]
    gs_pw = cp[9]
    any_per = periodic[0] or periodic[1] or periodic[2]
    lx, ly, lz = box_len[0], box_len[1], box_len[2]
    hx, hy, hz = 0.5 * lx, 0.5 * ly, 0.5 * lz
    px, py, pz = periodic[0], periodic[1], periodic[2]
    ncont = 0
    for i in range(n):
        xi0 = x[i, 0]
        xi1 = x[i, 1]
        xi2 = x[i, 2]
        ri = rad[i]
        fi0 = 0.0
        fi1 = 0.0
        fi2 = 0.0
        ti0 = 0.0
        ti1 = 0.0
        ti2 = 0.0
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            d0 = xi0 - x[j, 0]
            d1 = xi1 - x[j, 1]
            d2 = xi2 - x[j, 2]
            if any_per:
                if px:
                    if d0 > hx:
                        d0 -= lx
                    elif d0 < -hx:
                        d0 += lx
                if py:
                    if d1 > hy:
                        d1 -= ly
                    elif d1 < -hy:
                        d1 += ly
                if pz:
                    if d2 > hz:
                        d2 -= lz
                    elif d2 < -hz:
                        d2 += lz
            rj = rad[j]
            rs = ri + rj
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if dd >= rs * rs:
                if hist[k, 0] != 0.0 or hist[k, 1] != 0.0 or hist[k, 2] != 0.0:
                    hist[k, 0] = 0.0
                    hist[k, 1] = 0.0
                    hist[k, 2] = 0.0
                continue
            ncont += 1
            dist = math.sqrt(dd)
            inv = 1.0 / dist
            n0 = d0 * inv
            n1 = d1 * inv
            n2 = d2 * inv
            delta = rs - dist
            # relative velocity of the contact point: v_i − v_j − (r_i ω_i + r_j ω_j) × n
            s0 = ri * w[i, 0] + rj * w[j, 0]
            s1 = ri * w[i, 1] + rj * w[j, 1]
            s2 = ri * w[i, 2] + rj * w[j, 2]
            vc0 = v[i, 0] - v[j, 0] - (s1 * n2 - s2 * n1)
            vc1 = v[i, 1] - v[j, 1] - (s2 * n0 - s0 * n2)
            vc2 = v[i, 2] - v[j, 2] - (s0 * n1 - s1 * n0)
            vn = vc0 * n0 + vc1 * n1 + vc2 * n2
            vt0 = vc0 - vn * n0
            vt1 = vc1 - vn * n1
            vt2 = vc2 - vn * n2
            mi = mass[i]
            mj = mass[j]
            meff = mi * mj / (mi + mj)
            reff = ri * rj / rs
            fel, cn, ktt, ct = _coeffs(law, delta, meff, reff, kn, kt, an, at, es_pp, gs_pp)
            fn = fel - cn * vn
            ft0, ft1, ft2, h0, h1, h2 = _tangential(
                hist[k, 0], hist[k, 1], hist[k, 2], n0, n1, n2, vt0, vt1, vt2,
                dt_hist, ktt, ct, fn, mu,
            )
            hist[k, 0] = h0
            hist[k, 1] = h1
            hist[k, 2] = h2
            F0 = fn * n0 + ft0
            F1 = fn * n1 + ft1
            F2 = fn * n2 + ft2
            fi0 += F0
            fi1 += F1
            fi2 += F2
            f[j, 0] -= F0
            f[j, 1] -= F1
            f[j, 2] -= F2
            # torques: T_i = −r_i n × F_t, T_j = −r_j n × F_t
            c0 = n1 * ft2 - n2 * ft1
            c1 = n2 * ft0 - n0 * ft2
            c2 = n0 * ft1 - n1 * ft0
            ti0 -= ri * c0
            ti1 -= ri * c1
            ti2 -= ri * c2
            tq[j, 0] -= rj * c0
            tq[j, 1] -= rj * c1
            tq[j, 2] -= rj * c2
        f[i, 0] += fi0
        f[i, 1] += fi1
        f[i, 2] += fi2
        tq[i, 0] += ti0
        tq[i, 1] += ti1
        tq[i, 2] += ti2

    # particle–wall contacts (rigid planes, infinite mass)
    for wi in range(wf.shape[0]):
        wf[wi, 0] = 0.0
        wf[wi, 1] = 0.0
        wf[wi, 2] = 0.0
    for q in range(wp_i.shape[0]):
        i = wp_i[q]
        wi = wp_w[q]
        n0 = wall_n[wi, 0]
        n1 = wall_n[wi, 1]
        n2 = wall_n[wi, 2]
        dist = ((x[i, 0] - wall_p[wi, 0]) * n0 + (x[i, 1] - wall_p[wi, 1]) * n1
                + (x[i, 2] - wall_p[wi, 2]) * n2)
        ri = rad[i]
        delta = ri - dist
        if delta <= 0.0:
            whist[i, wi, 0] = 0.0
            whist[i, wi, 1] = 0.0
            whist[i, wi, 2] = 0.0
            continue
        s0 = ri * w[i, 0]
        s1 = ri * w[i, 1]
        s2 = ri * w[i, 2]
        vc0 = v[i, 0] - (s1 * n2 - s2 * n1)
        vc1 = v[i, 1] - (s2 * n0 - s0 * n2)
        vc2 = v[i, 2] - (s0 * n1 - s1 * n0)
        vn = vc0 * n0 + vc1 * n1 + vc2 * n2
        vt0 = vc0 - vn * n0
        vt1 = vc1 - vn * n1
        vt2 = vc2 - vn * n2
        fel, cn, ktt, ct = _coeffs(law, delta, mass[i], ri, kn, kt, an, at, es_pw, gs_pw)
        fn = fel - cn * vn
        ft0, ft1, ft2, h0, h1, h2 = _tangential(
            whist[i, wi, 0], whist[i, wi, 1], whist[i, wi, 2], n0, n1, n2, vt0, vt1, vt2,
            dt_hist, ktt, ct, fn, mu,
        )
        whist[i, wi, 0] = h0
        whist[i, wi, 1] = h1
        whist[i, wi, 2] = h2
        F0 = fn * n0 + ft0
        F1 = fn * n1 + ft1
        F2 = fn * n2 + ft2
        f[i, 0] += F0
        f[i, 1] += F1
        f[i, 2] += F2
        wf[wi, 0] -= F0
        wf[wi, 1] -= F1
        wf[wi, 2] -= F2
        c0 = n1 * ft2 - n2 * ft1
        c1 = n2 * ft0 - n0 * ft2
        c2 = n0 * ft1 - n1 * ft0
        tq[i, 0] -= ri * c0
        tq[i, 1] -= ri * c1
        tq[i, 2] -= ri * c2
    return ncont


@numba.njit(inline="always")
def _kick(v0, v1, v2, a0, a1, a2, h, gam, u0, u1, u2):
    """One implicit half kick: v ← (v + h (a + γ u)) / (1 + h γ), γ = β/m."""
    if gam > 0.0:
        d = 1.0 / (1.0 + h * gam)
        return ((v0 + h * (a0 + gam * u0)) * d, (v1 + h * (a1 + gam * u1)) * d,
                (v2 + h * (a2 + gam * u2)) * d)
    return v0 + h * a0, v1 + h * a1, v2 + h * a2


@numba.njit(**JIT)
def _kick_drift(x, v, w, vpr, wpr, f, tq, mass, inv_m, inv_i, fext, text, beta, udrag, xref, g, dt,
                nkick, lower, upper, box_len, periodic, has_ext, has_drag, zero_f, jdrag):
    """Apply nkick half kicks (1 or 2), then a drift.

    Returns:
        (max |x − x_ref|² (minimum image), power P = Σ (m g + F_ext)·v + T_ext·ω at the half step [W]).

    Also writes the predicted full-step velocities vpr = v_{n+1/2} + h a_n, wpr (one more half kick
    with the old acceleration) used by the dashpots and the tangential springs: this makes the
    velocity-dependent forces second order in Δt (plain v_{n+1/2} would be first order).
    """
    n = x.shape[0]
    h = 0.5 * dt
    any_per = periodic[0] or periodic[1] or periodic[2]
    maxd = 0.0
    # momentum Σ m v (the power of gravity is g·Σ m v) and the power of the external loads
    pm0 = 0.0
    pm1 = 0.0
    pm2 = 0.0
    pext = 0.0
    for i in range(n):
        im = inv_m[i]
        ii = inv_i[i]
        f0 = f[i, 0]
        f1 = f[i, 1]
        f2 = f[i, 2]
        t0 = tq[i, 0]
        t1 = tq[i, 1]
        t2 = tq[i, 2]
        gam = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        if has_ext:
            f0 += fext[i, 0]
            f1 += fext[i, 1]
            f2 += fext[i, 2]
            t0 += text[i, 0]
            t1 += text[i, 1]
            t2 += text[i, 2]
        if has_drag:
            gam = beta[i] * im
            u0 = udrag[i, 0]
            u1 = udrag[i, 1]
            u2 = udrag[i, 2]
        a0 = f0 * im + g[0]
        a1 = f1 * im + g[1]
        a2 = f2 * im + g[2]
        v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
        for _ in range(nkick):
            v0, v1, v2 = _kick(v0, v1, v2, a0, a1, a2, h, gam, u0, u1, u2)
            if has_drag:
                # the drag impulse this kick applied, β h (u − v_new): the coupling's exchange
                bh = h * beta[i]
                jdrag[i, 0] += bh * (u0 - v0)
                jdrag[i, 1] += bh * (u1 - v1)
                jdrag[i, 2] += bh * (u2 - v2)
        v[i, 0] = v0
        v[i, 1] = v1
        v[i, 2] = v2
        mi = mass[i]
        pm0 += mi * v0
        pm1 += mi * v1
        pm2 += mi * v2
        p0, p1, p2 = _kick(v0, v1, v2, a0, a1, a2, h, gam, u0, u1, u2)
        vpr[i, 0] = p0
        vpr[i, 1] = p1
        vpr[i, 2] = p2
        hk = h * nkick
        al0 = t0 * ii
        al1 = t1 * ii
        al2 = t2 * ii
        q0 = w[i, 0] + hk * al0
        q1 = w[i, 1] + hk * al1
        q2 = w[i, 2] + hk * al2
        w[i, 0] = q0
        w[i, 1] = q1
        w[i, 2] = q2
        wpr[i, 0] = q0 + h * al0
        wpr[i, 1] = q1 + h * al1
        wpr[i, 2] = q2 + h * al2
        if has_ext:
            pext += (fext[i, 0] * v0 + fext[i, 1] * v1 + fext[i, 2] * v2
                     + text[i, 0] * q0 + text[i, 1] * q1 + text[i, 2] * q2)
        if zero_f:
            f[i, 0] = 0.0
            f[i, 1] = 0.0
            f[i, 2] = 0.0
            tq[i, 0] = 0.0
            tq[i, 1] = 0.0
            tq[i, 2] = 0.0
        y0 = x[i, 0] + dt * v0
        y1 = x[i, 1] + dt * v1
        y2 = x[i, 2] + dt * v2
        if any_per:
            if periodic[0]:
                if y0 >= upper[0]:
                    y0 -= box_len[0]
                elif y0 < lower[0]:
                    y0 += box_len[0]
            if periodic[1]:
                if y1 >= upper[1]:
                    y1 -= box_len[1]
                elif y1 < lower[1]:
                    y1 += box_len[1]
            if periodic[2]:
                if y2 >= upper[2]:
                    y2 -= box_len[2]
                elif y2 < lower[2]:
                    y2 += box_len[2]
        # displacement since the last rebuild (minimum image on periodic axes)
        e0 = y0 - xref[i, 0]
        e1 = y1 - xref[i, 1]
        e2 = y2 - xref[i, 2]
        if any_per:
            if periodic[0]:
                if e0 > 0.5 * box_len[0]:
                    e0 -= box_len[0]
                elif e0 < -0.5 * box_len[0]:
                    e0 += box_len[0]
            if periodic[1]:
                if e1 > 0.5 * box_len[1]:
                    e1 -= box_len[1]
                elif e1 < -0.5 * box_len[1]:
                    e1 += box_len[1]
            if periodic[2]:
                if e2 > 0.5 * box_len[2]:
                    e2 -= box_len[2]
                elif e2 < -0.5 * box_len[2]:
                    e2 += box_len[2]
        x[i, 0] = y0
        x[i, 1] = y1
        x[i, 2] = y2
        dd = e0 * e0 + e1 * e1 + e2 * e2
        if dd > maxd:
            maxd = dd
    return maxd, g[0] * pm0 + g[1] * pm1 + g[2] * pm2 + pext


@numba.njit(**JIT)
def _final_kick(v, w, f, tq, inv_m, inv_i, rad, fext, text, beta, udrag, g, dt,
                has_ext, has_drag, jdrag):
    """Second half kick (to full-step velocities).

    Returns:
        (status, particle) of the run-away check, and E_k + E_rot at the full step [J].
    """
    n = v.shape[0]
    h = 0.5 * dt
    bad = -1
    status = 0
    ek = 0.0
    for i in range(n):
        im = inv_m[i]
        ii = inv_i[i]
        f0 = f[i, 0]
        f1 = f[i, 1]
        f2 = f[i, 2]
        t0 = tq[i, 0]
        t1 = tq[i, 1]
        t2 = tq[i, 2]
        gam = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        if has_ext:
            f0 += fext[i, 0]
            f1 += fext[i, 1]
            f2 += fext[i, 2]
            t0 += text[i, 0]
            t1 += text[i, 1]
            t2 += text[i, 2]
        if has_drag:
            gam = beta[i] * im
            u0 = udrag[i, 0]
            u1 = udrag[i, 1]
            u2 = udrag[i, 2]
        v0, v1, v2 = _kick(v[i, 0], v[i, 1], v[i, 2], f0 * im + g[0], f1 * im + g[1],
                           f2 * im + g[2], h, gam, u0, u1, u2)
        if has_drag:
            bh = h * beta[i]
            jdrag[i, 0] += bh * (u0 - v0)
            jdrag[i, 1] += bh * (u1 - v1)
            jdrag[i, 2] += bh * (u2 - v2)
        v[i, 0] = v0
        v[i, 1] = v1
        v[i, 2] = v2
        q0 = w[i, 0] + h * t0 * ii
        q1 = w[i, 1] + h * t1 * ii
        q2 = w[i, 2] + h * t2 * ii
        w[i, 0] = q0
        w[i, 1] = q1
        w[i, 2] = q2
        vv = v0 * v0 + v1 * v1 + v2 * v2
        ek += (vv / im + (q0 * q0 + q1 * q1 + q2 * q2) / ii)
        lim = RUNAWAY_FRACTION * rad[i] / dt
        if not (vv <= lim * lim):
            if status == 0:
                bad = i
                status = STATUS_RUNAWAY if vv == vv and vv < np.inf else STATUS_NONFINITE
    return status, bad, 0.5 * ek


@numba.njit(**JIT)
def _check_velocities(v, w, f, tq, rad, inv_m, inv_i, fext, text, beta, udrag, g, dt, has_ext, has_drag):
    """Run-away check on the half-step velocities, and E_k + E_rot at the full step [J].

    The full-step velocities are the half-step ones kicked with the forces just computed (what the
    next step's first half kick makes of them), so that the energy matches the work of the loads up to
    the same positions.
    """
    n = v.shape[0]
    h = 0.5 * dt
    ek = 0.0
    for i in range(n):
        vv = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        lim = RUNAWAY_FRACTION * rad[i] / dt
        if not (vv <= lim * lim):
            return (STATUS_RUNAWAY if vv == vv and vv < np.inf else STATUS_NONFINITE), i, 0.0
        im = inv_m[i]
        ii = inv_i[i]
        f0 = f[i, 0]
        f1 = f[i, 1]
        f2 = f[i, 2]
        t0 = tq[i, 0]
        t1 = tq[i, 1]
        t2 = tq[i, 2]
        gam = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        if has_ext:
            f0 += fext[i, 0]
            f1 += fext[i, 1]
            f2 += fext[i, 2]
            t0 += text[i, 0]
            t1 += text[i, 1]
            t2 += text[i, 2]
        if has_drag:
            gam = beta[i] * im
            u0 = udrag[i, 0]
            u1 = udrag[i, 1]
            u2 = udrag[i, 2]
        v0, v1, v2 = _kick(v[i, 0], v[i, 1], v[i, 2], f0 * im + g[0], f1 * im + g[1],
                           f2 * im + g[2], h, gam, u0, u1, u2)
        q0 = w[i, 0] + h * t0 * ii
        q1 = w[i, 1] + h * t1 * ii
        q2 = w[i, 2] + h * t2 * ii
        ek += ((v0 * v0 + v1 * v1 + v2 * v2) / im + (q0 * q0 + q1 * q1 + q2 * q2) / ii)
    return 0, -1, 0.5 * ek


@numba.njit(inline="always")
def _energy_exceeded(guard, ek):
    """The guard's test: E_k + E_rot > (E_ref + W) + (E_ref + W⁺) (module docstring)."""
    if guard[GUARD_ON] == 0.0:
        return False
    guard[GUARD_LAST_E] = ek
    e_ref = guard[GUARD_E_REF]
    return ek > (e_ref + guard[GUARD_WORK]) + (e_ref + guard[GUARD_WORK_POS])


@numba.njit(inline="always")
def _add_work(guard, power, dt):
    dw = dt * (power + guard[GUARD_DRAG_POWER])
    guard[GUARD_WORK] += dw
    if dw > 0.0:
        guard[GUARD_WORK_POS] += dw


@numba.njit(**JIT)
def run_steps(
    nsteps, dt, g, cp,
    x, v, w, vpr, wpr, f, tq, xref, fext, text, udrag,
    rad, mass, inv_m, inv_i, beta,
    ids, whist,
    start, nbr, hist,
    wp_i, wp_w,
    wall_p, wall_n, wall_on,
    lower, upper, box_len, inv_h, ncell, periodic, skin, sort,
    has_ext, has_drag,
    wf, wf_sum, info, jdrag, guard,
):
    """Advance nsteps velocity-Verlet steps, rebuilding the lists when needed.

    On entry f, tq hold the contact forces at the current (x, v); on exit likewise.
    info (int64, 5): [status, bad particle slot, rebuilds done, contacts at the last step,
    steps completed]. guard (float64, GUARD_SIZE): the energy guard (module docstring), its work
    terms updated in place; checked every 64 steps and at the last step.

    Returns:
        (start, nbr, hist, wp_i, wp_w), possibly new arrays after rebuilds.
    """
    half_skin2 = 0.25 * skin * skin
    nreb = 0
    ncont = 0
    for q in range(wf_sum.shape[0]):
        wf_sum[q, 0] = 0.0
        wf_sum[q, 1] = 0.0
        wf_sum[q, 2] = 0.0
    info[0] = 0
    info[1] = -1
    if nsteps <= 0:
        info[2] = 0
        info[4] = 0
        return start, nbr, hist, wp_i, wp_w
    # np.int64/np.bool_, not the literals 1, 2, True: a literal argument makes numba compile _kick_drift
    # once per value (Literal[int](1), Literal[int](2)), beside the (int64, bool) one dem/parallel.py calls
    maxd, power = _kick_drift(x, v, w, vpr, wpr, f, tq, mass, inv_m, inv_i, fext, text, beta, udrag,
                              xref, g, dt, np.int64(1), lower, upper, box_len, periodic, has_ext, has_drag,
                              np.bool_(True), jdrag)
    _add_work(guard, power, dt)
    for s in range(nsteps):
        if maxd > half_skin2:
            start, nbr, hist, wp_i, wp_w, _ = rebuild(
                (x, v, w, vpr, wpr, f, tq, xref, fext, text, udrag, jdrag),
                (rad, mass, inv_m, inv_i, beta),
                ids, whist, start, nbr, hist, lower, box_len, inv_h, ncell, periodic, skin,
                wall_p, wall_n, wall_on, sort,
            )
            for i in range(x.shape[0]):
                xref[i, 0] = x[i, 0]
                xref[i, 1] = x[i, 1]
                xref[i, 2] = x[i, 2]
            nreb += 1
        ncont = compute_forces(x, vpr, wpr, f, tq, rad, mass, start, nbr, hist, wp_i, wp_w, whist,
                               wall_p, wall_n, box_len, periodic, cp, dt, wf)
        for q in range(wf.shape[0]):
            wf_sum[q, 0] += wf[q, 0]
            wf_sum[q, 1] += wf[q, 1]
            wf_sum[q, 2] += wf[q, 2]
        if s < nsteps - 1:
            status = 0
            bad = -1
            if (s & 63) == 63:
                status, bad, ek = _check_velocities(v, w, f, tq, rad, inv_m, inv_i, fext, text, beta,
                                                    udrag, g, dt, has_ext, has_drag)
                if status == 0 and _energy_exceeded(guard, ek):
                    status = STATUS_ENERGY
            if status != 0:
                info[0] = status
                info[1] = bad
                info[2] = nreb
                info[3] = ncont
                info[4] = s + 1
                return start, nbr, hist, wp_i, wp_w
            maxd, power = _kick_drift(x, v, w, vpr, wpr, f, tq, mass, inv_m, inv_i, fext, text, beta,
                                      udrag, xref, g, dt, np.int64(2), lower, upper, box_len, periodic,
                                      has_ext, has_drag, np.bool_(True), jdrag)
            _add_work(guard, power, dt)
            if not (maxd < np.inf):
                info[0] = STATUS_NONFINITE
                info[1] = 0
                info[2] = nreb
                info[3] = ncont
                info[4] = s + 1
                return start, nbr, hist, wp_i, wp_w
        else:
            status, bad, ek = _final_kick(v, w, f, tq, inv_m, inv_i, rad, fext, text, beta, udrag,
                                          g, dt, has_ext, has_drag, jdrag)
            if status == 0 and _energy_exceeded(guard, ek):
                status = STATUS_ENERGY
            info[0] = status
            info[1] = bad
    info[2] = nreb
    info[3] = ncont
    info[4] = nsteps
    return start, nbr, hist, wp_i, wp_w


@numba.njit(**JIT)
def kinetic_energies(v, w, mass, inv_i):
    """(½ Σ m v², ½ Σ I ω²) [J]."""
    ek = 0.0
    er = 0.0
    for i in range(v.shape[0]):
        ek += mass[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        er += (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2) / inv_i[i]
    return 0.5 * ek, 0.5 * er


@numba.njit(**JIT)
def elastic_energy(x, rad, start, nbr, hist, wp_i, wp_w, whist, wall_p, wall_n, box_len,
                   periodic, cp):
    """Energy stored in the contact springs [J].

    Normal ½ k_n δ² (linear) or 8/15 E* √R* δ^{5/2} (Hertz), plus the tangential ½ k_t |ξ|²
    (linear law).
    """
    law = int(cp[0])
    kn = cp[1]
    kt = cp[2]
    e = 0.0
    for i in range(x.shape[0]):
        for k in range(start[i], start[i + 1]):
            j = nbr[k]
            dd = pair_distance2(x, i, j, box_len, periodic)
            rs = rad[i] + rad[j]
            if dd >= rs * rs:
                continue
            delta = rs - math.sqrt(dd)
            hh = hist[k, 0] ** 2 + hist[k, 1] ** 2 + hist[k, 2] ** 2
            if law == 0:
                e += 0.5 * kn * delta * delta + 0.5 * kt * hh
            else:
                reff = rad[i] * rad[j] / rs
                e += 8.0 / 15.0 * cp[6] * math.sqrt(reff) * delta**2.5
    for q in range(wp_i.shape[0]):
        i = wp_i[q]
        wi = wp_w[q]
        dist = 0.0
        for a in range(3):
            dist += (x[i, a] - wall_p[wi, a]) * wall_n[wi, a]
        delta = rad[i] - dist
        if delta <= 0.0:
            continue
        hh = whist[i, wi, 0] ** 2 + whist[i, wi, 1] ** 2 + whist[i, wi, 2] ** 2
        if law == 0:
            e += 0.5 * kn * delta * delta + 0.5 * kt * hh
        else:
            e += 8.0 / 15.0 * cp[8] * math.sqrt(rad[i]) * delta**2.5
    return e
