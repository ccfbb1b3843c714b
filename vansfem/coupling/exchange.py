"""The grains each mesh rank's projection needs, from the ranks of a distributed DEM (docs/coupling.md).

The distributed DEM (`dem.parallel.DistributedSimulation`) owns its grains by slabs along x; DOLFINx
partitions the mesh by its graph partitioner into parts that are not slabs. The projection of grain i onto
the mesh (φ = Σ_i V_i K_i, B, B_v) and its transpose, the kernel average ∫K_i f dx, need grain i on every
mesh rank whose owned cells its kernel support reaches. A **bounding-box exchange** provides them:

- each mesh rank's owned cells have a box; inflated by the kernel's reach (cutoff × σ per axis; not
  bounded along a periodic axis, whose images the projector adds itself), the boxes are gathered once;
- at each projection the DEM rank of grain i sends its centre and the per-grain columns to every rank
  whose box holds the centre (one ``Alltoallv``); a receiving rank keeps its *visitors* sorted by global id,
  so that it sums over grains in the order the replicated projection does;
- per-grain partial sums of the visitors (the kernel's normalisation Z_i, the kernel averages ũ_i) go back
  to the owner (the reverse ``Alltoallv``) and are summed there.

The DEM ranks and the mesh ranks are the ranks of one communicator (rank p holds slab p and mesh part p).

Checkpoints (vansfem/runs/checkpoint.py): the per-grain arrays of the owners are gathered on one rank by
global id (`gather_by_id`, the layout of the replicated run's arrays) and scattered back to the owners of a
restored run (`scatter_by_id`); the routing of the last projection is saved with the global ids of the
grains it sent (`GrainExchange.state_dict`), so that it is valid for the owners' order after the restore.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from mpi4py import MPI

__all__ = ["GrainExchange", "gather_by_id", "scatter_by_id"]


class GrainExchange:
    """Route owned grains to the mesh ranks whose kernel support they reach, and partial sums back.

    Args:
        comm: the communicator of the mesh and of the distributed DEM (the same ranks).
        box_lo: lower corner of this rank's owned cells (gdim,) [m] (+inf if it owns none).
        box_hi: upper corner (gdim,) [m] (−inf if it owns none).
        reach: the kernel's reach per axis (gdim,) [m]: a grain whose centre is farther than that from the
            box (along any axis) puts no weight on its cells.
        periodic: per axis, whether it is periodic (then the boxes are not bounded along it).

    Attributes:
        n_visitors: grains this rank received at the last :meth:`route`.
        visitor_ids: their global ids, sorted (n_visitors,).
        sent: grain copies this rank sent at the last route (to itself included).
    """

    def __init__(self, comm: MPI.Comm, box_lo: np.ndarray, box_hi: np.ndarray, reach: np.ndarray,
                 periodic: tuple[bool, ...]) -> None:
        lo = np.asarray(box_lo, dtype=float) - np.asarray(reach, dtype=float)
        hi = np.asarray(box_hi, dtype=float) + np.asarray(reach, dtype=float)
        for a, per in enumerate(periodic):
            if per:
                lo[a], hi[a] = -np.inf, np.inf
        self.comm = comm
        self.size = comm.Get_size()
        self.gdim = lo.size
        boxes = comm.allgather(np.concatenate([lo, hi]))
        self.lo = np.array([b[: self.gdim] for b in boxes])
        self.hi = np.array([b[self.gdim:] for b in boxes])
        self.n_owned = 0
        self.n_visitors = 0
        self.visitor_ids = np.zeros(0, dtype=np.int64)
        self.sent = 0
        self._send_ids = np.zeros(0, dtype=np.int64)

    def route(self, x: np.ndarray, ids: np.ndarray, columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Send each owned grain to the ranks that need it; return the visitors' (x, columns), id-sorted.

        Collective. Sets the routing that :meth:`to_owners` and :meth:`to_visitors` reverse and repeat.

        Args:
            x: owned centres (n_own, gdim) [m].
            ids: their global ids (n_own,).
            columns: per-grain values sent along (n_own, k).
        """
        n, gdim = x.shape[0], self.gdim
        inside = np.ones((n, self.size), dtype=bool)
        for a in range(gdim):
            inside &= (x[:, a: a + 1] >= self.lo[None, :, a]) & (x[:, a: a + 1] <= self.hi[None, :, a])
        dest, src = np.nonzero(inside.T)          # grouped by destination rank, grains in owned order
        counts = np.bincount(dest, minlength=self.size).astype(np.int64)
        self._send_idx = src
        self._send_ids = np.asarray(ids, dtype=np.int64).reshape(-1)[src]
        self._send_counts = counts
        self._recv_counts = np.empty(self.size, dtype=np.int64)
        self.comm.Alltoall(counts, self._recv_counts)
        self.n_owned = n
        self.sent = int(src.size)
        payload = np.column_stack([ids.astype(float), x, columns]) if n else np.zeros((0, 1 + gdim
                                                                                      + columns.shape[1]))
        got = self._alltoallv(np.ascontiguousarray(payload[src]), self._send_counts, self._recv_counts)
        vid = got[:, 0].astype(np.int64)
        # visitors in global-id order: the projection sums over them in the replicated run's order
        self._order = np.argsort(vid, kind="stable")
        got = got[self._order]
        self.visitor_ids = vid[self._order]
        self.n_visitors = int(vid.size)
        return np.ascontiguousarray(got[:, 1: 1 + gdim]), np.ascontiguousarray(got[:, 1 + gdim:])

    def _alltoallv(self, send: np.ndarray, scounts: np.ndarray, rcounts: np.ndarray) -> np.ndarray:
        k = send.shape[1]
        recv = np.empty((int(rcounts.sum()), k))
        sc, rc = scounts * k, rcounts * k
        sd = np.concatenate([[0], np.cumsum(sc)[:-1]])
        rd = np.concatenate([[0], np.cumsum(rc)[:-1]])
        self.comm.Alltoallv([np.ascontiguousarray(send, dtype=float).reshape(-1), (sc, sd), MPI.DOUBLE],
                            [recv.reshape(-1), (rc, rd), MPI.DOUBLE])
        return recv

    def to_owners(self, values: np.ndarray) -> np.ndarray:
        """Visitors' partial sums (n_visitors, k), summed on each grain's owner: (n_own, k). Collective."""
        v = _rows(values)
        back = np.empty_like(v)
        back[self._order] = v                     # the order they arrived in
        got = self._alltoallv(back, self._recv_counts, self._send_counts)
        out = np.zeros((self.n_owned, got.shape[1]))
        np.add.at(out, self._send_idx, got)
        return out

    def to_visitors(self, values: np.ndarray) -> np.ndarray:
        """Owned values (n_own, k) to every copy of the grain (n_visitors, k), id-sorted. Collective."""
        v = _rows(values)
        got = self._alltoallv(np.ascontiguousarray(v[self._send_idx]), self._send_counts, self._recv_counts)
        return got[self._order]

    def sum_over_ranks(self, values: np.ndarray) -> np.ndarray:
        """The sum over all copies of each grain, on every copy (n_visitors, k). Collective."""
        return self.to_visitors(self.to_owners(values))

    _ROUTING = ("send_ids", "send_counts", "recv_counts", "order", "visitor_ids")

    def state_dict(self) -> dict[str, Any]:
        """The routing of the last :meth:`route` on this rank (npz-storable), the sent grains by global id.

        What :meth:`to_owners` and :meth:`to_visitors` read before the next route: after a restore the
        kernel averages of the next step's start (φ_i) come back to the owners as in the uninterrupted run.
        """
        out: dict[str, Any] = {k: np.asarray(getattr(self, ("" if k == "visitor_ids" else "_") + k)).copy()
                               for k in self._ROUTING}
        out.update(n_owned=int(self.n_owned), n_visitors=int(self.n_visitors), sent=int(self.sent))
        return out

    def load_state_dict(self, d: dict[str, Any], owned_ids: np.ndarray) -> None:
        """Restore a :meth:`state_dict` for this rank's owned grains ``owned_ids`` (their order now).

        Raises:
            ValueError: a grain the saved routing sent is not owned here (another run or rank count).
        """
        owned = np.asarray(owned_ids, dtype=np.int64).reshape(-1)
        send_ids = np.asarray(d["send_ids"], dtype=np.int64).reshape(-1)
        srt = np.argsort(owned, kind="stable")
        pos, found = _lookup(owned[srt], send_ids)
        if owned.size != int(d["n_owned"]) or not found.all():
            raise ValueError(f"the saved grain routing does not match this rank's {owned.size} owned grains "
                             f"(saved for {int(d['n_owned'])})")
        self._send_idx = srt[pos] if send_ids.size else np.zeros(0, dtype=np.int64)
        self._send_ids = send_ids
        self._send_counts = np.asarray(d["send_counts"], dtype=np.int64)
        self._recv_counts = np.asarray(d["recv_counts"], dtype=np.int64)
        self._order = np.asarray(d["order"], dtype=np.int64)
        self.visitor_ids = np.asarray(d["visitor_ids"], dtype=np.int64)
        self.n_owned, self.n_visitors, self.sent = int(d["n_owned"]), int(d["n_visitors"]), int(d["sent"])


def gather_by_id(comm: MPI.Comm, ids: np.ndarray, arrays: dict[str, np.ndarray],
                 root: int = 0) -> dict[str, np.ndarray] | None:
    """Every rank's per-grain ``arrays`` (rows in the order of ``ids``) on ``root``, sorted by global id.

    Collective. Returns ``{"ids": sorted ids, name: rows in that order}`` on ``root``, None elsewhere:
    with the global ids 0 … N − 1 the layout of a replicated run's arrays. The root holds every grain
    while it writes a checkpoint; the other ranks never do.
    """
    parts = comm.gather((np.asarray(ids, dtype=np.int64).reshape(-1), arrays), root=root)
    if parts is None:
        return None
    gid = np.concatenate([p[0] for p in parts])
    srt = np.argsort(gid, kind="stable")
    out = {"ids": gid[srt]}
    for name in arrays:
        out[name] = np.concatenate([np.asarray(p[1][name]) for p in parts])[srt]
    return out


def scatter_by_id(comm: MPI.Comm, ids: np.ndarray, arrays: dict[str, np.ndarray] | None,
                  root: int = 0) -> dict[str, np.ndarray]:
    """The rows of ``arrays`` (held by ``root``, as `gather_by_id` returns them) for this rank's ``ids``.

    Collective; the inverse of `gather_by_id` for the owners of a restored run, in the order of their
    ``ids``. ``arrays`` must hold ``"ids"`` (sorted); other ranks pass None.

    Raises:
        ValueError: on every rank, when a rank asks for an id the root does not hold.
    """
    mine = np.asarray(ids, dtype=np.int64).reshape(-1)
    wanted = comm.gather(mine, root=root)
    parts: list[Any] | None = None
    if wanted is not None:
        saved = np.asarray(arrays["ids"], dtype=np.int64)
        parts = []
        for q, w in enumerate(wanted):
            pos, found = _lookup(saved, w)
            bad = np.flatnonzero(~found)
            if bad.size:
                parts = [f"grain {int(w[bad[0]])} of rank {q} is not among the {saved.size} saved grains"] \
                    * comm.Get_size()
                break
            parts.append({k: np.asarray(v)[pos] for k, v in arrays.items() if k != "ids"})
    got = comm.scatter(parts, root=root)
    if isinstance(got, str):
        raise ValueError(got)
    return got


def _lookup(sorted_ids: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The positions of ``wanted`` in ``sorted_ids`` and whether each is there (a valid index where not)."""
    pos = np.minimum(np.searchsorted(sorted_ids, wanted), max(sorted_ids.size - 1, 0))
    found = sorted_ids[pos] == wanted if sorted_ids.size else np.zeros(wanted.shape, dtype=bool)
    return pos, found


def _rows(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    return v[:, None] if v.ndim == 1 else v
