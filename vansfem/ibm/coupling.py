"""IBM/DEM: the resolved fluid (vansfem.ibm.fluid) and the soft-sphere DEM (dem), one fluid step at a time.

One step t^n → t^{n+1} (Δt_f = n_sub Δt_DEM):

1. the hydrodynamic force and torque of (1.4)–(1.5) from the previous fluid step are split into their
   stiff penalty part, linear in the grain's velocity (vansfem.ibm.fluid.IBMFlow.penalty_drag),
   β_j (u_j − v_j) and γ_j (ω_j^f − ω_j), and the rest (the rate term ρ d/dt ∫_{V_j} u, buoyancy,
   the non-isotropic remainder), held constant;
2. the DEM advances n_sub steps with the rest as external force/torque and β_j, u_j as its implicit
   drag (docs/design.md §3) — solid contacts, walls, gravity; then the spins relax implicitly over Δt_f,
   ω ← (ω + Δt_f (γ/I) ω^f) / (1 + Δt_f γ/I) (the DEM has no implicit angular drag);
3. the indicator is rebuilt at the new positions with the new velocities and spins;
4. the fluid advances one step with the implicit penalised forcing; F_j, T_j are evaluated.

With the direct forcing (``flow.forcing == "direct"``) F_j, T_j are explicit as a whole (no split), and the
first sub-cycle sees the fluid's force at its initial state (the buoyancy of a fluid at rest) instead of
zero.

Without the split, the explicit force would be unstable as soon as ρV Δt_f/(m_p τ) > 2, i.e. for any
strong penalty τ ≪ Δt_f; with it, the coupling is the explicit (staggered) one of direct-forcing IBM
(Uhlmann 2005; Kempe & Fröhlich 2012) for the rest, whose rate term keeps it stable for ρ_p/ρ_f > 1
(seed: r² = 2.56). The DEM applies the full weight m_j g; F_j carries the buoyancy −ρ V_j^α g.
"""

from __future__ import annotations

import numpy as np

from vansfem.ibm.fluid import IBMFlow

__all__ = ["IBMDEMCoupling"]


class IBMDEMCoupling:
    """Join an `IBMFlow` (3D) and a `dem.Simulation` over the same grains.

    Args:
        flow: the fluid with its indicator (3D mesh).
        sim: the DEM; its time step is set to Δt_f / substeps (validated against t_c/5 by dem).
        substeps: DEM steps per fluid step, ≥ 1.
    """

    def __init__(self, flow: IBMFlow, sim, substeps: int = 1) -> None:
        if flow.gdim != 3:
            raise ValueError(f"flow mesh dimension = {flow.gdim} is out of range: IBM/DEM needs 3")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps = {substeps!r} is out of range: allowed integers >= 1")
        self.flow = flow
        self.sim = sim
        self.substeps = int(substeps)
        sim.dt = flow.dt / self.substeps
        n = sim.state.x.shape[0]
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.time = 0.0
        self.steps = 0
        self._place()
        if flow.forcing == "direct":
            # the fluid's force at its initial state (at rest, hydrostatic p⁰, f_h = 0): the buoyancy
            # −ρ V_j^α g, so that the first sub-cycle does not load the contacts with the full weight (an
            # impulse that rings a packed column at rest, docs/ibm.md §3); the penalty keeps the zero start
            self.force, self.torque = flow.hydrodynamic_forces(include_rate=False)

    def _place(self) -> None:
        s = self.sim.state
        self.flow.set_grains(s.x, s.radius, s.v, s.omega)

    def step(self) -> None:
        """Advance one fluid step (and `substeps` DEM steps)."""
        s = self.sim.state
        if self.steps == 0 or self.flow.forcing == "direct":
            # direct forcing: F_j, T_j are explicit in the grain velocity (Uhlmann 2005), no stiff split
            self.sim.set_external(force=self.force, torque=self.torque)
            beta = None
        else:
            pd = self.flow.penalty_drag()
            beta, gamma = pd["beta"], pd["gamma"]
            f_rest = self.force - beta[:, None] * (pd["u"] - pd["v_used"])
            t_rest = self.torque - gamma[:, None] * (pd["omega"] - pd["omega_used"])
            self.sim.set_external(force=f_rest, torque=t_rest, drag_coefficient=beta, drag_velocity=pd["u"])
        self.sim.step(self.substeps)
        if beta is not None:
            k = self.flow.dt * gamma / s.inertia
            s.omega[:] = (s.omega + k[:, None] * pd["omega"]) / (1.0 + k[:, None])
        self._place()
        self.flow.step()
        self.force, self.torque = self.flow.hydrodynamic_forces()
        self.time += self.flow.dt
        self.steps += 1

    # -- checkpoint and restart (vansfem.runs.checkpoint) -------------------------------------------
    def state_dict(self) -> dict:
        """The coupling's and the flow's state (this rank's arrays; the DEM is saved on its own).

        The forces F_j, T_j of the last fluid step (the next sub-cycle's explicit rest), time, steps, and
        `IBMFlow.state_dict` under ``flow.``.
        """
        out = {f"flow.{k}": v for k, v in self.flow.state_dict().items()}
        out.update(force=self.force.copy(), torque=self.torque.copy(), time=float(self.time),
                   steps=int(self.steps))
        return out

    def load_state_dict(self, d: dict) -> None:
        """Restore a :meth:`state_dict` (after the DEM's: the indicator takes the grains' radii from it)."""
        self.flow.load_state_dict({k[5:]: v for k, v in d.items() if k.startswith("flow.")},
                                  radius=self.sim.state.radius)
        self.force = np.array(d["force"], dtype=float)
        self.torque = np.array(d["torque"], dtype=float)
        self.time = float(d["time"])
        self.steps = int(d["steps"])
