# # Dry granular collapse
#
# A column of glass beads, aspect ratio a = H_i/L_i = 0.5, L_i = 16 d long and L_z = 5 d deep (periodic
# spanwise), initial solid fraction φ_i = 0.58, is released at t = 0 by removing the gate at x = L_i and
# spreads over a floor of length L_x ≈ 3 L_i (seed §1.3, table 1, without the fluid). We follow the front
# X_f, the centre of mass (X_g, Y_g) and the energies until the deposit is at rest, and report the runout
# (X_f − L_i)/L_i and the spreading time T95·√(g/H_i) (docs/design.md §2).
#
# Usage: `python demos/dry_collapse.py [--out output/dry_collapse] [--quick]`; `make demo` runs it.

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

import dem
from dem.contact import ContactModel
from dem.diagnostics import CollapseGeometry, TimeSeriesRecorder, load_profiles, plot_collapse, t95
from dem.output import ParaViewWriter
from dem.packing import FLOOR_DENSITY_FACTOR, ColumnSpec, FixedGrains, floor_grains, prepare_column
from dem.simulation import Simulation
from dem.state import ParticleState
from dem.walls import Domain, PlaneWall

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--out", default="output/dry_collapse", help="output folder")
parser.add_argument("--quick", action="store_true",
                    help="reduced column (L_z = 3 d instead of 5 d) for tests")
parser.add_argument("--length", type=float, default=16.0, help="L_i/d (default 16)")
parser.add_argument("--depth", type=float, default=None, help="L_z/d (default 5, quick 3)")
parser.add_argument("--phi", type=float, default=0.58, help="initial solid fraction phi_i")
parser.add_argument("--seed", type=int, default=0, help="seed of the column preparation")
parser.add_argument("--cache", default=None, help="column cache folder (default ~/.cache/vansfem)")
parser.add_argument("--friction", type=float, default=0.5, help="friction mu_p (default 0.5)")
parser.add_argument("--max-time", type=float, default=30.0, help="cap of t sqrt(g/H_i)")
args = parser.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)
wall_start = time.perf_counter()

# ## Grains and contact law
#
# Soda-lime glass beads, d = 1 mm, ρ_p = 2500 kg/m³ (the dimensionless results do not depend on d once
# the stiffness is scaled as below). Normal restitution e = 0.97, measured for glass spheres by Foerster,
# Louge, Chang & Allia, Phys. Fluids 6, 1108 (1994). The same authors measured a sliding friction
# μ = 0.092 in fast binary collisions of clean beads; with it a column of spheres (no rolling resistance)
# cannot stand at φ_i = 0.58: its loosest rest state is φ_i ≈ 0.62 (measured with dem.packing). We use
# μ_p = 0.5, the particle friction of Silbert et al., Phys. Rev. E 64, 051302 (2001), the reference
# soft-sphere model of dense flows of spheres, with which φ_i = 0.58 is a rest state and lies near the
# loose/dense transition the seed (§3.2.1) reports for its columns. `--friction 0.092 --phi 0.62` runs the
# collisional value.
d = 1.0e-3
rho_p = 2500.0
g = 9.81
a = 0.5
length = args.length
depth = args.depth or (3.0 if args.quick else 5.0)
L_i = length * d
H_i = a * L_i
e = 0.97
mu_p = args.friction

# The grains are made much softer than glass (E ≈ 63 GPa would need Δt ~ 10⁻⁸ s): the linear stiffness is
# chosen so that a contact carrying the weight of the whole column over one grain's footprint,
# F = ρ_p φ_i g H_i d², overlaps by ε d with ε = 2·10⁻⁴; contacts on strong force chains (a few times
# the mean) stay below 10⁻³ d (measured in the prepared column: mean 1·10⁻⁴ d, largest 7.6·10⁻⁴ d), the
# rigid-grain limit in which the collapse no longer depends on k_n. Δt = t_c/20 (≈ 5 µs).
eps_overlap = 2.0e-4
k_n = rho_p * args.phi * g * H_i * d**2 / (eps_overlap * d)
contact = ContactModel(law="linear", stiffness_normal=k_n, restitution=e, friction=mu_p)
print(f"k_n = {k_n:.4g} N/m, e = {e}, mu_p = {mu_p}")

# ## The column
#
# `prepare_column` deposits the grains under gravity with a tuned preparation friction, cuts the bed at
# H_i, lets it come to rest with the run's own contact law, and measures φ_i at least 2 d from the walls
# and the surface (docs/dem.md). The column is cached: the second run starts here at once.
spec = ColumnSpec(aspect_ratio=a, length=length, depth=depth, phi=args.phi, diameter=d,
                  density=rho_p, seed=args.seed, gravity=g, rough_floor=True)
column = prepare_column(spec, contact, cache=args.cache or True, progress=print)
print(f"column: N = {column.n_particles}, phi_i = {column.phi:.4f}, Z = {column.coordination:.2f}, "
      f"mu_prep = {column.mu_prep:.3f}, prepared in {column.wall_time_s:.1f} s")

# ## Domain, rough floor and gate
#
# Floor y = 0, back wall x = 0, a far wall at L_x = 3 L_i, a lid high above the flow, periodic z; the
# gate is the plane x = L_i facing the column that `prepare_column` let the column come to rest against;
# it is lifted at t = 0, so the run starts with it inactive (the floor grains beyond L_i lie behind its
# plane, which an active wall would refuse). The floor is made rough by one layer of
# fixed grains (`floor_grains`, the same lattice the column was deposited on): on a bare plane, spheres
# without rolling resistance roll away for ever and the deposit never comes to rest. Heights are measured
# from the top of that layer, y_b = d.
L_x = 3.0 * L_i
y_b = spec.floor_height
L_y = y_b + 2.0 * H_i + 4 * d
gate = PlaneWall(name="gate", point=np.array([L_i, 0.0, 0.0]), normal=np.array([-1.0, 0.0, 0.0]),
                 active=False)
domain = Domain.box([0.0, 0.0, 0.0], [L_x, L_y, spec.L_z], periodic=(False, False, True),
                    extra_walls=(gate,))
x_floor, r_floor = floor_grains(L_x, spec.L_z, d)
n_floor = r_floor.size
state = ParticleState.from_arrays(
    np.vstack([x_floor, column.state.x]), np.concatenate([r_floor, column.state.radius]),
    np.concatenate([np.full(n_floor, rho_p * FLOOR_DENSITY_FACTOR), column.state.density]))
grains = np.arange(n_floor, state.n)  # the mobile grains: diagnostics are over these only
sim = Simulation(state, contact, domain, gravity=(0.0, -g, 0.0))
floor = FixedGrains(sim, np.arange(n_floor), np.array([0.0, -g, 0.0]))
print(f"{grains.size} grains on {n_floor} floor grains, dt = {sim.dt:.3e} s "
      f"(t_c = {sim.contact_time_min:.3e} s)")

# ## Time loop
#
# Diagnostics every 0.05 √(H_i/g) into `timeseries.csv` (flushed row by row), a ParaView frame every
# 0.25 √(H_i/g). The run stops when the front has not moved by more than d/10 over the last time unit and
# the kinetic energy of the connected pile is below 10⁻⁵ E_p⁰, after at least 2 time units, or at
# --max-time. (With e = 0.97 a few grains ejected ahead keep bouncing on the rough floor long after the
# deposit is still; they are not part of the pile and do not hold the run.)
geometry = CollapseGeometry(L_i=L_i, H_i=H_i, d=d, g=g, y_floor=y_b, L_x=L_x, L_z=spec.L_z)
t_unit = geometry.time_unit
steps_per_record = max(1, round(0.05 * t_unit / sim.dt))
records_per_frame = 5
recorder = TimeSeriesRecorder(out / "timeseries.csv", geometry, extra_columns=("contacts", "E_el"))
writer = ParaViewWriter(out / "paraview", "particles")
is_floor = (np.arange(state.n) < n_floor).astype(np.uint8)
mass0 = float(state.mass[grains].sum())


def record() -> dict:
    st = sim.state
    row = recorder.record(sim.time, st.x[grains], st.v[grains], st.omega[grains], st.radius[grains],
                          st.mass[grains], st.inertia[grains], step=sim.n_steps, contacts=sim.contacts(),
                          E_el=sim.elastic_energy())
    if len(recorder.rows) % records_per_frame == 1:
        writer.write_state(sim.time, st, fixed=is_floor)
    return row


row = record()
status = "at rest"
try:
    while True:
        sim.step(steps_per_record)
        floor.hold()
        row = record()
        if not math.isfinite(row["E_k"]):
            raise dem.SimulationUnstable(f"kinetic energy is {row['E_k']} at t = {sim.time:.4g} s")
        t_star = row["t_star"]
        back = [r for r in recorder.rows if r["t_star"] >= t_star - 1.0]
        front_still = (max(r["X_f"] for r in back) - min(r["X_f"] for r in back)) < 0.1 * d
        if t_star >= 2.0 and front_still and row["ek_pile_star"] < 1e-5:
            break
        if t_star >= args.max_time:
            status = f"stopped at t sqrt(g/H_i) = {args.max_time} (not at rest)"
            break
except dem.SimulationUnstable as exc:
    status = f"unstable: {exc}"
    print(f"the run went unstable and was stopped; everything written so far is kept: {exc}",
          file=sys.stderr)
recorder.close()
if not status.startswith("unstable"):
    writer.write_state(sim.time, sim.state, fixed=is_floor)

# ## Results
series = {k: np.array([r[k] for r in recorder.rows]) for k in recorder.rows[0]}
runout = float(series["runout"][-1])
T95 = t95(series["t"], series["X_f"], L_i) / t_unit
wall_time = time.perf_counter() - wall_start
print(f"runout (X_f - L_i)/L_i = {runout:.3f}, T95 sqrt(g/H_i) = {T95:.3f} ({status})")
plot_collapse(series, geometry, out / "collapse.png", profiles=load_profiles(recorder.profile_path),
              title=f"dry collapse, a = {a}, L_i/d = {length:g}, L_z/d = {depth:g}, "
                    f"phi_i = {column.phi:.3f}, e = {e}, mu_p = {mu_p}")
summary = {
    "runout": runout,
    "T95": T95,
    "n_particles": column.n_particles,
    "n_floor_grains": n_floor,
    "wall_time_s": wall_time,
    "status": status,
    "t_end_star": float(series["t_star"][-1]),
    "phi_i": column.phi,
    "coordination_i": column.coordination,
    "mu_prep": column.mu_prep,
    "n_steps": sim.n_steps,
    "dt": sim.dt,
    "parameters": {"a": a, "L_i/d": length, "L_z/d": depth, "L_x/L_i": 3.0, "d": d, "rho_p": rho_p,
                   "g": g, "restitution": e, "friction": mu_p, "k_n": k_n,
                   "k_t": contact.stiffness_tangential, "phi_target": args.phi, "seed": args.seed},
    "files": {"timeseries": "timeseries.csv", "profiles": recorder.profile_path.name,
              "plot": "collapse.png", "paraview": "paraview/particles.pvd"},
}
(out / "summary.json").write_text(json.dumps(summary, indent=2))
print(f"wrote {out}/summary.json, timeseries.csv, collapse.png, paraview/ ({len(writer.frames)} frames)"
      f" in {wall_time:.1f} s")

# ## Checks
#
# The deposit spread (positive runout); the grains lost potential energy and never held more kinetic and
# elastic energy than they had released, E_k + E_rot + E_el − E_el⁰ ≤ E_p⁰ − E_p (contacts only
# dissipate); every grain is still inside the domain (mass conserved: none lost through a wall); the run
# ended at rest.
assert status == "at rest", status
assert runout > 0.0, runout
assert series["ep_star"][-1] < 1.0, series["ep_star"][-1]
E_p0 = series["E_p"][0]
gained = series["E_k"] + series["E_rot"] + series["E_el"] - series["E_el"][0]
assert np.all(gained <= (E_p0 - series["E_p"]) + 1e-9 * E_p0), float(np.max(gained - E_p0 + series["E_p"]))
x_end = sim.state.x[grains]
assert x_end.shape[0] == column.n_particles and np.all(np.isfinite(x_end))
assert np.all((x_end[:, 0] > 0) & (x_end[:, 0] < L_x) & (x_end[:, 1] > 0) & (x_end[:, 1] < L_y))
assert abs(float(sim.state.mass[grains].sum()) - mass0) <= 1e-12 * mass0
