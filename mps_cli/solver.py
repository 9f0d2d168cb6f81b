"""One time step of the MPS method (Zhang & Wan 2012, eq. 9-17, and the consistent variants of
DESIGN.md section 1b). No file I/O, never sees TOML.

    dt   chosen from a Courant, force, viscous (and, for the sum gradients, pressure) condition,
         or fixed by the case
    u*   = u^n + dt (nu lap u^n + g)                  explicit viscosity and gravity (eq. 9)
    r*   = r^n + dt u*                                (eq. 10)
    walls and dummies take the tank pose at t^{n+1}
    n*, F, surface flags and div u* at r*             (eq. 6, 15-17)
    lap p^{n+1} = mixed source of eq. 14              pressure Poisson equation
    u^{n+1} = u* - dt/rho grad p^{n+1}                (eq. 12)
    r^{n+1} = r^n + dt u^{n+1} = r* + dt (u^{n+1} - u*)   (eq. 13), then particle shifting

The neighbour list is built once per step at r^n, with a radius of the largest kernel radius plus
a skin of half a spacing, so that a pair that comes within r_e during the explicit move is still
in it. A fluid particle that leaves the domain leaves the computation: it keeps its last position,
is no longer anyone's neighbour, and its escape time is recorded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numba import prange

from mps_cli import motion
from mps_cli.case import Case
from mps_cli.jit import compiled
from mps_cli.neighbors import ROW_CAPACITY, NeighborList, find_neighbors, neighbors_within, separation_change
from mps_cli.operators import (
    GRADIENTS,
    KERNELS,
    SURFACE_TESTS,
    classify_surface,
    collision_guard,
    corrected_gradient,
    density_surface_divergence,
    gradient,
    next_to_free_surface,
    pair_weights,
    shifting_displacement,
    viscous_acceleration,
)
from mps_cli.particles import DUMMY, FLUID, WALL, Particles
from mps_cli.ppe import (
    SOLVERS,
    Matrix,
    PressureSolver,
    build_matrix,
    compressibility_kappa,
    neumann_ghost_term,
    source_vector,
)
from mps_cli.updates import (
    add_velocity_change,
    advance_explicit,
    dry_boundary,
    dummy_pressures,
    fastest_speeds,
    interior_volume,
    largest_active,
    largest_force,
    outside_box,
    place_rigid,
    predict_walls,
    survey_fluid,
    wall_gradient,
)

if TYPE_CHECKING:
    from mps_cli.geometry import LatticeConstants

# ppe_setup: the AMG hierarchy, set up when solver.hierarchy_worth or solver.hierarchy_reuse says (its mean is
# its cost per step)
PHASES = ("neighbors", "explicit", "density_surface", "ppe_assembly", "ppe_setup", "ppe_solve", "correction")

NEIGHBOR_SKIN = 0.5  # l0 beyond the largest kernel radius: the list is kept while no pair moved this much
VISCOUS_LIMIT = 0.125  # dt <= 0.125 l0^2 / nu, the explicit viscous step's stability bound
STEP_COLLAPSE = 1e-3  # an adaptive step below this share of the gravity-limited one stops the run
BLOWUP_MINIMUM = 5  # particles: fewer leaving or outrunning at once is never a blow-up
REORDER_CELL = 1.0  # l0: side of the cells of the space-filling order of the fluid rows
REORDER_MINIMUM = 20  # steps between two reorderings at least


def _spread_bits(values: np.ndarray) -> np.ndarray:
    """Each bit k of a 32-bit value moved to bit 2k (for the Morton code)."""
    v = values.astype(np.uint64) & np.uint64(0xFFFFFFFF)
    for shift, mask in ((16, 0x0000FFFF0000FFFF), (8, 0x00FF00FF00FF00FF), (4, 0x0F0F0F0F0F0F0F0F),
                        (2, 0x3333333333333333), (1, 0x5555555555555555)):  # fmt: skip
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def spatial_order(position: np.ndarray, cell: float) -> np.ndarray:
    """Indices that sort points along a Z-order (Morton) curve through square cells of side `cell`:
    points close in space end up close in the order, at every scale."""
    cells = np.floor((position - position.min(axis=0)) / cell)
    key = _spread_bits(cells[:, 0]) | (_spread_bits(cells[:, 1]) << np.uint64(1))
    return np.argsort(key, kind="stable")


@compiled()
def _inside(bx, by, vertices):
    """Whether (bx, by) is inside the polygon `vertices` (even-odd crossings of a ray along +x)."""
    inside = False
    n = vertices.shape[0]
    for k in range(n):
        x1, y1 = vertices[k, 0], vertices[k, 1]
        x2, y2 = vertices[(k + 1) % n, 0], vertices[(k + 1) % n, 1]
        if (y1 > by) != (y2 > by) and bx < x1 + (by - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


@compiled()
def guard_segments(
    position, velocity, active, ox, oy, cos_a, sin_a, vx0, vy0, omega, segments, vertices, guard, behind, e
):
    """Keep fluid off the walls of a polygonal tank and off baffles, in the tank frame.

    Row k of `segments` is (a_x, a_y, b_x, b_y, n_x, n_y, half, reach_a, reach_b): a wall segment
    a -> b with unit normal n. A tank edge (half < 0) has the liquid on its -n side, s = -(x - a) . n
    the distance into the liquid. A particle inside the tank outline `vertices` closer than `guard`
    to an edge whose span it faces is put back at s = guard. A particle outside the outline went
    through a wall: it is put back at s = guard across the edge it went least far behind (within
    `behind`, the wall's thickness, and the edge's span extended past convex corners by reach_a,
    reach_b); no such edge (spray above an open rim), no correction. Testing the outline first
    keeps a particle beside a thin solid part from being taken for one that went through its far
    face. A baffle (half >= 0, faces at s = +-half) pushes a particle within half + guard of its
    centre line back to its own side. The velocity relative to the wall loses its component into
    the wall, times -e (the collision restitution).
    """
    n = position.shape[0]
    for i in prange(n):
        if not active[i]:
            continue
        dx = position[i, 0] - ox
        dy = position[i, 1] - oy
        bx = cos_a * dx + sin_a * dy
        by = -sin_a * dx + cos_a * dy
        # relative velocity in tank axes: v - (v_o + omega z x (r - o))
        ux = velocity[i, 0] - (vx0 - omega * dy)
        uy = velocity[i, 1] - (vy0 + omega * dx)
        rx = cos_a * ux + sin_a * uy
        ry = -sin_a * ux + cos_a * uy
        moved = False
        inside = _inside(bx, by, vertices)
        through = -1  # outside: the edge penetrated least
        least = behind
        for k in range(segments.shape[0]):
            ax, ay = segments[k, 0], segments[k, 1]
            ex, ey = segments[k, 2] - ax, segments[k, 3] - ay
            nx, ny = segments[k, 4], segments[k, 5]
            half = segments[k, 6]
            length = math.sqrt(ex * ex + ey * ey)
            along = ((bx - ax) * ex + (by - ay) * ey) / length
            offset = (bx - ax) * nx + (by - ay) * ny  # along the normal
            if half < 0.0:
                if inside:
                    depth = -offset  # < 0: behind a far edge of a concave outline, not this one's business
                    if along < 0.0 or along > length or depth >= guard or depth < 0.0:
                        continue
                elif along >= -segments[k, 7] and along <= length + segments[k, 8] and 0.0 <= offset < least:
                    least = offset
                    through = k
                    continue
                else:
                    continue
                bx -= (guard - depth) * nx
                by -= (guard - depth) * ny
                normal_speed = rx * nx + ry * ny  # > 0: into the wall
                if normal_speed > 0.0:
                    rx -= (1.0 + e) * normal_speed * nx
                    ry -= (1.0 + e) * normal_speed * ny
            else:
                if along < 0.0 or along > length or abs(offset) >= half + guard:
                    continue
                side = 1.0 if offset >= 0.0 else -1.0
                push = side * (half + guard) - offset
                bx += push * nx
                by += push * ny
                normal_speed = side * (rx * nx + ry * ny)  # < 0: towards the plate
                if normal_speed < 0.0:
                    rx -= (1.0 + e) * normal_speed * side * nx
                    ry -= (1.0 + e) * normal_speed * side * ny
            moved = True
        if through >= 0:
            nx, ny = segments[through, 4], segments[through, 5]
            bx -= (guard + least) * nx
            by -= (guard + least) * ny
            normal_speed = rx * nx + ry * ny
            if normal_speed > 0.0:
                rx -= (1.0 + e) * normal_speed * nx
                ry -= (1.0 + e) * normal_speed * ny
            moved = True
        if moved:
            px = ox + cos_a * bx - sin_a * by
            py = oy + sin_a * bx + cos_a * by
            position[i, 0] = px
            position[i, 1] = py
            ux = cos_a * rx - sin_a * ry
            uy = sin_a * rx + cos_a * ry
            velocity[i, 0] = ux + (vx0 - omega * (py - oy))
            velocity[i, 1] = uy + (vy0 + omega * (px - ox))


def guard_table(case: Case) -> np.ndarray:
    """The rows of `guard_segments` for a case: its walled tank edges, then its baffles.

    A tank edge reaches past an end by `behind` where the corner there is convex (there the
    extension lies outside the liquid), not at all where it is re-entrant."""
    polygon = case.polygon
    vertices, normals = polygon.vertices, polygon.normals
    n = len(vertices)
    behind = (case.particles.wall_layers + case.dummy_layers) * case.particles.spacing
    rows = []
    for i in range(n):
        if i in polygon.open_edges:
            continue
        a, b = vertices[i], vertices[(i + 1) % n]
        before, after = vertices[i - 1], vertices[(i + 2) % n]

        def convex(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> bool:
            return (q[0] - p[0]) * (r[1] - q[1]) - (q[1] - p[1]) * (r[0] - q[0]) > 0.0

        reach_a = behind if convex(before, a, b) and (i - 1) % n not in polygon.open_edges else 0.0
        reach_b = behind if convex(a, b, after) and (i + 1) % n not in polygon.open_edges else 0.0
        rows.append([a[0], a[1], b[0], b[1], normals[i, 0], normals[i, 1], -1.0, reach_a, reach_b])
    for baffle in case.baffles:
        a, b = np.array(baffle.start), np.array(baffle.end)
        direction = (b - a) / np.hypot(*(b - a))
        rows.append([a[0], a[1], b[0], b[1], -direction[1], direction[0], case.baffle_half_thickness(baffle), 0, 0])
    return np.array(rows, dtype=np.float64).reshape(-1, 9)


class SimulationError(RuntimeError):
    """The simulation cannot go on (NaN, a blow-up, the PPE did not converge, the step collapsed)."""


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
    n_escaped: int = 0  # fluid particles that have left the computation so far
    neighbor_builds: int = 1  # neighbour lists built in the step (0: the last one was still valid)
    seconds: dict[str, float] = field(default_factory=dict)  # wall time per phase


@dataclass(frozen=True)
class SolverState:
    """Everything one step hands to the next, exactly (float64, rows in the solver's order): with it
    a new solver of the same case continues as if it had never stopped (`Solver.checkpoint`, `restore`)."""

    position: np.ndarray  # (N, 2) m
    velocity: np.ndarray  # (N, 2) m/s
    pressure: np.ndarray  # (N,) Pa: the warm start and the previous pressure of the PPE source
    surface: np.ndarray  # (N,) bool
    escape_time: np.ndarray  # (N,) s, NaN: still in the computation
    identity: np.ndarray  # (N,) int64, each row's index at t = 0 (the fluid rows are renumbered)
    time: float  # s
    dt: float  # s, the last step's
    steps: int
    max_acceleration: float  # m/s^2, the last step's: the force condition of the next adaptive step
    reordered_at: int  # the step of the last renumbering of the fluid rows
    ppe_age: int  # solves since the last AMG setup
    ppe_aging: tuple[int, int]  # the setup rule's counts (PressureSolver.aging)
    setup_matrix: Matrix | None  # the PPE matrix of that setup (None: none yet)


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
    neumann: bool  # walls as Neumann ghosts (method.dummy_pressure = "neumann")
    closure: bool  # free-surface rows closed (method.surface_closure)
    correction_floor: float
    shifting: float
    shift_cap: float
    shift_limit: float  # m
    shift_band: bool
    numerical_viscosity: float  # m^2/s
    neighbor_radius: float  # m
    kernel_radius: float  # m, the largest of re_pnd and re_laplacian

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
            neumann=m.dummy_pressure == "neumann",
            closure=m.surface_closure,
            correction_floor=m.correction_floor,
            shifting=m.shifting,
            shift_cap=m.shift_cap,
            shift_limit=m.shift_limit * l0,
            shift_band=m.shift_band,
            # alpha l0 sqrt(g l0): it damps the particle scale (k = pi / l0) at alpha pi^2 sqrt(g / l0),
            # the rate at which gravity drives motion at that scale, at every spacing.
            numerical_viscosity=m.numerical_viscosity * l0 * math.sqrt(case.fluid.gravity * l0),
            neighbor_radius=max(m.re_laplacian, m.re_pnd + NEIGHBOR_SKIN) * l0,
            kernel_radius=max(m.re_laplacian, m.re_pnd) * l0,
        )

    @property
    def pressure_stiff(self) -> bool:
        """A gradient with the p_i of eq. 5 acts like a spring of stiffness ~ p / (rho l0^2): it
        limits the step to dt ~ 0.3 l0 sqrt(rho / p_max) (measured in still water, issue 8)."""
        return self.gradient in (GRADIENTS["sum"], GRADIENTS["corrected-sum"])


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
        self.fixed_dt = case.dt
        self.dt = case.dt if case.dt is not None else case.time.dt_max  # the last step's
        self.gravity = np.array([0.0, -case.fluid.gravity])
        solver_settings = case.solver
        self.ppe: PressureSolver = SOLVERS[solver_settings.engine](
            solver_settings.tolerance,
            solver_settings.max_iterations,
            solver_settings.hierarchy_reuse,
            solver_settings.hierarchy_worth,
        )
        self.neighbors: NeighborList | None = None
        self._list_origin = np.empty((0, 2))  # positions the neighbour list was built at
        self._list_escaped = 0  # fluid particles that had left the computation then
        self._list_builds = 0  # lists built in the current step
        # A list reaching past every kernel radius is kept over steps while the skin covers the
        # motion since it was built; without a skin (the paper's 4 l0 Laplacian is the list's own
        # radius) it is built at the start of every step, as the paper does.
        self._skin = self.scalars.neighbor_radius - self.scalars.kernel_radius
        self._bounds = self._domain()
        self.wall_guard = case.method.wall_guard * case.particles.spacing
        self._guard_table = None if case.on_lattice else guard_table(case)
        self._outline = np.ascontiguousarray(case.polygon.vertices, dtype=np.float64)
        # rho (g - a_wall) at walls and dummies: the pressure gradient a wall imposes on the liquid.
        self._ghost_gradient = np.zeros((particles.count, 2))
        self._max_acceleration = case.fluid.gravity  # m/s^2, fluid particles, the last step's
        self._blowup = max(BLOWUP_MINIMUM, math.ceil(solver_settings.blowup_fraction * self.n_fluid))
        self._reordered_at = -REORDER_MINIMUM
        self._setup_matrix: Matrix | None = None  # the PPE matrix of the last AMG setup, for `state`
        start = self._place_tank(0.0)
        if start.pose != (0.0, 0.0, 0.0):
            # A phase, or a motion file, can start the tank away from its reference pose: the liquid
            # is given in tank coordinates, so it goes with the tank (at rest, as at any start).
            p = particles
            p.position[: self.n_fluid] = motion.to_inertial(p.position[: self.n_fluid], start)

    # ---- helpers ----

    def _domain(self) -> tuple[float, float, float, float]:
        """The region (tank coordinates) a fluid particle may occupy: the tank and its wall layers,
        and above an open tank twice the tank's size again (spray may fall back)."""
        tank, layers = self.case.tank, self.case.particles.wall_layers + self.case.dummy_layers
        margin = layers * self.case.particles.spacing
        top = tank.height + margin if tank.closed else tank.height + 2.0 * max(tank.length, tank.height)
        return (-margin, tank.length + margin, -margin, top)

    def _place_tank(self, t: float) -> motion.TankState:
        """Put wall and dummy particles at the tank pose of time t, with the tank's velocity."""
        state = motion.tank_state(self.case, t)
        p, nf = self.particles, self.n_fluid
        place_rigid(
            p.body_position[nf:], p.position[nf:], p.velocity[nf:], state.x, state.y, math.cos(state.angle),
            math.sin(state.angle), state.vx, state.vy, state.omega,
        )  # fmt: skip
        self.tank = state
        return state

    def checkpoint(self) -> SolverState:
        """A copy of everything the next step depends on (see `SolverState`), from which a new solver
        goes on as this one does (`restore`). The neighbour list is not in it: a restored solver
        builds its list at its first step, so this one drops its list here and does the same."""
        self.neighbors = None
        p = self.particles
        return SolverState(
            position=p.position.copy(),
            velocity=p.velocity.copy(),
            pressure=p.pressure.copy(),
            surface=p.surface.copy(),
            escape_time=p.escape_time.copy(),
            identity=p.identity.copy(),
            time=self.time,
            dt=self.dt,
            steps=self.steps,
            max_acceleration=self._max_acceleration,
            reordered_at=self._reordered_at,
            ppe_age=self.ppe.age,
            ppe_aging=self.ppe.aging,
            setup_matrix=self._setup_matrix,
        )

    def restore(self, state: SolverState) -> None:
        """Continue from `state`, taken from a solver of the same case; this one must be new (t = 0,
        rows in their initial order). The AMG hierarchy is set up again from the saved matrix, so the
        next steps repeat the uninterrupted run's arithmetic."""
        p, nf = self.particles, self.n_fluid
        identity = np.asarray(state.identity, dtype=np.int64)
        if self.steps or not np.array_equal(p.identity, np.arange(p.count)):
            raise ValueError("a solver can only be restored before its first step")
        if identity.shape != (p.count,) or not (
            np.array_equal(identity[nf:], np.arange(nf, p.count))
            and np.array_equal(np.sort(identity[:nf]), np.arange(nf))
        ):
            raise ValueError(f"the saved state does not fit this case's {p.count} particles ({nf} fluid)")
        # Rows that never change in a step still follow the saved renumbering of the fluid rows.
        p.kind[:] = p.kind[identity]
        p.body_position[:] = p.body_position[identity]
        p.identity[:] = identity
        self.time = float(state.time)
        self.steps = int(state.steps)
        self.dt = float(state.dt)
        self._max_acceleration = float(state.max_acceleration)
        self._reordered_at = int(state.reordered_at)
        self._place_tank(self.time)  # the tank pose the frames record; walls are overwritten below
        p.position[:] = state.position
        p.velocity[:] = state.velocity
        p.pressure[:] = state.pressure
        p.surface[:] = state.surface
        p.escape_time[:] = state.escape_time
        self.neighbors = None
        self._setup_matrix = state.setup_matrix
        self.ppe.restore(state.setup_matrix, int(state.ppe_age), tuple(int(c) for c in state.ppe_aging))

    def _reorder(self) -> None:
        """Renumber the fluid rows along a space-filling curve, before an AMG setup.

        The flow mixes the particles, and rows that started as neighbours in memory end up far
        apart: with its fluid rows shuffled, case 1 took 56 % longer per step and its pressure solve
        66 % longer (one Numba thread); renumbered in Z-order, either start costs within 7 % of
        the initial lattice order, the best case. Only the fluid rows move (walls and dummies keep
        their rows, in order along the walls); `Particles.identity` keeps each particle's identity
        for the output. The AMG hierarchy, which numbers the same unknowns, is due for a new setup
        anyway.
        """
        nf = self.n_fluid
        order = spatial_order(self.particles.position[:nf], REORDER_CELL * self.case.particles.spacing)
        self.particles.permute_fluid(order)  # (the ghost gradient is only ever set on wall rows)
        self._reordered_at = self.steps
        self.neighbors = None  # its rows are the old numbering

    def _dummy_pressure(self) -> None:
        """Pressure of dummy particles as the gradient sees it (method.dummy_pressure)."""
        p = self.particles
        choice = self.case.method.dummy_pressure
        if choice == "zero" or len(self.dummies) == 0:
            p.pressure[self.dummies] = 0.0
            return
        # "neumann": the wall's pressure extended by G . (r_d - r_wall); behind a dry wall there is
        # nothing to extend (the gradient treats those dummies as ghosts, this value is for output).
        # "hydrostatic": extended by rho g times the depth of the dummy below the wall, where wet.
        mode = {"wall": 0, "hydrostatic": 1, "neumann": 2}[choice]
        rho_g = self.case.fluid.density * self.case.fluid.gravity
        dummy_pressures(
            p.pressure, p.position, self._ghost_gradient, p.surface, self.n_active, self.dummy_wall, mode, rho_g
        )

    def next_dt(self, until: float | None = None) -> float:
        """The step to take now: the case's fixed step, or the adaptive one, shortened so that the
        step ends at `until` (a frame or probe time) rather than just past it.

        Adaptive (DESIGN.md 1b): dt = min(C l0 / |u|max, C_f sqrt(l0 / |a|max), C l0 sqrt(rho / p_max)),
        the last only for the pressure-stiff sum gradients, at most 0.125 l0^2 / nu and time.dt_max.
        |u|max covers the walls too, |a|max is at least g.
        """
        if self.fixed_dt is not None:
            return self.fixed_dt
        case, l0 = self.case, self.case.particles.spacing
        courant = case.time.courant
        p, nf = self.particles, self.n_fluid
        fluid_speed, wall_speed = fastest_speeds(p.velocity, p.active, nf)
        speed = max(fluid_speed, wall_speed)
        limits = {"dt_max": case.time.dt_max}
        if speed > 0.0:
            limits["courant"] = courant * l0 / speed
        # The force condition resolves the particle-scale surface waves (omega^2 = g pi / l0). Free
        # sloshing at 6 mm, 0.2 sqrt(l0/g): decay 0.41/s, 3.6 % compression; 0.08: period -2.0 %;
        # 0.05: -1.4 %, decay 0.057/s, as at dt = 5e-4 s (docs/validation.md).
        limits["force"] = case.time.force_factor * math.sqrt(l0 / max(self._max_acceleration, 1e-12))
        nu = case.fluid.viscosity + self.scalars.numerical_viscosity
        if nu > 0.0:
            limits["viscous"] = VISCOUS_LIMIT * l0 * l0 / nu
        if self.scalars.pressure_stiff:
            p_max = largest_active(p.pressure[:nf], p.active)
            if p_max > 0.0:
                limits["pressure"] = courant * l0 * math.sqrt(case.fluid.density / p_max)
        dt = min(limits.values())
        # A step a thousand times below the one gravity alone allows is a blow-up in slow motion:
        # the standard MPS in free sloshing reached 15 MPa with dt shrinking to 3 us, never stopping.
        floor = case.time.dt_min
        if case.fluid.gravity > 0.0:
            floor = max(floor, STEP_COLLAPSE * case.time.force_factor * math.sqrt(l0 / case.fluid.gravity))
        if dt < floor:
            reason = min(limits, key=limits.get)
            raise SimulationError(
                f"the adaptive time step fell to {dt:.3g} s at t = {self.time:.5f} s, below {floor:.3g} s "
                f"(time.dt_min, or 1/1000 of the gravity-limited step): a blow-up in slow motion, held back by "
                f"the {reason} condition (fastest particle {speed:.3g} m/s, largest acceleration "
                f"{self._max_acceleration:.3g} m/s^2); try a smaller time.courant or another method.preset"
            )
        if until is not None:
            remaining = until - self.time
            if remaining <= dt * (1.0 + 1e-9):
                dt = remaining
            elif remaining < 2.0 * dt:
                dt = 0.5 * remaining  # two even steps rather than a full one and a sliver
        return dt

    # ---- the step ----

    def _neighbors_now(self, escaped: int, start_of_step: bool) -> NeighborList:
        """The neighbour list for the particles where they are now (Verlet 1967).

        A list of radius r_e + skin, built where the particles were, holds every pair now closer
        than r_e as long as no pair's separation has changed by the skin (`separation_change`), so
        it is kept until then and built anew here after, and whenever a particle has left the
        computation since. Without a skin the list is built at the start of each step only.
        """
        nl = self.neighbors
        if nl is not None and escaped == self._list_escaped:
            if self._skin <= 0.0:
                if not start_of_step:
                    return nl
            elif separation_change(self.particles.position, self._list_origin) < self._skin:
                return nl
        p = self.particles
        capacity = nl.next_capacity() if nl is not None else ROW_CAPACITY
        nl = find_neighbors(p.position, self.n_active, self.scalars.neighbor_radius, p.active, capacity)
        self.neighbors = nl
        self._list_origin = p.position.copy()
        self._list_escaped = escaped
        self._list_builds += 1
        return nl

    def step(self, until: float | None = None) -> StepStats:
        p, s, c = self.particles, self.scalars, self.constants
        nf, m = self.n_fluid, self.n_active
        dt = self.next_dt(until)
        if self.ppe.setup_due and self.steps - self._reordered_at >= REORDER_MINIMUM:
            self._reorder()
        rho = self.case.fluid.density
        pos, vel = p.position, p.velocity
        active = p.active  # as the step starts: only `_check_state` takes particles out, at its end
        escaped = np.flatnonzero(~active[:nf])
        frozen = pos[escaped].copy() if len(escaped) else None
        seconds: dict[str, float] = {}
        clock = time.perf_counter()

        def lap(phase: str) -> None:
            nonlocal clock
            now = time.perf_counter()
            seconds[phase] = now - clock
            clock = now

        self._list_builds = 0
        nl = self._neighbors_now(len(escaped), start_of_step=True)
        lap("neighbors")

        # Explicit viscosity and gravity on fluid particles (eq. 9-10).
        acceleration = viscous_acceleration(
            pos, vel, nl.offsets, nl.indices, nf, s.kernel, s.re_laplacian, c.n0_laplacian, c.lam,
            self.case.fluid.viscosity, s.numerical_viscosity, self.gravity[0], self.gravity[1],
        )  # fmt: skip
        advance_explicit(pos, vel, acceleration, active, dt)
        if s.neumann:
            # Walls and dummies as the projection sees them: predicted like the fluid, u_w^n + g dt.
            # G = rho (u_pred - u_w^{n+1}) / dt = rho (g - a_wall) is then the normal pressure gradient
            # that stops the liquid at the wall (see ppe.neumann_ghost_term).
            predicted = np.empty((p.count - nf, 2))
            predict_walls(vel, nf, dt, self.gravity[0], self.gravity[1], predicted)
        self._place_tank(self.time + dt)
        if s.neumann:
            div_velocity = np.empty_like(vel)
            wall_gradient(vel, predicted, nf, rho / dt, self._ghost_gradient, div_velocity)
        else:
            div_velocity = vel
        # At r* every sum up to the velocity correction uses the pairs within the kernel radius: a
        # third of the list is skin, which would only be tested and skipped by each of them.
        nl = self._neighbors_now(len(escaped), start_of_step=False)
        near = nl
        if s.kernel_radius < 0.95 * nl.radius:
            near = neighbors_within(nl, pos, s.kernel_radius)
        # The number-density sums (density, surface vector, divergence, pressure gradient) reach
        # r_e = re_pnd only. Where the Laplacian reaches further (the paper's 4 l0 against 2.1 l0)
        # they get the pairs within re_pnd at r*: the very pairs they would not skip, in the same
        # order, so the same arithmetic on a quarter of the visits. (The collision guard keeps the
        # longer list: it works after the correction has moved the particles.)
        density_pairs = near
        if s.re_pnd < 0.95 * near.radius:
            density_pairs = neighbors_within(near, pos, s.re_pnd)
        lap("explicit")

        # Number density, surface flags and velocity divergence at r* (eq. 6, 14-17).
        n_star, f, div_star, count, grad_c, pair_w_r2 = density_surface_divergence(
            pos, div_velocity, density_pairs.offsets, density_pairs.indices, m, s.kernel, s.re_pnd, c.n0
        )
        surface = classify_surface(
            n_star, f, count, m, s.surface_test, c.n0, s.alpha, s.beta, s.beta_low, self.case.method.min_neighbors
        )
        near_surface = np.zeros(nf, np.bool_)
        if s.shifting > 0.0 and s.shift_band:
            near_surface = next_to_free_surface(
                pos, density_pairs.offsets, density_pairs.indices, nf, surface, s.re_pnd
            )
        # Dry boundary: a wall particle on the free-surface side of the test, and the dummies behind it.
        dry = dry_boundary(surface, nf, m, self.dummy_wall, p.count) if s.neumann else np.zeros(p.count, np.bool_)
        lap("density_surface")

        kappa = compressibility_kappa(self.case.method.sound_speed, c.n0_laplacian, c.lam, dt)
        # The Laplacian's weights: the density pass's where it sums the same pairs at its radius
        # (the default method), else their own pass (the paper's 4 l0 Laplacian).
        if density_pairs is near and s.re_laplacian == s.re_pnd:
            laplacian_w_r2 = pair_w_r2
        else:
            laplacian_w_r2 = pair_weights(pos, near.offsets, near.indices, m, s.kernel, s.re_laplacian)
        matrix = build_matrix(
            pos, near.offsets, near.indices, m, surface, s.kernel, s.re_laplacian, kappa, c.n0_laplacian,
            dry, s.neumann, s.closure, laplacian_w_r2,
        )  # fmt: skip
        b = source_vector(
            n_star, div_star, p.pressure, surface, m, c.n0, c.n0_laplacian, c.lam, rho, dt, s.gamma, kappa
        )
        if s.neumann:
            b += neumann_ghost_term(pos, near.offsets, near.indices, m, surface, laplacian_w_r2,
                                    self._ghost_gradient, dry)  # fmt: skip
        x0 = np.where(surface, 0.0, p.pressure[:m])
        lap("ppe_assembly")

        pressure, stats = self.ppe.solve(matrix, b, x0)
        if stats.rebuilt:
            self._setup_matrix = matrix
        lap("ppe_solve")
        seconds["ppe_setup"] = stats.setup_seconds
        seconds["ppe_solve"] -= stats.setup_seconds
        if not stats.converged:
            raise SimulationError(
                f"the pressure equation did not converge at t = {self.time + dt:.5f} s "
                f"(relative residual {stats.residual:.2e} after {stats.iterations} CG iterations, "
                f"tolerance {self.ppe.tolerance:.1e}); try a smaller time step (time.courant or time.dt)"
            )
        if self.case.method.clamp_negative:
            np.maximum(pressure, 0.0, out=pressure)
        p.pressure[:m] = pressure
        p.surface[:m] = surface
        self._dummy_pressure()

        # Pressure correction of fluid particles (eq. 12-13).
        if s.gradient in (GRADIENTS["corrected"], GRADIENTS["corrected-sum"]):
            # The particles are still at r*: the density pass's weights of these pairs serve.
            grad = corrected_gradient(
                pos, p.pressure, density_pairs.offsets, density_pairs.indices, nf, pair_w_r2, n_star,
                s.correction_floor, dry, self._ghost_gradient, s.gradient == GRADIENTS["corrected-sum"],
            )  # fmt: skip
        else:
            grad = gradient(
                pos, p.pressure, density_pairs.offsets, density_pairs.indices, nf, s.kernel, s.re_pnd, c.n0, s.gradient
            )
        add_velocity_change(pos, vel, grad, -dt / rho, active, dt)
        if s.collision_distance > 0.0:
            # A pair beyond r_e at r* cannot close to the collision distance in one correction.
            dv = collision_guard(
                pos, vel, p.kind, near.offsets, near.indices, nf, s.collision_distance, s.collision_restitution, FLUID
            )
            add_velocity_change(pos, vel, dv, 1.0, active, dt)
        if s.shifting > 0.0:
            # The concentration's sums are the density pass's at r* (see shifting_displacement).
            pos[:nf] += shifting_displacement(
                vel, surface, near_surface, n_star, f, grad_c, nf, c.n0, s.shifting, dt,
                self.case.particles.spacing, s.shift_cap, s.shift_limit, s.beta_low,
            )  # fmt: skip
        if self.wall_guard > 0.0:
            self._guard_walls(active[:nf])
        if len(escaped):
            vel[escaped] = 0.0
            pos[escaped] = frozen
            p.pressure[escaped] = 0.0
            p.surface[escaped] = False
        lap("correction")

        self.time += dt
        self.steps += 1
        self.dt = dt
        # The force condition sees the forces (gravity, viscosity, pressure), not the velocity
        # jumps of the collision and wall guards: those are position fixes, and a few splash
        # particles bouncing off a wall held case 1's step at a third of the force limit.
        self._max_acceleration = max(largest_force(acceleration, grad, rho, active), self.case.fluid.gravity)
        courant, leaving = self._check_state(dt, active[:nf])
        volume, n_surface = interior_volume(n_star[:nf], surface, active, c.n0)
        return StepStats(
            time=self.time,
            dt=dt,
            cg_iterations=stats.iterations,
            residual=stats.residual,
            max_courant=courant,
            n_surface=n_surface,
            volume_ratio=volume,
            hierarchy_rebuilt=stats.rebuilt,
            neighbor_builds=self._list_builds,
            n_escaped=len(escaped) + leaving,
            seconds=seconds,
        )

    def _guard_walls(self, active: np.ndarray | None = None) -> None:
        """Keep fluid particles off the wall lines of the (rectangular) tank.

        The pair collision guard cannot stop a particle that falls straight into the gap between
        two wall particles: it approaches neither of them along their line of centres. Any fluid
        particle closer than `wall_guard` to a wall line (tank frame) is put back at that distance
        and the outward part of its velocity relative to the tank is reversed with the collision
        restitution. Above an open tank's rim there is no side wall to guard.
        """
        nf, g = self.n_fluid, self.wall_guard
        p, tank, state = self.particles, self.case.tank, self.tank
        if active is None:
            active = p.active[:nf]
        if self._guard_table is not None:  # a polygon or baffles: guard every segment
            behind = (self.case.particles.wall_layers + self.case.dummy_layers) * self.case.particles.spacing
            guard_segments(
                p.position[:nf], p.velocity[:nf], active, state.x, state.y, math.cos(state.angle),
                math.sin(state.angle), state.vx, state.vy, state.omega, self._guard_table, self._outline, g,
                behind, self.case.method.collision_restitution,
            )  # fmt: skip
            return
        low = (g, g)
        high = (tank.length - g, tank.height - g if tank.closed else np.inf)
        outside, count = outside_box(
            p.position[:nf], active, state.x, state.y, math.cos(state.angle), math.sin(state.angle),
            low[0], high[0], low[1], high[1], np.inf if tank.closed else tank.height,
        )  # fmt: skip
        if count == 0:
            return
        index = np.flatnonzero(outside)
        b = motion.to_tank(p.position[index], state)
        wall_velocity = motion.rigid_velocity(p.position[index], state)
        cos_a, sin_a = math.cos(state.angle), math.sin(state.angle)
        rotate_in = np.array([[cos_a, sin_a], [-sin_a, cos_a]])  # inertial -> tank axes
        relative = (p.velocity[index] - wall_velocity) @ rotate_in.T
        e = self.case.method.collision_restitution
        for axis in (0, 1):
            below = b[:, axis] < low[axis]
            above = b[:, axis] > high[axis]
            if axis == 0 and not tank.closed:
                below &= b[:, 1] <= tank.height
                above &= b[:, 1] <= tank.height
            relative[below & (relative[:, axis] < 0), axis] *= -e
            relative[above & (relative[:, axis] > 0), axis] *= -e
            b[below, axis] = low[axis]
            b[above, axis] = high[axis]
        p.position[index] = motion.to_inertial(b, state)
        p.velocity[index] = wall_velocity + relative @ rotate_in

    def _check_state(self, dt: float, active: np.ndarray) -> tuple[float, int]:
        """NaN, escapes and blow-ups after a step, among the fluid rows `active` (still in the
        computation); returns the largest Courant number and how many rows left the computation.

        A fluid particle outside the domain (see `_domain`) leaves the computation. The run stops as
        diverged on NaN, or when more than `solver.blowup_fraction` of the fluid (at least 5
        particles) leaves the domain, or moves more than `solver.courant_limit` spacings, in one step.
        """
        p, nf, l0 = self.particles, self.n_fluid, self.case.particles.spacing
        pos, vel = p.position[:nf], p.velocity[:nf]
        x0, x1, y0, y1 = self._bounds
        state = self.tank
        limit = self.case.solver.courant_limit
        bad, leaving, count, courant, fast, fastest = survey_fluid(
            pos, vel, active, state.x, state.y, math.cos(state.angle), math.sin(state.angle), x0, x1, y0, y1, dt, l0,
            limit,
        )  # fmt: skip
        if bad >= 0:
            raise SimulationError(
                f"fluid particle {bad} got a NaN position or velocity at t = {self.time:.5f} s; "
                "try a smaller time step (time.courant or time.dt)"
            )
        if count > self._blowup:
            i = int(np.flatnonzero(leaving)[0])
            local = motion.to_tank(pos[i : i + 1], state)[0]
            raise SimulationError(
                f"{count} fluid particles left the domain in one step at t = {self.time:.5f} s "
                f"(particle {i} at tank coordinates {local[0]:.4f}, {local[1]:.4f} m), more than the "
                f"{self._blowup} that solver.blowup_fraction allows: a blow-up; try a smaller time step"
            )
        if count:
            p.escape_time[:nf][leaving] = self.time
            vel[leaving] = 0.0
            p.pressure[:nf][leaving] = 0.0
            p.surface[:nf][leaving] = False
        if fast > self._blowup:
            speed = math.hypot(*vel[fastest])
            raise SimulationError(
                f"{fast} fluid particles moved more than solver.courant_limit = {limit} spacings in the step "
                f"to t = {self.time:.5f} s (fastest: particle {fastest}, {speed:.3g} m/s): a blow-up; try a "
                "smaller time step"
            )
        return float(courant), int(count)
