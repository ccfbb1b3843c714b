"""PETSc set-up of the fractional-step (pressure-correction) scheme of vansfem.ibm.fluid.

The forms live in `vansfem.ibm.fluid`; this module holds what is PETSc only: a Krylov solver for one
sub-problem reduced by a `PeriodicConstraint` (PᵀAP x_r = Pᵀb, x = P x_r) with an optional constant
null space and a near-null space for GAMG (the rigid-body modes of `vansfem.vans.nullspace`, re-exported
here), and its default options (one flat dict per sub-problem, Firedrake style, under a unique prefix).

Sub-problems and their defaults (GAMG = smoothed aggregation, Chebyshev/Jacobi smoothing):

* ``velocity`` (P2 vector; mass + viscous + penalty [+ Oseen convection]): CG + GAMG when the
  operator is symmetric (no convection), GMRES + GAMG otherwise; rigid-body modes as near-null space,
  block size gdim on the reduced matrix;
* ``pressure`` (P1 Laplacian of the increment φ): CG + GAMG, constant null space on a closed or
  periodic box (no traction boundary);
* ``divergence`` (P1 mass matrix, the L² projection of ∇·ũ of the rotational update): CG + Jacobi.

All start from the previous solution (``ksp_initial_guess_nonzero``) and raise when not converged.
"""

from __future__ import annotations

import time
from typing import Any

import basix
import dolfinx_solver  # noqa: F401  (must precede dolfinx/petsc4py)
import numpy as np
import ufl
from dolfinx import fem, la
from mpi4py import MPI
from petsc4py import PETSc

from vansfem.vans.nullspace import orthonormalise, rigid_body_modes
from vansfem.vans.periodic import PeriodicConstraint, expand_solution, reduce_rhs, reduced_vectors

__all__ = ["SUBPROBLEMS", "P2NodalForcing", "ReducedKrylovSolver", "fractional_options", "rigid_body_modes"]

SUBPROBLEMS = ("velocity", "pressure", "divergence")


def _gamg() -> dict[str, Any]:
    return {
        "pc_type": "gamg",
        "pc_gamg_type": "agg",
        "pc_gamg_agg_nsmooths": 1,
        "pc_gamg_threshold": 0.02,
        "pc_gamg_reuse_interpolation": True,
        "mg_levels_ksp_type": "chebyshev",
        "mg_levels_ksp_max_it": 2,
        "mg_levels_pc_type": "jacobi",
        "mg_coarse_ksp_type": "preonly",
        "mg_coarse_pc_type": "lu",
        "mg_coarse_pc_factor_mat_solver_type": "mumps",
    }


def fractional_options(symmetric: bool, rtol: float = 1e-10,
                       overrides: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """PETSc options of the three sub-problems: the defaults (module docstring) with ``overrides``.

    Args:
        symmetric: the velocity operator is symmetric (no convection): CG, else GMRES.
        rtol: relative tolerance of the velocity and pressure solves (the divergence projection
            uses rtol/100: it is a well-conditioned mass matrix).
        overrides: per sub-problem, options that replace the defaults; a ``pc_type`` other than
            GAMG drops the GAMG defaults of that sub-problem (PETSc would warn they went unused).

    Returns:
        {"velocity": {...}, "pressure": {...}, "divergence": {...}}, option names without prefix.
    """
    common = {"ksp_rtol": rtol, "ksp_atol": 1e-50, "ksp_max_it": 1000, "ksp_initial_guess_nonzero": True,
              "ksp_error_if_not_converged": True}
    vel = {**common, "ksp_type": "cg" if symmetric else "gmres", **_gamg()}
    if not symmetric:
        vel["ksp_gmres_restart"] = 100
    pre = {**common, "ksp_type": "cg", **_gamg()}
    div = {**common, "ksp_rtol": rtol / 100, "ksp_type": "cg", "pc_type": "jacobi"}
    opts = {"velocity": vel, "pressure": pre, "divergence": div}
    for k, chosen in (overrides or {}).items():
        if chosen.get("pc_type", opts[k].get("pc_type")) != opts[k].get("pc_type"):
            opts[k] = {o: v for o, v in opts[k].items() if not o.startswith(("pc_gamg", "mg_"))}
        opts[k].update(chosen)
    return opts


class ReducedKrylovSolver:
    """a(·,·) = L(·) with Dirichlet bcs, reduced by an optional `PeriodicConstraint`, solved by a KSP.

    Args:
        a, L: compiled forms (dolfinx.fem.form) on one (non-mixed) space.
        constraint: the periodic constraint of that space, or None.
        bcs: Dirichlet conditions on that space.
        options: PETSc options without prefix (e.g. from `fractional_options`).
        prefix: unique options prefix.
        constant_nullspace: the constant spans the null space (P1 Neumann/periodic Laplacian).
        near_nullspace: full-space owned Vecs (e.g. ``rigid_body_modes(V, orthonormal=False)``) for
            GAMG; restricted to the reduced space and orthonormalised there.
        block_size: block size to set on the reduced matrix (gdim for a vector space).
        fixed: forms on the same spaces whose matrices F_i do not change; they are assembled once
            (Dirichlet rows and columns zeroed, zero diagonal) and the operator is
            A = A(a) + Σ_i s_i F_i with the scales s_i given to `assemble_matrix` — only the varying
            part a is reassembled.
        pattern: a form over all cells whose sparsity the matrix takes (default a); needed when a is
            integrated over a subset of the cells (`set_form` may then change the subset).

    Attributes:
        seconds: accumulated wall time {"assemble", "reduce", "solve"} (s, this rank).
        iterations: Krylov iterations of the last solve.
    """

    def __init__(self, a, L, constraint: PeriodicConstraint | None, bcs, options: dict[str, Any],
                 prefix: str, constant_nullspace: bool = False, near_nullspace: list | None = None,
                 block_size: int = 1, fixed=(), pattern=None) -> None:
        from dolfinx.fem import petsc as fem_petsc

        self._fp = fem_petsc
        self.a, self.L = a, L
        self.bcs = list(bcs)
        self.c = constraint
        self.block_size = int(block_size)
        comm = a.mesh.comm
        self.comm = comm
        self.A = fem_petsc.create_matrix(a if pattern is None else pattern)
        self.fixed = []
        self.fixed_forms = list(fixed)
        for f in fixed:
            F = fem_petsc.create_matrix(f)
            fem_petsc.assemble_matrix(F, f, bcs=self.bcs, diag=0.0)
            F.assemble()
            self.fixed.append(F)
        self.scales = [1.0] * len(self.fixed)
        self._C: PETSc.Mat | None = None
        self._C_scales: list[float] = []
        self._A_is_C = False
        self.b = fem_petsc.create_vector(L.function_spaces)
        self.Ar: PETSc.Mat | None = None
        self.br, self.xr = reduced_vectors(constraint, self.A)
        self.xr.set(0.0)
        self.prefix = prefix
        o = PETSc.Options()
        for k, v in options.items():
            if v is None:
                o[prefix + k] = ""
            else:
                o[prefix + k] = v
        self.ksp = PETSc.KSP().create(comm)
        self.ksp.setOptionsPrefix(prefix)
        self.nullspace = None
        if constant_nullspace:
            e = self.xr.duplicate()
            e.set(1.0)
            e.normalize()
            self.nullspace = PETSc.NullSpace().create(vectors=[e], comm=comm)
        self.near = None
        if near_nullspace:
            vecs = [self._restrict(v) for v in near_nullspace]
            vecs = orthonormalise(vecs)
            self.near = PETSc.NullSpace().create(vectors=vecs, comm=comm)
        self.seconds = {"assemble": 0.0, "reduce": 0.0, "solve": 0.0}
        self.iterations = 0
        self._ready = False

    def _restrict(self, v_full: PETSc.Vec) -> PETSc.Vec:
        """The reduced vector whose prolongation best matches v_full: (Pᵀv)/(Pᵀ1) (injection)."""
        r = self.xr.duplicate()
        if self.c is None:
            v_full.copy(r)
            return r
        ones = self.c.P.createVecLeft()
        ones.set(1.0)
        cnt = self.xr.duplicate()
        self.c.P.multTranspose(ones, cnt)
        full = self.c.P.createVecLeft()
        full.array[:] = v_full.array[: full.getLocalSize()]
        self.c.P.multTranspose(full, r)
        r.pointwiseDivide(r, cnt)
        return r

    def set_form(self, a) -> None:
        """Replace the varying bilinear form (same spaces, sparsity within the pattern's)."""
        self.a = a

    def assemble_matrix(self, scales=None) -> None:
        """(Re)assemble A (+ Σ s_i F_i with s = scales), reduce to PᵀAP, hand it to the KSP."""
        t0 = time.perf_counter()
        if scales is not None:
            if len(scales) != len(self.fixed):
                raise ValueError(f"scales = {scales!r}: expected {len(self.fixed)} values")
            self.scales = [float(x) for x in scales]
        if self.fixed:
            # A = C + A(a), C = Σ s_i F_i over the full pattern (PETSc squeezes never-set entries at
            # assembly, so A takes C's structure and a is added into it)
            same = PETSc.Mat.Structure.SAME_NONZERO_PATTERN
            if self._C is None or self._C_scales != self.scales:
                if self._C is None:
                    self._C = self.fixed[0].copy()
                else:
                    self.fixed[0].copy(self._C, structure=same)
                self._C.scale(self.scales[0])
                for s_i, F in zip(self.scales[1:], self.fixed[1:], strict=True):
                    self._C.axpy(s_i, F, structure=same)
                self._C_scales = list(self.scales)
            if self._A_is_C:
                self._C.copy(self.A, structure=same)
            else:
                self.A.destroy()
                self.A = self._C.copy()
                self._A_is_C = True
        else:
            self.A.zeroEntries()
        self._fp.assemble_matrix(self.A, self.a, bcs=self.bcs)
        self.A.assemble()
        t1 = time.perf_counter()
        first = self.Ar is None
        self.Ar = self.A if self.c is None else self.c.reduce_matrix(self.A, self.Ar)
        if first:
            if self.block_size > 1 and self.c is not None:
                self.Ar.setBlockSize(self.block_size)
            if self.nullspace is not None:
                self.Ar.setNullSpace(self.nullspace)
            if self.near is not None:
                self.Ar.setNearNullSpace(self.near)
        self.ksp.setOperators(self.Ar)
        if not self._ready:
            self.ksp.setFromOptions()
        self._ready = True
        self.seconds["assemble"] += t1 - t0
        self.seconds["reduce"] += time.perf_counter() - t1

    def solve(self, u: fem.Function, reassemble_matrix: bool = False, scales=None) -> int:
        """Solve into u (a Function on the form's space); return the Krylov iteration count."""
        if reassemble_matrix or not self._ready:
            self.assemble_matrix(scales)
        t0 = time.perf_counter()
        with self.b.localForm() as loc:
            loc.set(0.0)
        self._fp.assemble_vector(self.b, self.L)
        self._fp.apply_lifting(self.b, [self.a], bcs=[self.bcs])
        for s_i, f in zip(self.scales, self.fixed_forms, strict=True):
            self._fp.apply_lifting(self.b, [f], bcs=[self.bcs], alpha=s_i)
        self.b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        self._fp.set_bc(self.b, self.bcs)
        t1 = time.perf_counter()
        reduce_rhs(self.c, self.nullspace, self.b, self.br)
        t2 = time.perf_counter()
        self.ksp.solve(self.br, self.xr)
        expand_solution(self.c, self.nullspace, self.xr, u)
        t3 = time.perf_counter()
        self.seconds["assemble"] += t1 - t0
        self.seconds["reduce"] += t2 - t1
        self.seconds["solve"] += t3 - t2
        self.iterations = self.ksp.getIterationNumber()
        return self.iterations

    def max_seconds(self) -> dict[str, float]:
        """The accumulated times, max over ranks."""
        return {k: self.comm.allreduce(v, op=MPI.MAX) for k, v in self.seconds.items()}

    def destroy(self) -> None:
        """Free the PETSc objects."""
        objs = [self.ksp, self.A, self.b, self.br, self.xr, *self.fixed]
        if self._C is not None:
            objs.append(self._C)
        if self.c is not None and self.Ar is not None:
            objs.append(self.Ar)
        for obj in objs:
            obj.destroy()


class P2NodalForcing:
    """The direct forcing's representation on the P2 velocity nodes, and its exact reduction to P1 vertices.

    The forcing is nodal on the P2 velocity dofs, f_h = Σ_i f_i φ_i (φ_i the P2 basis), entering the
    velocity step as the source ∫ f_h·v. Its indicator is the P2 interpolant of the P1 interpolant of
    α, α2 = I₂(α_h), and its target the same of m_h = I_h(α ū), m2 = I₂(m_h) — the fields the penalty
    uses, read at the P2 nodes: on a simplex I₂ is exact for P1, φ_v^{P1} = Σ_i w_iv φ_i with
    w_iv = φ_v^{P1}(x_i). Hence, with m_i = ∫ φ_i dV and X_i = ∫ φ_i x dV,

        Σ_i w_iv m_i = M_v = ∫ φ_v^{P1} dV,     Σ_i w_iv X_i = ∫ φ_v^{P1} x dV,

    so the integrals ∫ f_j and ∫ r × f_j of the grain-wise forcing f_j = (I₂(a_j V_j) − I₂(a_j) s)
    (s a P2 field) reduce exactly to P1 vertex sums with the vertex moments g'_v = Σ_i w_iv m_i s_i and
    k'_v = Σ_i w_iv X_i × s_i — the sums `IBMFlow` already uses for the penalty (docs/ibm.md §3).

    Args:
        V: the collapsed P2 vector velocity space.
        S1: the scalar P1 space of α (its node numbering is that of the vector P1 space).
    """

    def __init__(self, V: fem.FunctionSpace, S1: fem.FunctionSpace) -> None:

        msh = V.mesh
        self.gdim = msh.geometry.dim
        tdim = msh.topology.dim
        n_cells = msh.topology.index_map(tdim).num_ghosts + msh.topology.index_map(tdim).size_local
        d2 = V.dofmap.list[:n_cells]
        d1 = S1.dofmap.list[:n_cells]
        # P1 basis at the P2 reference nodes (both are basix Lagrange with the same cell ordering)
        cell = msh.basix_cell()
        e1 = basix.create_element(basix.ElementFamily.P, cell, 1)
        e2 = basix.create_element(basix.ElementFamily.P, cell, 2)
        w = e1.tabulate(0, e2.points)[0]                             # (n2_cell, n1_cell)
        i = np.repeat(d2, d1.shape[1], axis=1).reshape(-1)
        v = np.tile(d1, (1, d2.shape[1])).reshape(-1)
        ww = np.tile(w.reshape(-1), d2.shape[0])
        keep = np.abs(ww) > 1e-12
        i, v, ww = i[keep], v[keep], ww[keep]
        n1 = S1.dofmap.index_map.size_local + S1.dofmap.index_map.num_ghosts
        _, first = np.unique(i.astype(np.int64) * n1 + v, return_index=True)
        self.i, self.v, self.w = i[first], v[first], ww[first]
        self.n2 = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
        self.n1 = n1
        self.n2_owned = V.dofmap.index_map.size_local
        self.V1 = fem.functionspace(msh, ("Lagrange", 1, (self.gdim,)))
        self._tmp = fem.Function(self.V1)
        self._tmp_s = fem.Function(S1)
        # m_i = ∫ φ_i dV and X_i = ∫ φ_i x dV, per P2 node
        vt = ufl.TestFunction(V)
        x = ufl.SpatialCoordinate(msh)
        mvec = self._assemble(fem.form(sum(vt[k] for k in range(self.gdim)) * ufl.dx)).reshape(-1, self.gdim)
        self.m = mvec[:, 0].copy()
        self.X = self._assemble(fem.form(ufl.inner(x, vt) * ufl.dx)).reshape(-1, self.gdim)

    @staticmethod
    def _assemble(form):

        b = fem.assemble_vector(form)
        b.scatter_reverse(la.InsertMode.add)
        b.scatter_forward()
        return b.array.copy()

    def interpolate(self, vertex_values):
        """I₂ of P1 nodal values (n1,) or (n1, k): the values at all local P2 nodes, (n2,) or (n2, k)."""
        a = np.asarray(vertex_values)
        out = np.zeros((self.n2,) + a.shape[1:])
        wv = self.w.reshape((-1,) + (1,) * (a.ndim - 1))
        np.add.at(out, self.i, wv * a[self.v])
        return out

    def vertex_moments(self, s):
        """(g'_v, k'_v) of a P2 nodal field s (n2, gdim): g' (n1, gdim), k' (n1, 3) in 3D or (n1, 1) in 2D.

        Contributions of owned P2 nodes only, summed into the owning ranks of the vertices.
        """
        own = self.i < self.n2_owned
        i, v, w = self.i[own], self.v[own], self.w[own]
        g = np.zeros((self.n1, self.gdim))
        np.add.at(g, v, (w * self.m[i])[:, None] * s[i])
        X = self.X[i]
        if self.gdim == 3:
            k = np.zeros((self.n1, 3))
            np.add.at(k, v, w[:, None] * np.cross(X, s[i]))
        else:
            k = np.zeros((self.n1, 1))
            np.add.at(k[:, 0], v, w * (X[:, 0] * s[i, 1] - X[:, 1] * s[i, 0]))
        out = []
        for arr, f in ((g, self._tmp), (k, self._tmp if self.gdim == 3 else self._tmp_s)):
            f.x.array[:] = arr.reshape(-1)
            f.x.scatter_reverse(la.InsertMode.add)
            f.x.scatter_forward()
            out.append(f.x.array.copy().reshape(arr.shape))
        return out[0], out[1]

    def integral(self, f, comm):
        """∫ f_h dV = Σ_i m_i f_i over the owned nodes, (gdim,)."""
        n = self.n2_owned
        return comm.allreduce(np.sum(self.m[:n, None] * f[:n], axis=0), op=MPI.SUM)
