"""Case files: TOML -> frozen dataclasses, with defaults, validation and `--set` overrides.

Every key and its default lives in exactly one place: the dataclass fields below. Each field carries
its unit, a one-line help text and its allowed range in `metadata`; the validator, `mps check`, the
resolved TOML written into every output file and the README reference are all derived from them.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w


class CaseError(ValueError):
    """A case file or an override is wrong; the message is one sentence for the user."""


def _key(default: Any, unit: str, help: str, *, quiet: bool = False, **rules: Any) -> Any:
    """A case key: its default, unit, help text and validation rules (gt, ge, lt, le, choices).

    A `quiet` key is left out of the resolved case while it has its default (for a method key, its
    preset's value): keys added after runs were made, so that those runs' stored cases still read the
    same (a validation run is reused when its case text matches) and parse back to the same case.
    """
    return field(default=default, metadata={"unit": unit, "help": help, "quiet": quiet, **rules})


# --------------------------------------------------------------------------------------------------
# The schema. Defaults reproduce Zhang & Wan (2012) case 1 (DESIGN.md section 2).
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Tank:
    length: float = _key(0.6, "m", "inner length along x (with vertices: their extent)", gt=0.0)
    height: float = _key(0.3, "m", "inner height along y (with vertices: their extent)", gt=0.0)
    closed: bool = _key(True, "", "a ceiling of wall particles closes the tank (open: no wall on the top edge)")
    vertices: tuple[tuple[float, float], ...] | None = _key(
        None, "m", "a polygonal tank instead of the rectangle: [[x, y], ...], lowest and leftmost extent at 0"
    )


@dataclass(frozen=True)
class Baffle:
    name: str = _key("", "", "a name for force probes (default: baffle1, baffle2, ... in order)")
    start: tuple[float, float] = _key((0.0, 0.0), "m", "one end of the plate's centre line, tank coordinates")
    end: tuple[float, float] = _key((0.0, 0.0), "m", "the other end")
    layers: int | None = _key(
        None,
        "",
        "rows of particles across the plate: wall rows on both faces, dummies between (default: the fewest odd "
        "number, at least 3, that the kernels do not reach through)",
        ge=2,
        le=8,
    )


@dataclass(frozen=True)
class Block:
    x: tuple[float, float] = _key((0.0, 0.0), "m", "x range of the fluid rectangle, tank coordinates")
    y: tuple[float, float] = _key((0.0, 0.0), "m", "y range of the fluid rectangle, tank coordinates")


@dataclass(frozen=True)
class Fluid:
    depth: float | None = _key(
        None, "m", "still water over the whole floor (default 0.06 when no fill is given)", gt=0.0
    )
    fill_ratio: float | None = _key(None, "", "depth as a fraction of the tank height", gt=0.0, le=1.0)
    blocks: tuple[Block, ...] | None = _key(None, "", "fluid rectangles instead of a depth")
    surface_slope: float = _key(
        0.0, "", "initial free-surface slope dy/dx about mid-tank, with depth or fill_ratio (free sloshing)"
    )
    density: float = _key(1000.0, "kg/m^3", "density rho", gt=0.0)
    viscosity: float = _key(1.01e-6, "m^2/s", "kinematic viscosity nu", ge=0.0)
    gravity: float = _key(9.81, "m/s^2", "gravitational acceleration g, along -y", ge=0.0)


DEFAULT_DEPTH = 0.06


@dataclass(frozen=True)
class ParticleSettings:
    spacing: float = _key(0.003, "m", "initial particle spacing l0", gt=0.0)
    wall_layers: int = _key(1, "", "layers of wall particles on the tank boundary", ge=1, le=3)
    dummy_layers: int | None = _key(
        None, "", "layers of dummy particles outside the wall (default: as many as the kernel radii reach)", ge=0, le=6
    )
    # Ensembles: runs that differ only by a seeded perturbation of the initial fluid lattice. At most
    # 0.2 l0, so that a particle stays in its own lattice cell and at least 0.8 l0 from a wall line.
    jitter: float | None = _key(
        None,
        "l0",
        "uniform random offset of each fluid particle's start, per component, up to this (default: the "
        "method preset's: 0.01 for consistent, 0 for the paper's presets)",
        ge=0.0,
        le=0.2,
    )
    seed: int = _key(0, "", "seed of the particles.jitter offsets (vary it for an ensemble)", quiet=True, ge=0)


MOTION_KINDS = ("none", "sway", "heave", "roll", "combined", "file")
COMPONENT_KINDS = ("sway", "heave", "roll")
MOTION_COLUMNS = ("time", "x", "y", "angle", "-")


@dataclass(frozen=True)
class MotionComponent:
    kind: str = _key("sway", "", "sway (x), heave (y) or roll (angle about motion.center)", choices=COMPONENT_KINDS)
    amplitude: float = _key(0.0, "m or deg", "m for sway and heave, degrees for roll", ge=0.0)
    period: float = _key(1.0, "s", "X(t) = amplitude sin(2 pi t / period + phase)", gt=0.0)
    phase: float = _key(0.0, "deg", "phase of the sine", ge=-360.0, le=360.0)
    ramp: float = _key(0.0, "s", "time over which the amplitude rises smoothly from 0", ge=0.0)


@dataclass(frozen=True)
class Motion:
    kind: str = _key(
        "sway",
        "",
        "tank motion: one sine, several (combined: motion.components) or a table (file: motion.file)",
        choices=MOTION_KINDS,
    )
    amplitude: float = _key(0.06, "m or deg", "m for sway and heave, degrees for roll", ge=0.0)
    period: float = _key(1.3, "s", "X(t) = amplitude sin(2 pi t / period + phase)", gt=0.0)
    phase: float = _key(0.0, "deg", "phase of the sine", quiet=True, ge=-360.0, le=360.0)
    ramp: float = _key(0.0, "s", "time over which the amplitude rises smoothly from 0", ge=0.0)
    center: tuple[float, float] | None = _key(
        None, "m", "rotation centre in tank coordinates, whose displacement sway and heave give (default: tank centre)"
    )
    components: tuple[MotionComponent, ...] | None = _key(
        None, "", "kind = combined: sines added per degree of freedom, [[motion.components]] kind/amplitude/period/..."
    )
    file: str | None = _key(
        None, "", "kind = file: table of time, x, y, angle (cubic spline), relative to the case file"
    )
    columns: tuple[str, ...] = _key(
        ("time", "x", "y", "angle"),
        "",
        "the motion file's columns in order ('-' skips one)",
        quiet=True,
        choices=MOTION_COLUMNS,
    )
    time_unit: str = _key("s", "", "unit of the motion file's time column", quiet=True, choices=("s", "ms"))
    length_unit: str = _key("m", "", "unit of the motion file's x and y columns", quiet=True, choices=("m", "cm", "mm"))
    angle_unit: str = _key("deg", "", "unit of the motion file's angle column", quiet=True, choices=("deg", "rad"))
    scale: float = _key(
        1.0, "", "factor on the motion file's displacements and angles (record scaling)", quiet=True, gt=0.0
    )


@dataclass(frozen=True)
class Time:
    end: float = _key(8.0, "s", "simulated time", gt=0.0)
    dt: float | None = _key(None, "s", "fixed time step (default: adaptive, see time.courant)", gt=0.0)
    dt_per_period: float | None = _key(None, "", "fixed time step as a fraction of motion.period", gt=0.0, le=0.1)
    courant: float = _key(0.2, "", "adaptive step: dt <= courant x min(l0/|u|max, l0 sqrt(rho/p_max)*)", gt=0.0, le=1.0)
    force_factor: float = _key(
        0.05, "", "adaptive step: dt <= force_factor x sqrt(l0/|a|max), |a|max >= g", gt=0.0, le=1.0
    )
    dt_max: float = _key(0.01, "s", "largest adaptive time step", gt=0.0)
    dt_min: float = _key(
        1e-7, "s", "an adaptive step below this, or below 1/1000 of the gravity-limited one, is a blow-up", gt=0.0
    )


_PAPER: dict[str, Any] = {
    "kernel": "zhang-wan",
    "gradient": "sum",
    "gamma": 0.01,
    "surface": "vector",
    "alpha": 0.5,
    "beta": 0.97,
    "beta_low": 0.8,
    "min_neighbors": 0,
    "re_pnd": 2.1,
    "re_laplacian": 4.0,
    "dummy_pressure": "wall",
    "surface_closure": False,
    "clamp_negative": True,
    "collision_distance": 0.8,
    "collision_restitution": 0.2,
    "sound_speed": 200.0,
    "wall_guard": 0.5,
    "correction_floor": 0.2,
    "shifting": 0.0,
    "shift_cap": 0.1,
    "shift_limit": 0.2,
    "shift_band": False,
    "numerical_viscosity": 0.0,
}
# The fluid's start, per preset: an exactly regular lattice is a degenerate state that particle
# shifting keeps in order (stretched lattice domains), and small-amplitude sloshing from it runs 4-5 %
# fast in a shallow tank at 3 mm (docs/validation.md, natural period); any perturbation of 0.01 l0 or
# more avoids it. The paper's presets keep the paper's exact lattice.
START_JITTER: dict[str, float] = {"consistent": 0.01, "zhang-wan-2012": 0.0, "koshizuka-oka-1996": 0.0}
PRESETS: dict[str, dict[str, Any]] = {
    "consistent": {
        **_PAPER,
        "gradient": "corrected",
        "re_laplacian": 2.1,
        "dummy_pressure": "neumann",
        "surface_closure": True,
        "shifting": 20.0,
        "numerical_viscosity": 0.07,
    },
    "zhang-wan-2012": _PAPER,
    "koshizuka-oka-1996": {**_PAPER, "kernel": "koshizuka", "gradient": "min", "gamma": 1.0, "surface": "pnd"},
}
"""Method presets: every method key's value. `consistent` (the default) is the measured best:
corrected gradient, Neumann walls, closed free-surface rows, shifting, numerical viscosity (README,
docs/validation.md). `zhang-wan-2012` is the paper's improved MPS with the choices it leaves open
as first measured; `koshizuka-oka-1996` the standard MPS (kernel eq. 3, min gradient, density
source, number-density surface test) with the same open choices. A key written in the case file
overrides its preset's value."""

DEFAULT_PRESET = "consistent"


def _method_key(name: str, unit: str, help: str, **rules: Any) -> Any:
    """A method key whose default is the default preset's value."""
    return _key(PRESETS[DEFAULT_PRESET][name], unit, help, **rules)


@dataclass(frozen=True)
class Method:
    preset: str = _key(
        DEFAULT_PRESET, "", "the method's keys at once; a key set here overrides it", choices=tuple(PRESETS)
    )
    kernel: str = _method_key(
        "kernel", "", "weight function: eq. 4 (non-singular) or eq. 3", choices=("zhang-wan", "koshizuka")
    )
    gradient: str = _method_key(
        "gradient",
        "",
        "pressure gradient: (p_j + p_i), eq. 5; (p_j - min p); C^-1 (p_j - p_i) (corrected); C^-1 (p_j + p_i)",
        choices=("sum", "min", "corrected", "corrected-sum"),
    )
    gamma: float = _method_key("gamma", "", "weight of the density term in the mixed source, eq. 14", ge=0.0, le=1.0)
    surface: str = _method_key(
        "surface", "", "free-surface test: vector F of eq. 16-17, or n* < beta n0 (eq. 15)", choices=("vector", "pnd")
    )
    alpha: float = _method_key("alpha", "", "threshold on the length of F for the vector test", gt=0.0)
    beta: float = _method_key("beta", "", "n*/n0 at or above which a particle is interior", gt=0.0, le=1.0)
    beta_low: float = _method_key(
        "beta_low", "", "n*/n0 below which a particle is surface (vector test)", gt=0.0, le=1.0
    )
    min_neighbors: int = _method_key(
        "min_neighbors",
        "",
        "a particle with fewer neighbours within re_pnd is surface (12 in the lattice; 0 = off)",
        ge=0,
    )
    re_pnd: float = _method_key(
        "re_pnd", "l0", "radius for number density, gradient, divergence, surface, shifting", ge=1.2, le=5.0
    )
    re_laplacian: float = _method_key(
        "re_laplacian", "l0", "radius for the Laplacian (PPE and viscosity)", ge=1.2, le=6.0
    )
    dummy_pressure: str = _method_key(
        "dummy_pressure",
        "",
        "walls: dummies at the nearest wall's pressure, that plus rho g depth, or zero, all left out of the PPE; or "
        "neumann: dummies and dry walls extend the pressure with rho (g - a_wall) in the PPE and the gradient",
        choices=("wall", "hydrostatic", "zero", "neumann"),
    )
    surface_closure: bool = _method_key(
        "surface_closure", "", "PPE rows below a free surface close their missing neighbours as a linear field"
    )
    clamp_negative: bool = _method_key("clamp_negative", "", "negative pressures are set to zero after the solve")
    collision_distance: float = _method_key(
        "collision_distance",
        "l0",
        "particles closer than this are pushed apart inelastically (0 = off)",
        ge=0.0,
        lt=1.0,
    )
    collision_restitution: float = _method_key(
        "collision_restitution", "", "restitution of the collision guards", ge=0.0, le=1.0
    )
    sound_speed: float = _method_key(
        "sound_speed", "m/s", "quasi-compressibility of the PPE: the fluid's sound speed (0 = incompressible)", ge=0.0
    )
    wall_guard: float = _method_key(
        "wall_guard",
        "l0",
        "fluid closer than this to a wall line is put back, its outward velocity reflected (0 = off)",
        ge=0.0,
        lt=1.0,
    )
    correction_floor: float = _method_key(
        "correction_floor",
        "",
        "smallest eigenvalue of the corrective matrix (1 = full lattice) left uncapped",
        gt=0.0,
        le=1.0,
    )
    shifting: float = _method_key(
        "shifting", "", "particle shifting A: dr = -min(A l0 |u| dt, shift_cap l0^2) grad C (0 = off)", ge=0.0
    )
    shift_cap: float = _method_key("shift_cap", "", "largest shifting coefficient per step, in l0^2", gt=0.0, le=0.25)
    shift_limit: float = _method_key("shift_limit", "l0", "largest shift of a particle in one step", gt=0.0, le=1.0)
    shift_band: bool = _method_key(
        "shift_band",
        "",
        "shifting also keeps only the along-surface part for particles next to the free surface",
        quiet=True,
    )
    numerical_viscosity: float = _method_key(
        "numerical_viscosity", "", "alpha of the fluid-fluid viscosity alpha l0 sqrt(g l0) (0 = off)", ge=0.0
    )


@dataclass(frozen=True)
class Solver:
    engine: str = _key(
        "numba",
        "",
        "CG and V-cycle in Numba on pyamg's hierarchy, or scipy's CG with pyamg's V-cycle",
        choices=("numba", "scipy"),
    )
    # 1e-6: the pressure it leaves differs from the exact solution of the step's system by at most
    # 0.013 Pa in case 1's developed flow (2e-5 of rho g h; under 2e-6 of it in still water), about
    # a hundredth of the method's own hydrostatic error; on case 1 (ten jitter seeds at 1e-6 and at
    # 1e-7), a still tank 0.1 m deep, free sloshing at h/L = 0.375 and a dam break the same results
    # within the runs' own spread, for 13 % fewer CG iterations than 1e-7 (README, Speed;
    # docs/speed/history.md).
    tolerance: float = _key(
        1e-6, "", "relative residual at which CG stops (the norm of b - A p over that of b)", gt=0.0, lt=1.0
    )
    max_iterations: int = _key(500, "", "CG iterations before the solve counts as failed", ge=1)
    courant_limit: float = _key(
        1.0, "", "spacings per step beyond which a particle counts toward a blow-up (solver.blowup_fraction)", gt=0.0
    )
    hierarchy_reuse: int = _key(
        100, "steps", "most steps one AMG setup is reused by the preconditioner (1 = set up every step)", ge=1
    )
    # About what a setup costs in CG iterations on one thread, measured (docs/speed/history.md,
    # 2026-12-23 evening): 33-36 in case 1 at 3 mm, 30 at 1 mm; on two threads an iteration is
    # cheaper and a setup is not (it runs on one core), so 40 lies between. The setup's own
    # kernels (2026-12-23 night) brought a setup to 19-20 iterations on one thread and 29 on two,
    # but a worth of 25 cost the same (2-4 % fewer iterations for 30 % more setups, within 1 %,
    # and ten jittered runs of case 1 alike): the cost is flat here, and 40 stays.
    hierarchy_worth: int = _key(
        40,
        "",
        "CG iterations an aged AMG setup may cost beyond its first solve's before it is set up again "
        "(0 = every solver.hierarchy_reuse steps only)",
        ge=0,
    )
    blowup_fraction: float = _key(
        0.005,
        "",
        "more fluid particles than this share (at least 5) leaving or outrunning in one step: diverged",
        gt=0.0,
        le=1.0,
    )


@dataclass(frozen=True)
class Probe:
    name: str = _key("", "", "probe name, used as the dataset name")
    kind: str = _key(
        "pressure",
        "",
        "pressure (Pa), elevation (m), or force: Fx, Fy (N/m) and moment about motion.center (N m/m) on walls",
        choices=("pressure", "elevation", "force"),
    )
    position: tuple[float, float] = _key(
        (0.0, 0.0), "m", "tank coordinates; elevation probes use x only, force probes none"
    )
    wall: str = _key(
        "all",
        "",
        "force probe: all, left, right, floor or ceiling (tank edges with that normal), or a baffle's name",
        quiet=True,
    )
    radius: float = _key(2.1, "l0", "radius of the kernel-weighted average around the position", gt=0.0, le=10.0)
    time_window: float = _key(0.0, "s", "moving time average of the per-step values (0 = none)", ge=0.0)
    average: str = _key(
        "auto",
        "",
        "pressure probe over 'wall' particles only, 'all' (fluid and wall), or 'auto': wall on a wall",
        choices=("auto", "wall", "all"),
    )


FRAME_FIELDS = ("position", "velocity", "pressure", "surface")


@dataclass(frozen=True)
class Output:
    frame_interval: float = _key(0.02, "s", "time between particle frames", gt=0.0)
    probe_interval: float = _key(0.0, "s", "time between probe samples (0 = every step)", ge=0.0)
    fields: tuple[str, ...] = _key(FRAME_FIELDS, "", "particle fields stored in each frame", choices=FRAME_FIELDS)


DEFAULT_PROBES: tuple[Probe, ...] = ()
"""No probes unless the case asks for them: only the output asked for is computed."""


@dataclass(frozen=True)
class Case:
    title: str = _key("untitled case", "", "one line naming the case and its source")
    tank: Tank = field(default_factory=Tank)
    fluid: Fluid = field(default_factory=Fluid)
    particles: ParticleSettings = field(default_factory=ParticleSettings)
    motion: Motion = field(default_factory=Motion)
    time: Time = field(default_factory=Time)
    method: Method = field(default_factory=Method)
    solver: Solver = field(default_factory=Solver)
    probes: tuple[Probe, ...] = DEFAULT_PROBES
    baffles: tuple[Baffle, ...] = field(default=(), metadata={"quiet": True})
    output: Output = field(default_factory=Output)

    # ---- derived quantities used by the solver ----

    @property
    def dt(self) -> float | None:
        """The fixed time step: `time.dt`, else `time.dt_per_period * motion.period`; None: adaptive."""
        if self.time.dt is not None:
            return self.time.dt
        if self.time.dt_per_period is not None and self.excitation_period is not None:
            return self.time.dt_per_period * self.excitation_period
        return None

    @property
    def excitation_period(self) -> float | None:
        """The period of a periodic excitation: `motion.period`, or the first component's for a
        combined motion; None for no motion or a tabulated one."""
        motion = self.motion
        if motion.kind in COMPONENT_KINDS:
            return motion.period
        if motion.kind == "combined" and motion.components:
            return motion.components[0].period
        return None

    @property
    def dummy_layers(self) -> int:
        """Dummy layers: `particles.dummy_layers`, or as many as the kernels reach behind the wall.

        A wall particle's kernel reaches ceil(r_e / l0) - 1 rows past it. The number density and
        gradient (re_pnd) always see the dummies; the PPE (re_laplacian) only with Neumann walls.
        """
        if self.particles.dummy_layers is not None:
            return self.particles.dummy_layers
        reach = self.method.re_pnd
        if self.method.dummy_pressure == "neumann":
            reach = max(reach, self.method.re_laplacian)
        return max(0, math.ceil(reach - 1e-9) - self.particles.wall_layers)

    @property
    def roll_center(self) -> tuple[float, float]:
        """The rotation centre of the motion, tank coordinates: `motion.center` or the tank centre."""
        if self.motion.center is not None:
            return self.motion.center
        return (0.5 * self.tank.length, 0.5 * self.tank.height)

    @property
    def fluid_blocks(self) -> tuple[tuple[float, float, float, float], ...]:
        """The fluid as rectangles (x0, x1, y0, y1) in tank coordinates."""
        fluid = self.fluid
        if fluid.blocks is not None:
            return tuple((b.x[0], b.x[1], b.y[0], b.y[1]) for b in fluid.blocks)
        depth = self.still_depth
        return ((0.0, self.tank.length, 0.0, depth),)

    def surface_height(self, x: Any) -> Any:
        """Initial free-surface height at tank x (a float or an array): the depth, tilted by
        fluid.surface_slope about mid-tank."""
        return self.still_depth + self.fluid.surface_slope * (x - 0.5 * self.tank.length)

    # ---- tank shape ----

    @property
    def on_lattice(self) -> bool:
        """Whether every particle sits on one square lattice: a rectangle whose sides are whole
        numbers of spacings, without baffles (the original geometry, kept bit for bit)."""
        if self.tank.vertices is not None or self.baffles:
            return False
        l0 = self.particles.spacing
        return all(abs(size / l0 - round(size / l0)) <= 1e-6 * max(1.0, size / l0) for size in
                   (self.tank.length, self.tank.height))  # fmt: skip

    @property
    def polygon(self) -> Any:
        """The tank outline as a `tank.Polygon` (the rectangle unless tank.vertices is given)."""
        from mps_cli import tank as shapes

        if self.tank.vertices is None:
            return shapes.rectangle(self.tank.length, self.tank.height, self.tank.closed)
        return shapes.make_polygon(self.tank.vertices, self.tank.closed, self.particles.spacing, "tank.vertices")

    @property
    def wall_segments(self) -> tuple[Any, Any]:
        """(starts, ends) of the walled edges of the tank outline."""
        return self.polygon.edges

    def baffle_layers(self, baffle: Baffle) -> int:
        """Rows across a plate: as given, or the fewest odd number (at least 3) for which fluid on
        one face is beyond the largest kernel radius from fluid on the other, (rows + 1) l0 >= r_e.
        An odd number puts the rows, and so the faces, on lattice columns when the centre line is
        one, so that the liquid starts one spacing from each face as it does from a tank wall."""
        if baffle.layers is not None:
            return baffle.layers
        reach = max(self.method.re_pnd, self.method.re_laplacian)
        rows = max(3, math.ceil(reach - 1.0 - 1e-9))
        return rows if rows % 2 else rows + 1

    def baffle_half_thickness(self, baffle: Baffle) -> float:
        """Distance from a plate's centre line to the wall particles of its faces."""
        return 0.5 * (self.baffle_layers(baffle) - 1) * self.particles.spacing

    @property
    def still_depth(self) -> float:
        """Still-water depth; for block fluid, the top of the highest block."""
        fluid = self.fluid
        if fluid.depth is not None:
            return fluid.depth
        if fluid.fill_ratio is not None:
            if self.tank.vertices is not None:
                from mps_cli import tank as shapes

                polygon = self.polygon
                return shapes.level_of_area(polygon.vertices, fluid.fill_ratio * polygon.area)
            return fluid.fill_ratio * self.tank.height
        if fluid.blocks is not None:
            return max(b.y[1] for b in fluid.blocks)
        return DEFAULT_DEPTH


SECTIONS: dict[str, type] = {
    "tank": Tank,
    "fluid": Fluid,
    "particles": ParticleSettings,
    "motion": Motion,
    "time": Time,
    "method": Method,
    "solver": Solver,
    "output": Output,
}
"""Table name -> dataclass; `probes` (array of tables) and `title` are handled separately."""

TOP_LEVEL_KEYS = ("title", *SECTIONS, "probes", "baffles")


# --------------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------------


def load_case(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Case:
    """Read a case file, apply `--set key=value` overrides, validate, and return the frozen case."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError(f"case file {path} does not exist.") from None
    except OSError as error:
        raise CaseError(f"case file {path} cannot be read: {error.strerror}.") from None
    return parse_case(text, overrides, source=str(path), base=path.parent)


def parse_case(
    text: str, overrides: list[str] | tuple[str, ...] = (), source: str = "<case>", base: Path | None = None
) -> Case:
    """Parse TOML text into a validated case (see `load_case`); relative file names in it are taken
    from `base` (the case file's folder), else from the current folder."""
    raw = _parse_toml(text, source)
    for override in overrides:
        apply_override(raw, override)
    return case_from_dict(raw, base)


def parse_stored_case(text: str, overrides: list[str] | tuple[str, ...] = (), source: str = "<run file>") -> Case:
    """The case stored in a run file (see `parse_case`). A file written before `particles.jitter`
    defaulted to the preset's start does not name its jitter, and it ran from the exact lattice:
    for it the jitter is 0, not the default of today's preset."""
    raw = _parse_toml(text, source)
    raw.setdefault("particles", {}).setdefault("jitter", 0.0)
    for override in overrides:
        apply_override(raw, override)
    return case_from_dict(raw)


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise CaseError(f"{source}: TOML syntax error: {error}.") from None


def apply_override(raw: dict[str, Any], override: str) -> None:
    """Apply one `key=value` override (the value in TOML syntax) to the raw case dictionary.

    Keys are dotted: `motion.period=1.5`, `method.kernel=koshizuka`, `probes.P1.position=[0.6, 0.1]`
    (a probe is addressed by its name). A bare word that is not valid TOML is taken as a string, so
    that `--set motion.kind=roll` works without shell-quoted TOML quotes.
    """
    key, sep, value_text = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise CaseError(f"--set {override!r} is not of the form key=value, for example motion.period=1.5.")
    try:
        value = tomllib.loads(f"value = {value_text.strip()}")["value"]
    except tomllib.TOMLDecodeError:
        value = value_text.strip()
    parts = key.split(".")
    if parts[0] == "probes":
        if len(parts) != 3:
            raise CaseError(f"--set key {key!r} must name a probe and a key, for example probes.P1.position.")
        probes = raw.get("probes", [])
        if not isinstance(probes, list):
            raise CaseError("probes must be an array of tables ([[probes]]).")
        matches = [p for p in probes if isinstance(p, dict) and p.get("name") == parts[1]]
        if not matches:
            names = [p.get("name") for p in probes if isinstance(p, dict)]
            listed = ", ".join(map(str, names)) or "none"
            raise CaseError(f"--set key {key!r} names no probe of this case; its probes are: {listed}.")
        matches[0][parts[2]] = value
        return
    if parts[0] not in TOP_LEVEL_KEYS:
        raise CaseError(f"--set key {key!r} is not a case key{_suggest(parts[0], TOP_LEVEL_KEYS)}")
    if parts[0] == "title":
        if len(parts) != 1:
            raise CaseError(f"--set key {key!r}: title has no sub-keys.")
        raw["title"] = value
        return
    if len(parts) != 2:
        raise CaseError(f"--set key {key!r} must be section.key, for example {parts[0]}.{_first_key(parts[0])}.")
    table = raw.setdefault(parts[0], {})
    if not isinstance(table, dict):
        raise CaseError(f"{parts[0]} must be a table.")
    table[parts[1]] = value


def _first_key(section: str) -> str:
    return dataclasses.fields(SECTIONS[section])[0].name


def _suggest(name: str, choices: Any) -> str:
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else f"; valid keys are {', '.join(choices)}."


def case_from_dict(raw: dict[str, Any], base: Path | None = None) -> Case:
    """Validate a raw TOML dictionary and build the frozen case; every error is a `CaseError`.

    A `motion.file` is made absolute (relative to `base`, else the current folder), so that the
    resolved case stored in a run file still finds it.
    """
    for name in raw:
        if name not in TOP_LEVEL_KEYS:
            raise CaseError(f"unknown top-level key {name!r}{_suggest(name, TOP_LEVEL_KEYS)}")
    values: dict[str, Any] = {}
    if "title" in raw:
        values["title"] = _check_value(Case, _field(Case, "title"), raw["title"], "title")
    for section, cls in SECTIONS.items():
        if section == "method":
            values[section] = _build_method(raw.get("method", {}))
        elif section == "motion" and section in raw:
            values[section] = _build_motion(raw[section], base)
        elif section in raw:
            values[section] = _build(cls, raw[section], section)
    if "probes" in raw:
        probes = raw["probes"]
        if not isinstance(probes, list) or not all(isinstance(p, dict) for p in probes):
            raise CaseError("probes must be an array of tables, written [[probes]].")
        values["probes"] = tuple(_build(Probe, p, f"probes[{i}]") for i, p in enumerate(probes))
    if "baffles" in raw:
        baffles = raw["baffles"]
        if not isinstance(baffles, list) or not all(isinstance(b, dict) for b in baffles):
            raise CaseError("baffles must be an array of tables, written [[baffles]].")
        values["baffles"] = tuple(
            dataclasses.replace(baffle, name=baffle.name or f"baffle{i + 1}")
            for i, baffle in enumerate(_build(Baffle, b, f"baffles[{i}]") for i, b in enumerate(baffles))
        )
    if "tank" in values and values["tank"].vertices is not None:
        values["tank"] = _polygon_extent(values["tank"], raw.get("tank", {}))
    case = Case(**values)
    if case.particles.jitter is None:
        # The preset's start: written into the resolved case, so it reads back the same.
        jitter = START_JITTER[case.method.preset]
        case = dataclasses.replace(case, particles=dataclasses.replace(case.particles, jitter=jitter))
    if case.motion.center is None and case.motion.kind in ("roll", "combined", "file"):
        # The default centre is written into the resolved case, so it reads back the same.
        case = dataclasses.replace(case, motion=dataclasses.replace(case.motion, center=case.roll_center))
    check_consistency(case)
    return case


def _build_method(table: Any) -> Method:
    """The method: its preset's values, then every key the case writes (validated as usual)."""
    if not isinstance(table, dict):
        raise CaseError(f"method must be a table, got {table!r}.")
    preset = _check_value(Method, _field(Method, "preset"), table.get("preset", DEFAULT_PRESET), "method.preset")
    return _build(Method, {**PRESETS[preset], **table, "preset": preset}, "method")


def _polygon_extent(tank: Tank, table: dict[str, Any]) -> Tank:
    """A polygonal tank's length and height are its vertices' extent, which must start at 0."""
    xs = [v[0] for v in tank.vertices or ()]
    ys = [v[1] for v in tank.vertices or ()]
    if len(xs) < 3:
        raise CaseError(f"tank.vertices has {len(xs)} point(s); a polygon needs at least three [x, y].")
    if abs(min(xs)) > 1e-12 or abs(min(ys)) > 1e-12:
        raise CaseError(
            f"tank.vertices reach down to x = {min(xs)!r} and y = {min(ys)!r}; shift them so that both start at 0 "
            "(tank coordinates have their origin at the lower left of the tank's extent)."
        )
    length, height = max(xs), max(ys)
    for name, value in (("length", length), ("height", height)):
        if name in table and abs(table[name] - value) > 1e-9 * max(1.0, value):
            raise CaseError(
                f"tank.{name} = {table[name]!r} disagrees with tank.vertices, whose extent is {value!r} m; "
                f"leave tank.{name} out."
            )
    return dataclasses.replace(tank, length=float(length), height=float(height))


def _build_motion(table: Any, base: Path | None) -> Motion:
    """The motion; `kind` defaults to combined when components are given, to file with a file."""
    if not isinstance(table, dict):
        raise CaseError(f"motion must be a table, got {table!r}.")
    table = dict(table)
    if "kind" not in table:
        if "components" in table:
            table["kind"] = "combined"
        elif "file" in table:
            table["kind"] = "file"
    motion = _build(Motion, table, "motion")
    if motion.file is not None:
        path = Path(motion.file).expanduser()
        if not path.is_absolute():
            path = (base or Path.cwd()) / path
        motion = dataclasses.replace(motion, file=str(path.resolve()))
    return motion


def method_overrides(method: Method) -> dict[str, Any]:
    """The method keys whose value differs from the method's preset: what the case itself set."""
    preset = PRESETS[method.preset]
    return {name: getattr(method, name) for name in preset if getattr(method, name) != preset[name]}


def _field(cls: type, name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(cls) if f.name == name)


def _build(cls: type, table: Any, where: str) -> Any:
    if not isinstance(table, dict):
        raise CaseError(f"{where} must be a table, got {table!r}.")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name in table:
        if name not in fields:
            raise CaseError(f"unknown key {where}.{name}{_suggest(name, fields)}")
    values = {name: _check_value(cls, fields[name], value, f"{where}.{name}") for name, value in table.items()}
    return cls(**values)


def _type_name(annotation: str) -> str:
    return annotation.replace(" | None", "")


def _check_value(cls: type, f: dataclasses.Field, value: Any, where: str) -> Any:
    """Check one value against its field's type and rules; return it in the dataclass's type."""
    annotation = str(f.type)
    rules = f.metadata
    if f.name == "components":
        if not isinstance(value, list) or not value or not all(isinstance(c, dict) for c in value):
            raise CaseError(
                f"{where} must be a non-empty array of tables [[motion.components]] with kind, amplitude, period."
            )
        return tuple(_build(MotionComponent, c, f"{where}[{i}]") for i, c in enumerate(value))
    if f.name == "blocks":
        if not isinstance(value, list) or not value:
            raise CaseError(f"{where} must be a non-empty array of tables {{ x = [x0, x1], y = [y0, y1] }}.")
        return tuple(_build(Block, block, f"{where}[{i}]") for i, block in enumerate(value))
    base = _type_name(annotation)
    if base == "bool":
        if not isinstance(value, bool):
            raise CaseError(f"{where} = {value!r} must be true or false.")
        return value
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{where} = {value!r} must be an integer.")
        _check_range(value, rules, where)
        return value
    if base == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CaseError(f"{where} = {value!r} must be a number.")
        value = float(value)
        if not math.isfinite(value):
            raise CaseError(f"{where} = {value!r} must be a finite number.")
        _check_range(value, rules, where)
        return value
    if base == "str":
        if not isinstance(value, str):
            raise CaseError(f"{where} = {value!r} must be a string.")
        choices = rules.get("choices")
        if choices and value not in choices:
            close = difflib.get_close_matches(value, list(choices), n=1, cutoff=0.5)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CaseError(f"{where} = {value!r} is not allowed; choose one of {', '.join(map(repr, choices))}{hint}.")
        return value
    if base == "tuple[float, float]":
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise CaseError(f"{where} = {value!r} must be a pair of numbers [a, b].")
        return (float(value[0]), float(value[1]))
    if base == "tuple[tuple[float, float], ...]":
        pairs = isinstance(value, list) and all(
            isinstance(v, list)
            and len(v) == 2
            and all(isinstance(c, int | float) and not isinstance(c, bool) for c in v)
            for v in value
        )
        if not pairs:
            raise CaseError(f"{where} = {value!r} must be an array of [x, y] pairs of numbers.")
        return tuple((float(a), float(b)) for a, b in value)
    if base == "tuple[str, ...]":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise CaseError(f"{where} = {value!r} must be an array of strings.")
        choices = rules.get("choices", ())
        for v in value:
            if v not in choices:
                raise CaseError(f"{where} contains {v!r}; allowed are {', '.join(map(repr, choices))}.")
        return tuple(value)
    raise AssertionError(f"no validator for {annotation}")  # a schema bug, not user input


def _check_range(value: float, rules: Any, where: str) -> None:
    bounds = (
        ("gt", lambda v, b: v > b, "greater than"),
        ("ge", lambda v, b: v >= b, "at least"),
        ("lt", lambda v, b: v < b, "less than"),
        ("le", lambda v, b: v <= b, "at most"),
    )
    for name, ok, words in bounds:
        if name in rules and not ok(value, rules[name]):
            raise CaseError(f"{where} = {value!r} must be {words} {rules[name]!r}.")


def _check_motion(case: Case) -> None:
    """The motion's keys agree with its kind, rolls stay below 60 degrees, a file covers the run."""
    motion = case.motion
    if motion.kind != "combined" and motion.components is not None:
        raise CaseError(f"motion.components is given but motion.kind = {motion.kind!r}; set kind = 'combined'.")
    if motion.kind == "combined" and not motion.components:
        raise CaseError("motion.kind = 'combined' needs [[motion.components]], each with kind, amplitude and period.")
    if motion.kind != "file" and motion.file is not None:
        raise CaseError(f"motion.file is given but motion.kind = {motion.kind!r}; set kind = 'file'.")
    if motion.kind == "roll" and motion.amplitude >= 60.0:
        raise CaseError(f"motion.amplitude = {motion.amplitude!r} degrees of roll must be below 60.")
    for i, component in enumerate(motion.components or ()):
        if component.kind == "roll" and component.amplitude >= 60.0:
            raise CaseError(
                f"motion.components[{i}].amplitude = {component.amplitude!r} degrees of roll must be below 60."
            )
    rolls = sum(c.amplitude for c in motion.components or () if c.kind == "roll")
    if rolls >= 60.0:
        raise CaseError(f"motion.components roll by up to {rolls!r} degrees together; the sum must be below 60.")
    if motion.kind == "file":
        from mps_cli.motion_file import MotionFileError, read_motion_table

        if motion.file is None:
            raise CaseError("motion.kind = 'file' needs motion.file, a table of time, x, y, angle.")
        try:
            table = read_motion_table(
                motion.file, motion.columns, motion.time_unit, motion.length_unit, motion.angle_unit, motion.scale
            )
        except MotionFileError as error:
            raise CaseError(str(error)) from None
        if table.end < case.time.end:
            raise CaseError(
                f"motion.file {motion.file!r} ends at t = {table.end:g} s, before time.end = {case.time.end!r} s; "
                "give a longer table or a shorter time.end."
            )
        if float(abs(table.angle).max()) >= math.radians(60.0):
            raise CaseError(f"motion.file {motion.file!r} rolls the tank by 60 degrees or more.")


def _check_shape(case: Case) -> None:
    """A polygon that is simple and big enough; baffles inside the tank and longer than 2 l0."""
    import numpy as np  # only for a polygon's checks: reading a plain case needs no numpy

    from mps_cli import tank as shapes

    try:
        polygon = case.polygon
    except shapes.ShapeError as error:
        raise CaseError(str(error)) from None
    l0 = case.particles.spacing
    names = [b.name for b in case.baffles]
    for i, baffle in enumerate(case.baffles):
        where = f"baffles[{i}]"
        if baffle.name in ("all", "left", "right", "floor", "ceiling") or names.count(baffle.name) > 1:
            raise CaseError(
                f"{where}.name = {baffle.name!r} is taken (by a wall name or another baffle); give each baffle "
                "its own name."
            )
        ends = np.array([baffle.start, baffle.end])
        length = float(np.hypot(*(ends[1] - ends[0])))
        if length < 2.0 * l0 - 1e-12:
            raise CaseError(f"{where} is {length:.4g} m long, shorter than 2 particles.spacing = {2 * l0:.4g} m.")
        starts, stops = polygon.edges
        near = shapes.distance_to_segments(ends, starts, stops) <= 0.5 * l0
        inside = shapes.inside_polygon(ends, polygon.vertices) | near
        if not inside.all():
            point = ends[int(np.argmin(inside))].tolist()
            raise CaseError(f"{where} has its end {point} outside the tank.")


def check_consistency(case: Case) -> None:
    """Refuse impossible geometry and contradictory keys, with the reason."""
    tank, fluid, l0 = case.tank, case.fluid, case.particles.spacing
    if case.particles.seed != 0 and case.particles.jitter == 0.0:  # a seed sweep would repeat one run
        raise CaseError(
            f"particles.seed = {case.particles.seed!r} has no effect with particles.jitter = 0; "
            "set particles.jitter (a fraction of l0, at most 0.2) for runs that differ."
        )
    _check_shape(case)
    for name, size in (("tank.length", tank.length), ("tank.height", tank.height)):
        cells = size / l0
        if cells < 4 - 1e-9:
            raise CaseError(
                f"{name} = {size!r} is only {cells:.3f} particles.spacing = {l0!r} across; at least 4 are needed."
            )
    given = [k for k in ("depth", "fill_ratio", "blocks") if getattr(fluid, k) is not None]
    if len(given) > 1:
        raise CaseError(f"fluid.{given[0]} and fluid.{given[1]} are both given; give one of depth, fill_ratio, blocks.")
    if fluid.blocks is None:
        depth = case.still_depth
        key = "fluid.fill_ratio" if fluid.fill_ratio is not None else "fluid.depth"
        if depth >= tank.height - 0.5 * l0 and tank.closed:
            raise CaseError(f"{key} gives a depth of {depth!r} m, which reaches the ceiling at {tank.height!r} m.")
        if depth > tank.height:
            raise CaseError(f"{key} gives a depth of {depth!r} m, above the tank height {tank.height!r} m.")
        if depth < 4 * l0 - 1e-12:
            raise CaseError(
                f"{key} gives a depth of {depth!r} m, fewer than 4 particles of spacing {l0!r} m across it."
            )
        rise = abs(fluid.surface_slope) * 0.5 * tank.length
        if depth - rise < 4 * l0 - 1e-12 or depth + rise >= tank.height - 0.5 * l0:
            raise CaseError(
                f"fluid.surface_slope = {fluid.surface_slope!r} tilts the surface by {rise:.4g} m at the walls; "
                f"it must stay at least 4 spacings above the floor and below the tank top (|slope| < "
                f"{(depth - 4 * l0) / (0.5 * tank.length):.4g} here)."
            )
    else:
        if fluid.surface_slope != 0.0:
            raise CaseError(
                f"fluid.surface_slope = {fluid.surface_slope!r} needs fluid.depth or fluid.fill_ratio, "
                "not fluid.blocks."
            )
        for i, (x0, x1, y0, y1) in enumerate(case.fluid_blocks):
            where = f"fluid.blocks[{i}]"
            if not (x0 < x1 and y0 < y1):
                raise CaseError(f"{where} has x = [{x0}, {x1}], y = [{y0}, {y1}]; each range must increase.")
            if x0 < 0 or y0 < 0 or x1 > tank.length + 1e-12 or y1 > tank.height + 1e-12:
                raise CaseError(f"{where} extends outside the tank [0, {tank.length}] x [0, {tank.height}] m.")
            if min(x1 - x0, y1 - y0) < 4 * l0 - 1e-12:
                raise CaseError(f"{where} is narrower than 4 particles of spacing {l0!r} m.")
    if case.method.beta_low >= case.method.beta:
        raise CaseError(f"method.beta_low = {case.method.beta_low!r} must be below method.beta = {case.method.beta!r}.")
    if case.method.re_laplacian < case.method.re_pnd:
        raise CaseError(
            f"method.re_laplacian = {case.method.re_laplacian!r} must be at least "
            f"method.re_pnd = {case.method.re_pnd!r}."
        )
    _check_motion(case)
    if case.time.dt_per_period is not None and case.excitation_period is None:
        raise CaseError(
            f"time.dt_per_period = {case.time.dt_per_period!r} needs a periodic motion, and motion.kind = "
            f"{case.motion.kind!r} has no period; give time.dt or neither for the adaptive step."
        )
    if case.time.dt is not None and case.time.dt_per_period is not None:
        raise CaseError(
            "time.dt and time.dt_per_period are both given; give one of them, or neither for the adaptive step."
        )
    if case.dt is not None and case.dt > 0.5 * case.time.end:
        raise CaseError(f"the time step {case.dt!r} s is longer than half of time.end = {case.time.end!r} s.")
    if case.time.dt_min >= case.time.dt_max:
        raise CaseError(f"time.dt_min = {case.time.dt_min!r} s must be below time.dt_max = {case.time.dt_max!r} s.")
    names = [p.name for p in case.probes]
    for i, probe in enumerate(case.probes):
        where = f"probes[{i}]"
        if not probe.name or not all(c.isalnum() or c in "_-" for c in probe.name):
            raise CaseError(f"{where}.name = {probe.name!r} must be a non-empty name of letters, digits, _ and -.")
        if probe.name == "time":
            raise CaseError(f"{where}.name = 'time' is taken by the probe time axis; choose another name.")
        if names.count(probe.name) > 1:
            raise CaseError(f"{where}.name = {probe.name!r} is used by more than one probe.")
        if probe.kind == "force":
            walls = ("all", "left", "right", "floor", "ceiling", *(b.name for b in case.baffles))
            if probe.wall not in walls:
                raise CaseError(
                    f"{where}.wall = {probe.wall!r} is not allowed; choose one of {', '.join(map(repr, walls))}."
                )
            if probe.wall == "ceiling" and not tank.closed:
                raise CaseError(f"{where}.wall = 'ceiling' names no wall: tank.closed is false.")
            continue
        if probe.wall != "all":
            raise CaseError(f"{where}.wall = {probe.wall!r} is for force probes; this probe's kind is {probe.kind!r}.")
        x, y = probe.position
        tol = 1e-9
        if not (-tol <= x <= tank.length + tol) or (probe.kind == "pressure" and not (-tol <= y <= tank.height + tol)):
            raise CaseError(
                f"{where}.position = [{x}, {y}] is outside the tank [0, {tank.length}] x [0, {tank.height}] m."
            )
        if probe.kind == "pressure" and tank.vertices is not None:
            import numpy as np  # a polygon's check only

            from mps_cli.tank import distance_to_segments, inside_polygon

            point, vertices = np.array([[x, y]]), case.polygon.vertices
            on_wall = distance_to_segments(point, vertices, np.roll(vertices, -1, axis=0))[0] <= 0.5 * l0
            if not (inside_polygon(point, vertices)[0] or on_wall):
                raise CaseError(f"{where}.position = [{x}, {y}] is outside the tank's polygon (tank.vertices).")


# --------------------------------------------------------------------------------------------------
# Resolved TOML out
# --------------------------------------------------------------------------------------------------


def case_to_dict(case: Case) -> dict[str, Any]:
    """The resolved case as plain TOML-able data: every key with its value, unset options left out."""

    def default(value: Any, f: dataclasses.Field) -> Any:
        if isinstance(value, Method):  # a method key's default is its preset's value
            return PRESETS[value.preset].get(f.name, f.default)
        return f.default

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {
                f.name: plain(getattr(value, f.name))
                for f in dataclasses.fields(value)
                if getattr(value, f.name) is not None
                and not (f.metadata.get("quiet") and getattr(value, f.name) == default(value, f))
            }
        if isinstance(value, tuple):
            return [plain(v) for v in value]
        return value

    data = plain(case)
    if case.motion.kind in ("roll", "combined", "file"):
        data["motion"]["center"] = list(case.roll_center)
    return data


def case_to_toml(case: Case) -> str:
    """The resolved case as TOML text; `parse_case` of it gives the same case back."""
    return tomli_w.dumps(case_to_dict(case))


def schema_rows() -> list[tuple[str, Any, str, str]]:
    """(key, default, unit, help) for every case key, for `mps check --keys` and the README."""
    rows: list[tuple[str, Any, str, str]] = [("title", Case.title, "", _field(Case, "title").metadata["help"])]
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            rows.append((f"{section}.{f.name}", f.default, f.metadata["unit"], f.metadata["help"]))
            if cls is Motion and f.name == "components":
                for c in dataclasses.fields(MotionComponent):
                    rows.append((f"motion.components[].{c.name}", c.default, c.metadata["unit"], c.metadata["help"]))
    for f in dataclasses.fields(Probe):
        rows.append((f"probes[].{f.name}", f.default, f.metadata["unit"], f.metadata["help"]))
    return rows
