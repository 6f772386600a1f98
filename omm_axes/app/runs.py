"""Complete NVE runs of a propane box, with the principal-axis integrator or OpenMM's Verlet.

This is the layer the command line calls: it builds the system, runs it, samples the energy,
writes the output folder and returns the measured figures; the command line only parses and
prints. Forces come from the NumPy backend (``platform="numpy"``) or from an OpenMM platform;
``integrator="verlet"`` is OpenMM's ``VerletIntegrator`` with the molecules' constraints, so
that both sides of a comparison are one option apart.

The output folder is written under a temporary name and renamed when the run is complete, so
a folder with the final name is never half-written.
"""

from __future__ import annotations

import csv
import json
import os
import platform as python_platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes import __version__
from omm_axes.core.dynamics import AxisDynamics
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.schemes import METHODS
from omm_axes.models.propane import DEFAULT_TEMPERATURE, PropaneBox, PropaneModel, build_propane
from omm_axes.units import BOLTZMANN, FEMTOSECOND

__all__ = [
    "ENERGY_COLUMNS",
    "INTEGRATORS",
    "OUTPUT_FILES",
    "PAPER_TABLES",
    "PropaneRun",
    "RunEngine",
    "RunResult",
    "energy_statistics",
    "leapfrog_start",
    "run_propane",
]

#: The paper's Tables 2 and 3 (molecules, steps, percentage variation in energy, max scalar-product deviation).
PAPER_TABLES = {
    2: {"molecules": 2, "steps": 3000, "energy_variation_percent": 3e-8, "max_scalar_product_deviation": 1e-14},
    3: {"molecules": 16, "steps": 1000, "energy_variation_percent": 1e-8, "max_scalar_product_deviation": 1e-13},
}
#: Integrators a run can use: this package's schemes and OpenMM's constrained Verlet.
INTEGRATORS = (*METHODS, "verlet")
#: Columns of energies.csv (energies kJ/mol, time ps, temperature K).
ENERGY_COLUMNS = (
    "step",
    "time_ps",
    "potential",
    "kinetic_translational",
    "kinetic_rotational",
    "total",
    "temperature",
    "constraint_deviation",
)
#: Files of an output folder.
OUTPUT_FILES = ("topology.pdb", "trajectory.dcd", "energies.csv", "system.xml", "state0.xml", "summary.json")


def energy_statistics(times: NDArray, energies: NDArray) -> dict[str, float]:
    """Energy-conservation figures of a sampled total energy.

    Returns
    -------
    dict
        ``energy_variation_percent`` = 100 (max E - min E) / |mean E| (the paper's
        "percentage variation in energy", read as the full range over the run);
        ``relative_std`` = std(E) / |mean E|; ``relative_drift_per_ps`` = slope of a
        least-squares line through E(t), divided by |mean E| (1/ps); and the mean (kJ/mol).
    """
    energies = np.asarray(energies, dtype=float)
    times = np.asarray(times, dtype=float)
    scale = abs(float(energies.mean()))
    slope = float(np.polyfit(times, energies, 1)[0]) if energies.size > 2 else 0.0
    return {
        "energy_mean": float(energies.mean()),
        "energy_variation_percent": 100.0 * float(energies.max() - energies.min()) / scale,
        "relative_std": float(energies.std()) / scale,
        "relative_drift_per_ps": slope / scale,
    }


@dataclass
class PropaneRun:
    """Settings of an NVE run of a propane box (MD units; timesteps in fs for readability)."""

    cells: int = 2
    temperature: float = DEFAULT_TEMPERATURE
    density: float = 2.5
    outer_bond_length: float | None = None  # unequal bonds: OpenMM then uses CCMA instead of SETTLE
    seed: int = 0
    cutoff: float = 0.9
    switch_distance: float | None = 0.6
    image_sum: bool = False
    platform: str = "numpy"
    integrator: str = "paper"
    form: str = "lagrangian"
    correction: str | None = "paper"
    timestep_fs: float = 2.1
    start_timestep_fs: float = 0.52
    constraint_tolerance: float = 1e-10
    steps: int = 1000
    report_interval: int = 10

    def validate(self) -> None:
        """One-line ValueErrors for settings that cannot run, before anything is built."""
        if self.steps < 1:
            raise ValueError(f"steps must be at least 1, got {self.steps}")
        if self.report_interval < 1:
            raise ValueError(f"report interval must be at least 1, got {self.report_interval}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; choose one of: {', '.join(INTEGRATORS)}")
        if self.timestep_fs <= 0 or self.start_timestep_fs <= 0:
            raise ValueError("timesteps must be positive")
        if self.platform == "numpy":
            if self.integrator == "verlet":
                raise ValueError("the verlet integrator needs an OpenMM platform (Reference, CPU, ...), not numpy")
        else:
            from omm_axes.openmm.forces import available_platforms

            names = available_platforms()
            if self.platform not in names:
                raise ValueError(f"unknown platform {self.platform!r}; available: numpy, {', '.join(names)}")
            if self.image_sum:
                raise ValueError("image_sum is a NumPy-backend option; OpenMM uses the minimum image")


@dataclass
class RunResult:
    """What a run measured."""

    settings: PropaneRun
    molecules: int
    times: NDArray
    energies: dict[str, NDArray]
    statistics: dict[str, float]
    diagnostics: dict[str, Any]
    wall_time_s: float
    steps_per_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: settings, versions, figures and diagnostics."""
        import mdtraj
        import openmm

        return {
            "settings": asdict(self.settings),
            "molecules": self.molecules,
            "versions": {
                "omm_axes": __version__,
                "openmm": openmm.__version__,
                "numpy": np.__version__,
                "mdtraj": mdtraj.__version__,
                "python": python_platform.python_version(),
            },
            **self.statistics,
            **self.diagnostics,
            **self.extra,
            "wall_time_s": self.wall_time_s,
            "steps_per_s": self.steps_per_s,
        }


class _Output:
    """An output folder written under a temporary name and renamed when complete."""

    def __init__(self, folder: Path | None):
        self.folder = folder
        self.partial = None if folder is None else folder.with_name(folder.name + ".partial")
        if folder is None:
            return
        if folder.exists() and any(folder.iterdir()):
            raise ValueError(f"output folder {folder} exists and is not empty; choose another or remove it")
        try:
            if self.partial.exists():
                shutil.rmtree(self.partial)
            self.partial.mkdir(parents=True)
        except OSError as error:
            raise ValueError(f"cannot create output folder {folder}: {error.strerror or error}") from None

    def path(self, name: str) -> Path:
        return self.partial / name

    def finish(self) -> None:
        if self.folder is not None:
            if self.folder.exists():
                self.folder.rmdir()
            os.replace(self.partial, self.folder)

    def abandon(self) -> None:
        if self.partial is not None and self.partial.exists():
            shutil.rmtree(self.partial, ignore_errors=True)


def leapfrog_start(context, timestep: float, tolerance: float) -> None:
    """Turn the on-step velocities v(0) in ``context`` into a leapfrog start v(-h/2) = v(0) - (h/2) a(0).

    OpenMM's VerletIntegrator takes the Context's velocities as half a step behind the positions
    (and reports the kinetic energy of v + (h/2) a); shifting them back, tangent to the
    constraints, makes it start from the same state as an integrator with on-step velocities.
    """
    state = context.getState(getVelocities=True, getForces=True)
    system = context.getSystem()
    masses = np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])[:, None]
    acceleration = state.getForces(asNumpy=True)._value / masses
    context.setVelocities(state.getVelocities(asNumpy=True)._value - 0.5 * timestep * acceleration)
    context.applyVelocityConstraints(tolerance)


def _translational_rotational(bodies: RigidBodySet, positions: NDArray, velocities: NDArray) -> tuple[float, float]:
    """Translational and rotational kinetic energy of the rigid motion nearest to the site velocities (kJ/mol)."""
    _, axes, center_velocities, axes_velocity = bodies.project_site_state(positions, velocities)
    rigid = bodies.site_velocities(center_velocities, axes_velocity)
    total = 0.5 * float(bodies.site_masses @ np.sum(rigid**2, axis=1))
    translational = 0.5 * float(bodies.masses @ np.sum(center_velocities**2, axis=1))
    return translational, total - translational


def _geometry_errors(box: PropaneBox, positions: NDArray) -> tuple[float, float]:
    """max | |r_i - r_j| - d_ij | over the site pairs of every molecule (nm), and max |angle - angle_0| (rad)."""
    molecules = positions.reshape(-1, 3, 3)
    lengths = np.linalg.norm(molecules[:, [0, 1, 0]] - molecules[:, [1, 2, 2]], axis=-1)
    first, second = molecules[:, 0] - molecules[:, 1], molecules[:, 2] - molecules[:, 1]
    cosine = np.einsum("md,md->m", first, second) / (lengths[:, 0] * lengths[:, 1])
    angle = np.arccos(np.clip(cosine, -1.0, 1.0))
    bond_error = float(np.abs(lengths - box.model.site_distances()).max())
    return bond_error, float(np.abs(angle - np.radians(box.model.bond_angle)).max())


class RunEngine:
    """A propane run on either backend with either integrator, stepped and observed the same way.

    ``step(n)`` advances, ``observe()`` returns one row of energies.csv, ``positions_velocities()``
    the site state; :func:`run_propane` and the equilibrium comparison drive it.
    """

    def __init__(self, settings: PropaneRun, box: PropaneBox):
        self.settings = settings
        self.box = box
        self.bodies = RigidBodySet(box.rigid_bodies())
        self.dof = box.degrees_of_freedom()
        h = settings.timestep_fs * FEMTOSECOND
        self.h = h
        if settings.platform == "numpy":
            forces = box.lennard_jones(settings.cutoff, settings.switch_distance, image_sum=settings.image_sum)
            self.dynamics = AxisDynamics(
                self.bodies,
                forces,
                method=settings.integrator,
                timestep=h,
                start_timestep=settings.start_timestep_fs * FEMTOSECOND,
                form=settings.form,
                correction=settings.correction,
            )
            self.dynamics.set_site_state(box.positions, box.velocities)
            self.simulation = None
            self.precision = "double"
        else:
            import openmm
            from openmm.app import Simulation

            from omm_axes.openmm.forces import platform_precision
            from omm_axes.openmm.integrator import AxisIntegrator

            system, topology, positions = box.to_openmm(settings.cutoff, settings.switch_distance)
            if settings.integrator == "verlet":
                integrator = openmm.VerletIntegrator(h)
                integrator.setConstraintTolerance(settings.constraint_tolerance)
            else:
                integrator = AxisIntegrator(
                    h, method=settings.integrator, form=settings.form, correction=settings.correction
                )
            platform = openmm.Platform.getPlatformByName(settings.platform)
            self.simulation = Simulation(topology, system, integrator, platform)
            self.simulation.context.setPositions(positions)
            self.simulation.context.setVelocities(box.velocities)
            if settings.integrator == "verlet":
                context = self.simulation.context
                context.applyConstraints(settings.constraint_tolerance)
                context.applyVelocityConstraints(settings.constraint_tolerance)
                leapfrog_start(context, h, settings.constraint_tolerance)
            else:
                integrator.prepare()
            self.system = system
            self.precision = platform_precision(self.simulation.context)
        self.step_count = 0
        self.time = 0.0
        self.max_angle_error = 0.0

    def step(self, steps: int) -> None:
        if self.simulation is None:
            self.dynamics.step(steps)
            self.time = self.dynamics.time
        else:
            self.simulation.step(steps)
            self.time = self.simulation.context.getState().getTime()._value
        self.step_count += steps

    def positions_velocities(self) -> tuple[NDArray, NDArray]:
        if self.simulation is None:
            return self.dynamics.site_positions(), self.dynamics.site_velocities()
        state = self.simulation.context.getState(getPositions=True, getVelocities=True)
        return state.getPositions(asNumpy=True)._value, state.getVelocities(asNumpy=True)._value

    def observe(self) -> dict[str, float]:
        """One row of energies.csv."""
        if self.simulation is None:
            energies = self.dynamics.energies()
            translational, rotational = energies["kinetic_translational"], energies["kinetic_rotational"]
            potential = energies["potential"]
            deviation = self.dynamics.diagnostics()["constraint_deviation"]
        else:
            verlet = self.settings.integrator == "verlet"
            state = self.simulation.context.getState(
                getEnergy=True, getPositions=True, getVelocities=True, getForces=verlet
            )
            potential = state.getPotentialEnergy()._value
            positions = state.getPositions(asNumpy=True)._value
            if verlet:
                # Leapfrog velocities are half a step behind: shift them by (h/2) a and take the rigid
                # part (the mass-weighted projection, as OpenMM's velocity constraints do) - the
                # kinetic energy OpenMM itself reports for VerletIntegrator, split in two.
                masses = self.bodies.site_masses[:, None]
                velocities = state.getVelocities(asNumpy=True)._value
                velocities = velocities + 0.5 * self.h * state.getForces(asNumpy=True)._value / masses
                translational, rotational = _translational_rotational(self.bodies, positions, velocities)
                deviation, angle_error = _geometry_errors(self.box, positions)
                self.max_angle_error = max(self.max_angle_error, angle_error)
            else:
                kinetic = self.simulation.integrator.kinetic_energies()
                translational, rotational = kinetic["kinetic_translational"], kinetic["kinetic_rotational"]
                deviation = self.simulation.integrator.dynamics.diagnostics()["constraint_deviation"]
        kinetic = translational + rotational
        return {
            "step": self.step_count,
            "time_ps": self.time,
            "potential": potential,
            "kinetic_translational": translational,
            "kinetic_rotational": rotational,
            "total": potential + kinetic,
            "temperature": 2.0 * kinetic / (self.dof * BOLTZMANN),
            "constraint_deviation": deviation,
        }

    def diagnostics(self) -> dict[str, Any]:
        if self.settings.integrator == "verlet":
            equal = self.box.model.outer_bond_length == self.box.model.bond_length
            return {
                "constraint_solver": "SETTLE (two equal bonds, equal end masses)" if equal else "CCMA (unequal bonds)",
                "constraint_tolerance": self.settings.constraint_tolerance,
                "max_angle_error_rad": self.max_angle_error,
            }
        dynamics = self.dynamics if self.simulation is None else self.simulation.integrator.dynamics
        found = dynamics.diagnostics()
        keys = ("max_constraint_deviation", "max_constraint_deviation_before_correction", "force_evaluations")
        return {key: found[key] for key in keys}

    def write_start(self, output: _Output) -> None:
        """topology.pdb, system.xml and state0.xml: the very start, rerunnable with plain OpenMM."""
        import openmm

        self.box.write_pdb(output.path("topology.pdb"))
        system, _, _ = self.box.to_openmm(self.settings.cutoff, self.settings.switch_distance)
        positions, velocities = self.positions_velocities()
        context = openmm.Context(
            system, openmm.VerletIntegrator(self.h), openmm.Platform.getPlatformByName("Reference")
        )
        context.setPositions(positions)
        context.setVelocities(velocities)
        state = context.getState(getPositions=True, getVelocities=True)
        output.path("system.xml").write_text(openmm.XmlSerializer.serialize(system))
        output.path("state0.xml").write_text(openmm.XmlSerializer.serialize(state))


def run_propane(
    settings: PropaneRun,
    output: Path | str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> RunResult:
    """Build the propane box of ``settings``, run it NVE and measure it; optionally write ``output``.

    The energy is sampled every ``report_interval`` steps (on the NumPy backend at one extra
    force evaluation each); the wall time, and so ``steps_per_s``, covers the whole loop,
    sampling and output included.
    """
    settings.validate()
    model = PropaneModel(number_density=settings.density, outer_bond_length=settings.outer_bond_length)
    box = build_propane(settings.cells, settings.temperature, seed=settings.seed, model=model)
    if settings.platform != "numpy" and settings.cutoff > box.box.min() / 2:
        raise ValueError(
            f"cutoff {settings.cutoff} nm exceeds half the box edge ({box.box.min() / 2:.3f} nm) of this "
            f"{box.n_molecules}-molecule box; OpenMM needs cutoff <= L/2: use a smaller cutoff or more cells"
        )
    folder = _Output(None if output is None else Path(output))
    try:
        return _run(settings, box, folder, progress)
    except BaseException:
        folder.abandon()
        raise


def _run(settings: PropaneRun, box: PropaneBox, output: _Output, progress) -> RunResult:
    engine = RunEngine(settings, box)
    dcd = None
    if output.folder is not None:
        from openmm.app import DCDFile

        engine.write_start(output)
        dcd_stream = open(output.path("trajectory.dcd"), "wb")  # noqa: SIM115 (closed below)
        topology = box.to_topology()
        dcd = DCDFile(dcd_stream, topology, engine.h, 0, settings.report_interval)
        csv_stream = open(output.path("energies.csv"), "w", newline="")  # noqa: SIM115
        writer = csv.DictWriter(csv_stream, fieldnames=ENERGY_COLUMNS)
        writer.writeheader()
    rows = [engine.observe()]
    if dcd is not None:
        writer.writerow(rows[0])
    start = time.perf_counter()
    stepping = 0.0  # time in the integrator alone, without sampling and output
    try:
        while engine.step_count < settings.steps:
            begin = time.perf_counter()
            engine.step(min(settings.report_interval, settings.steps - engine.step_count))
            stepping += time.perf_counter() - begin
            rows.append(engine.observe())
            if dcd is not None:
                positions, _ = engine.positions_velocities()
                dcd.writeModel(positions)  # nm; the box comes from the topology
                writer.writerow(rows[-1])
            if progress is not None:
                progress(engine.step_count, settings.steps)
        wall = time.perf_counter() - start
    finally:
        if dcd is not None:
            dcd_stream.close()
            csv_stream.close()
    times = np.array([row["time_ps"] for row in rows])
    energies = {key: np.array([row[key] for row in rows]) for key in ENERGY_COLUMNS[2:]}
    diagnostics = engine.diagnostics()
    if settings.integrator == "verlet":
        diagnostics["max_constraint_deviation"] = float(energies["constraint_deviation"].max())
    result = RunResult(
        settings=settings,
        molecules=box.n_molecules,
        times=times,
        energies=energies,
        statistics=energy_statistics(times, energies["total"]),
        diagnostics=diagnostics,
        wall_time_s=wall,
        steps_per_s=settings.steps / wall,
        extra={
            "platform": settings.platform,
            "precision": engine.precision,
            "temperature_final": float(energies["temperature"][-1]),
            "stepping_steps_per_s": settings.steps / stepping,
            "paper": PAPER_TABLES.get({2: 2, 16: 3}.get(box.n_molecules, 0)),
        },
    )
    if output.folder is not None:
        output.path("summary.json").write_text(json.dumps(result.summary(), indent=2, default=float))
        output.finish()
    return result
