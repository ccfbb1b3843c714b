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
"""

from __future__ import annotations

import numpy as np
from mpi4py import MPI

__all__ = ["GrainExchange"]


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


def _rows(values: np.ndarray) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    return v[:, None] if v.ndim == 1 else v
