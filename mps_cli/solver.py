"""One time step of the improved MPS (Zhang & Wan 2012, eq. 9-17). No file I/O, never sees TOML.

    u*   = u^n + dt (nu lap u^n + g)                  explicit viscosity and gravity (eq. 9)
    r*   = r^n + dt u*                                (eq. 10)
    walls and dummies take the tank pose at t^{n+1}
    n*, F, surface flags at r*                        (eq. 6, 15-17)
    lap p^{n+1} = mixed source of eq. 14              pressure Poisson equation
    u^{n+1} = u* - dt/rho grad p^{n+1}                (eq. 12)
    r^{n+1} = r^n + dt u^{n+1} = r* + dt (u^{n+1} - u*)   (eq. 13)

The neighbour list is built once per step at r^n with the Laplacian radius; the operators at r*
recompute distances, so a pair that comes within r_e during the explicit move is only missed if it
was farther than the Laplacian radius (4 l0) before it, far beyond one step's travel.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mps_cli import motion
from mps_cli.case import Case
from mps_cli.neighbors import NeighborList, find_neighbors
from mps_cli.operators import (
    GRADIENTS,
    KERNELS,
    SURFACE_TESTS,
    classify_surface,
    collision_guard,
    density_surface_divergence,
    gradient,
    laplacian_vector,
)
from mps_cli.particles import DUMMY, FLUID, WALL, Particles

if TYPE_CHECKING:
    from mps_cli.geometry import LatticeConstants
from mps_cli.ppe import SOLVERS, PressureSolver, build_matrix, compressibility_kappa, source_vector

PHASES = ("neighbors", "explicit", "density_surface", "ppe_assembly", "ppe_solve", "correction")


class SimulationError(RuntimeError):
    """The simulation cannot go on (NaN, a particle left the tank, the PPE did not converge)."""


@dataclass(frozen=True)
class StepStats:
    time: float  # s, time at the end of the step
    dt: float
    cg_iterations: int
    residual: float
    max_courant: float  # max |u| dt / l0 over fluid particles
    n_surface: int  # fluid particles flagged as free surface
    volume_ratio: float  # mean n*/n0 of the interior (non-surface) fluid particles
    hierarchy_rebuilt: bool
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per phase


@dataclass(frozen=True)
class MethodScalars:
    """The case's method choices as the integer codes and SI scalars the kernels take."""

    kernel: int
    gradient: int
    surface_test: int
    re_pnd: float  # m
    re_laplacian: float  # m
    gamma: float
    alpha: float
    beta: float
    beta_low: float
    collision_distance: float  # m
    collision_restitution: float

    @classmethod
    def from_case(cls, case: Case) -> MethodScalars:
        m, l0 = case.method, case.particles.spacing
        return cls(
            kernel=KERNELS[m.kernel],
            gradient=GRADIENTS[m.gradient],
            surface_test=SURFACE_TESTS[m.surface],
            re_pnd=m.re_pnd * l0,
            re_laplacian=m.re_laplacian * l0,
            gamma=m.gamma,
            alpha=m.alpha,
            beta=m.beta,
            beta_low=m.beta_low,
            collision_distance=m.collision_distance * l0,
            collision_restitution=m.collision_restitution,
        )


def nearest_wall(particles: Particles) -> np.ndarray:
    """For every dummy particle, the index of the nearest wall particle (tank frame, fixed)."""
    walls = np.flatnonzero(particles.kind == WALL)
    dummies = np.flatnonzero(particles.kind == DUMMY)
    if len(dummies) == 0:
        return np.zeros(0, dtype=np.int64)
    wall_xy = particles.body_position[walls]
    nearest = np.empty(len(dummies), dtype=np.int64)
    for chunk in range(0, len(dummies), 512):
        d = particles.body_position[dummies[chunk : chunk + 512]]
        distance = ((d[:, None, :] - wall_xy[None, :, :]) ** 2).sum(axis=2)
        nearest[chunk : chunk + 512] = walls[np.argmin(distance, axis=1)]
    return nearest


class Solver:
    """Advances the particles of one case in time; `step()` does one step and returns its stats."""

    def __init__(self, case: Case, particles: Particles, constants: LatticeConstants):
        self.case = case
        self.particles = particles
        self.scalars = MethodScalars.from_case(case)
        self.constants = constants
        kind = particles.kind
        self.n_fluid = int(np.count_nonzero(kind == FLUID))
        self.n_active = int(np.count_nonzero(kind != DUMMY))  # fluid and wall: the PPE unknowns
        if not (np.all(kind[: self.n_fluid] == FLUID) and np.all(kind[self.n_fluid : self.n_active] == WALL)):
            raise ValueError("particles must be ordered fluid, wall, dummy")
        self.dummies = np.arange(self.n_active, particles.count)
        self.dummy_wall = nearest_wall(particles)
        self.time = 0.0
        self.steps = 0
        self.dt = case.dt
        self.gravity = np.array([0.0, -case.fluid.gravity])
        engine = SOLVERS[case.solver.engine]
        solver_settings = case.solver
        self.ppe: PressureSolver = engine(
            solver_settings.tolerance, solver_settings.max_iterations, solver_settings.hierarchy_reuse
        )
        self.neighbors: NeighborList | None = None
        self._bounds = self._tank_bounds()
        self.wall_guard = case.method.wall_guard * case.particles.spacing
        self.kappa = compressibility_kappa(case.method.sound_speed, constants.n0_laplacian, constants.lam, self.dt)
        self._place_tank(0.0)

    # ---- helpers ----

    def _tank_bounds(self) -> tuple[float, float, float, float]:
        """The region (tank coordinates) a fluid particle may occupy: inside the outermost layer."""
        tank, layers = self.case.tank, self.case.particles.wall_layers + self.case.particles.dummy_layers
        margin = layers * self.case.particles.spacing
        top = tank.height + margin if tank.closed else 2.0 * tank.height + margin
        return (-margin, tank.length + margin, -margin, top)

    def _place_tank(self, t: float) -> motion.TankState:
        """Put wall and dummy particles at the tank pose of time t, with the tank's velocity."""
        state = motion.tank_state(self.case, t)
        p = self.particles
        body = p.body_position[self.n_fluid :]
        p.position[self.n_fluid :] = motion.to_inertial(body, state)
        p.velocity[self.n_fluid :] = motion.rigid_velocity(p.position[self.n_fluid :], state)
        self.tank = state
        return state

    def _dummy_pressure(self) -> None:
        """Pressure of dummy particles as the gradient sees it (method.dummy_pressure)."""
        p = self.particles
        choice = self.case.method.dummy_pressure
        if choice == "zero" or len(self.dummies) == 0:
            p.pressure[self.dummies] = 0.0
            return
        wall_p = p.pressure[self.dummy_wall]
        if choice == "hydrostatic":
            # Extend the wall's pressure by rho g times the depth of the dummy below it, where wet.
            drop = p.position[self.dummy_wall, 1] - p.position[self.dummies, 1]
            extra = self.case.fluid.density * self.case.fluid.gravity * drop
            wall_p = np.where(wall_p > 0.0, np.maximum(wall_p + extra, 0.0), 0.0)
        p.pressure[self.dummies] = wall_p

    # ---- the step ----

    def step(self) -> StepStats:
        p, s, c = self.particles, self.scalars, self.constants
        nf, m, dt = self.n_fluid, self.n_active, self.dt
        pos, vel = p.position, p.velocity
        seconds: dict[str, float] = {}
        clock = time.perf_counter()

        def lap(phase: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            seconds[phase] = now - clock
            clock = now

        nl = find_neighbors(pos, m, s.re_laplacian)
        self.neighbors = nl
        lap("neighbors")

        # Explicit viscosity and gravity on fluid particles (eq. 9-10).
        nu = self.case.fluid.viscosity
        if nu > 0.0:
            visc = laplacian_vector(
                pos, vel, nl.offsets, nl.indices, nf, s.kernel, s.re_laplacian, c.n0_laplacian, c.lam
            )
            vel[:nf] += dt * (nu * visc + self.gravity)
        else:
            vel[:nf] += dt * self.gravity
        pos[:nf] += dt * vel[:nf]
        self._place_tank(self.time + dt)
        lap("explicit")

        # Number density, surface flags and velocity divergence at r* (eq. 6, 14-17).
        n_star, f, div_star, count = density_surface_divergence(
            pos, vel, nl.offsets, nl.indices, m, s.kernel, s.re_pnd, c.n0
        )
        surface = classify_surface(
            n_star, f, count, m, s.surface_test, c.n0, s.alpha, s.beta, s.beta_low, self.case.method.min_neighbors
        )
        lap("density_surface")

        matrix = build_matrix(
            pos,
            nl.offsets,
            nl.indices,
            m,
            surface,
            s.kernel,
            s.re_laplacian,
            self.kappa,
            c.n0_laplacian,
        )
        b = source_vector(
            n_star,
            div_star,
            p.pressure,
            surface,
            m,
            c.n0,
            c.n0_laplacian,
            c.lam,
            self.case.fluid.density,
            dt,
            s.gamma,
            self.kappa,
        )
        x0 = np.where(surface, 0.0, p.pressure[:m])
        lap("ppe_assembly")

        pressure, stats = self.ppe.solve(matrix, b, x0)
        lap("ppe_solve")
        if not stats.converged:
            raise SimulationError(
                f"the pressure equation did not converge at t = {self.time + dt:.5f} s "
                f"(relative residual {stats.residual:.2e} after {stats.iterations} CG iterations, "
                f"tolerance {self.ppe.tolerance:.1e})"
            )
        if self.case.method.clamp_negative:
            np.maximum(pressure, 0.0, out=pressure)
        p.pressure[:m] = pressure
        p.surface[:m] = surface
        self._dummy_pressure()

        # Pressure correction of fluid particles (eq. 12-13).
        grad = gradient(pos, p.pressure, nl.offsets, nl.indices, nf, s.kernel, s.re_pnd, c.n0, s.gradient)
        dv = -dt / self.case.fluid.density * grad
        if s.collision_distance > 0.0:
            vel[:nf] += dv
            pos[:nf] += dt * dv
            dv = collision_guard(
                pos, vel, p.kind, nl.offsets, nl.indices, nf, s.collision_distance, s.collision_restitution, FLUID
            )
        vel[:nf] += dv
        pos[:nf] += dt * dv
        if self.wall_guard > 0.0:
            self._guard_walls()
        lap("correction")

        self.time += dt
        self.steps += 1
        self._check_state()
        speed = np.sqrt((vel[:nf] ** 2).sum(axis=1))
        courant = float(speed.max() * dt / self.case.particles.spacing) if nf else 0.0
        if courant > self.case.solver.courant_limit:
            i = int(np.argmax(speed))
            raise SimulationError(
                f"fluid particle {i} moves {speed[i]:.3g} m/s at t = {self.time:.5f} s, "
                f"{courant:.2f} spacings per step (solver.courant_limit = {self.case.solver.courant_limit})"
            )
        interior = ~surface[:nf]
        volume = float(n_star[:nf][interior].mean() / c.n0) if interior.any() else math.nan
        return StepStats(
            time=self.time,
            dt=dt,
            cg_iterations=stats.iterations,
            residual=stats.residual,
            max_courant=courant,
            n_surface=int(np.count_nonzero(surface[:nf])),
            volume_ratio=volume,
            hierarchy_rebuilt=stats.rebuilt,
            seconds=seconds,
        )

    def _guard_walls(self) -> None:
        """Keep fluid particles off the wall lines of the (rectangular) tank.

        The pair collision guard cannot stop a particle that falls straight into the gap between
        two wall particles: it approaches neither of them along their line of centres. Any fluid
        particle closer than `wall_guard` to a wall line (tank frame) is put back at that distance
        and the outward part of its velocity relative to the tank is reversed with the collision
        restitution.
        """
        nf, g = self.n_fluid, self.wall_guard
        p, tank, state = self.particles, self.case.tank, self.tank
        local = motion.to_tank(p.position[:nf], state)
        low = np.array([g, g])
        high = np.array([tank.length - g, tank.height - g if tank.closed else np.inf])
        outside = np.any((local < low) | (local > high), axis=1)
        if not outside.any():
            return
        index = np.flatnonzero(outside)
        b = local[index]
        wall_velocity = motion.rigid_velocity(p.position[index], state)
        cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
        rotate_in = np.array([[cos_a, sin_a], [-sin_a, cos_a]])  # inertial -> tank axes
        relative = (p.velocity[index] - wall_velocity) @ rotate_in.T
        e = self.case.method.collision_restitution
        for axis in (0, 1):
            below, above = b[:, axis] < low[axis], b[:, axis] > high[axis]
            relative[below & (relative[:, axis] < 0), axis] *= -e
            relative[above & (relative[:, axis] > 0), axis] *= -e
        b = np.clip(b, low, high)
        p.position[index] = motion.to_inertial(b, state)
        p.velocity[index] = wall_velocity + relative @ rotate_in

    def _check_state(self) -> None:
        nf = self.n_fluid
        pos = self.particles.position[:nf]
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(self.particles.velocity[:nf]))):
            raise SimulationError(f"particle positions or velocities became NaN at t = {self.time:.5f} s")
        local = motion.to_tank(pos, self.tank)
        x0, x1, y0, y1 = self._bounds
        outside = (local[:, 0] < x0) | (local[:, 0] > x1) | (local[:, 1] < y0) | (local[:, 1] > y1)
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise SimulationError(
                f"fluid particle {i} left the tank at t = {self.time:.5f} s "
                f"(tank coordinates {local[i, 0]:.4f}, {local[i, 1]:.4f} m; {int(outside.sum())} outside in all)"
            )
