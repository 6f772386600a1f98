"""Complete NVE runs of a propane box, with the principal-axis integrator or OpenMM's Verlet.

This is the layer the command line calls: it builds the system, runs it, samples the energy,
writes the output folder and returns the measured figures; the command line only parses and
prints. :func:`make_engine` picks the engine of a run from its settings
(:mod:`omm_axes.app.engines`): forces from the NumPy backend (``platform="numpy"``) or from an
OpenMM platform, and ``integrator="verlet"`` is OpenMM's ``VerletIntegrator`` with the molecules'
constraints, so that both sides of a comparison are one option apart.

The output folder is written under a temporary name and renamed when the run is complete, so
a folder with the final name is never half-written.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import platform as python_platform
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from omm_axes import __version__
from omm_axes.app.engines import (
    AxisIntegratorEngine,
    NumpyEngine,
    RunEngine,
    RunModel,
    VerletEngine,
    leapfrog_start,
)
from omm_axes.core.schemes import METHODS
from omm_axes.models.propane import (
    DEFAULT_TEMPERATURE,
    PAPER_TABLES,
    PropaneBox,
    PropaneModel,
    build_propane,
)
from omm_axes.units import FEMTOSECOND

__all__ = [
    "DEFAULT_START_TIMESTEP_FS",
    "ENERGY_COLUMNS",
    "INTEGRATORS",
    "OUTPUT_FILES",
    "PropaneRun",
    "RunEngine",
    "RunResult",
    "energy_statistics",
    "leapfrog_start",
    "make_engine",
    "paper_figures",
    "propane_model",
    "run_propane",
]

#: Integrators a run can use: this package's schemes and OpenMM's constrained Verlet.
INTEGRATORS = (*METHODS, "verlet")
#: RK5 start step of the paper scheme on the numpy platform, fs (the paper's).
DEFAULT_START_TIMESTEP_FS = 0.52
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
    """Settings of an NVE run of a propane box: the options of ``omm-axes run``.

    MD units, timesteps in fs for readability. :meth:`validate` names the command line's flags
    in its messages.

    Attributes
    ----------
    start_timestep_fs : float or None
        RK5 start step of the paper scheme on the numpy platform; None: the paper's 0.52 fs. On
        OpenMM platforms the start is always RK5 substeps of a quarter of the timestep, and a
        value here is refused.
    outer_bond_length : float or None
        Unequal bonds (nm): OpenMM then uses CCMA instead of SETTLE.
    """

    cells: int = 2
    temperature: float = DEFAULT_TEMPERATURE
    density: float = 2.5
    outer_bond_length: float | None = None
    seed: int = 0
    cutoff: float = 0.9
    switch_distance: float | None = 0.6
    image_sum: bool = False
    platform: str = "numpy"
    integrator: str = "paper"
    form: str = "lagrangian"
    correction: str | None = "paper"
    timestep_fs: float = 2.1
    start_timestep_fs: float | None = None
    constraint_tolerance: float = 1e-10
    steps: int = 1000
    report_interval: int = 10

    def validate(self) -> None:
        """One-line ValueErrors for settings that cannot run, before anything is built."""
        if self.steps < 1:
            raise ValueError(f"--steps must be at least 1, got {self.steps}")
        if self.report_interval < 1:
            raise ValueError(f"--report-interval must be at least 1, got {self.report_interval}")
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"--integrator: unknown integrator {self.integrator!r}; choose one of: {', '.join(INTEGRATORS)}"
            )
        if self.timestep_fs <= 0:
            raise ValueError(f"--timestep must be positive, got {self.timestep_fs} fs")
        if self.start_timestep_fs is not None and self.start_timestep_fs <= 0:
            raise ValueError(f"--start-timestep must be positive, got {self.start_timestep_fs} fs")
        if self.density <= 0:
            raise ValueError(f"--density must be positive, got {self.density} molecules/nm^3")
        if self.temperature < 0:
            raise ValueError(f"--temperature must not be negative, got {self.temperature} K")
        if self.cutoff <= 0:
            raise ValueError(f"--cutoff must be positive, got {self.cutoff} nm")
        if self.switch_distance is not None and not 0 < self.switch_distance < self.cutoff:
            raise ValueError(
                f"--switch-distance {self.switch_distance} nm must lie below --cutoff {self.cutoff} nm; "
                "give a smaller one, or 0 for none"
            )
        if self.platform == "numpy":
            if self.integrator == "verlet":
                raise ValueError(
                    "--integrator verlet needs an OpenMM platform (--platform Reference, CPU, ...), not numpy"
                )
            return
        from omm_axes.openmm.forces import available_platforms

        names = available_platforms()
        if self.platform not in names:
            raise ValueError(f"--platform: unknown platform {self.platform!r}; available: numpy, {', '.join(names)}")
        if self.image_sum:
            raise ValueError("--image-sum is a numpy-platform option; OpenMM uses the minimum image: drop it")
        if self.start_timestep_fs is not None:
            raise ValueError(
                "--start-timestep is a numpy-platform option; on OpenMM platforms the paper scheme starts "
                "with RK5 steps of a quarter of --timestep: drop it"
            )


def propane_model(box: PropaneBox, settings: PropaneRun) -> RunModel:
    """What the run engines need from a propane box, with the forces of ``settings``."""

    def angle_error(positions: NDArray) -> float:
        molecules = positions.reshape(-1, 3, 3)
        first, second = molecules[:, 0] - molecules[:, 1], molecules[:, 2] - molecules[:, 1]
        cosine = np.einsum("md,md->m", first, second) / (
            np.linalg.norm(first, axis=1) * np.linalg.norm(second, axis=1)
        )
        angle = np.arccos(np.clip(cosine, -1.0, 1.0))
        return float(np.abs(angle - np.radians(box.model.bond_angle)).max())

    equal = box.model.outer_bond_length in (None, box.model.bond_length)
    return RunModel(
        bodies=box.rigid_bodies(),
        positions=box.positions,
        velocities=box.velocities,
        openmm_system=partial(box.to_openmm, settings.cutoff, settings.switch_distance),
        write_pdb=box.write_pdb,
        topology=box.to_topology,
        numpy_forces=partial(
            box.lennard_jones, settings.cutoff, settings.switch_distance, image_sum=settings.image_sum
        ),
        angle_error=angle_error,
        constraint_solver="SETTLE (two equal bonds, equal end masses)" if equal else "CCMA (unequal bonds)",
    )


def make_engine(settings: PropaneRun, model: RunModel) -> RunEngine:
    """The engine of a run: NumPy backend, AxisIntegrator or OpenMM's Verlet, as ``settings`` say."""
    h = settings.timestep_fs * FEMTOSECOND
    if settings.platform == "numpy":
        start = DEFAULT_START_TIMESTEP_FS if settings.start_timestep_fs is None else settings.start_timestep_fs
        return NumpyEngine(
            model, settings.integrator, h, start * FEMTOSECOND, form=settings.form, correction=settings.correction
        )
    if settings.integrator == "verlet":
        return VerletEngine(model, settings.platform, h, settings.constraint_tolerance)
    return AxisIntegratorEngine(
        model, settings.platform, settings.integrator, h, form=settings.form, correction=settings.correction
    )


def paper_figures(settings: PropaneRun, molecules: int) -> dict[str, Any] | None:
    """The paper's published figures for a run of its protocol (Table 2 or 3), else None.

    The protocol: the paper scheme with its correction, the Table 1 model, NVE, and the size,
    length and timesteps of one of the tables.
    """
    if settings.integrator != "paper" or settings.correction != "paper":
        return None
    if settings.density != PropaneModel().number_density or settings.outer_bond_length is not None:
        return None
    for table in PAPER_TABLES.values():
        start = settings.start_timestep_fs
        if (
            molecules == table["molecules"]
            and settings.steps == table["steps"]
            and settings.timestep_fs == table["timestep_fs"]
            and (start is None or start == table["start_timestep_fs"])
        ):
            return table
    return None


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
    half_edge = float(box.box.min()) / 2
    if settings.cutoff > half_edge and not (settings.platform == "numpy" and settings.image_sum):
        remedy = ", or --image-sum on the numpy platform" if settings.platform == "numpy" else ""
        raise ValueError(
            f"--cutoff {settings.cutoff} nm exceeds half the box edge ({half_edge:.3f} nm) of this "
            f"{box.n_molecules}-molecule box; use a smaller --cutoff or more --cells{remedy}"
        )
    folder = _Output(None if output is None else Path(output))
    try:
        return _run(settings, box, folder, progress)
    except BaseException:
        folder.abandon()
        raise


def _run(settings: PropaneRun, box: PropaneBox, output: _Output, progress) -> RunResult:
    engine = make_engine(settings, propane_model(box, settings))
    with contextlib.ExitStack() as files:
        dcd = writer = None
        if output.folder is not None:
            from openmm.app import DCDFile

            engine.write_start(output.partial)
            dcd_stream = files.enter_context(open(output.path("trajectory.dcd"), "wb"))
            dcd = DCDFile(dcd_stream, box.to_topology(), engine.timestep, 0, settings.report_interval)
            writer = csv.DictWriter(
                files.enter_context(open(output.path("energies.csv"), "w", newline="")), fieldnames=ENERGY_COLUMNS
            )
            writer.writeheader()
        rows = [engine.observe()]
        if writer is not None:
            writer.writerow(rows[0])
        start = time.perf_counter()
        stepping = 0.0  # time in the integrator alone, without sampling and output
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
            "paper": paper_figures(settings, box.n_molecules),
        },
    )
    if output.folder is not None:
        output.path("summary.json").write_text(json.dumps(result.summary(), indent=2, default=float))
        output.finish()
    return result
