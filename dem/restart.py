"""Exact restart of a :class:`~dem.simulation.Simulation`: its whole state as a flat, npz-storable dict.

What makes the next steps bit-identical (docs/dem.md, "Restart"): besides positions, velocities, spins,
radii and densities, the explicit step carries the forces of the last evaluation, the predicted
velocities the dashpots saw, the tangential springs ξ of every pair (stored parallel to the neighbour
list, so the list itself, its reference positions and the cell order of the working copy come too),
the wall springs, the walls and the gate as the simulation last saw them and as the domain holds them
now, the external inputs, the counters, the time step and the energy guard. The DEM draws no random
numbers, so there is no generator state.

Keys: ``format``; ``contact`` (the ContactModel fields as JSON); ``domain.*`` (box, periodic axes and
the walls' names, points, normals, active flags); ``state.*`` (the caller's ParticleState, in the
caller's order, as it is now, edits included); ``work.*`` (the cell-sorted working copy and every
internal array, dtype kept); ``history_pairs`` (the caller indices (i, j) of each row of
``work.history``, the pair keys of the tangential springs); the scalars listed in :data:`SCALARS`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .contact import ContactModel
from .neighbours import CellGrid
from .state import ParticleState
from .walls import Domain, PlaneWall

if TYPE_CHECKING:
    from .simulation import Simulation

__all__ = ["FORMAT", "simulation_state", "restore_simulation", "new_from_state", "write_state", "read_state"]

FORMAT = "vansfem.dem.Simulation/1"

F8 = np.float64
# (key, attribute of the Simulation, dtype): the working copy and internal arrays, copied verbatim
WORK_ARRAYS: tuple[tuple[str, str, Any], ...] = (
    ("ids", "_ids", np.int64),
    ("x", "_x", F8), ("v", "_v", F8), ("omega", "_w", F8),
    ("v_predicted", "_vpr", F8), ("omega_predicted", "_wpr", F8),
    ("force", "_f", F8), ("torque", "_t", F8), ("x_ref", "_xref", F8),
    ("force_ext", "_fext", F8), ("torque_ext", "_text", F8), ("drag_velocity", "_udrag", F8),
    ("drag_coefficient", "_beta", F8), ("drag_impulse", "_jdrag", F8),
    ("radius", "_rad", F8), ("mass", "_mass", F8), ("inv_mass", "_inv_m", F8),
    ("inv_inertia", "_inv_i", F8),
    ("wall_history", "_whist", F8),
    ("list_start", "_start", np.int64), ("list_neighbours", "_nbr", np.int32), ("history", "_hist", F8),
    ("wall_list_particle", "_wp_i", np.int32), ("wall_list_wall", "_wp_w", np.int32),
    ("wall_force", "_wf", F8), ("wall_force_sum", "_wf_sum", F8), ("info", "_info", np.int64),
    ("guard", "_guard", F8), ("recheck", "_recheck", np.bool_),
    ("user_force", "_fext_user", F8), ("user_torque", "_text_user", F8),
    ("user_drag_coefficient", "_beta_user", F8), ("user_drag_velocity", "_udrag_user", F8),
    ("radius0", "_radius0", F8), ("density0", "_density0", F8),
    ("wall_point", "_wall_p", F8), ("wall_normal", "_wall_n", F8), ("wall_active", "_wall_on", np.bool_),
    ("lower", "_lower", F8), ("upper", "_upper", F8), ("box_length", "_box_len", F8),
    ("periodic", "_periodic", np.bool_), ("gravity", "gravity", F8),
)
# (key, attribute, type): scalars; None is stored as NaN for the optional user inputs
SCALARS: tuple[tuple[str, str, type], ...] = (
    ("time", "time", float), ("n_steps", "n_steps", int), ("n_rebuilds", "n_rebuilds", int),
    ("wall_force_steps", "_wf_steps", int), ("dt", "_dt", float), ("dt_user", "_dt_user", float),
    ("dt_safety", "dt_safety", float), ("skin", "skin", float), ("skin_user", "_skin_user", float),
    ("sort", "_sort", bool), ("has_ext", "_has_ext", bool), ("has_drag", "_has_drag", bool),
    ("contact_time_min", "contact_time_min", float), ("energy_guard", "_energy_guard", bool),
)
STATE_FIELDS = ("x", "v", "omega", "radius", "density")


def _contact_json(contact: ContactModel) -> str:
    return json.dumps(dataclasses.asdict(contact), sort_keys=True)


def _history_pairs(sim: Simulation) -> np.ndarray:
    rows = np.repeat(np.arange(sim._start.shape[0] - 1), np.diff(sim._start))
    return np.stack([sim._ids[rows], sim._ids[sim._nbr]], axis=1).astype(np.int64)


def simulation_state(sim: Simulation) -> dict[str, np.ndarray | float | int | str]:
    """The whole state of ``sim`` (copies), see the module docstring."""
    d: dict[str, np.ndarray | float | int | str] = {"format": FORMAT, "contact": _contact_json(sim.contact)}
    dom = sim.domain
    d["domain.lower"] = dom.lower.copy()
    d["domain.upper"] = dom.upper.copy()
    d["domain.periodic"] = np.array(dom.periodic, dtype=np.bool_)
    d["domain.wall_names"] = np.array([w.name for w in dom.walls], dtype=np.str_)
    d["domain.wall_points"] = np.array([w.point for w in dom.walls], dtype=F8).reshape(-1, 3)
    d["domain.wall_normals"] = np.array([w.normal for w in dom.walls], dtype=F8).reshape(-1, 3)
    d["domain.wall_active"] = np.array([bool(w.active) for w in dom.walls], dtype=np.bool_)
    for name in STATE_FIELDS:
        d[f"state.{name}"] = np.array(getattr(sim.state, name), dtype=F8, copy=True)
    for key, attr, dtype in WORK_ARRAYS:
        d[f"work.{key}"] = np.array(getattr(sim, attr), dtype=dtype, copy=True)
    d["work.grid_ncell"] = np.array(sim._grid.ncell, dtype=np.int64)
    d["work.grid_inv_h"] = np.array(sim._grid.inv_h, dtype=F8)
    d["grid_cutoff"] = float(sim._grid.cutoff)
    d["history_pairs"] = _history_pairs(sim)
    for key, attr, kind in SCALARS:
        value = getattr(sim, attr)
        d[key] = math.nan if value is None else kind(value)
    return d


def _scalar(d: dict[str, Any], key: str, kind: type) -> Any:
    value = d[key]
    if isinstance(value, np.ndarray):
        value = value.item()
    if kind is float:
        return float(value)
    return kind(value)


def _check_format(d: dict[str, Any]) -> None:
    missing = [k for k in ("format", "contact", "state.x", "work.x", "time") if k not in d]
    if missing:
        raise ValueError(f"not a Simulation state dict: keys {missing} are missing")
    fmt = str(d["format"])
    if fmt != FORMAT:
        raise ValueError(f"state dict format {fmt!r} is not supported; allowed: {FORMAT!r}")


def _check_compatible(sim: Simulation, d: dict[str, Any]) -> None:
    """The dict comes from a Simulation with the same contact law, box and walls (names) and N."""
    saved = json.loads(str(d["contact"]))
    mine = json.loads(_contact_json(sim.contact))
    diff = sorted(k for k in set(saved) | set(mine) if saved.get(k) != mine.get(k))
    if diff:
        raise ValueError(f"the state dict was written with another contact law: fields {diff} differ "
                         f"(saved {[saved.get(k) for k in diff]}, here {[mine.get(k) for k in diff]})")
    dom = sim.domain
    if not (np.array_equal(dom.lower, d["domain.lower"]) and np.array_equal(dom.upper, d["domain.upper"])
            and tuple(bool(p) for p in d["domain.periodic"]) == tuple(dom.periodic)):
        raise ValueError("the state dict was written for another domain box: lower/upper/periodic differ "
                         f"(saved {np.asarray(d['domain.lower']).tolist()}, "
                         f"{np.asarray(d['domain.upper']).tolist()}; here {dom.lower.tolist()}, "
                         f"{dom.upper.tolist()})")
    names = [str(n) for n in np.asarray(d["domain.wall_names"]).reshape(-1)]
    if names != [w.name for w in dom.walls]:
        raise ValueError(f"the state dict was written with the walls {names}; this domain has "
                         f"{[w.name for w in dom.walls]}")
    n_saved = np.asarray(d["state.x"]).shape[0]
    if n_saved != sim.state.n:
        raise ValueError(f"the state dict holds N = {n_saved} particles; this Simulation has N = "
                         f"{sim.state.n}")


def restore_simulation(sim: Simulation, d: dict[str, Any]) -> None:
    """Overwrite every piece of state of ``sim`` from ``d`` (a :func:`simulation_state` dict).

    The caller's ParticleState arrays are written in place when their shapes match; the domain's walls
    get back their points, normals and active flags (the gate state).
    """
    _check_format(d)
    _check_compatible(sim, d)
    for w, p, nrm, on in zip(sim.domain.walls, d["domain.wall_points"], d["domain.wall_normals"],
                             d["domain.wall_active"], strict=True):
        w.point = np.array(p, dtype=F8)
        w.normal = np.array(nrm, dtype=F8)  # verbatim: renormalising could change the last bit
        w.active = bool(on)
    st = sim.state
    for name in STATE_FIELDS:
        src = np.asarray(d[f"state.{name}"], dtype=F8)
        cur = getattr(st, name)
        if isinstance(cur, np.ndarray) and cur.shape == src.shape and cur.dtype == F8 and cur.flags.writeable:
            cur[...] = src
        else:
            setattr(st, name, np.array(src, copy=True))
    for key, attr, dtype in WORK_ARRAYS:
        setattr(sim, attr, np.array(d[f"work.{key}"], dtype=dtype, copy=True, order="C"))
    sim._grid = CellGrid(np.array(d["work.grid_ncell"], dtype=np.int64, copy=True),
                         np.array(d["work.grid_inv_h"], dtype=F8, copy=True),
                         _scalar(d, "grid_cutoff", float))
    for key, attr, kind in SCALARS:
        value = _scalar(d, key, kind)
        if attr in ("_dt_user", "_skin_user") and math.isnan(value):
            value = None
        setattr(sim, attr, value)
    sim._n_walls = len(sim.domain.walls)
    sim._wall_names = [w.name for w in sim.domain.walls]
    sim._cp = sim.contact.kernel_parameters()
    sim._moved = np.zeros(sim._x.shape[0], dtype=np.bool_)
    if "history_pairs" in d and not np.array_equal(_history_pairs(sim), np.asarray(d["history_pairs"])):
        raise ValueError("state dict is inconsistent: history_pairs does not match the neighbour list")


def new_from_state(cls: type[Simulation], d: dict[str, Any]) -> Simulation:
    """A new Simulation (with its own ContactModel, Domain and ParticleState) restored from ``d``."""
    _check_format(d)
    contact = ContactModel(**json.loads(str(d["contact"])))
    names = [str(n) for n in np.asarray(d["domain.wall_names"]).reshape(-1)]
    walls = [PlaneWall(n, np.asarray(p), np.asarray(nrm), bool(on)) for n, p, nrm, on in
             zip(names, d["domain.wall_points"], d["domain.wall_normals"], d["domain.wall_active"],
                 strict=True)]
    domain = Domain(np.asarray(d["domain.lower"]), np.asarray(d["domain.upper"]),
                    tuple(bool(p) for p in d["domain.periodic"]), walls)
    state = ParticleState(*(np.array(d[f"state.{k}"], dtype=F8, copy=True) for k in STATE_FIELDS))
    sim = cls.__new__(cls)
    sim.state = state
    sim.contact = contact
    sim.domain = domain
    restore_simulation(sim, d)
    return sim


def write_state(path: str | os.PathLike, d: dict[str, Any]) -> Path:
    """Write a state dict to ``path`` (``.npz`` appended when missing) atomically.

    The file is written to ``<path>.tmp`` in the same folder, flushed to disk, then renamed over
    ``path`` (``os.replace``): a reader never sees a half-written checkpoint.
    """
    p = Path(path)
    if p.suffix != ".npz":
        p = p.with_name(p.name + ".npz")
    tmp = p.with_name(p.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **d)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()
    return p


def read_state(path: str | os.PathLike) -> dict[str, Any]:
    """Read a state dict written by :func:`write_state` (no pickles).

    Raises:
        ValueError: the file is not a readable Simulation checkpoint (names the file).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no Simulation checkpoint at {p}")
    try:
        with np.load(p, allow_pickle=False) as f:
            d = {k: f[k] for k in f.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{p} is not a readable Simulation checkpoint ({type(exc).__name__}: {exc}); "
                         "write a new one with Simulation.save") from None
    _check_format(d)
    for k, v in list(d.items()):
        if v.ndim == 0 and v.dtype.kind in "U":
            d[k] = str(v)
    return d
