"""Particle state of the soft-sphere DEM: a structure of arrays (float64, C-contiguous).

The order of the particles in a :class:`ParticleState` is the caller's order and never changes: the
simulation sorts its own working copy by cell for memory locality and maps back through an index
array (see ``docs/dem.md``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["ParticleState"]


def _per_particle(name: str, a: np.ndarray | float, n: int) -> np.ndarray:
    """A scalar or an (n,) array as a fresh (n,) float64 array, with a clear error on a wrong length."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        got = f"length {arr.shape[0]}" if arr.ndim == 1 else f"shape {arr.shape}"
        raise ValueError(f"{name} has {got}; expected a scalar or length N = {n} (one per position in x)")
    return np.ascontiguousarray(arr).copy()


def _vec3(name: str, a: np.ndarray | None, n: int) -> np.ndarray:
    if a is None:
        return np.zeros((n, 3))
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if arr.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        i = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise ValueError(f"{name}[{i}] = {arr[i].tolist()} is not finite; allowed: finite values")
    return arr.copy()


class ParticleState:
    """Spheres with per-particle radius and density (SI units).

    Attributes:
        x: positions x_i, shape (N, 3) [m].
        v: velocities v_i, shape (N, 3) [m/s].
        omega: angular velocities ω_i, shape (N, 3) [rad/s].
        radius: radii r_i, shape (N,) [m].
        density: densities ρ_i, shape (N,) [kg/m³].
    """

    __slots__ = ("x", "v", "omega", "radius", "density")

    def __init__(
        self,
        x: np.ndarray,
        v: np.ndarray,
        omega: np.ndarray,
        radius: np.ndarray,
        density: np.ndarray,
    ) -> None:
        self.x = x
        self.v = v
        self.omega = omega
        self.radius = radius
        self.density = density

    @classmethod
    def from_arrays(
        cls,
        x: np.ndarray,
        radius: np.ndarray | float,
        density: np.ndarray | float,
        v: np.ndarray | None = None,
        omega: np.ndarray | None = None,
    ) -> ParticleState:
        """Build a validated state (copies the inputs).

        Args:
            x: positions, (N, 3) [m].
            radius: radii r_i > 0, (N,) or a scalar [m].
            density: densities ρ_i > 0, (N,) or a scalar [kg/m³].
            v: velocities, (N, 3) [m/s]; zero by default.
            omega: angular velocities, (N, 3) [rad/s]; zero by default.

        Raises:
            ValueError: on a wrong shape (a radius or density array whose length is not N), a non-finite
                value, a radius ≤ 0 or a density ≤ 0.
        """
        x_arr = np.asarray(x, dtype=np.float64)
        if x_arr.ndim != 2 or x_arr.shape[1] != 3:
            raise ValueError(f"x must have shape (N, 3), got {x_arr.shape}")
        n = x_arr.shape[0]
        x_arr = _vec3("x", x_arr, n)
        r = _per_particle("radius", radius, n)
        rho = _per_particle("density", density, n)
        bad = np.flatnonzero(~(r > 0.0) | ~np.isfinite(r))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"radius[{i}] = {float(r[i]):.6g} m is invalid; allowed range: 0 < radius < inf "
                f"({bad.size} particle(s) affected)"
            )
        bad = np.flatnonzero(~(rho > 0.0) | ~np.isfinite(rho))
        if bad.size:
            i = int(bad[0])
            raise ValueError(
                f"density[{i}] = {float(rho[i]):.6g} kg/m^3 is invalid; allowed range: 0 < density < inf "
                f"({bad.size} particle(s) affected)"
            )
        return cls(x_arr, _vec3("v", v, n), _vec3("omega", omega, n), r, rho)

    @property
    def n(self) -> int:
        """Number of particles N."""
        return int(self.radius.shape[0])

    def __len__(self) -> int:
        return self.n

    @property
    def volume(self) -> np.ndarray:
        """Volumes V_i = 4/3 π r_i³ [m³], shape (N,)."""
        return 4.0 / 3.0 * np.pi * self.radius**3

    @property
    def mass(self) -> np.ndarray:
        """Masses m_i = ρ_i V_i [kg], shape (N,)."""
        return self.density * self.volume

    @property
    def inertia(self) -> np.ndarray:
        """Moments of inertia I_i = 2/5 m_i r_i² [kg m²], shape (N,)."""
        return 0.4 * self.mass * self.radius**2

    def copy(self) -> ParticleState:
        """Deep copy."""
        return ParticleState(
            self.x.copy(), self.v.copy(), self.omega.copy(), self.radius.copy(), self.density.copy()
        )

    def save(self, path: str | Path) -> Path:
        """Write the state to an ``.npz`` file (exact round-trip of these five arrays with :meth:`load`).

        This is **not** a restart of a simulation: a new :class:`~dem.simulation.Simulation` built on the
        loaded state starts with no tangential springs and a fresh neighbour list, so a dense frictional
        run diverges from the uninterrupted one (measured in docs/dem.md). Use
        :meth:`dem.simulation.Simulation.save` / :meth:`~dem.simulation.Simulation.load` to restart.

        Args:
            path: file name; ``.npz`` is appended by numpy when missing.

        Returns:
            The path written.
        """
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_name(p.name + ".npz")
        np.savez(
            p, x=self.x, v=self.v, omega=self.omega, radius=self.radius, density=self.density
        )
        return p

    @classmethod
    def load(cls, path: str | Path) -> ParticleState:
        """Read a state written by :meth:`save` (validated like :meth:`from_arrays`)."""
        with np.load(Path(path)) as f:
            return cls.from_arrays(f["x"], f["radius"], f["density"], v=f["v"], omega=f["omega"])
