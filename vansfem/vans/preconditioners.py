"""PETSc Python preconditioners for the VANS Schur complement.

``CahouetChabardPC`` approximates S⁻¹ for S = −B A⁻¹ Bᵀ by −[M_w⁻¹ + L_w⁻¹] (Cahouet & Chabard 1988,
Int. J. Numer. Meth. Fluids 8, 869), with M_w the pressure mass matrix weighted by ε/η_eff (viscous
part of A) and L_w the pressure Laplacian weighted by ε ε_G/c_r, c_r = ρ_f ε a0/Δt + β̃ (reaction part
of A: time derivative and drag). The solver assembles both matrices each step and registers them under
its options prefix; PETSc instantiates this class from the option
``fieldsplit_p_pc_python_type = vansfem.vans.preconditioners.CahouetChabardPC``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import dolfinx_solver  # noqa: F401  (must precede petsc4py)
from petsc4py import PETSc

__all__ = ["CahouetChabardPC", "SchurContext", "register", "unregister"]


@dataclass
class SchurContext:
    """Matrices of the Schur-complement approximation (pressure-space layout).

    Attributes:
        mass: weighted pressure mass matrix M_w.
        laplacian: weighted pressure Laplacian L_w (None: mass part only).
    """

    mass: Any
    laplacian: Any = None


_REGISTRY: dict[str, SchurContext] = {}


def register(prefix: str, ctx: SchurContext) -> None:
    """Make ``ctx`` available to the preconditioners under the solver options prefix ``prefix``."""
    _REGISTRY[prefix] = ctx


def unregister(prefix: str) -> None:
    """Forget the context of a solver prefix."""
    _REGISTRY.pop(prefix, None)


def _lookup(prefix: str) -> SchurContext:
    best = max((k for k in _REGISTRY if prefix.startswith(k)), key=len, default=None)
    if best is None:
        raise RuntimeError(
            f"CahouetChabardPC: no Schur context registered for options prefix {prefix!r}"
        )
    return _REGISTRY[best]


class CahouetChabardPC:
    """y = −(M_w⁻¹ x + L_w⁻¹ x): one Jacobi sweep on M_w and one GAMG V-cycle on L_w."""

    def __init__(self) -> None:
        self.ksp_m: Any = None
        self.ksp_l: Any = None
        self.work: Any = None

    def setUp(self, pc: Any) -> None:  # noqa: N802  (petsc4py interface)
        """Create (once) and refresh the sub-solvers; called by PETSc at PCSetUp."""
        prefix = pc.getOptionsPrefix() or ""
        ctx = _lookup(prefix)
        use_lap = PETSc.Options(prefix).getBool("cc_laplacian", True) and ctx.laplacian is not None
        if self.ksp_m is None:
            self.ksp_m = PETSc.KSP().create(pc.comm)
            self.ksp_m.setOptionsPrefix(prefix + "mass_")
            self.ksp_m.setOperators(ctx.mass)
            self.ksp_m.setFromOptions()
            if use_lap:
                self.ksp_l = PETSc.KSP().create(pc.comm)
                self.ksp_l.setOptionsPrefix(prefix + "lap_")
                self.ksp_l.setOperators(ctx.laplacian)
                self.ksp_l.setFromOptions()
                self.work = ctx.mass.createVecLeft()
        else:
            self.ksp_m.setOperators(ctx.mass)
            if self.ksp_l is not None:
                self.ksp_l.setOperators(ctx.laplacian)

    def apply(self, pc: Any, x: Any, y: Any) -> None:
        """Y = −(M_w⁻¹ + L_w⁻¹) x."""
        self.ksp_m.solve(x, y)
        if self.ksp_l is not None:
            self.ksp_l.solve(x, self.work)
            y.axpy(1.0, self.work)
        y.scale(-1.0)

    def view(self, pc: Any, viewer: Any) -> None:
        """Describe the preconditioner in -ksp_view output."""
        viewer.printfASCII("Cahouet-Chabard: -(M_w^-1 + L_w^-1)\n")
        if self.ksp_m is not None:
            self.ksp_m.view(viewer)
        if self.ksp_l is not None:
            self.ksp_l.view(viewer)

    def destroy(self, pc: Any) -> None:
        """Free the sub-solvers."""
        for k in (self.ksp_m, self.ksp_l, self.work):
            if k is not None:
                k.destroy()
