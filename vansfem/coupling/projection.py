"""Projection between particles and the fluid mesh (docs/design.md §5).

Particles → mesh (`Projector`): the solid fraction φ, the number density n, the volume-weighted
particle velocity ⟨v⟩_p, the drag coefficient field B = Σ_i β_i K_i and the drag momentum field
B_v = Σ_i β_i v_i K_i, by a cell kernel or a Gaussian kernel, as dolfinx Functions in DG0 or P1
(lumped), renormalised so that ∫φ dx = Σ_i V_i to round-off. Mesh → particles
(`ParticleInterpolator`): u, ∇p and ε at the particle centres, with a per-particle cell cache
(`CellLocator`). docs/projection.md gives the definitions, the parallel model and the costs.

Every rank holds all particles; each rank works on its own (owned) cells; per-particle sums are
combined by one allreduce, so every rank ends with the same per-particle numbers. With
``distributed=True`` each rank gives only the grains it owns in a distributed DEM instead: they are routed
to the ranks whose cells their kernel reaches (`vansfem.coupling.exchange.GrainExchange`) and the
per-grain sums go back to the owner.
"""

import itertools
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import basix
import dolfinx_solver  # noqa: F401  (must precede dolfinx/petsc4py)
import numpy as np
import ufl
from dolfinx import fem, la
from dolfinx.mesh import Mesh
from mpi4py import MPI

from vansfem.coupling import kernels as _k

__all__ = [
    "CellLocator",
    "ParticleInterpolator",
    "ParticleValues",
    "PhiMaxWarning",
    "ProjectedFields",
    "ProjectionReport",
    "Projector",
]

_SIMPLICES = (basix.CellType.interval, basix.CellType.triangle, basix.CellType.tetrahedron)
# weights of the cell key (an injective-in-practice scalar of the centroid; irrational ratios)
_KEY_WEIGHTS = np.array([1.0, 0.7548776662466927, 0.5698402909980532])


class PhiMaxWarning(UserWarning):
    """The projected solid fraction exceeds the set φ_max somewhere."""


# ---------------------------------------------------------------------------------------------
# element tables (monomial representation of Lagrange bases, evaluated in the numba kernels)


def _exponents(cell: basix.CellType, degree: int) -> np.ndarray:
    tdim = len(basix.topology(cell)) - 1
    rng = [range(degree + 1)] * tdim
    if cell in _SIMPLICES:
        ex = [e for e in itertools.product(*rng) if sum(e) <= degree]
    else:
        ex = list(itertools.product(*rng))
    return np.array(ex, dtype=np.int64).reshape(len(ex), tdim)


def _monomials_np(E: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """m[p, k] = Π_d pts[p, d]^E[k, d] and dm[p, k, d] = ∂m_k/∂ξ_d."""
    pts = np.asarray(pts, dtype=np.float64)
    npts, tdim = pts.shape
    m = np.ones((npts, E.shape[0]))
    dm = np.ones((npts, E.shape[0], tdim))
    for k in range(E.shape[0]):
        for d in range(tdim):
            m[:, k] *= pts[:, d] ** E[k, d]
            for dd in range(tdim):
                if dd == d:
                    e = E[k, dd]
                    dm[:, k, d] *= e * pts[:, dd] ** max(e - 1, 0) if e > 0 else 0.0
                else:
                    dm[:, k, d] *= pts[:, dd] ** E[k, dd]
    return m, dm


def _tables(cell: basix.CellType, degree: int, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E, C) with ψ_j(ξ) = Σ_k C[j, k] m_k(ξ) for the Lagrange element with dof points `points`."""
    E = _exponents(cell, degree)
    vander, _ = _monomials_np(E, points)
    if vander.shape[0] != vander.shape[1]:
        raise ValueError(
            f"element of degree {degree} on {cell.name}: {vander.shape[0]} dofs for "
            f"{vander.shape[1]} monomials; only full P_k/Q_k Lagrange elements are supported"
        )
    C = np.ascontiguousarray(np.linalg.inv(vander).T)
    return E, C


@dataclass
class _SpaceTables:
    space: fem.FunctionSpace
    E: np.ndarray
    C: np.ndarray
    dofs: np.ndarray  # (n_owned_cells, n_dofs) int64
    bs: int


def _space_tables(V: fem.FunctionSpace, n_cells: int) -> _SpaceTables:
    if V.element.needs_dof_transformations:
        raise ValueError(
            f"function space {V.ufl_element()} needs dof transformations; "
            "supported: Lagrange/DG (scalar or blocked vector) spaces"
        )
    ufl_el = V.ufl_element()
    scalar = ufl_el.sub_elements[0] if ufl_el.block_size > 1 else ufl_el
    be = scalar.basix_element
    if be.family != basix.ElementFamily.P:
        raise ValueError(f"function space family {be.family.name}: only Lagrange/DG is supported")
    E, C = _tables(be.cell_type, be.degree, be.points)
    dofs = np.ascontiguousarray(V.dofmap.list[:n_cells], dtype=np.int64)
    return _SpaceTables(V, E, C, dofs, int(V.dofmap.bs))


class _MeshData:
    """Per-mesh arrays shared by the locator, the projector and the interpolator."""

    def __init__(self, mesh: Mesh):
        self.mesh = mesh
        self.comm = mesh.comm
        self.gdim = mesh.geometry.dim
        self.tdim = mesh.topology.dim
        if self.gdim != self.tdim:
            raise ValueError(
                f"mesh of topological dimension {self.tdim} in {self.gdim}-D space: "
                "only gdim == tdim (2 or 3) is supported"
            )
        if self.tdim not in (2, 3):
            raise ValueError(f"mesh dimension {self.tdim}: allowed 2 or 3")
        self.n_cells = mesh.topology.index_map(self.tdim).size_local
        cmap = mesh.geometry.cmaps[0]
        self.cell = mesh.basix_cell()
        self.simplex = self.cell in _SIMPLICES
        ge = basix.create_element(
            basix.ElementFamily.P, self.cell, cmap.degree, basix.LagrangeVariant(cmap.variant)
        )
        self.Eg, self.Cg = _tables(self.cell, cmap.degree, ge.points)
        self.affine = self.simplex and cmap.degree == 1
        self.maxit = 1 if self.affine else 30
        self.xi0 = np.full(self.tdim, 0.0 if self.simplex else 0.5)
        self.geom_x = np.ascontiguousarray(mesh.geometry.x[:, : self.gdim], dtype=np.float64)
        self.geom_dofs = np.ascontiguousarray(mesh.geometry.dofmaps[0][: self.n_cells], dtype=np.int64)
        nodes = self.geom_x[self.geom_dofs]  # (n_cells, n_nodes, gdim)
        self.node_centroid = nodes.mean(axis=1)
        self.key = np.ascontiguousarray(self.node_centroid @ _KEY_WEIGHTS[: self.gdim])
        self.box_lo = nodes.min(axis=1)
        self.box_hi = nodes.max(axis=1)
        # affine simplices: ξ = A⁻¹ (x − x_0) with A's columns x_{d+1} − x_0 (basix vertex order)
        if self.affine and self.n_cells:
            A = np.transpose(nodes[:, 1:, :] - nodes[:, :1, :], (0, 2, 1))  # (nc, gdim, tdim)
            self.Ainv = np.ascontiguousarray(np.linalg.inv(A))
            self.x0 = np.ascontiguousarray(nodes[:, 0, :])
        else:
            self.Ainv = np.zeros((0, self.tdim, self.gdim))
            self.x0 = np.zeros((0, self.gdim))


def _grid(lo: np.ndarray, hi: np.ndarray, h: np.ndarray | float, max_bins: int) -> tuple:
    """A uniform grid over the boxes [lo_c, hi_c] with bin sizes h (per axis): (origin, h, nb, bptr, bidx)."""
    gdim = lo.shape[1]
    if lo.shape[0] == 0:
        origin = np.zeros(gdim)
        nb = np.ones(gdim, dtype=np.int64)
        return origin, np.ones(gdim), nb, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64)
    glo = lo.min(axis=0)
    ghi = hi.max(axis=0)
    ext = np.maximum(ghi - glo, 1e-300)
    pad = 1e-9 * float(ext.max())
    origin = glo - pad
    h = np.maximum(np.broadcast_to(np.asarray(h, dtype=np.float64), (gdim,)).copy(), 1e-300)
    while True:
        nb = np.floor((ext + 2 * pad) / h).astype(np.int64) + 1
        if int(np.prod(nb)) <= max_bins:
            break
        h *= 1.25
    bptr, bidx = _k.build_box_grid(np.ascontiguousarray(lo), np.ascontiguousarray(hi), origin, h, nb)
    return origin, h, nb, bptr, bidx


def _block_rows(W: fem.FunctionSpace, V: fem.FunctionSpace) -> np.ndarray:
    """Rows such that a (n_dofs, bs) array of the blocked space W, taken at rows, is in V's order."""
    n = V.dofmap.index_map.size_local + V.dofmap.index_map.num_ghosts
    rows = np.full(n, -1, dtype=np.int64)
    rows[V.dofmap.list.reshape(-1)] = W.dofmap.list.reshape(-1)
    if np.any(rows < 0):
        raise RuntimeError("blocked and scalar dofmaps do not cover the same dofs")
    return rows


def _points(x: np.ndarray, gdim: int, name: str = "x") -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    allowed = (3,) if gdim == 3 else (2, 3)
    if x.ndim != 2 or x.shape[1] not in allowed:
        raise ValueError(f"{name} has shape {x.shape}: expected (n_particles, k) with k in {allowed}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} has {int(np.sum(~np.isfinite(x)))} non-finite entries")
    return np.ascontiguousarray(x[:, :gdim])


# ---------------------------------------------------------------------------------------------
# point location


class CellLocator:
    """Owned cell of each particle centre, cached between calls and searched only when it leaves.

    A particle keeps its cached cell while the cell contains it (reference coordinates inside to
    ``tol``); otherwise it is searched in a uniform background grid of the bounding boxes of this
    rank's owned cells. In parallel every rank searches every particle it does not hold, and one
    allreduce (MIN over a geometric cell key, done only on calls where some cache changed) makes
    exactly one rank the owner of each particle, the same cell on 1 or n ranks.

    Args:
        mesh: the dolfinx mesh (affine or Q1 cells, gdim == tdim).
        tol: inside tolerance in reference coordinates (dimensionless).
    """

    def __init__(self, mesh: Mesh, tol: float = 1e-10):
        if not (0.0 <= tol < 0.1):
            raise ValueError(f"tol = {tol}: allowed 0 <= tol < 0.1")
        self._m = md = mesh if isinstance(mesh, _MeshData) else _MeshData(mesh)
        self.tol = float(tol)
        # bins of the mean cell extent per axis (anisotropic cells, e.g. Δz = 10 Δx, get long bins)
        h = (md.box_hi - md.box_lo).mean(axis=0) if md.n_cells else 1.0
        self._grid = _grid(md.box_lo, md.box_hi, h, 4 * md.n_cells + 64)
        self.cells = np.full(0, -1, dtype=np.int64)
        self.xi = np.zeros((0, md.tdim))
        self.owned = np.zeros(0, dtype=bool)
        self.missing = np.zeros(0, dtype=np.int64)
        self.n_relocated = 0

    @property
    def mesh(self) -> Mesh:
        """The dolfinx mesh."""
        return self._m.mesh

    def update(self, x: np.ndarray) -> int:
        """Locate the particle centres x (n, gdim or 3) [m]; return how many changed owner cell.

        The count is over all ranks: particles whose owning cell (on whichever rank) differs from
        the previous call's, every particle on the first call or when n changes.

        After the call, ``cells[i]`` is the local owned cell holding particle i on this rank (−1 if
        none), ``xi[i]`` its reference coordinates, ``owned[i]`` whether this rank owns particle i,
        and ``missing`` the particles that no rank holds (outside the mesh).
        """
        md = self._m
        xp = _points(x, md.gdim)
        n = xp.shape[0]
        first = self.cells.shape[0] != n
        if first:
            self.cells = np.full(n, -1, dtype=np.int64)
            self.xi = np.zeros((n, md.tdim))
        prev = np.where(self.owned, self.cells, -1) if not first else np.full(n, -1, dtype=np.int64)
        origin, h, nb, bptr, bidx = self._grid
        changed = _k.locate(
            xp,
            self.cells,
            self.xi,
            md.geom_x,
            md.geom_dofs,
            md.Cg,
            md.Eg,
            md.simplex,
            md.xi0,
            md.maxit,
            self.tol,
            origin,
            h,
            nb,
            bptr,
            bidx,
            md.key,
            md.Ainv,
            md.x0,
        )
        n_changed = md.comm.allreduce(int(changed), op=MPI.SUM)
        if first or n_changed:
            claim = np.full(n, np.inf)
            found = self.cells >= 0
            claim[found] = md.key[self.cells[found]]
            gmin = claim.copy()
            if md.comm.size > 1:
                md.comm.Allreduce(MPI.IN_PLACE, gmin, op=MPI.MIN)
            self.owned = found & (claim == gmin)
            self.missing = np.flatnonzero(np.isinf(gmin))
            moved = int(np.count_nonzero(self.owned & (self.cells != prev)))
            self.n_relocated = md.comm.allreduce(moved, op=MPI.SUM)
        else:
            self.n_relocated = 0
        return self.n_relocated


# ---------------------------------------------------------------------------------------------
# mesh → particles


@dataclass
class ParticleValues:
    """Fluid fields at the particle centres (identical on every rank).

    Attributes:
        u: fluid velocity u(x_i), shape (n, gdim) [m/s], or None.
        grad_p: pressure gradient ∇p(x_i), shape (n, gdim) [Pa/m], or None.
        eps: fluid fraction ε(x_i), shape (n,) [-], or None.
        n_relocated: particles whose owning cell changed in this call (all ranks).
    """

    u: np.ndarray | None
    grad_p: np.ndarray | None
    eps: np.ndarray | None
    n_relocated: int


class ParticleInterpolator:
    """Evaluate finite-element fields at particle centres (mesh → particles).

    The basis functions are evaluated in numba from the reference coordinates kept by the
    `CellLocator` (scalar or vector Lagrange/DG elements on simplices, quadrilaterals, hexahedra).
    Each rank evaluates the particles it owns; one allreduce of all requested values gives every
    rank all of them.

    Args:
        mesh: the dolfinx mesh of the functions.
        locator: a `CellLocator` to share (e.g. with a `Projector` using the cell kernel); a new
            one if None.
    """

    def __init__(self, mesh: Mesh, locator: CellLocator | None = None):
        if locator is not None and locator.mesh is not mesh:
            raise ValueError("locator was built on a different mesh than `mesh`")
        self.locator = locator if locator is not None else CellLocator(mesh)
        self._m = self.locator._m
        self._tables: dict[int, _SpaceTables] = {}

    def _tab(self, f: fem.Function) -> _SpaceTables:
        V = f.function_space
        if V.mesh is not self._m.mesh:
            raise ValueError(f"function {f.name!r} lives on another mesh than the interpolator's")
        t = self._tables.get(id(V))
        if t is None or t.space is not V:
            t = _space_tables(V, self._m.n_cells)
            self._tables[id(V)] = t
        return t

    def interpolate(
        self,
        x: np.ndarray,
        functions: Sequence[fem.Function],
        gradients: Sequence[bool] | None = None,
        update_cells: bool = True,
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """Values (n, bs) and, where asked, gradients (n, bs, gdim) of `functions` at x [m].

        Args:
            x: particle centres (n, gdim or 3) [m].
            functions: dolfinx Functions on the interpolator's mesh.
            gradients: per function, whether its gradient is wanted (default: none).
            update_cells: locate x first (default); False reuses the cells and reference
                coordinates of the last call (x must then be the same positions).

        Raises:
            ValueError: a particle centre lies in no cell of the mesh.
        """
        md = self._m
        xp = _points(x, md.gdim)
        gradients = [False] * len(functions) if gradients is None else list(gradients)
        if len(gradients) != len(functions):
            raise ValueError(f"gradients has {len(gradients)} entries for {len(functions)} functions")
        tabs = [self._tab(f) for f in functions]
        loc = self.locator
        if update_cells or loc.cells.shape[0] != xp.shape[0]:
            loc.update(xp)
        if loc.missing.size:
            i = int(loc.missing[0])
            raise ValueError(
                f"{loc.missing.size} particle centre(s) outside the mesh, first: particle {i} at "
                f"x = {xp[i].tolist()}"
            )
        n = xp.shape[0]
        sizes = [t.bs * (1 + (md.gdim if g else 0)) for t, g in zip(tabs, gradients, strict=True)]
        buf = np.zeros((n, sum(sizes)))
        views = []
        col = 0
        for f, t, g, s in zip(functions, tabs, gradients, sizes, strict=True):
            f.x.scatter_forward()
            val = np.zeros((n, t.bs))
            grad = np.zeros((n, t.bs, md.gdim))
            _k.evaluate(
                loc.cells,
                loc.xi,
                loc.owned,
                t.E,
                t.C,
                t.dofs,
                t.bs,
                f.x.array,
                g,
                md.geom_x,
                md.geom_dofs,
                md.Cg,
                md.Eg,
                md.Ainv,
                val,
                grad,
            )
            buf[:, col : col + t.bs] = val
            if g:
                buf[:, col + t.bs : col + s] = grad.reshape(n, -1)
            views.append((col, t.bs, g))
            col += s
        if md.comm.size > 1:
            md.comm.Allreduce(MPI.IN_PLACE, buf, op=MPI.SUM)
        out = []
        for c0, bs, g in views:
            val = buf[:, c0 : c0 + bs].copy()
            grad = buf[:, c0 + bs : c0 + bs + bs * md.gdim].reshape(n, bs, md.gdim) if g else None
            out.append((val, grad))
        return out

    def evaluate(
        self,
        x: np.ndarray,
        u: fem.Function | None = None,
        p: fem.Function | None = None,
        eps: fem.Function | None = None,
    ) -> ParticleValues:
        """u(x_i), ∇p(x_i) and ε(x_i) at the particle centres x (n, gdim or 3) [m].

        Args:
            x: particle centres [m]; in the 2D spanwise-averaged mode the z column is ignored.
            u: fluid velocity (vector Lagrange, e.g. P2) or None.
            p: pressure (scalar Lagrange, e.g. P1) or None; its gradient is returned.
            eps: fluid fraction (scalar DG0/P1) or None.

        Returns:
            ParticleValues, identical on every rank.
        """
        fs, gs, names = [], [], []
        for name, f, g in (("u", u, False), ("p", p, True), ("eps", eps, False)):
            if f is not None:
                fs.append(f)
                gs.append(g)
                names.append(name)
        res = dict(zip(names, self.interpolate(x, fs, gs), strict=True)) if fs else {}
        if not fs:
            self.locator.update(_points(x, self._m.gdim))
        return ParticleValues(
            u=res["u"][0] if "u" in res else None,
            grad_p=res["p"][1][:, 0, :].copy() if "p" in res else None,
            eps=res["eps"][0][:, 0].copy() if "eps" in res else None,
            n_relocated=self.locator.n_relocated,
        )


# ---------------------------------------------------------------------------------------------
# particles → mesh


@dataclass
class ProjectionReport:
    """What a projection produced, identical on every rank.

    Attributes:
        n_particles: number of particles projected.
        volume_particles: Σ_i V_i (3D) or Σ_i V_i / L_z (2D spanwise-averaged) [m³ or m²].
        volume_projected: ∫ φ dx of the projected field [m³ or m²].
        phi_max: the threshold checked (None: not checked).
        phi_peak: the largest φ dof value on the mesh [-].
        phi_peak_location: coordinates of that dof (cell centroid for DG0, vertex for P1) [m].
        n_exceeding: number of φ dofs above phi_max (all ranks).
        exceeding_locations: coordinates of up to 20 of them, shape (k, gdim) [m].
        n_cell_fallback: Gaussian particles whose support held no quadrature point, projected with
            the cell kernel instead.
    """

    n_particles: int
    volume_particles: float
    volume_projected: float
    phi_max: float | None
    phi_peak: float
    phi_peak_location: np.ndarray
    n_exceeding: int
    exceeding_locations: np.ndarray
    n_cell_fallback: int = 0

    @property
    def relative_volume_error(self) -> float:
        """|∫φ dx − Σ V_i| / Σ V_i (0 for no particles)."""
        if self.volume_particles == 0.0:
            return abs(self.volume_projected)
        return abs(self.volume_projected - self.volume_particles) / self.volume_particles

    @property
    def exceeded(self) -> bool:
        """Whether φ > φ_max anywhere."""
        return self.n_exceeding > 0


@dataclass
class ProjectedFields:
    """Fields projected from the particles (dolfinx Functions, updated in place by each call).

    Attributes:
        phi: solid fraction φ = Σ_i V_i K_i [-].
        n: number density Σ_i K_i [1/m³].
        vp: volume-weighted particle velocity ⟨v⟩_p = Σ V_i v_i K_i / Σ V_i K_i [m/s] (0 where
            φ = 0), or None without velocities.
        beta: drag coefficient field B = Σ_i β_i K_i [kg/(m³ s)], or None without β_i.
        beta_v: drag momentum field B_v = Σ_i β_i v_i K_i [kg/(m² s²)], or None.
        report: a `ProjectionReport`.
    """

    phi: fem.Function
    n: fem.Function
    vp: fem.Function | None
    beta: fem.Function | None
    beta_v: fem.Function | None
    report: ProjectionReport = field(repr=False)


class Projector:
    """Project particle quantities onto the mesh (particles → mesh), conserving Σ_i V_i.

    Every per-particle quantity q_i is spread as Σ_i q_i K_i^h with a discrete kernel K_i^h whose
    integral is exactly one: for the Gaussian kernel the weights of particle i (kernel values at
    the cell quadrature points, summed over all ranks and periodic images by one allreduce) are
    divided by their total; for the cell kernel the particle goes to the cell holding its centre
    (DG0) or to that cell's vertices with its barycentric/Q1 weights (P1). The DG0 value is the
    cell integral divided by |c|; the P1 value is the vertex integral divided by the lumped mass
    m_v = ∫ψ_v dx, so that ∫φ_h dx = Σ_i V_i to round-off on both spaces, near walls too.

    Args:
        mesh: the fluid mesh (3D, or 2D in (x, y) for the spanwise-averaged mode).
        kernel: "gaussian" or "cell".
        width: Gaussian standard deviation σ [m], or one per mesh axis (an anisotropic kernel, e.g.
            σ_z ≈ Δz on a 3D mesh with Δz = 10 d); None: the mean particle diameter of the first
            `project` call, kept afterwards. Only for kernel="gaussian".
        cutoff: the Gaussian support radius in units of σ (default 3).
        truncation: "shifted" (default): K ∝ exp(−r²/2σ²) − exp(−cutoff²/2) for r < cutoff σ,
            continuous at the cut; "sharp": the plain Gaussian cut at cutoff σ.
        spanwise_depth: L_z [m] of the 2D spanwise-averaged mode (required for a 2D mesh, None for
            a 3D one): fields are per unit volume of the 3D slab, ∫φ dA = Σ V_i / L_z.
        space: "DG0" or "P1" (lumped) for the output Functions.
        phi_max: report (and warn) where φ > phi_max; None: no check.
        periodic_lengths: per mesh axis the period [m] (None: not periodic) for the periodic
            images of the Gaussian kernel; must equal the mesh extent along that axis.
        quadrature_degree: degree of the cell quadrature of the Gaussian weights (1–8).
        locator: a shared `CellLocator` (cell kernel and Gaussian fall-back); new if None.
        warn: emit a `PhiMaxWarning` (rank 0) when φ_max is exceeded.
        max_weight_entries: the Gaussian weights (one entry per particle and dof of its support,
            12 bytes each) are kept for the scatter and `kernel_average` up to this many entries per
            rank; beyond, they are recomputed in each sweep (same numbers, 2–4 times slower).
        reuse_tolerance: None (default): the Gaussian weights are recomputed at every `project`.
            A length δ [m] ≥ 0: a particle keeps the weights of its previous call while it stays within
            δ (per axis) of the position they were computed at; only the others are recomputed. Its
            kernel is then centred up to δ away from the particle; ∫φ dx = Σ V_i and the transpose
            identity of `kernel_average` stay exact. δ = 0 reuses only for particles that did not move.
        distributed: each rank gives `project` only its own grains of a distributed DEM, with their global
            ids; `kernel_average` then returns their rows (owned order). Gaussian kernel only.
    """

    def __init__(
        self,
        mesh: Mesh,
        kernel: str = "gaussian",
        width: float | None = None,
        cutoff: float = 3.0,
        truncation: str = "shifted",
        spanwise_depth: float | None = None,
        space: str = "DG0",
        phi_max: float | None = None,
        periodic_lengths: Sequence[float | None] | None = None,
        quadrature_degree: int = 2,
        locator: CellLocator | None = None,
        warn: bool = True,
        max_weight_entries: int = 25_000_000,
        reuse_tolerance: float | None = None,
        distributed: bool = False,
    ):
        gdim = mesh.geometry.dim
        if distributed and kernel != "gaussian":
            raise ValueError(f"kernel = {kernel!r} with distributed = True: allowed 'gaussian' only (the "
                             "cell kernel's locator needs every grain on every rank)")
        if kernel not in ("gaussian", "cell"):
            raise ValueError(f"kernel = {kernel!r}: allowed 'gaussian' or 'cell'")
        if space not in ("DG0", "P1"):
            raise ValueError(f"space = {space!r}: allowed 'DG0' or 'P1'")
        if truncation not in ("shifted", "sharp"):
            raise ValueError(f"truncation = {truncation!r}: allowed 'shifted' or 'sharp'")
        if width is not None:
            if kernel != "gaussian":
                raise ValueError(f"width = {width}: only the 'gaussian' kernel has a width")
            wa = np.atleast_1d(np.asarray(width, dtype=np.float64))
            if wa.ndim != 1 or wa.size not in (1, gdim) or not np.all(np.isfinite(wa) & (wa > 0)):
                raise ValueError(
                    f"width = {width}: allowed a finite value > 0 [m] or {gdim} of them (one per axis)"
                )
        if not (np.isfinite(cutoff) and 0.5 <= cutoff <= 10.0):
            raise ValueError(f"cutoff = {cutoff}: allowed 0.5 <= cutoff <= 10 (units of σ)")
        if gdim == 2:
            if spanwise_depth is None or not (np.isfinite(spanwise_depth) and spanwise_depth > 0):
                raise ValueError(
                    f"spanwise_depth = {spanwise_depth}: a 2D mesh needs the spanwise depth "
                    "L_z > 0 [m] of the 2D spanwise-averaged mode"
                )
        elif spanwise_depth is not None:
            raise ValueError(f"spanwise_depth = {spanwise_depth}: only for a 2D mesh (this one is {gdim}D)")
        if phi_max is not None and not (0.0 < phi_max <= 1.0):
            raise ValueError(f"phi_max = {phi_max}: allowed 0 < phi_max <= 1")
        if not (isinstance(quadrature_degree, int | np.integer) and 1 <= quadrature_degree <= 8):
            raise ValueError(f"quadrature_degree = {quadrature_degree}: allowed 1, …, 8")
        periodic = [None] * gdim if periodic_lengths is None else list(periodic_lengths)
        if len(periodic) != gdim:
            raise ValueError(f"periodic_lengths = {periodic_lengths}: needs one entry per mesh axis ({gdim})")
        for a, L in enumerate(periodic):
            if L is not None and not (np.isfinite(L) and L > 0):
                raise ValueError(f"periodic_lengths[{a}] = {L}: allowed None or a length > 0 [m]")
        if locator is not None and locator.mesh is not mesh:
            raise ValueError("locator was built on a different mesh than `mesh`")

        self.mesh = mesh
        self.kernel = kernel
        if width is None:
            self.width = None
        elif np.ndim(width) == 0 or np.size(width) == 1:
            self.width = float(np.ravel(width)[0])
        else:
            self.width = tuple(float(w) for w in width)
        self.cutoff = float(cutoff)
        self.truncation = truncation
        self.spanwise_depth = None if spanwise_depth is None else float(spanwise_depth)
        self.space = space
        self.phi_max = phi_max
        self.periodic_lengths = tuple(periodic)
        self.quadrature_degree = int(quadrature_degree)
        self.warn = warn
        if not (isinstance(max_weight_entries, int | np.integer) and max_weight_entries >= 0):
            raise ValueError(f"max_weight_entries = {max_weight_entries}: allowed an integer >= 0")
        self.max_weight_entries = int(max_weight_entries)
        if reuse_tolerance is not None and not (np.isfinite(reuse_tolerance) and reuse_tolerance >= 0):
            raise ValueError(f"reuse_tolerance = {reuse_tolerance}: allowed None or a length >= 0 [m]")
        self.reuse_tolerance = None if reuse_tolerance is None else float(reuse_tolerance)
        self._cache = None   # (xp at which each particle's weights were computed, ptr, tgt, w, Z_local)
        self._cache_ids = None   # distributed: the global ids of the cached rows (the visitors)
        self.distributed = bool(distributed)
        self.exchange = None     # the GrainExchange of the distributed mode, made at the first `project`
        self.n_recomputed = 0
        self.locator = locator if locator is not None else CellLocator(mesh)
        self._m = md = self.locator._m
        self._check_periods()

        family = ("DG", 0) if space == "DG0" else ("Lagrange", 1)
        self.V = fem.functionspace(mesh, family)
        self.Vv = fem.functionspace(mesh, (*family, (gdim,)))
        self._tab = _space_tables(self.V, md.n_cells)
        self._n_owned_dofs = self.V.dofmap.index_map.size_local
        self._dof_x = self.V.tabulate_dof_coordinates()[:, :gdim]
        w = ufl.TestFunction(self.V)
        mass = fem.assemble_vector(fem.form(w * ufl.dx))
        mass.scatter_reverse(la.InsertMode.add)
        mass.scatter_forward()
        self.mass = mass.array.copy()  # |c| (DG0) or m_v = ∫ψ_v dx (P1), local incl. ghosts
        # P1 on a periodic axis: a vertex on the upper face and its image on the lower face are one
        # dof of the periodic fluid space; their integrals and lumped masses are summed
        self._faces = self._periodic_faces() if space == "P1" else None
        if self._faces is not None:
            self.mass = self._combine(self.mass[:, None])[:, 0]
        self.phi = fem.Function(self.V, name="phi")
        self.n = fem.Function(self.V, name="n")
        self.vp = fem.Function(self.Vv, name="vp")
        self.beta = fem.Function(self.V, name="beta")
        self.beta_v = fem.Function(self.Vv, name="beta_v")
        # vector row of each scalar dof: Vv.x.array.reshape(-1, gdim)[rows[j]] is dof j's block
        self._vrows = _block_rows(self.Vv, self.V)
        self._vectors: dict[int, la.Vector] = {}
        self._avg_forms: dict[int, tuple] = {}
        self._gauss = None
        self._state = None

    # -- set-up -------------------------------------------------------------------------------

    def _check_periods(self) -> None:
        md = self._m
        if not any(L is not None for L in self.periodic_lengths):
            return
        x = md.geom_x
        for a, L in enumerate(self.periodic_lengths):
            if L is None:
                continue
            amin = md.comm.allreduce(float(x[:, a].min()) if x.size else np.inf, op=MPI.MIN)
            amax = md.comm.allreduce(float(x[:, a].max()) if x.size else -np.inf, op=MPI.MAX)
            if abs((amax - amin) - L) > 1e-9 * max(L, amax - amin):
                raise ValueError(
                    f"periodic_lengths[{a}] = {L}: the mesh extent along axis {a} is "
                    f"{amax - amin}; a periodic axis must span exactly one period"
                )

    def _periodic_faces(self) -> tuple | None:
        """Local P1 dofs on periodic faces, their class (one per periodic dof) and the class count."""
        md = self._m
        axes = [a for a, L in enumerate(self.periodic_lengths) if L is not None]
        if not axes:
            return None
        x = md.geom_x
        lo = np.array([md.comm.allreduce(float(x[:, a].min()), op=MPI.MIN) for a in range(md.gdim)])
        hi = np.array([md.comm.allreduce(float(x[:, a].max()), op=MPI.MAX) for a in range(md.gdim)])
        tol = 1e-8 * float((hi - lo).max())
        xd = self._dof_x
        canon = xd.copy()
        face = np.zeros(xd.shape[0], dtype=bool)
        for a in axes:
            up = np.abs(xd[:, a] - hi[a]) < tol
            face |= up | (np.abs(xd[:, a] - lo[a]) < tol)
            canon[up, a] = lo[a]
        idx = np.flatnonzero(face)
        q = np.rint((canon[idx] - lo) / tol).astype(np.int64)
        owned = idx < self._n_owned_dofs
        allq = np.concatenate(md.comm.allgather(q[owned]), axis=0).reshape(-1, md.gdim)
        classes = {tuple(row): k for k, row in enumerate(np.unique(allq, axis=0))}
        cls = np.array([classes[tuple(row)] for row in q], dtype=np.int64)
        return idx, cls, owned, len(classes)

    def _combine(self, F: np.ndarray) -> np.ndarray:
        """Sum the rows of F over each periodic dof class (all ranks) and give every row the sum."""
        idx, cls, owned, ncls = self._faces
        acc = np.zeros((ncls, F.shape[1]))
        np.add.at(acc, cls[owned], F[idx[owned]])
        if self._m.comm.size > 1:
            self._m.comm.Allreduce(MPI.IN_PLACE, acc, op=MPI.SUM)
        F[idx] = acc[cls]
        return F

    def _setup_gaussian(self, sigma: float | tuple) -> None:
        # Work in coordinates scaled by 1/σ per axis: the kernel is then exp(−|x̂|²/2) cut at
        # |x̂| = cutoff, whatever σ (isotropic or per axis); quadrature weights stay physical.
        md = self._m
        scale = 1.0 / np.broadcast_to(np.asarray(sigma, dtype=np.float64), (md.gdim,))
        R = self.cutoff
        pts, wts = basix.make_quadrature(md.cell, self.quadrature_degree)
        pts = np.asarray(pts, dtype=np.float64)
        mg, dmg = _monomials_np(md.Eg, pts)
        Nq = mg @ md.Cg.T  # (nq, n_nodes)
        dNq = np.einsum("qkd,jk->qjd", dmg, md.Cg)  # (nq, n_nodes, tdim)
        X = md.geom_x[md.geom_dofs]  # (nc, n_nodes, gdim)
        J = np.einsum("qjd,cja->cqad", dNq, X)
        xq = np.einsum("qj,cja->cqa", Nq, X) * scale
        wq = np.ascontiguousarray(np.abs(np.linalg.det(J)) * np.asarray(wts)[None, :])
        m, _ = _monomials_np(self._tab.E, pts)
        T = np.ascontiguousarray(m @ self._tab.C.T)  # (nq, n_dofs): ψ_j(ξ_q); DG0: ones
        if md.n_cells:
            xc = xq.mean(axis=1)
            qlo = xq.min(axis=1)
            qhi = xq.max(axis=1)
            ext = np.maximum(xc - qlo, qhi - xc).max(axis=0)  # (gdim,)
            vol = float(np.prod((md.box_hi.max(axis=0) - md.box_lo.min(axis=0)) * scale))
            hcell = (vol / md.n_cells) ** (1.0 / md.gdim)
        else:
            xc = qlo = qhi = np.zeros((0, md.gdim))
            ext = np.zeros(md.gdim)
            hcell = 1.0
        # cells binned by centroid; bins of about a quarter of the reach R + ext (not below a cell)
        origin, h, nb, bptr, bidx = _grid(xc, xc, np.maximum((R + ext) / 4.0, hcell), 8 * md.n_cells + 64)
        # store the cells bin by bin (each centroid is in one bin, so bidx is a permutation): the
        # sweeps then read memory in order
        perm = bidx
        grid = (origin, h, nb, bptr, np.arange(perm.shape[0], dtype=np.int64))
        shifts = [[0.0] for _ in range(md.gdim)]
        for a, L in enumerate(self.periodic_lengths):
            if L is not None:
                Ls = L * scale[a]
                M = int(math.ceil((R + ext[a]) / Ls))
                shifts[a] = [k * Ls for k in range(-M, M + 1)]
        shifts = np.ascontiguousarray(np.array(list(itertools.product(*shifts)), dtype=np.float64))
        shift_value = math.exp(-0.5 * self.cutoff**2) if self.truncation == "shifted" else 0.0
        self._gauss = dict(
            scale=scale,
            R=R,
            inv2s2=0.5,
            shift_value=shift_value,
            xq=np.ascontiguousarray(xq[perm]),
            wq=np.ascontiguousarray(wq[perm]),
            qlo=np.ascontiguousarray(qlo[perm]),
            qhi=np.ascontiguousarray(qhi[perm]),
            ext=np.ascontiguousarray(ext),
            T=T,
            dofs=np.ascontiguousarray(self._tab.dofs[perm]),
            grid=grid,
            shifts=shifts,
        )

    def _vector(self, ncol: int) -> la.Vector:
        v = self._vectors.get(ncol)
        if v is None:
            v = la.vector(self.V.dofmap.index_map, bs=ncol)
            self._vectors[ncol] = v
        return v

    # -- kernel sweeps ------------------------------------------------------------------------

    def _gauss_pass(self, mode, xp, active, Z, q, F, G):
        g = self._gauss
        origin, h, nb, bptr, bidx = g["grid"]
        _k.gaussian_pass(
            mode,
            xp,
            active,
            g["shifts"],
            g["R"],
            g["inv2s2"],
            g["shift_value"],
            Z,
            g["xq"],
            g["wq"],
            g["qlo"],
            g["qhi"],
            g["ext"],
            g["T"],
            g["dofs"],
            origin,
            h,
            nb,
            bptr,
            bidx,
            q,
            F,
            G,
        )

    def _gauss_weights(self, xp):
        """(ptr, tgt, w, Z_local) of the Gaussian weights, or None beyond max_weight_entries."""
        g = self._gauss
        origin, h, nb, bptr, bidx = g["grid"]
        ok, ptr, tgt, w, Z = _k.gaussian_weights(
            xp,
            g["shifts"],
            g["R"],
            g["inv2s2"],
            g["shift_value"],
            g["xq"],
            g["wq"],
            g["qlo"],
            g["qhi"],
            g["ext"],
            g["T"],
            g["dofs"],
            self.mass.shape[0],
            origin,
            h,
            nb,
            bptr,
            bidx,
            int(self.max_weight_entries),
        )
        return (ptr, tgt, w, Z) if ok else None

    def _remap_cache(self, ids: np.ndarray) -> None:
        """Distributed mode: the cached weights re-indexed to this call's visitors (by global id).

        A visitor that was not cached gets an infinitely far reference position, so it is recomputed.
        """
        old = self._cache_ids
        if self._cache is None or old is None or np.array_equal(old, ids):
            return
        x0, ptr, tgt, w, z = self._cache
        n = ids.size
        pos = np.minimum(np.searchsorted(old, ids), max(old.size - 1, 0))
        found = (old[pos] == ids) if old.size else np.zeros(n, dtype=bool)
        o = np.where(found, pos, 0)
        lens = np.where(found, ptr[o + 1] - ptr[o], 0) if old.size else np.zeros(n, dtype=np.int64)
        new_ptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(lens, out=new_ptr[1:])
        src = np.repeat(ptr[o] - new_ptr[:-1], lens) + np.arange(new_ptr[-1]) if n else np.zeros(0, np.int64)
        x0n = np.where(found[:, None], x0[o] if old.size else 0.0, np.inf)
        zn = np.where(found, z[o] if old.size else 0.0, 0.0)
        self._cache = (x0n, new_ptr, np.ascontiguousarray(tgt[src]), np.ascontiguousarray(w[src]), zn)
        self._cache_ids = ids.copy()

    def _weights(self, xp: np.ndarray, xs: np.ndarray, ids: np.ndarray | None = None):
        """Gaussian weights of every particle, reusing those of particles within reuse_tolerance."""
        if ids is not None and self.reuse_tolerance is not None:
            self._remap_cache(ids)
        c = self._cache
        n = xp.shape[0]
        if self.reuse_tolerance is None or c is None or c[0].shape != xp.shape:
            csr = self._gauss_weights(xs)
            self.n_recomputed = n
            self._cache = None if csr is None else (xp.copy(), *csr)
            self._cache_ids = None if ids is None else ids.copy()
            return None if csr is None else (csr[0], csr[1], csr[2], csr[3].copy())
        x0, ptr, tgt, w, z = c
        moved = np.flatnonzero(np.any(np.abs(xp - x0) > self.reuse_tolerance, axis=1))
        self.n_recomputed = int(moved.size)
        if moved.size:
            sub = self._gauss_weights(np.ascontiguousarray(xs[moved]))
            if sub is None:
                self._cache = None
                return self._weights(xp, xs, ids)
            index = np.full(n, -1, dtype=np.int64)
            index[moved] = np.arange(moved.size)
            ptr, tgt, w = _k.csr_merge(ptr, tgt, w, index, sub[0], sub[1], sub[2])
            z = z.copy()
            z[moved] = sub[3]
            x0 = x0.copy()
            x0[moved] = xp[moved]
            self._cache = (x0, ptr, tgt, w, z)
        return ptr, tgt, w, z.copy()

    def _scatter(self, q: np.ndarray) -> np.ndarray:
        """Σ_i q_i K_i^h integrated against each basis function: (n_local_dofs, ncol), global."""
        st = self._state
        ncol = q.shape[1]
        vec = self._vector(ncol)
        F = vec.array.reshape(-1, ncol)
        F[:] = 0.0
        empty = np.zeros((0, ncol))
        if st["csr"] is not None:
            ptr, tgt, w = st["csr"]
            _k.csr_scatter(ptr, tgt, w, st["Z"], st["gauss_active"], q, F)
        elif st["gauss_active"] is not None:
            self._gauss_pass(1, st["xs"], st["gauss_active"], st["Z"], q, F, empty)
        if st["cell_mask"] is not None:
            t = self._tab
            _k.cell_scatter(st["cells"], st["xi"], st["cell_mask"], t.E, t.C, t.dofs, q, F)
        vec.scatter_reverse(la.InsertMode.add)
        vec.scatter_forward()
        F = F.copy()
        return F if self._faces is None else self._combine(F)

    # -- public API ---------------------------------------------------------------------------

    def project(
        self,
        x: np.ndarray,
        radius: float | np.ndarray,
        v: np.ndarray | None = None,
        drag_coefficient: np.ndarray | None = None,
        ids: np.ndarray | None = None,
    ) -> ProjectedFields:
        """Project the particles (centres x, radii, velocities v, drag coefficients β_i).

        Args:
            x: centres, shape (n, 3) (or (n, 2) on a 2D mesh) [m].
            radius: radius per particle, scalar or shape (n,) [m]; V_i = 4/3 π r_i³.
            v: velocities, shape (n, 3) or (n, gdim) [m/s]; None: no ⟨v⟩_p, no B_v.
            drag_coefficient: β_i ≥ 0 with F_i = β_i (u − v_i), shape (n,) [kg/s]; None: no B.
            ids: the grains' global ids (n,), with ``distributed=True`` only (this rank's own grains).

        Returns:
            ProjectedFields (the projector's own Functions, updated in place) with a report.
        """
        md = self._m
        gdim = md.gdim
        xp = _points(x, gdim)
        n = xp.shape[0]
        r = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
        if not (np.all(np.isfinite(r)) and np.all(r > 0)):
            raise ValueError(f"radius: all entries must be finite and > 0 (min {r.min(initial=0)})")
        if v is not None:
            v = np.asarray(v, dtype=np.float64)
            if v.ndim != 2 or v.shape[0] != n or v.shape[1] not in (gdim, 3):
                raise ValueError(f"v has shape {v.shape}: expected ({n}, 3) or ({n}, {gdim})")
            if not np.all(np.isfinite(v)):
                raise ValueError("v has non-finite entries")
            v = v[:, :gdim]
        if drag_coefficient is not None:
            beta = np.asarray(drag_coefficient, dtype=np.float64)
            if beta.shape != (n,) or not np.all(np.isfinite(beta)) or np.any(beta < 0):
                raise ValueError(
                    f"drag_coefficient: expected shape ({n},) of finite values >= 0 [kg/s], got "
                    f"shape {beta.shape}"
                )
        else:
            beta = None
        n_global, vol_owned = n, None
        if self.distributed:
            xp, r, v, beta, n_global, vol_owned = self._route(xp, r, v, beta, ids)
            n = xp.shape[0]
        elif ids is not None:
            raise ValueError("ids are for distributed = True only")

        vol = (4.0 / 3.0) * np.pi * r**3
        depth = 1.0 if self.spanwise_depth is None else self.spanwise_depth
        cols = [vol / depth, np.full(n, 1.0 / depth)]
        if v is not None:
            cols += [vol * v[:, a] / depth for a in range(gdim)]
        if beta is not None:
            cols.append(beta / depth)
            if v is not None:
                cols += [beta * v[:, a] / depth for a in range(gdim)]
        q = np.ascontiguousarray(np.stack(cols, axis=1))

        state = dict(xp=xp, xs=None, gauss_active=None, Z=None, csr=None, cell_mask=None, cells=None, xi=None)
        n_fallback = 0
        if self.kernel == "gaussian":
            if self.width is None:
                if n == 0:
                    raise ValueError("width = None needs particles to take the mean diameter")
                self.width = float(2.0 * r.mean())
            if self._gauss is None:
                self._setup_gaussian(self.width)
            active = np.ones(n, dtype=bool)
            xs = np.ascontiguousarray(xp * self._gauss["scale"])
            state["xs"] = xs
            csr = self._weights(xp, xs, self.exchange.visitor_ids if self.distributed else None)
            if csr is not None:
                Z = csr[3]
                state["csr"] = csr[:3]
            else:
                Z = np.zeros(n)
                empty = np.zeros((0, 1))
                self._gauss_pass(0, xs, active, Z, empty, empty, empty)
            if self.distributed:
                Z = np.ascontiguousarray(self.exchange.sum_over_ranks(Z)[:, 0])
            elif md.comm.size > 1:
                md.comm.Allreduce(MPI.IN_PLACE, Z, op=MPI.SUM)
            state.update(gauss_active=active, Z=Z)
            fallback = Z <= 0.0
            n_fallback = int(fallback.sum())
            if self.distributed and md.comm.allreduce(n_fallback, op=MPI.SUM):
                bad = [int(i) for i in self.exchange.visitor_ids[fallback][:1]]
                bad = [b for part in md.comm.allgather(bad) for b in part]
                raise ValueError(f"grain {bad[0] if bad else '?'}: its Gaussian kernel puts no weight on "
                                 "the mesh (centre outside it?); the distributed projection has no cell "
                                 "fall-back")
            if n_fallback:
                active &= ~fallback
                self.locator.update(xp)
                self._require_located(xp, np.flatnonzero(fallback))
                state.update(
                    cell_mask=self.locator.owned & fallback,
                    cells=self.locator.cells.copy(),
                    xi=self.locator.xi.copy(),
                )
        else:
            self.locator.update(xp)
            self._require_located(xp, np.arange(n))
            state.update(
                cell_mask=self.locator.owned.copy(),
                cells=self.locator.cells.copy(),
                xi=self.locator.xi.copy(),
            )
        self._state = state

        F = self._scatter(q)
        m = self.mass
        self.phi.x.array[:] = F[:, 0] / m
        self.n.x.array[:] = F[:, 1] / m
        col = 2
        vp = beta_f = beta_v = None
        if v is not None:
            safe = np.where(F[:, 0] > 0.0, F[:, 0], 1.0)
            vals = np.where(F[:, :1] > 0.0, F[:, col : col + gdim] / safe[:, None], 0.0)
            self.vp.x.array.reshape(-1, gdim)[self._vrows] = vals
            vp = self.vp
            col += gdim
        if beta is not None:
            self.beta.x.array[:] = F[:, col] / m
            beta_f = self.beta
            col += 1
            if v is not None:
                self.beta_v.x.array.reshape(-1, gdim)[self._vrows] = F[:, col : col + gdim] / m[:, None]
                beta_v = self.beta_v
        vol_particles = float(q[:, 0].sum()) if vol_owned is None else vol_owned
        report = self._report(F[:, 0], vol_particles, n_global, n_fallback)
        return ProjectedFields(self.phi, self.n, vp, beta_f, beta_v, report)

    def _make_exchange(self) -> None:
        """Distributed mode: the GrainExchange of this mesh partition and kernel (collective)."""
        from vansfem.coupling.exchange import GrainExchange

        md, g = self._m, self._gauss
        # a grain farther than cutoff·σ (per axis) from every quadrature point of the cells puts no
        # weight on them; the quadrature points lie in the cells' node boxes (plus a round-off pad)
        reach = g["R"] / g["scale"] * (1.0 + 1e-9)
        lo = md.box_lo.min(axis=0) if md.n_cells else np.full(md.gdim, np.inf)
        hi = md.box_hi.max(axis=0) if md.n_cells else np.full(md.gdim, -np.inf)
        periodic = tuple(L is not None for L in self.periodic_lengths)
        self.exchange = GrainExchange(md.comm, lo, hi, reach, periodic)

    def _route(self, xp, r, v, beta, ids):
        """Distributed mode: this rank's grains → the visitors of its cells (GrainExchange)."""
        md = self._m
        n = xp.shape[0]
        ids = np.asarray(ids).reshape(-1) if ids is not None else None
        ok = ids is not None and ids.shape == (n,)
        # refused on every rank if on one (no rank is left waiting in the exchange)
        if not md.comm.allreduce(ok, op=MPI.LAND):
            raise ValueError(f"ids: distributed = True needs the global ids of the {n} grains given (on "
                             f"every rank), got {None if ids is None else ids.shape}")
        n_global = int(md.comm.allreduce(n, op=MPI.SUM))
        depth = 1.0 if self.spanwise_depth is None else self.spanwise_depth
        vol_owned = md.comm.allreduce(float(np.sum((4.0 / 3.0) * np.pi * r**3 / depth)), op=MPI.SUM)
        if self.width is None:
            tot = md.comm.allreduce(float(np.sum(2.0 * r)), op=MPI.SUM)
            if n_global == 0:
                raise ValueError("width = None needs particles to take the mean diameter")
            self.width = tot / n_global
        if self._gauss is None:
            self._setup_gaussian(self.width)
        if self.exchange is None:
            self._make_exchange()
        cols = [r[:, None]]
        if v is not None:
            cols.append(v)
        if beta is not None:
            cols.append(beta[:, None])
        xv, cv = self.exchange.route(xp, ids, np.column_stack(cols) if n else np.zeros((0, sum(
            c.shape[1] for c in cols))))
        k = 1
        rv = cv[:, 0]
        vv = bv = None
        if v is not None:
            vv = cv[:, k: k + v.shape[1]]
            k += v.shape[1]
        if beta is not None:
            bv = cv[:, k]
        return xv, rv, vv, bv, n_global, vol_owned

    def _require_located(self, xp: np.ndarray, which: np.ndarray) -> None:
        bad = np.intersect1d(self.locator.missing, which)
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"{bad.size} particle centre(s) outside the mesh cannot be projected with the "
                f"cell kernel, first: particle {i} at x = {xp[i].tolist()}"
            )

    def _report(self, F0: np.ndarray, vol_particles: float, n: int, n_fb: int) -> ProjectionReport:
        md = self._m
        no = self._n_owned_dofs
        phi = self.phi.x.array[:no]
        vol_proj = float(F0[:no].sum())
        imax = int(np.argmax(phi)) if no else -1
        peak = float(phi[imax]) if no else -np.inf
        loc = self._dof_x[imax] if no else np.zeros(md.gdim)
        if self.phi_max is not None:
            ex = np.flatnonzero(phi > self.phi_max)
            n_ex = int(ex.size)
            ex_loc = self._dof_x[ex[:20]]
        else:
            n_ex, ex_loc = 0, np.zeros((0, md.gdim))
        parts = md.comm.allgather((vol_proj, peak, loc, n_ex, ex_loc))
        vol_proj = math.fsum(p[0] for p in parts)
        best = max(range(len(parts)), key=lambda k: parts[k][1])
        n_ex = sum(p[3] for p in parts)
        ex_loc = np.concatenate([p[4] for p in parts], axis=0)[:20]
        rep = ProjectionReport(
            n_particles=n,
            volume_particles=vol_particles,
            volume_projected=vol_proj,
            phi_max=self.phi_max,
            phi_peak=parts[best][1],
            phi_peak_location=np.asarray(parts[best][2]),
            n_exceeding=n_ex,
            exceeding_locations=ex_loc,
            n_cell_fallback=n_fb,
        )
        if rep.exceeded and self.warn and md.comm.rank == 0:
            warnings.warn(
                f"projected solid fraction exceeds phi_max = {self.phi_max} at {n_ex} "
                f"{self.space} dof(s); peak {rep.phi_peak:.4g} at {rep.phi_peak_location.tolist()}",
                PhiMaxWarning,
                stacklevel=3,
            )
        return rep

    def rows(self, f: fem.Function) -> np.ndarray:
        """Dof values of a projector-space Function (phi, vp, …) as (n_local_dofs, bs) rows.

        Row j belongs to dof j of the scalar space ``V`` (coordinates
        ``V.tabulate_dof_coordinates()[j]``), also for the vector fields.
        """
        bs = f.function_space.dofmap.bs
        if f.function_space.mesh is not self.mesh or f.function_space.element.signature not in (
            self.V.element.signature,
            self.Vv.element.signature,
        ):
            raise ValueError(f"function {f.name!r} is not in the projector's {self.space} spaces")
        a = f.x.array.reshape(-1, bs)
        return a if bs == 1 else a[self._vrows]

    def lumped_projection(self, f: fem.Function) -> np.ndarray:
        """(∫ f ψ_j dx) / m_j for every local dof j of the projector's space: shape (n_dofs, bs).

        For DG0 this is the exact cell average of f; for P1 its lumped L2 projection.
        """
        V = f.function_space
        if V.mesh is not self.mesh:
            raise ValueError(f"function {f.name!r} lives on another mesh than the projector's")
        bs = int(np.prod(V.value_shape)) if len(V.value_shape) else 1
        entry = self._avg_forms.get(id(f))
        if entry is None or entry[0] is not f:
            if bs == 1:
                W = self.V
                rows = np.arange(self.mass.shape[0])
            else:
                family = ("DG", 0) if self.space == "DG0" else ("Lagrange", 1)
                W = fem.functionspace(self.mesh, (*family, V.value_shape))
                rows = _block_rows(W, self.V)
            w = ufl.TestFunction(W)
            form = fem.form(ufl.inner(f, w) * ufl.dx)
            entry = (f, form, bs, rows)
            self._avg_forms[id(f)] = entry
        f.x.scatter_forward()
        b = fem.assemble_vector(entry[1])
        b.scatter_reverse(la.InsertMode.add)
        b.scatter_forward()
        g = b.array.reshape(-1, bs)[entry[3]]
        if self._faces is not None:
            g = self._combine(g)
        return g / self.mass[:, None]

    def kernel_average(self, f: fem.Function | np.ndarray) -> np.ndarray:
        """ũ_i = ∫ K_i^h f dx at the particles of the last `project` call: shape (n, bs).

        This is the transpose of the projection: for any f, Σ_i q_i ũ_i = ∫ (Σ_i q_i K_i^h) f dx,
        so the drag Σ_i β_i (ũ_i − v_i) given to the particles equals ∫ (B u − B_v) dx (times L_z in
        the 2D mode) taken from the fluid, to round-off.

        Args:
            f: a Function on the mesh (any Lagrange space; vector or scalar), or an array of the
                projector-space dof values (n_local_dofs, bs) such as `lumped_projection` returns.
        """
        if self._state is None:
            raise ValueError("kernel_average needs a previous project() call")
        st = self._state
        g = self.lumped_projection(f) if isinstance(f, fem.Function) else np.asarray(f, float)
        g = np.ascontiguousarray(g.reshape(g.shape[0], -1))
        n = st["xp"].shape[0]
        G = np.zeros((n, g.shape[1]))
        empty = np.zeros((0, g.shape[1]))
        if st["csr"] is not None:
            ptr, tgt, w = st["csr"]
            _k.csr_gather(ptr, tgt, w, st["Z"], st["gauss_active"], g, G)
        elif st["gauss_active"] is not None:
            self._gauss_pass(2, st["xs"], st["gauss_active"], st["Z"], empty, g, G)
        if st["cell_mask"] is not None:
            t = self._tab
            _k.cell_gather(st["cells"], st["xi"], st["cell_mask"], t.E, t.C, t.dofs, g, G)
        if self.distributed:
            return self.exchange.to_owners(G)
        if self._m.comm.size > 1:
            self._m.comm.Allreduce(MPI.IN_PLACE, G, op=MPI.SUM)
        return G

    # -- checkpoint and restart (vansfem.runs.checkpoint) --------------------------------------

    _STATE_FIELDS = ("phi", "n", "vp", "beta", "beta_v")
    _STATE_ARRAYS = ("xp", "xs", "gauss_active", "Z", "cell_mask", "cells", "xi")

    def state_dict(self) -> dict[str, object]:
        """What the next `project` and `kernel_average` read, as this rank's arrays (npz-storable).

        The projected fields (φ, n, ⟨v⟩_p, B, B_v), the particles of the last `project` call with their
        weights (what `kernel_average` sums over), the weight-reuse cache (each particle's reference
        position x⁰_i and its weights, so that the reuse decisions |x_i − x⁰_i| > δ after a restore are
        those of the uninterrupted run), the kernel width and the cell locator's last cells (its
        starting guesses). Restored by :meth:`load_state_dict` on the same mesh and partition, the next
        projections are bit-identical. Distributed mode: the particles are this rank's visitors; their
        global ids (``cache_ids``, the key of the weight reuse) and the routing of the last projection
        (``exchange.*``, `GrainExchange.state_dict`) are saved too; :meth:`restore_routing` takes the
        owners' order after the restore.
        """
        out: dict[str, object] = {f"field.{k}": getattr(self, k).x.array.copy() for k in self._STATE_FIELDS}
        w = self.width
        out["width"] = np.array([np.nan] if w is None else np.atleast_1d(np.asarray(w, dtype=float)))
        out["n_recomputed"] = int(self.n_recomputed)
        st = self._state
        out["has_state"] = int(st is not None)
        if st is not None:
            for k in self._STATE_ARRAYS:
                if st[k] is not None:
                    out[f"state.{k}"] = np.asarray(st[k]).copy()
            if st["csr"] is not None:
                for name, a in zip(("ptr", "tgt", "w"), st["csr"], strict=True):
                    out[f"state.csr.{name}"] = np.asarray(a).copy()
        out["has_cache"] = int(self._cache is not None)
        if self._cache is not None:
            for name, a in zip(("x0", "ptr", "tgt", "w", "z"), self._cache, strict=True):
                out[f"cache.{name}"] = np.asarray(a).copy()
        if self.distributed:
            out["has_cache_ids"] = int(self._cache_ids is not None)
            if self._cache_ids is not None:
                out["cache_ids"] = np.asarray(self._cache_ids).copy()
            out["has_exchange"] = int(self.exchange is not None)
            if self.exchange is not None:
                out.update({f"exchange.{k}": v for k, v in self.exchange.state_dict().items()})
        loc = self.locator
        out.update({"locator.cells": loc.cells.copy(), "locator.xi": loc.xi.copy(),
                    "locator.owned": loc.owned.copy(), "locator.missing": loc.missing.copy(),
                    "locator.n_relocated": int(loc.n_relocated)})
        return out

    def load_state_dict(self, d: dict[str, object]) -> None:
        """Restore a :meth:`state_dict` of this rank (same mesh, partition, kernel and space).

        Raises:
            ValueError: a field whose local size differs (another mesh or partition), named.
        """
        from vansfem.vans.io import restore_local_values

        for k in self._STATE_FIELDS:
            restore_local_values(getattr(self, k).x.array, d[f"field.{k}"], "projector", "projector", k)
        w = np.asarray(d["width"], dtype=float).reshape(-1)
        self.width = None if np.isnan(w[0]) else (float(w[0]) if w.size == 1 else tuple(float(x) for x in w))
        if self.kernel == "gaussian" and self.width is not None and self._gauss is None:
            self._setup_gaussian(self.width)
        self.n_recomputed = int(d["n_recomputed"])
        self._state = None
        if int(d["has_state"]):
            st: dict = {k: (np.ascontiguousarray(d[f"state.{k}"]) if f"state.{k}" in d else None)
                                  for k in self._STATE_ARRAYS}
            st["csr"] = (tuple(np.ascontiguousarray(d[f"state.csr.{name}"]) for name in ("ptr", "tgt", "w"))
                         if "state.csr.ptr" in d else None)
            self._state = st
        names = ("x0", "ptr", "tgt", "w", "z")
        self._cache = (tuple(np.ascontiguousarray(d[f"cache.{name}"]) for name in names)
                       if int(d["has_cache"]) else None)
        if self.distributed:
            self._cache_ids = (np.asarray(d["cache_ids"], dtype=np.int64)
                               if int(d.get("has_cache_ids", 0)) else None)
            self._routing = None
            if int(d.get("has_exchange", 0)):
                if self.exchange is None:
                    # collective: every rank of the run made one at its first project
                    self._make_exchange()
                self._routing = {k[len("exchange."):]: v for k, v in d.items() if k.startswith("exchange.")}
        loc = self.locator
        loc.cells = np.ascontiguousarray(d["locator.cells"], dtype=np.int64)
        loc.xi = np.ascontiguousarray(d["locator.xi"], dtype=float)
        loc.owned = np.asarray(d["locator.owned"], dtype=bool)
        loc.missing = np.asarray(d["locator.missing"], dtype=np.int64)
        loc.n_relocated = int(d["locator.n_relocated"])

    def restore_routing(self, owned_ids: np.ndarray) -> None:
        """Distributed mode, after :meth:`load_state_dict`: the saved routing for the owners' grains now.

        Args:
            owned_ids: this rank's owned grains' global ids, in the order the next `kernel_average`
                returns them (the DEM's owned order after its restore).
        """
        routing = getattr(self, "_routing", None)
        if routing is not None:
            self.exchange.load_state_dict(routing, owned_ids)
            self._routing = None
