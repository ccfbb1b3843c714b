"""The distributed DEM: a slab decomposition along x on MPI ranks, the serial kernels on owned + ghost grains.

Each rank owns the grains whose centres lie in its slab [b_p, b_{p+1}) (dem/decomposition.py) and holds, as
ghosts, copies of the grains of its two neighbour slabs that lie within one halo width h = 2 r_max + skin of
its slab (or a wider support given by the coupling). Its local arrays hold the owned grains first, sorted by
cell, then the ghosts, sorted by cell; the half neighbour list keeps the rows of the owned grains only
(dem/halo.py), so a pair of an owned grain and a ghost is computed on both ranks from the same data and each
rank keeps the force on its own grain (no reverse communication).

One step is the serial one (dem/integrate.py) cut where data must cross ranks:

1. kick–drift of the owned grains (``_kick_drift``);
2. the largest displacement since the last rebuild, reduced over the ranks (one ``allreduce``): above half
   the skin, a *rebuild*: periodic wrap, migration of the grains that left their slab to the neighbour (with
   every per-grain array, the wall springs, and the tangential springs of their pairs keyed by global ids),
   a new ghost set, cell sort and neighbour list, springs carried over by global-id key; otherwise a *ghost
   update*: the owners send x, v* and ω* (the predicted velocities the dashpots see) of the ghosts, 9
   doubles each, to the two neighbours (posted with the reduction, non-blocking, and dropped when the
   reduction asks for a rebuild: one wait per step instead of three);
3. the contact forces of the owned rows (``compute_forces``);
4. every 64 steps and at the last one, the run-away check and the energy guard on global sums (one
   ``allreduce`` of 4 numbers).

Grains keep their global id forever (the caller's index in the initial state), so outputs, diagnostics
(energies and wall forces are reduced over the ranks) and the gathered state do not depend on the rank count.
On periodic x the ghosts across the period are shifted by ±L_x, so that each rank's local problem is
non-periodic along x; one rank on a periodic x is its own left and right neighbour. The same code runs on one
rank (``comm=MPI.COMM_SELF``) and agrees with :class:`~dem.simulation.Simulation` to round-off (the sums of
the forces on a grain are taken in another order; docs/dem.md "Distributed DEM").

Collective calls: the constructor, :meth:`step`, :meth:`set_wall_active` (on every rank, before the
next step), :meth:`rebalance`, :meth:`state_dict`, :meth:`from_state_dict`, every reduction (energies,
``contacts``, ``wall_forces``, ``front_position``) and :meth:`gather` must be called on every rank of the
communicator. An input error found on one rank is raised on every rank.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from mpi4py import MPI

from .binning import bin_points
from .contact import ContactModel
from .decomposition import balanced_bounds, check_bounds, halo_width, owner_of
from .halo import fill_history, history_records, pack_ghosts, pair_sums, unpack_ghosts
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
    _check_velocities,
    _final_kick,
    _kick_drift,
    compute_forces,
    kinetic_energies,
)
from .neighbours import grid_for, rebuild
from .restart import _contact_json
from .simulation import Simulation, SimulationUnstable, _as_vec3
from .state import ParticleState
from .validation import (
    MAX_INITIAL_OVERLAP,
    check_in_domain,
    check_state_arrays,
    check_wall_overlaps,
    max_pair_overlap,
    real_number,
    step_count,
)
from .walls import AXIS_NAMES, Domain, PlaneWall

__all__ = ["DistributedSimulation", "DIST_FORMAT"]

DIST_FORMAT = "vansfem.dem.DistributedSimulation/1"

# per-grain arrays of the local set, (n, 3) and (n,): all of them migrate with an owned grain
VEC_FIELDS = ("x", "v", "w", "vpr", "wpr", "f", "t", "xref", "fext", "text", "udrag", "jdrag")
SCALAR_FIELDS = ("rad", "mass", "inv_m", "inv_i", "beta", "density")
# what a ghost carries at a rebuild; at a ghost update only x, vpr, wpr (GHOST_STRIDE doubles)
GHOST_VEC = ("x", "vpr", "wpr")
GHOST_SCALAR = ("rad", "mass", "density")
GHOST_STRIDE = 9

# the keys of the caller's per-grain arrays (`carry`) among the migrating arrays
CARRIED_PREFIX = "carried."

_NO_MASK = np.zeros(0, dtype=np.bool_)
_EMPTY_START = np.zeros(1, dtype=np.int64)
_EMPTY_NBR = np.zeros(0, dtype=np.int32)
_EMPTY_HIST = np.zeros((0, 3))


class DistributedSimulation:
    """Soft-sphere DEM of grains distributed over the ranks of an MPI communicator (slabs along x).

    Args:
        state: the grains. With ``global_ids`` None: every grain, the same on every rank (global ids
            0 … N − 1); each rank keeps the grains of its slab. With ``global_ids``: this rank's part (any
            grains, sent to their owners at construction).
        contact: the contact law.
        domain: box, periodic axes, walls and gate (the same on every rank; toggle a wall on every rank).
        comm: the communicator (default MPI.COMM_WORLD).
        global_ids: (n,) int64 ids of the grains of ``state`` when each rank gives its own part.
        gravity: gravitational acceleration g (3,) [m/s²].
        dt: time step Δt [s]; default t_c / dt_safety (the rules of :class:`~dem.simulation.Simulation`).
        dt_safety: t_c / Δt when dt is None (≥ 5).
        skin: Verlet skin [m]; default 0.2 r_max, as the serial Simulation.
        bounds: slab bounds (P + 1,) [m] along x; default balanced on the grain count.
        support: a reach the ghosts must cover beyond the contact cut-off [m] (e.g. a projection kernel's
            support); the halo is max(2 r_max + skin, support).
        energy_guard: the energy guard of dem/integrate.py on global sums (default True).

    Attributes:
        time: simulated time t [s].
        n_steps: steps done.
        n_rebuilds: rebuilds (with migration) so far.
        bounds: the slab bounds (P + 1,) [m].
        halo: the halo width h [m].
        n_migrated: grains this rank sent to a neighbour so far.
        n_springs_migrated: tangential springs that arrived with migrants on this rank so far.
        restored_exactly: after :meth:`from_state_dict` or :meth:`load_state_dict`: whether the layout of
            the saved run (slabs, owned orders) was restored, so that the run continues bit for bit; None
            for a run that was not restored.
    """

    # False only in the tests' control: the migrants arrive without their tangential springs
    _carry_springs = True

    # the time-step rules of the serial Simulation, shared (they read contact, _n_walls, _dt_user, dt_safety)
    _checked_time_step = Simulation._checked_time_step
    _min_stable_restitution = Simulation._min_stable_restitution
    _min_contact_time = Simulation._min_contact_time

    def __init__(
        self,
        state: ParticleState,
        contact: ContactModel,
        domain: Domain,
        comm: MPI.Comm | None = None,
        global_ids: np.ndarray | None = None,
        gravity: Sequence[float] = (0.0, -9.81, 0.0),
        dt: float | None = None,
        dt_safety: float = 20.0,
        skin: float | None = None,
        bounds: np.ndarray | None = None,
        support: float = 0.0,
        energy_guard: bool = True,
        _restore: dict[str, np.ndarray] | None = None,
    ) -> None:
        if not isinstance(state, ParticleState):
            raise TypeError(f"state must be a ParticleState, got {type(state).__name__}")
        if not isinstance(contact, ContactModel):
            raise TypeError(f"contact must be a ContactModel, got {type(contact).__name__}")
        if not isinstance(domain, Domain):
            raise TypeError(f"domain must be a Domain, got {type(domain).__name__}")
        self.comm = MPI.COMM_WORLD if comm is None else comm
        self.rank = self.comm.Get_rank()
        self.size = self.comm.Get_size()
        self.contact = contact
        self.domain = domain
        self._collective(domain.validate)
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity = {gravity!r} is invalid; allowed: a finite 3-vector [m/s^2]")
        self.gravity = g.copy()
        safety = real_number("dt_safety", dt_safety, "dt_safety >= 5")
        if not (math.isfinite(safety) and safety >= 5.0):
            raise ValueError(f"dt_safety = {dt_safety!r} is invalid; allowed range: dt_safety >= 5")
        self.dt_safety = safety
        self._dt_user = None if dt is None else real_number("dt [s]", dt, "0 < dt <= t_c/5")
        self._energy_guard = bool(energy_guard)
        self._cp = contact.kernel_parameters()
        self._n_walls = len(domain.walls)
        self.time = 0.0
        self.n_steps = 0
        self.n_rebuilds = 0
        self.n_migrated = 0
        self.n_springs_migrated = 0
        self.restored_exactly: bool | None = None
        # wall seconds of this rank in step(): rebuilds (migration, ghosts, lists), ghost updates, the
        # reductions (their waits include the other ranks' imbalance), and everything else (the kernels)
        # compute_cpu: process (CPU) time of the kernels alone (kick–drift, forces, final kick), which the
        # waits for a core on a loaded machine do not inflate
        self.timers = {"rebuild": 0.0, "ghost_update": 0.0, "allreduce": 0.0, "total": 0.0,
                       "compute_cpu": 0.0}
        self._sync_walls()
        self._restoring = _restore is not None
        self._springs = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
        self._carried: dict[str, np.ndarray] = {}
        self._v_edited = False
        self._collective(self._take_grains, state, global_ids, _restore)
        self._setup(skin, bounds, float(support))

    # ------------------------------------------------------------------ collective helpers
    def _collective(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run fn on every rank; an error on any rank is raised on every rank (no rank is left waiting)."""
        err = None
        out = None
        try:
            out = fn(*args)
        except (ValueError, TypeError, SimulationUnstable) as exc:
            err = (type(exc).__name__, str(exc))
        errs = self.comm.allgather(err)
        for e in errs:
            if e is not None:
                kind = {"ValueError": ValueError, "TypeError": TypeError,
                        "SimulationUnstable": SimulationUnstable}[e[0]]
                raise kind(e[1])
        return out

    def _sum(self, *values: float) -> np.ndarray:
        send = np.array(values, dtype=np.float64)
        out = np.empty_like(send)
        self.comm.Allreduce(send, out, op=MPI.SUM)
        return out

    # ------------------------------------------------------------------ set-up
    def _take_grains(self, state: ParticleState, global_ids: np.ndarray | None,
                     restore: dict[str, np.ndarray] | None) -> None:
        """Validate this rank's grains and keep them as (not yet distributed) owned arrays."""
        n = state.n
        if n > 0 or global_ids is None:   # a rank may give no grains when each gives its own part
            check_state_arrays(state.x, state.v, state.omega, state.radius, state.density)
        if global_ids is None:
            gid = np.arange(n, dtype=np.int64)
            self._replicated = True
        else:
            gid = np.asarray(global_ids).reshape(-1)
            if gid.shape != (n,) or gid.dtype.kind not in "iu":
                raise ValueError(f"global_ids must be {n} integers (one per grain of state), got "
                                 f"shape {gid.shape}, dtype {gid.dtype}")
            gid = gid.astype(np.int64)
            self._replicated = False
        dom = self.domain
        x = np.array(state.x, dtype=np.float64)
        for a in range(3):
            if dom.periodic[a]:
                lo, ln = dom.lower[a], dom.length[a]
                x[:, a] = lo + np.mod(x[:, a] - lo, ln)
                x[:, a] = np.where(x[:, a] >= dom.upper[a], lo, x[:, a])
        if n > 0:
            check_in_domain(x, dom, labels=gid)
            check_wall_overlaps(x, state.radius, dom, labels=gid)
        mass = state.mass.astype(np.float64)
        d: dict[str, np.ndarray] = {f: np.zeros((n, 3)) for f in VEC_FIELDS}
        d["x"] = x
        d["v"] = np.array(state.v, dtype=np.float64)
        d["w"] = np.array(state.omega, dtype=np.float64)
        d["vpr"] = d["v"].copy()
        d["wpr"] = d["w"].copy()
        d["rad"] = np.array(state.radius, dtype=np.float64)
        d["mass"] = mass
        d["inv_m"] = 1.0 / mass
        d["inv_i"] = 1.0 / state.inertia.astype(np.float64)
        d["beta"] = np.zeros(n)
        d["density"] = np.array(state.density, dtype=np.float64)
        d["gid"] = gid
        d["whist"] = np.zeros((n, self._n_walls, 3))
        if restore is not None:
            # a restart: every per-grain array of the run (the checkpoint's), and the springs by key
            for k in VEC_FIELDS + SCALAR_FIELDS + ("whist",):
                d[k] = np.array(restore[k], dtype=np.float64).reshape(d[k].shape)
            self._springs = (np.asarray(restore["spring_keys"], dtype=np.int64),
                             np.asarray(restore["spring_xi"], dtype=np.float64).reshape(-1, 3))
            # per-grain arrays that must follow the grains through the distribution (an exact restart:
            # the positions of now, while the layout is rebuilt at the reference positions)
            for k, v in restore.items():
                if k.startswith(CARRIED_PREFIX):
                    d[k] = np.asarray(v)
        self._pending = d

    def _setup(self, skin: float | None, bounds: np.ndarray | None, support: float) -> None:
        d = self._pending
        dom = self.domain
        comm = self.comm
        big = np.inf
        # global extremes (replicated: every rank already holds every grain)
        loc = np.array([d["mass"].min(initial=big), d["rad"].min(initial=big), -d["rad"].max(initial=-big),
                        -float(d["gid"].max(initial=-1))])
        glob = loc.copy()
        if not self._replicated:
            comm.Allreduce(loc, glob, op=MPI.MIN)
        m_min, r_min, r_max, gid_max = float(glob[0]), float(glob[1]), -float(glob[2]), -float(glob[3])
        self._n_ids = int(gid_max) + 1
        self.n_particles = int(d["gid"].size if self._replicated else comm.allreduce(d["gid"].size))
        if self.n_particles == 0:
            raise ValueError("the state holds no grains; allowed: N >= 1")
        t_c = self._min_contact_time(np.array([m_min]), np.array([r_min]))
        self.contact_time_min = t_c
        self._m_min, self._r_min = m_min, r_min
        dt = t_c / self.dt_safety if self._dt_user is None else self._dt_user
        self._dt = self._checked_time_step(dt, np.array([m_min]), np.array([r_min]), t_c)
        if skin is None:
            skin = 0.2 * r_max
        else:
            skin = real_number("skin [m]", skin, "0 < skin < inf")
            if not (math.isfinite(skin) and skin > 0.0):
                raise ValueError(f"skin = {skin!r} m is invalid; allowed range: 0 < skin < inf")
        self.skin = float(skin)
        cutoff = 2.0 * r_max + self.skin
        for a in range(3):
            if dom.periodic[a] and dom.length[a] < 2.0 * cutoff:
                raise ValueError(
                    f"periodic length along {AXIS_NAMES[a]} = {float(dom.length[a]):.6g} m is too short; "
                    f"allowed range: >= 2 (2 r_max + skin) = {float(2.0 * cutoff):.6g} m")
        if not (math.isfinite(support) and support >= 0.0):
            raise ValueError(f"support = {support!r} m is invalid; allowed range: 0 <= support < inf")
        self.halo = halo_width(r_max, self.skin, support)
        lo_x, hi_x = float(dom.lower[0]), float(dom.upper[0])
        if bounds is None:
            def red(h: np.ndarray) -> np.ndarray:
                out = np.empty_like(h)
                comm.Allreduce(h, out, op=MPI.SUM)
                return out

            if self._replicated:
                red = None
            self.bounds = balanced_bounds(d["x"][:, 0], lo_x, hi_x, self.size, self.halo, red)
        else:
            self.bounds = check_bounds(bounds, lo_x, hi_x, self.size, self.halo)
        self._per_x = bool(dom.periodic[0])
        p, P = self.rank, self.size
        self._left = (p - 1) % P if (p > 0 or self._per_x) else MPI.PROC_NULL
        self._right = (p + 1) % P if (p < P - 1 or self._per_x) else MPI.PROC_NULL
        self._lx = float(dom.length[0])
        # the local problem: non-periodic along x, a cell grid over the slab and its two halos
        self._periodic = np.array([False, dom.periodic[1], dom.periodic[2]], dtype=np.bool_)
        self._lower = dom.lower.copy()
        self._upper = dom.upper.copy()
        self._box_len = dom.length.copy()
        self._cutoff = cutoff
        self._set_grid()
        # the grains of this rank's slab
        dest = owner_of(d["x"][:, 0], self.bounds)
        keys, h = self._springs
        if self._replicated:
            d = {k: np.ascontiguousarray(v[dest == p]) for k, v in d.items()}
        else:
            # springs (a restart) go to the owners of both grains; their grains are among this rank's
            owner = np.full(self._n_ids, -1, dtype=np.int64)
            owner[d["gid"]] = dest
            lo, hi = keys // self._n_ids, keys % self._n_ids
            packs = [{**{k: v[dest == q] for k, v in d.items()},
                      "_sel": (owner[lo] == q) | (owner[hi] == q)} for q in range(P)]
            for q in packs:
                sel = q.pop("_sel")
                q["_keys"], q["_h"] = keys[sel], h[sel]
            got = comm.alltoall(packs)
            keys = np.concatenate([g.pop("_keys") for g in got])
            h = np.concatenate([g.pop("_h") for g in got])
            d = {k: np.concatenate([g[k] for g in got]) for k in d}
        del self._pending
        self._own = d
        self._records = (keys, h)
        self._wf = np.zeros((self._n_walls, 3))
        self._wf_sum = np.zeros((self._n_walls, 3))
        self._wf_steps = 0
        self._guard = np.zeros(GUARD_SIZE)
        self._assemble()
        self.n_rebuilds = 1     # the first list, as the serial Simulation counts it
        self._collective(self._check_pair_overlaps)
        if not self._restoring:
            self._forces(dt_hist=0.0)
            self._rebaseline()

    # ------------------------------------------------------------------ walls
    def _sync_walls(self) -> None:
        walls = self.domain.walls
        if len(walls) != self._n_walls:
            raise ValueError("walls cannot be added to or removed from the domain after the "
                             "DistributedSimulation is built; use set_wall_active")
        nw = len(walls)
        self._wall_p = np.array([w.point for w in walls], dtype=np.float64).reshape(nw, 3)
        self._wall_n = np.array([w.normal for w in walls], dtype=np.float64).reshape(nw, 3)
        self._wall_on = np.array([bool(w.active) for w in walls], dtype=np.bool_).reshape(nw)
        self._wall_names = [w.name for w in walls]

    def _walls_changed(self) -> bool:
        walls = self.domain.walls
        if len(walls) != self._n_walls:
            return True
        return any(bool(w.active) != bool(self._wall_on[k]) or not np.array_equal(w.point, self._wall_p[k])
                   or not np.array_equal(w.normal, self._wall_n[k]) for k, w in enumerate(walls))

    # ------------------------------------------------------------------ migration, ghosts, lists
    def _owned_views(self) -> dict[str, np.ndarray]:
        n = self._n_own
        out = {f: getattr(self, "_" + f)[:n] for f in VEC_FIELDS + SCALAR_FIELDS}
        out["gid"] = self._gid[:n]
        out["whist"] = self._whist[:n]
        for name, a in self._carried.items():
            out[CARRIED_PREFIX + name] = a[:n]
        return out

    def _migrate(self) -> None:
        """Send the owned grains that left the slab to their new owner (a neighbour), with their springs."""
        d = self._owned_views()
        keys, h = history_records(self._start, self._nbr, self._hist, self._gid, self._n_own, self._n_ids)
        x = d["x"]
        if self._per_x:
            lo = self._lower[0]
            x[:, 0] = lo + np.mod(x[:, 0] - lo, self._lx)
            x[:, 0] = np.where(x[:, 0] >= self._upper[0], lo, x[:, 0])
        dest = owner_of(x[:, 0], self.bounds)
        stay = dest == self.rank
        go_left = ~stay & (dest == self._left)
        go_right = ~stay & ~go_left & (dest == self._right)
        lost = ~stay & ~go_left & ~go_right
        if lost.any():
            k = int(np.flatnonzero(lost)[0])
            raise SimulationUnstable(
                f"grain {int(d['gid'][k])} at x = {float(x[k, 0]):.6g} m left rank {self.rank}'s slab "
                f"[{self.bounds[self.rank]:.6g}, {self.bounds[self.rank + 1]:.6g}) m by more than one slab "
                "between two rebuilds (it may move at most half a skin)")
        lo_ids = keys // max(self._n_ids, 1)
        hi_ids = keys % max(self._n_ids, 1)

        def pack(mask: np.ndarray) -> dict[str, np.ndarray] | None:
            if not mask.any():
                return None
            ids = d["gid"][mask]
            mine = np.isin(lo_ids, ids) | np.isin(hi_ids, ids)
            out = {k: v[mask].copy() for k, v in d.items()}
            out["_keys"] = keys[mine]
            out["_h"] = h[mine]
            return out

        from_right = self.comm.sendrecv(pack(go_left), dest=self._left, source=self._right)
        from_left = self.comm.sendrecv(pack(go_right), dest=self._right, source=self._left)
        n_gone = int(go_left.sum() + go_right.sum())
        self.n_migrated += n_gone
        arrived = [got for got in (from_right, from_left) if isinstance(got, dict)]
        if n_gone == 0 and not arrived:
            # nobody moved: the owned arrays as they are (views; _assemble gathers them into new arrays)
            self._own = d
            self._records = (keys, h)
            return
        keep = np.flatnonzero(stay)
        parts = [{k: v[keep] for k, v in d.items()}]
        all_keys = [keys]
        all_h = [h]
        for got in arrived:
            keys_in, h_in = got.pop("_keys"), got.pop("_h")
            if self._carry_springs:
                self.n_springs_migrated += int(keys_in.size)
                all_keys.append(keys_in)
                all_h.append(h_in)
            parts.append(got)
        self._own = {k: np.concatenate([q[k] for q in parts]) for k in d}
        self._records = (np.concatenate(all_keys), np.concatenate(all_h))

    def _assemble(self) -> None:
        """Local arrays from self._own: owned grains sorted by cell, the ghosts, the lists, the springs."""
        own = self._own
        g = self._grid
        n_own = own["gid"].size
        _, _, order = bin_points(np.ascontiguousarray(own["x"]), self._grid_lower, g.inv_h, g.ncell)
        x = own["x"][order]
        p = self.rank
        lo, hi = self.bounds[p], self.bounds[p + 1]
        # ghosts: owned grains within one halo of a slab face go to the neighbour across it
        send_l = np.flatnonzero(x[:, 0] < lo + self.halo) if self._left != MPI.PROC_NULL else np.zeros(0, int)
        send_r = (np.flatnonzero(x[:, 0] >= hi - self.halo) if self._right != MPI.PROC_NULL
                  else np.zeros(0, int))
        # across the period the ghost's x is shifted by ±L_x (the receiver's problem is non-periodic in x)
        shift_l = self._lx if (self._per_x and p == 0) else 0.0
        shift_r = -self._lx if (self._per_x and p == self.size - 1) else 0.0

        def ghost_pack(idx: np.ndarray, shift: float) -> dict[str, np.ndarray]:
            src = order[idx]     # idx: slots in the cell-sorted owned order; src: rows of `own`
            out = {f: own[f][src] for f in GHOST_VEC + GHOST_SCALAR + ("gid",)}
            out["x"][:, 0] += shift
            return out

        from_right = self.comm.sendrecv(ghost_pack(send_l, shift_l), dest=self._left, source=self._right)
        from_left = self.comm.sendrecv(ghost_pack(send_r, shift_r), dest=self._right, source=self._left)
        parts = [q for q in (from_right, from_left) if isinstance(q, dict)]
        n_r = from_right["gid"].size if isinstance(from_right, dict) else 0
        if parts:
            ghost = {k: np.concatenate([q[k] for q in parts]) for k in parts[0]}
        else:
            ghost = {f: np.zeros((0, 3)) for f in GHOST_VEC}
            ghost.update({f: np.zeros(0) for f in GHOST_SCALAR})
            ghost["gid"] = np.zeros(0, dtype=np.int64)
        n_gh = ghost["gid"].size
        _, _, gorder = bin_points(np.ascontiguousarray(ghost["x"]), self._grid_lower, g.inv_h, g.ncell)
        n = n_own + n_gh
        # new local arrays: owned rows gathered in cell order, then the ghosts (zero where they carry nothing)
        for f, shape in [(f, (n, 3)) for f in VEC_FIELDS] + [(f, (n,)) for f in SCALAR_FIELDS]:
            a = np.empty(shape)
            np.take(own[f], order, axis=0, out=a[:n_own])
            if f in GHOST_VEC or f in GHOST_SCALAR:
                np.take(ghost[f], gorder, axis=0, out=a[n_own:])
            else:
                a[n_own:] = 1.0 if f in ("inv_m", "inv_i") else 0.0
            setattr(self, "_" + f, a)
        self._gid = np.empty(n, dtype=np.int64)
        np.take(own["gid"], order, out=self._gid[:n_own])
        np.take(ghost["gid"], gorder, out=self._gid[n_own:])
        self._whist = np.zeros((n, self._n_walls, 3))
        np.take(own["whist"], order, axis=0, out=self._whist[:n_own])
        # the caller's per-grain arrays (`carry`): owned rows only, in the new owned order
        self._carried = {k[len(CARRIED_PREFIX):]: np.ascontiguousarray(v[order]) for k, v in own.items()
                         if k.startswith(CARRIED_PREFIX)}
        self._n_own = n_own
        self._n_ghost = n_gh
        # the per-step ghost update
        self._send_l = send_l.astype(np.int64)
        self._send_r = send_r.astype(np.int64)
        self._buf_l = np.empty((send_l.size, GHOST_STRIDE))
        self._buf_r = np.empty((send_r.size, GHOST_STRIDE))
        self._shift_l, self._shift_r = shift_l, shift_r
        self._n_from_right = n_r
        self._gorder = gorder.astype(np.int64)
        self._recv = np.zeros((n_gh, GHOST_STRIDE))
        # lists: the kernel's rebuild on the pre-sorted local arrays (sort=False), no carry-over there
        vec2 = (self._x,) * 12
        vec1 = (self._rad,) * 5
        start, nbr, _, wp_i, wp_w, _ = rebuild(
            vec2, vec1, self._gid, self._whist, _EMPTY_START, _EMPTY_NBR, _EMPTY_HIST,
            self._grid_lower, self._box_len, g.inv_h, g.ncell, self._periodic, self.skin,
            self._wall_p, self._wall_n, self._wall_on, False,
        )
        # owned rows only (ghost rows hold ghost–ghost pairs, which no rank needs here)
        m = int(start[n_own])
        start[n_own + 1:] = m
        self._start = start
        self._nbr = nbr[:m].copy()
        keep = wp_i < n_own
        self._wp_i = np.ascontiguousarray(wp_i[keep])
        self._wp_w = np.ascontiguousarray(wp_w[keep])
        self._hist = np.zeros((m, 3))
        keys, h = self._records
        srt = np.argsort(keys, kind="stable")
        fill_history(self._start, self._nbr, self._gid, n_own, self._n_ids, keys[srt],
                     np.ascontiguousarray(h[srt]), self._hist)
        self._records = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)))
        self._xref[:] = self._x
        self._own = {}
        # views of the owned rows, made once per rebuild (the time loop passes them to the kernels)
        self._ov = {f: getattr(self, "_" + f)[:n_own] for f in VEC_FIELDS + SCALAR_FIELDS}
        # inputs that arrived with migrants
        o = slice(0, n_own)
        self._has_ext = bool(np.any(self._fext[o]) or np.any(self._text[o]))
        self._has_drag = bool(np.any(self._beta[o]))
        self._set_drag_power()

    def _set_grid(self) -> None:
        """The local cell grid over this rank's slab and its two halos (non-periodic along x)."""
        dom = self.domain
        lo_loc = dom.lower.copy()
        hi_loc = dom.upper.copy()
        lo_loc[0] = self.bounds[self.rank] - self.halo
        hi_loc[0] = self.bounds[self.rank + 1] + self.halo
        self._grid_lower = lo_loc
        self._grid = grid_for(lo_loc, hi_loc, self._cutoff, max(1, self.n_particles // self.size))

    def rebalance(self, bounds: np.ndarray | None = None) -> None:
        """New slab bounds (default: balanced on the grain count now) and every grain sent to its new owner.

        Collective, between two :meth:`step` calls (the forces of the last evaluation travel with the grains,
        so the next step is the one the run would have made). An all-to-all of the grains that change rank,
        with their springs: worth it when the grains have moved far from the slabs they were balanced on (a
        collapse spreading into its runout).
        """
        d = {k: v.copy() for k, v in self._owned_views().items()}
        n = self._n_own
        keys, h = history_records(self._start, self._nbr, self._hist, self._gid, n, self._n_ids)
        x = d["x"]
        lo_x, hi_x = float(self._lower[0]), float(self._upper[0])
        if self._per_x:
            x[:, 0] = lo_x + np.mod(x[:, 0] - lo_x, self._lx)
            x[:, 0] = np.where(x[:, 0] >= hi_x, lo_x, x[:, 0])
        comm = self.comm

        def red(hist: np.ndarray) -> np.ndarray:
            out = np.empty_like(hist)
            comm.Allreduce(hist, out, op=MPI.SUM)
            return out

        if bounds is None:
            new = self._collective(balanced_bounds, x[:, 0], lo_x, hi_x, self.size, self.halo, red)
        else:
            new = self._collective(check_bounds, bounds, lo_x, hi_x, self.size, self.halo)
        self.bounds = new
        self._set_grid()
        dest = owner_of(x[:, 0], self.bounds)
        # each spring goes to the new owner of each of its grains that this rank owns
        srt = np.argsort(d["gid"], kind="stable")
        gs, ds = d["gid"][srt], dest[srt]

        def dest_of(ids: np.ndarray) -> np.ndarray:
            pos = np.minimum(np.searchsorted(gs, ids), max(n - 1, 0))
            ok = (gs[pos] == ids) if n else np.zeros(ids.size, dtype=bool)
            return np.where(ok, ds[pos] if n else -1, -1)

        d_lo = dest_of(keys // self._n_ids)
        d_hi = dest_of(keys % self._n_ids)
        packs = []
        for q in range(self.size):
            sel = (d_lo == q) | (d_hi == q)
            packs.append({**{k: v[dest == q] for k, v in d.items()}, "_keys": keys[sel], "_h": h[sel]})
        got = comm.alltoall(packs)
        self.n_migrated += int(np.count_nonzero(dest != self.rank))
        self._records = (np.concatenate([g.pop("_keys") for g in got]),
                         np.concatenate([g.pop("_h") for g in got]))
        self._own = {k: np.concatenate([g[k] for g in got]) for k in d}
        self._assemble()
        self.n_rebuilds += 1

    def _rebuild(self) -> None:
        self._migrate()
        self._assemble()
        self.n_rebuilds += 1

    def _start_ghost_update(self) -> list:
        """Post the ghost update (non-blocking): x, v*, ω* of every ghost, 9 doubles, to the neighbours.

        x is shifted by ±L_x across a periodic period; the receiver unpacks once the requests complete.
        """
        comm = self.comm
        pack_ghosts(self._x, self._vpr, self._wpr, self._send_l, self._shift_l, self._buf_l)
        pack_ghosts(self._x, self._vpr, self._wpr, self._send_r, self._shift_r, self._buf_r)
        nr = self._n_from_right
        # tags 1, 2: the data sent left arrives from the right, and the other way (one rank on a periodic
        # x is its own neighbour on both sides)
        return [comm.Irecv(self._recv[:nr], source=self._right, tag=1),
                comm.Irecv(self._recv[nr:], source=self._left, tag=2),
                comm.Isend(self._buf_l, dest=self._left, tag=1),
                comm.Isend(self._buf_r, dest=self._right, tag=2)]

    def _check_pair_overlaps(self) -> None:
        ratio, i, j = max_pair_overlap(self._x, self._rad, self._start, self._nbr, self._box_len,
                                       self._periodic, _NO_MASK)
        if ratio > MAX_INITIAL_OVERLAP:
            a, b = sorted((int(self._gid[i]), int(self._gid[j])))
            raise ValueError(f"initial overlap of particles {a} and {b} is {ratio * 100:.3g} % of the "
                             f"smaller diameter; allowed range: <= {MAX_INITIAL_OVERLAP * 100:g} %")

    # ------------------------------------------------------------------ forces and the guard
    def _forces(self, dt_hist: float) -> None:
        self._f[:] = 0.0
        self._t[:] = 0.0
        self._compute(dt_hist)

    def _compute(self, dt_hist: float) -> None:
        compute_forces(self._x, self._vpr, self._wpr, self._f, self._t, self._rad, self._mass,
                       self._start, self._nbr, self._hist, self._wp_i, self._wp_w, self._whist,
                       self._wall_p, self._wall_n, self._box_len, self._periodic, self._cp, dt_hist, self._wf)

    def _set_drag_power(self) -> None:
        o = slice(0, self._n_own)
        u2 = np.einsum("ij,ij->i", self._udrag[o], self._udrag[o])
        self._guard[GUARD_DRAG_POWER] = 0.25 * float(self._beta[o] @ u2) if self._has_drag else 0.0

    def _rebaseline(self) -> None:
        """E_ref = E_k + E_rot + E_el of all ranks now; work reset (dem/integrate.py's guard)."""
        o = slice(0, self._n_own)
        ek, er = kinetic_energies(self._v[o], self._w[o], self._mass[o], self._inv_i[o])
        e_el, _ = self._pair_sums()
        tot = self._sum(ek + er + e_el)
        g = self._guard
        g[GUARD_E_REF] = float(tot[0])
        g[GUARD_WORK] = 0.0
        g[GUARD_WORK_POS] = 0.0
        g[GUARD_ON] = 1.0 if self._energy_guard else 0.0

    def _pair_sums(self) -> tuple[float, float]:
        e, nc = pair_sums(self._x, self._rad, self._start, self._nbr, self._hist, self._n_own, self._wp_i,
                          self._wp_w, self._whist, self._wall_p, self._wall_n, self._box_len, self._periodic,
                          self._cp)
        return float(e), float(nc)

    def _add_work(self, power: float) -> None:
        # each rank sums its own grains' work; W⁺ sums each rank's positive part (a bound >= the global one)
        dw = self._dt * (power + self._guard[GUARD_DRAG_POWER])
        self._guard[GUARD_WORK] += dw
        if dw > 0.0:
            self._guard[GUARD_WORK_POS] += dw

    def _check(self, status: int, bad: int, ek: float) -> None:
        """The run-away check and the energy guard on global sums; raises on every rank."""
        g = self._guard
        tot = self._sum(1.0 if status else 0.0, ek, g[GUARD_WORK], g[GUARD_WORK_POS])
        if tot[0] > 0.0:
            msg = None
            if status:
                gid = int(self._gid[bad]) if bad >= 0 else -1
                vel = self._v[bad] if bad >= 0 else np.full(3, np.nan)
                what = "non-finite velocity" if status == STATUS_NONFINITE else "runs away"
                msg = f"particle {gid} {what}: v = {vel.tolist()} (rank {self.rank})"
            msgs = [m for m in self.comm.allgather(msg) if m]
            self._fail("; ".join(msgs))
        if g[GUARD_ON] != 0.0:
            e_ref = g[GUARD_E_REF]
            g[GUARD_LAST_E] = tot[1]
            if tot[1] > (e_ref + tot[2]) + (e_ref + tot[3]):
                self._fail(f"energy gain: E_k + E_rot = {tot[1]:.4g} J exceeds E_ref + W = "
                           f"{e_ref + tot[2]:.4g} J by more than E_ref + W+ = {e_ref + tot[3]:.4g} J "
                           f"(status {STATUS_ENERGY}; docs/dem.md 'Stability')")

    def _fail(self, msg: str) -> None:
        raise SimulationUnstable(
            f"simulation unstable at step {self.n_steps} (t = {self.time:.6g} s): {msg}. Check the time step "
            f"(dt = {self._dt:.4g} s, t_c = {self.contact_time_min:.4g} s), the stiffness and the external "
            "forces.")

    # ------------------------------------------------------------------ the time loop
    @property
    def dt(self) -> float:
        """Time step Δt [s]."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        # a new step is validated like the first one (0 < Δt ≤ t_c/5, stable damped contacts), as the
        # serial Simulation's; the same value on every rank (the caller's)
        user = self._dt_user
        self._dt_user = value
        try:
            self._dt = self._checked_time_step(value, np.array([self._m_min]), np.array([self._r_min]),
                                               self.contact_time_min)
        except (TypeError, ValueError):
            self._dt_user = user
            raise
        self._dt_user = self._dt

    def step(self, n: int = 1) -> None:
        """Advance n time steps (collective).

        Raises:
            TypeError, ValueError: n is not an integer ≥ 0.
            SimulationUnstable: on every rank, as :meth:`dem.simulation.Simulation.step`.
        """
        n = step_count(n)
        if n == 0:
            return
        comm = self.comm
        if any(comm.allgather(self._walls_changed() or self._v_edited)):
            # walls switched, or velocities edited (`set_owned_velocity`): as the serial Simulation
            # after an edit of its state
            self._v_edited = False
            self._collective(self._sync_walls)
            for k, on in enumerate(self._wall_on):
                if not on:
                    self._whist[:, k, :] = 0.0
            # as the serial Simulation: the forces are re-evaluated with the full-step velocities
            n_own = self._n_own
            self._vpr[:n_own] = self._v[:n_own]
            self._wpr[:n_own] = self._w[:n_own]
            self._rebuild()
            self._forces(dt_hist=0.0)
            self._rebaseline()
        half_skin2 = 0.25 * self.skin * self.skin
        self._jdrag[:] = 0.0
        self._wf_sum[:] = 0.0
        dt = self._dt
        g = self.gravity

        cpu = time.process_time

        def kick_drift(nkick: int) -> float:
            ov = self._ov
            c0 = cpu()
            maxd, power = _kick_drift(
                ov["x"], ov["v"], ov["w"], ov["vpr"], ov["wpr"], ov["f"], ov["t"], ov["mass"], ov["inv_m"],
                ov["inv_i"], ov["fext"], ov["text"], ov["beta"], ov["udrag"], ov["xref"], g, dt, nkick,
                self._lower, self._upper, self._box_len, self._periodic, self._has_ext, self._has_drag, True,
                ov["jdrag"])
            self._add_work(power)
            tm["compute_cpu"] += cpu() - c0
            return maxd

        clock = time.perf_counter
        tm = self.timers
        ov = self._ov
        red_in = np.zeros(1)
        red_out = np.zeros(1)
        t_start = clock()
        maxd = kick_drift(1)
        for s in range(n):
            t0 = clock()
            red_in[0] = maxd
            # the reduction and the ghost update in flight together (one wait instead of three): the
            # ghosts are sent speculatively and dropped if the reduction asks for a rebuild
            req = comm.Iallreduce(red_in, red_out, op=MPI.MAX)
            ghosts = self._start_ghost_update()
            req.Wait()
            gmax = red_out[0]
            t1 = clock()
            tm["allreduce"] += t1 - t0
            MPI.Request.Waitall(ghosts)
            if not gmax < np.inf:
                self._finish(s)
                self._fail("non-finite position or velocity")
            if gmax > half_skin2:
                self._rebuild()
                ov = self._ov
                tm["rebuild"] += clock() - t1
            else:
                unpack_ghosts(self._recv, self._gorder, self._n_own, self._x, self._vpr, self._wpr)
                tm["ghost_update"] += clock() - t1
            self._f[self._n_own:] = 0.0
            self._t[self._n_own:] = 0.0
            c0 = cpu()
            self._compute(dt)
            tm["compute_cpu"] += cpu() - c0
            self._wf_sum += self._wf
            if s < n - 1:
                if (s & 63) == 63:
                    status, bad, ek = _check_velocities(
                        ov["v"], ov["w"], ov["f"], ov["t"], ov["rad"], ov["inv_m"], ov["inv_i"], ov["fext"],
                        ov["text"], ov["beta"], ov["udrag"], g, dt, self._has_ext, self._has_drag)
                    try:
                        self._check(status, bad, ek)
                    except SimulationUnstable:
                        self._finish(s + 1)
                        raise
                maxd = kick_drift(2)
            else:
                c0 = cpu()
                status, bad, ek = _final_kick(
                    ov["v"], ov["w"], ov["f"], ov["t"], ov["inv_m"], ov["inv_i"], ov["rad"], ov["fext"],
                    ov["text"], ov["beta"], ov["udrag"], g, dt, self._has_ext, self._has_drag, ov["jdrag"])
                tm["compute_cpu"] += cpu() - c0
                self._finish(n)
                tm["total"] += clock() - t_start
                self._check(status, bad, ek)

    def _finish(self, done: int) -> None:
        self.n_steps += done
        self.time += done * self._dt
        self._wf_steps = done

    # ------------------------------------------------------------------ inputs (owned grains, owned order)
    @property
    def global_ids(self) -> np.ndarray:
        """Global ids of this rank's owned grains, in the local order every per-grain array uses (n_own,)."""
        return self._gid[: self._n_own].copy()

    def set_external(self, force: np.ndarray | None = None, torque: np.ndarray | None = None,
                     drag_coefficient: np.ndarray | float | None = None,
                     drag_velocity: np.ndarray | None = None) -> None:
        """Per-grain external inputs of this rank's owned grains, in the order of :attr:`global_ids`.

        They migrate with their grains; ``None`` keeps an input (as :meth:`Simulation.set_external`).
        """
        n = self._n_own
        o = slice(0, n)
        if force is not None:
            self._fext[o] = _as_vec3("force", force, n)
        if torque is not None:
            self._text[o] = _as_vec3("torque", torque, n)
        if drag_coefficient is not None:
            b = np.asarray(drag_coefficient, dtype=np.float64)
            b = np.broadcast_to(b, (n,)) if b.ndim == 0 else b
            if b.shape != (n,):
                raise ValueError(f"drag_coefficient must have shape ({n},) or be a scalar, got {b.shape}")
            bad = np.flatnonzero(~(b >= 0.0) | ~np.isfinite(b))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"drag_coefficient[{i}] = {float(b[i]):.6g} kg/s is invalid; allowed range: "
                                 "0 <= beta < inf")
            self._beta[o] = b
        if drag_velocity is not None:
            self._udrag[o] = _as_vec3("drag_velocity", drag_velocity, n)
        self._has_ext = bool(np.any(self._fext[o]) or np.any(self._text[o]))
        self._has_drag = bool(np.any(self._beta[o]))
        self._set_drag_power()

    def drag_impulse(self) -> np.ndarray:
        """Drag impulse J_i of the last :meth:`step` call, owned grains (n_own, 3) [N s]."""
        return self._jdrag[: self._n_own].copy()

    def contact_forces(self) -> np.ndarray:
        """Contact force on each owned grain at the last evaluation (n_own, 3) [N]."""
        return self._f[: self._n_own].copy()

    def carry(self, arrays: dict[str, np.ndarray]) -> None:
        """Per-grain arrays of the caller (owned order, first axis n_own) that migrate with their grains.

        Every rebuild (migration, cell sort) and :meth:`rebalance` permutes them with the owned grains and
        sends them with the grains that change rank, so that :meth:`carried` returns them in the owned order
        of that time: e.g. the VANS/DEM coupling's lagged fluid velocity at each grain and the momentum owed
        to it (vansfem/coupling/step.py). The same names on every rank; they replace the arrays carried so
        far. Not part of :meth:`state_dict`.
        """
        n = self._n_own
        out = {}
        for name, a in arrays.items():
            a = np.asarray(a)
            if a.ndim == 0 or a.shape[0] != n:
                raise ValueError(f"carried array {name!r} has shape {a.shape}: allowed ({n}, ...) "
                                 "(one row per owned grain)")
            out[name] = np.array(a, copy=True)
        self._carried = out

    def carried(self) -> dict[str, np.ndarray]:
        """The arrays of :meth:`carry`, in the current owned order (the order of :attr:`global_ids`)."""
        return {name: a[: self._n_own] for name, a in self._carried.items()}

    def set_owned_velocity(self, v: np.ndarray) -> None:
        """Overwrite the owned grains' velocities (n_own, 3) [m/s] (a coupling's velocity correction)."""
        self._v[: self._n_own] = _as_vec3("v", v, self._n_own)
        # the next step re-evaluates the forces with them (the dashpots) and rebaselines the energy
        # guard, as the serial Simulation does after an edit of state.v
        self._v_edited = True

    def set_wall_active(self, name: str, active: bool) -> None:
        """Switch a wall on or off at the next step (call on every rank, like every collective)."""
        self.domain.wall(name).active = bool(active)

    def remove_wall(self, name: str) -> None:
        """Remove a wall (e.g. the gate at t = 0): ``set_wall_active(name, False)``."""
        self.set_wall_active(name, False)

    # ------------------------------------------------------------------ owned data and reductions
    @property
    def n_owned(self) -> int:
        """Grains this rank owns."""
        return int(self._n_own)

    @property
    def n_ghosts(self) -> int:
        """Ghost grains this rank holds."""
        return int(self._n_ghost)

    @property
    def neighbour_pairs(self) -> int:
        """Pairs in this rank's Verlet list (owned rows)."""
        return int(self._nbr.shape[0])

    def owned(self, name: str) -> np.ndarray:
        """A copy of an owned per-grain array: x, v, omega, radius, density or mass (owned order)."""
        key = {"x": "_x", "v": "_v", "omega": "_w", "radius": "_rad", "density": "_density",
               "mass": "_mass"}.get(name)
        if key is None:
            raise ValueError(f"owned({name!r}): allowed: x, v, omega, radius, density, mass")
        if name == "x":
            return self._wrapped_x()
        return getattr(self, key)[: self._n_own].copy()

    def _wrapped_x(self) -> np.ndarray:
        """Owned positions, wrapped into [lower, upper) on a periodic x (between rebuilds they may not be)."""
        x = self._x[: self._n_own].copy()
        if self._per_x:
            lo = self._lower[0]
            x[:, 0] = lo + np.mod(x[:, 0] - lo, self._lx)
            x[:, 0] = np.where(x[:, 0] >= self._upper[0], lo, x[:, 0])
        return x

    def gather(self) -> dict[str, np.ndarray]:
        """Every grain's id, x, v, omega, radius, density on every rank, sorted by global id (collective).

        O(N) memory per rank: for outputs, diagnostics and tests, not for the time loop.
        """
        n = self._n_own
        mine = {"id": self._gid[:n], "x": self._wrapped_x(), "v": self._v[:n], "omega": self._w[:n],
                "radius": self._rad[:n], "density": self._density[:n]}
        parts = self.comm.allgather(mine)
        out = {k: np.concatenate([q[k] for q in parts]) for k in mine}
        srt = np.argsort(out["id"], kind="stable")
        return {k: v[srt] for k, v in out.items()}

    def kinetic_energy(self) -> float:
        """Translational kinetic energy ½ Σ m_i |v_i|² of all ranks [J]."""
        o = slice(0, self._n_own)
        return float(self._sum(kinetic_energies(self._v[o], self._w[o], self._mass[o], self._inv_i[o])[0])[0])

    def rotational_energy(self) -> float:
        """Rotational kinetic energy ½ Σ I_i |ω_i|² of all ranks [J]."""
        o = slice(0, self._n_own)
        return float(self._sum(kinetic_energies(self._v[o], self._w[o], self._mass[o], self._inv_i[o])[1])[0])

    def elastic_energy(self) -> float:
        """Energy in the contact springs of all ranks [J] (owned–ghost pairs counted once over the ranks)."""
        return float(self._sum(self._pair_sums()[0])[0])

    def gravitational_energy(self) -> float:
        """Potential energy −Σ m_i g·x_i of all ranks [J]."""
        o = slice(0, self._n_own)
        return float(self._sum(-np.sum(self._mass[o] * (self._x[o] @ self.gravity)))[0])

    def contacts(self) -> int:
        """Particle–particle contacts (overlap > 0) of all ranks."""
        return int(round(float(self._sum(self._pair_sums()[1])[0])))

    def wall_forces(self, mean: bool = False) -> dict[str, np.ndarray]:
        """Force by all grains on each wall [N]: at the last step, or (mean=True) over the last call."""
        data = self._wf_sum / self._wf_steps if (mean and self._wf_steps > 0) else self._wf
        tot = np.empty_like(data)
        self.comm.Allreduce(np.ascontiguousarray(data), tot, op=MPI.SUM)
        return {name: tot[k].copy() for k, name in enumerate(self._wall_names)}

    def front_position(self) -> float:
        """max_i (x_i + r_i) over all grains [m] (the front of a collapse with no detached grain)."""
        o = slice(0, self._n_own)
        loc = float(np.max(self._x[o, 0] + self._rad[o], initial=-np.inf))
        return float(self.comm.allreduce(loc, op=MPI.MAX))

    def stats(self) -> dict[str, float]:
        """Decomposition figures of this rank: owned, ghosts, halo fraction n_ghost / n_own, migrations."""
        return {"rank": self.rank, "n_owned": self._n_own, "n_ghosts": self._n_ghost,
                "halo_fraction": self._n_ghost / max(self._n_own, 1),
                "slab_lo": float(self.bounds[self.rank]),
                "slab_hi": float(self.bounds[self.rank + 1]), "n_migrated": self.n_migrated,
                "neighbour_pairs": int(self._nbr.size), "n_rebuilds": self.n_rebuilds}

    # ------------------------------------------------------------------ restart in any rank count
    def state_dict(self, root: int = 0) -> dict[str, Any] | None:
        """The whole run gathered on ``root`` as a flat npz-storable dict (collective; None on other ranks).

        Every grain's per-grain arrays by global id (positions, velocities, spins, the predicted velocities,
        the forces of the last evaluation, the external inputs, the wall springs), the tangential springs
        keyed by global-id pair, the walls and gate, time, counters, Δt and the energy guard; and the
        layout of the last rebuild: each grain's rank and slot in that rank's owned order (``grain.rank``,
        ``grain.slot``), its position now (``grain.x_now``, not wrapped), the slab bounds, and per rank
        (``rank.*``) the energy guard, the wall forces, the migration counters and whether the velocities
        were edited since the last step.

        :meth:`from_state_dict` on as many ranks rebuilds that layout (the same slabs, owned order, ghosts,
        neighbour lists and springs): the continuation is bit-identical to the uninterrupted run. On another
        number of ranks it balances new slabs and agrees to round-off (the forces are summed in another
        order). The root holds every grain while it writes: a checkpoint, not the time loop.
        """
        n = self._n_own
        keys, h = history_records(self._start, self._nbr, self._hist, self._gid, n, self._n_ids)
        part = {k: getattr(self, "_" + k)[:n] for k in VEC_FIELDS + SCALAR_FIELDS}
        part["x"] = self._wrapped_x()
        part.update(gid=self._gid[:n], whist=self._whist[:n], spring_keys=keys, spring_xi=h,
                    work=self._guard[[GUARD_WORK, GUARD_WORK_POS]], wf=self._wf, wf_sum=self._wf_sum,
                    x_now=self._x[:n], guard=self._guard,
                    counters=np.array([self.n_migrated, self.n_springs_migrated, int(self._v_edited)]))
        parts = self.comm.gather(part, root=root)
        if self.rank != root:
            return None
        gid = np.concatenate([q["gid"] for q in parts])
        srt = np.argsort(gid, kind="stable")
        d: dict[str, Any] = {"format": DIST_FORMAT, "contact": _contact_json(self.contact),
                             "grain.gid": gid[srt]}
        for k in VEC_FIELDS + SCALAR_FIELDS + ("whist", "x_now"):
            d[f"grain.{k}"] = np.concatenate([q[k] for q in parts])[srt]
        d["grain.rank"] = np.concatenate([np.full(q["gid"].size, k, dtype=np.int64)
                                          for k, q in enumerate(parts)])[srt]
        d["grain.slot"] = np.concatenate([np.arange(q["gid"].size, dtype=np.int64) for q in parts])[srt]
        # each rank's springs as it holds them (rank by rank, ``spring_rank_ptr``): an owned–ghost pair is on
        # both owners' lists, and the two copies may differ in the last bit (each rank sums its own terms)
        d["spring_keys"] = np.concatenate([q["spring_keys"] for q in parts])
        d["spring_xi"] = np.concatenate([q["spring_xi"] for q in parts])
        d["spring_rank_ptr"] = np.concatenate([[0], np.cumsum([q["spring_keys"].size for q in parts])])
        work = np.sum([q["work"] for q in parts], axis=0)
        d["guard"] = self._guard.copy()
        d["guard"][GUARD_WORK], d["guard"][GUARD_WORK_POS] = work
        d["wall_force"] = np.sum([q["wf"] for q in parts], axis=0)
        d["wall_force_sum"] = np.sum([q["wf_sum"] for q in parts], axis=0)
        d["rank.guard"] = np.array([q["guard"] for q in parts])
        d["rank.wall_force"] = np.array([q["wf"] for q in parts])
        d["rank.wall_force_sum"] = np.array([q["wf_sum"] for q in parts])
        d["rank.counters"] = np.array([q["counters"] for q in parts], dtype=np.int64)
        dom = self.domain
        d.update({"domain.lower": dom.lower, "domain.upper": dom.upper,
                  "domain.periodic": np.array(dom.periodic), "domain.wall_names": np.array(self._wall_names),
                  "domain.wall_points": self._wall_p.copy(), "domain.wall_normals": self._wall_n.copy(),
                  "domain.wall_active": self._wall_on.copy(), "gravity": self.gravity.copy(),
                  "time": self.time, "n_steps": self.n_steps, "n_rebuilds": self.n_rebuilds, "dt": self._dt,
                  "dt_safety": self.dt_safety, "skin": self.skin, "halo": self.halo, "n_ids": self._n_ids,
                  "bounds": self.bounds.copy(), "n_ranks": self.size,
                  "wall_force_steps": self._wf_steps, "energy_guard": int(self._energy_guard)})
        return d

    @classmethod
    def from_state_dict(cls, d: dict[str, Any] | None, comm: MPI.Comm | None = None, root: int = 0,
                        bounds: np.ndarray | None = None) -> DistributedSimulation:
        """Continue a :meth:`state_dict` (held by ``root``; None elsewhere) on the ranks of ``comm``.

        On as many ranks as wrote it (and ``bounds`` None) the layout of its last rebuild is restored and
        the run continues bit for bit (:attr:`restored_exactly` says that the owned orders came out as
        saved). Otherwise the slabs are balanced anew for this rank count unless ``bounds`` are given, and
        the run continues to round-off.

        Raises:
            ValueError: a dict of another format (on every rank).
        """
        comm = MPI.COMM_WORLD if comm is None else comm
        head = None
        if comm.Get_rank() == root:
            fmt = str(d.get("format", "")) if d is not None else ""
            head = {"error": None if fmt == DIST_FORMAT else f"not a DistributedSimulation state dict "
                    f"(format {fmt!r}; allowed {DIST_FORMAT!r})"}
            if head["error"] is None:
                head.update({k: v for k, v in d.items() if not k.startswith("grain.")
                             and k not in ("spring_keys", "spring_xi", "spring_rank_ptr")})
                head["has_layout"] = "grain.slot" in d and "bounds" in d
        head = comm.bcast(head, root=root)
        if head["error"] is not None:
            raise ValueError(head["error"])
        contact = ContactModel(**json.loads(str(head["contact"])))
        walls = [PlaneWall(str(nm), np.asarray(p), np.asarray(nr), bool(on)) for nm, p, nr, on in
                 zip(head["domain.wall_names"], head["domain.wall_points"], head["domain.wall_normals"],
                     head["domain.wall_active"], strict=True)]
        domain = Domain(np.asarray(head["domain.lower"]), np.asarray(head["domain.upper"]),
                        tuple(bool(p) for p in head["domain.periodic"]), walls)
        exact = bounds is None and bool(head.get("has_layout")) and int(head.get("n_ranks", -1)) == comm.size
        mine = comm.Get_rank() == root
        n = int(np.asarray(d["grain.gid"]).size) if mine else 0
        order = None
        if mine:
            # the exact layout: grains by (rank, slot), so that each rank receives its owned order of then
            order = (np.lexsort((np.asarray(d["grain.slot"]), np.asarray(d["grain.rank"]))) if exact
                     else np.arange(n))
        pick = (lambda k: np.asarray(d[f"grain.{k}"])[order]) if mine else None
        restore: dict[str, np.ndarray] = {}
        for k in VEC_FIELDS:
            restore[k] = pick(k) if mine else np.zeros((0, 3))
        for k in SCALAR_FIELDS:
            restore[k] = pick(k) if mine else np.zeros(0)
        restore["whist"] = pick("whist") if mine else np.zeros((0, len(walls), 3))
        keys = np.asarray(d["spring_keys"], dtype=np.int64) if mine else np.zeros(0, dtype=np.int64)
        xi = np.asarray(d["spring_xi"], dtype=np.float64).reshape(-1, 3) if mine else np.zeros((0, 3))
        own_springs = None
        if mine and "spring_rank_ptr" in d:
            ptr = np.asarray(d["spring_rank_ptr"], dtype=np.int64)
            own_springs = [(keys[ptr[q]:ptr[q + 1]], xi[ptr[q]:ptr[q + 1]]) for q in range(ptr.size - 1)]
        if exact:
            keys, xi = keys[:0], xi[:0]     # each rank gets its own springs after the construction
        elif own_springs is not None:
            keys, first = np.unique(keys, return_index=True)     # one spring per pair (the lower rank's)
            xi = xi[first]
        restore["spring_keys"], restore["spring_xi"] = keys, xi
        if exact:
            # the grains at the positions of the last rebuild (x_ref): distributed, cell-sorted (a stable
            # sort of the saved order) and listed as they were then; their positions of now follow them
            restore["x"] = restore["xref"].copy()
            restore[CARRIED_PREFIX + "x_now"] = pick("x_now") if mine else np.zeros((0, 3))
            bounds = np.asarray(head["bounds"], dtype=np.float64)
        state = ParticleState(restore["x"].copy(), restore["v"].copy(), restore["w"].copy(),
                              restore["rad"].copy(), restore["density"].copy())
        gid = np.asarray(d["grain.gid"], dtype=np.int64)[order] if mine else np.zeros(0, dtype=np.int64)
        expected = None
        if exact and mine:
            ranks = np.asarray(d["grain.rank"])[order]
            expected = [gid[ranks == q] for q in range(comm.size)]
        sim = cls(state, contact, domain, comm=comm, global_ids=gid[:n], gravity=head["gravity"],
                  dt=float(head["dt"]), dt_safety=float(head.get("dt_safety", 20.0)),
                  skin=float(head["skin"]), bounds=bounds, support=float(head["halo"]),
                  energy_guard=bool(int(head["energy_guard"])), _restore=restore)
        sim.time = float(head["time"])
        sim.n_steps = int(head["n_steps"])
        sim._wf_steps = int(head["wall_force_steps"])
        if exact:
            sim._restore_layout(head, comm.scatter(expected, root=root), comm.scatter(own_springs, root=root))
            return sim
        sim.restored_exactly = False
        sim.n_rebuilds = int(head["n_rebuilds"]) + 1
        sim._guard[:] = np.asarray(head["guard"])
        if comm.Get_rank() != root:
            sim._guard[GUARD_WORK] = sim._guard[GUARD_WORK_POS] = 0.0   # the root carries the work so far
            sim._wf[:] = sim._wf_sum[:] = 0.0
        else:
            sim._wf[:] = np.asarray(head["wall_force"])
            sim._wf_sum[:] = np.asarray(head["wall_force_sum"])
        return sim

    def _restore_layout(self, head: dict[str, Any], expected: np.ndarray,
                        springs: tuple[np.ndarray, np.ndarray]) -> None:
        """After the construction of an exact restart: positions, ghosts, springs and per-rank state."""
        n = self._n_own
        keys, xi = springs
        srt = np.argsort(keys, kind="stable")
        fill_history(self._start, self._nbr, self._gid, n, self._n_ids, np.ascontiguousarray(keys[srt]),
                     np.ascontiguousarray(xi[srt]), self._hist)
        self._x[:n] = self._carried.pop("x_now")
        # the ghosts as the last step left them: the owners' x, v*, ω* of now
        MPI.Request.Waitall(self._start_ghost_update())
        unpack_ghosts(self._recv, self._gorder, n, self._x, self._vpr, self._wpr)
        r = self.rank
        self._guard[:] = np.asarray(head["rank.guard"])[r]
        self._wf[:] = np.asarray(head["rank.wall_force"])[r]
        self._wf_sum[:] = np.asarray(head["rank.wall_force_sum"])[r]
        c = np.asarray(head["rank.counters"])[r]
        self.n_migrated, self.n_springs_migrated, self._v_edited = int(c[0]), int(c[1]), bool(c[2])
        self.n_rebuilds = int(head["n_rebuilds"])
        same = np.array_equal(self._gid[:n], np.asarray(expected))
        self.restored_exactly = bool(self.comm.allreduce(same, op=MPI.LAND))

    def load_state_dict(self, d: dict[str, Any] | None, root: int = 0) -> None:
        """Continue the run of a :meth:`state_dict` in this object (collective; ``d`` is read on ``root``).

        As :meth:`from_state_dict`, in place, so that whoever holds this object (a coupling) steps the
        restored run. The wall-time counters (:attr:`timers`) go on from this object's.
        """
        new = type(self).from_state_dict(d if self.rank == root else None, comm=self.comm, root=root)
        timers = self.timers
        self.__dict__.clear()
        self.__dict__.update(new.__dict__)
        self.timers = timers
