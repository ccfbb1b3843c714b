"""PETSc options, one dict per sub-problem (Firedrake style), applied under a unique options prefix.

A dict maps option names *without* the prefix to values; the solver pushes its own prefix
(``vans<k>_``), so two solvers never share options. Nested sub-solvers use PETSc's own prefixes
(``fieldsplit_u_``, ``fieldsplit_p_``, and inside the Cahouet–Chabard preconditioner ``…mass_`` and
``…lap_``), written out in the same flat dict.

Available in this wheel (PETSc 3.25): MUMPS, SuperLU_dist, GAMG; not hypre, not ML.
"""

from __future__ import annotations

from typing import Any

__all__ = ["mumps", "MUMPS_ORDERINGS", "superlu_dist", "fieldsplit_schur", "named", "SOLVER_NAMES",
           "with_monitors"]

SOLVER_NAMES = ("mumps", "superlu_dist", "iterative", "iterative-lsc", "iterative-mass")


MUMPS_ORDERINGS = {"auto": 7, "amd": 0, "amf": 2, "scotch": 3, "pord": 4, "metis": 5, "qamd": 6}
"""MUMPS's fill-reducing orderings: name -> the value of ICNTL(7) (MUMPS users' guide)."""


def mumps(ordering: str = "auto") -> dict[str, Any]:
    """Direct solve with MUMPS LU (the default for small and 2D problems).

    ICNTL(24) = 1 detects null pivots, so a closed domain (pressure defined up to a constant, null
    space attached by the solver) factorises.

    Args:
        ordering: ICNTL(7), a key of ``MUMPS_ORDERINGS``. "auto" lets MUMPS choose (METIS here).
            "amf" (approximate minimum fill) factorises the elongated 2D collapse meshes with a third
            fewer flops (demo mesh, 5,924 dofs: 4.4e7 against 6.6e7; 23 k dofs: 3.8e8 against 5.3e8)
            but square boxes and 3D meshes with more (box n = 64: 2.9e9 against 1.7e9; 3D n = 8: 2×):
            docs/vans.md, "Cost per fluid step".
    """
    if ordering not in MUMPS_ORDERINGS:
        raise ValueError(f"ordering must be one of {sorted(MUMPS_ORDERINGS)}, got {ordering!r}")
    opts: dict[str, Any] = {
        "ksp_type": "preonly",
        "pc_type": "lu",
        "pc_factor_mat_solver_type": "mumps",
        "mat_mumps_icntl_24": 1,
        "mat_mumps_icntl_25": 0,
        "ksp_error_if_not_converged": True,
    }
    if ordering != "auto":
        opts["mat_mumps_icntl_7"] = MUMPS_ORDERINGS[ordering]
    return opts


def superlu_dist() -> dict[str, Any]:
    """Direct solve with SuperLU_dist (alternative to MUMPS; no null-pivot handling: open domains)."""
    return {
        "ksp_type": "preonly",
        "pc_type": "lu",
        "pc_factor_mat_solver_type": "superlu_dist",
        "ksp_error_if_not_converged": True,
    }


def _gamg(prefix: str, smoother: str = "chebyshev") -> dict[str, Any]:
    """One smoothed-aggregation GAMG V-cycle; level smoother 2 Chebyshev–Jacobi or 2 SOR sweeps."""
    levels = ({f"{prefix}mg_levels_ksp_type": "chebyshev", f"{prefix}mg_levels_pc_type": "jacobi"}
              if smoother == "chebyshev" else
              {f"{prefix}mg_levels_ksp_type": "richardson", f"{prefix}mg_levels_pc_type": "sor"})
    return {
        f"{prefix}ksp_type": "preonly",
        f"{prefix}pc_type": "gamg",
        f"{prefix}pc_gamg_type": "agg",
        f"{prefix}pc_gamg_agg_nsmooths": 1,
        f"{prefix}pc_gamg_threshold": 0.02,
        f"{prefix}pc_gamg_square_graph": 1,
        f"{prefix}pc_gamg_reuse_interpolation": True,
        **levels,
        f"{prefix}mg_levels_ksp_max_it": 2,
        f"{prefix}mg_coarse_ksp_type": "preonly",
        f"{prefix}mg_coarse_pc_type": "lu",
        f"{prefix}mg_coarse_pc_factor_mat_solver_type": "mumps",
    }


def fieldsplit_schur(
    schur: str = "cahouet-chabard",
    rtol: float = 1e-10,
    atol: float = 1e-14,
    max_it: int = 500,
) -> dict[str, Any]:
    """Iterative solve: FGMRES + block upper-triangular Schur-complement preconditioner.

    FGMRES orthogonalises by modified Gram–Schmidt: with PETSc's default (classical, unrefined) the
    recurrence residual drifted away from the true one after ~30 iterations on open-top boxes, and
    the solve ran on to the restart at 200 (150–230 iterations, docs/vans.md).

    Velocity block: one V-cycle of smoothed-aggregation GAMG (rigid-body near-null space attached
    by the solver), two SOR sweeps per level. Schur complement S = −B A⁻¹ Bᵀ approximated by

    * ``"cahouet-chabard"`` (default): S⁻¹ ≈ −[(M_{ε/η_eff})⁻¹ + (L_{ε ε_G/c_r})⁻¹], the weighted
      pressure mass matrix (viscous part, Jacobi) plus the weighted pressure Laplacian (reaction part
      c_r = ρ_f ε a0/Δt + β̃, one GAMG V-cycle); robust from the Stokes limit to the
      time-step- and drag-dominated limit (Cahouet & Chabard 1988). With an open boundary the
      Laplacian is A_pu diag(A_uu)⁻¹ A_up, taken from the operator (`VANSSolver`).
    * ``"mass"``: the weighted pressure mass matrix only (Stokes-like flows).
    * ``"lsc"``: PETSc's least-squares commutator (no assembled pressure operator).

    Args:
        schur: "cahouet-chabard", "mass" or "lsc".
        rtol: relative tolerance of the outer FGMRES.
        atol: absolute tolerance of the outer FGMRES.
        max_it: maximum outer iterations.

    Returns:
        The options dict.
    """
    if schur not in ("cahouet-chabard", "mass", "lsc"):
        raise ValueError(f"schur must be 'cahouet-chabard', 'mass' or 'lsc', got {schur!r}")
    opts: dict[str, Any] = {
        "ksp_type": "fgmres",
        "ksp_gmres_restart": 200,
        "ksp_gmres_modifiedgramschmidt": None,
        "ksp_rtol": rtol,
        "ksp_atol": atol,
        "ksp_max_it": max_it,
        "ksp_error_if_not_converged": True,
        "pc_type": "fieldsplit",
        "pc_fieldsplit_type": "schur",
        "pc_fieldsplit_schur_fact_type": "upper",
        "fieldsplit_p_ksp_type": "preonly",
    }
    # SOR sweeps on the velocity levels, measured against 2 Chebyshev–Jacobi sweeps: 11 against 19
    # FGMRES iterations on the 2D closed box, 21–23 against 26–29 on the 3D open-top box (docs/vans.md)
    opts.update(_gamg("fieldsplit_u_", smoother="sor"))
    if schur == "lsc":
        opts.update({
            "pc_fieldsplit_schur_precondition": "self",
            "fieldsplit_p_pc_type": "lsc",
            "fieldsplit_p_lsc_ksp_type": "preonly",
            "fieldsplit_p_lsc_pc_type": "gamg",
        })
    else:
        opts.update({
            "pc_fieldsplit_schur_precondition": "a11",
            "fieldsplit_p_pc_type": "python",
            "fieldsplit_p_pc_python_type": "vansfem.vans.preconditioners.CahouetChabardPC",
            "fieldsplit_p_mass_ksp_type": "preonly",
            "fieldsplit_p_mass_pc_type": "jacobi",
            "fieldsplit_p_cc_laplacian": schur == "cahouet-chabard",
        })
        opts.update(_gamg("fieldsplit_p_lap_"))
    return opts


def named(name: str) -> dict[str, Any]:
    """The options dict of a named configuration (``SOLVER_NAMES``)."""
    if name == "mumps":
        return mumps()
    if name == "superlu_dist":
        return superlu_dist()
    if name == "iterative":
        return fieldsplit_schur("cahouet-chabard")
    if name == "iterative-mass":
        return fieldsplit_schur("mass")
    if name == "iterative-lsc":
        return fieldsplit_schur("lsc")
    raise ValueError(f"unknown solver name {name!r}; known: {SOLVER_NAMES}")


def with_monitors(opts: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``opts`` that also prints the outer residual history and converged reason."""
    out = dict(opts)
    out.update({"ksp_monitor": None, "ksp_converged_reason": None})
    return out
