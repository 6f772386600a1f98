"""Complete NVE, NVT and NPT runs of a propane box, a water box or a user's System.

This is the layer the command line calls: it builds the system, runs it, samples the energy,
writes the output folder and returns the measured figures; the command line only parses and
prints. :func:`make_engine` picks the engine of a run from its settings
(:mod:`omm_axes.app.engines`): forces from the NumPy backend (``platform="numpy"``) or from an
OpenMM platform, and ``integrator="verlet"`` is OpenMM's ``VerletIntegrator`` with the molecules'
constraints (``LangevinMiddleIntegrator``, and a ``MonteCarloBarostat`` in NPT), so that both sides
of a comparison are one option apart. NVT with the principal-axis integrator is the splitting
scheme with a rigid-body thermostat (:mod:`omm_axes.core.thermostats`).

The output folder is written under a unique temporary name beside it and renamed when the run
is complete (:mod:`omm_axes.app.output`), so a folder with the final name is never half-written;
an interrupted run keeps what it wrote, cut to its last whole report, in ``<output>.incomplete``.
The ensemble of a run is what its System does where it says (:meth:`PropaneRun.resolved`), and
``summary.json`` records the settings as run, read from the Context (:mod:`omm_axes.app.as_run`).
With ``checkpoint_interval`` the run saves a checkpoint every so many steps into that folder, and
:func:`resume_propane` continues it after a crash or a kill.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import platform as python_platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from numpy.typing import NDArray

from omm_axes import __version__
from omm_axes.app.engines import (
    ENSEMBLES,
    THERMOSTATS,
    AxisIntegratorEngine,
    Ensemble,
    NumpyEngine,
    RunEngine,
    RunModel,
    VerletEngine,
    leapfrog_start,
)
from omm_axes.app.output import LOCK_FILE, OutputFolder
from omm_axes.app.trajectory import TrajectoryWriter, truncate_dcd
from omm_axes.app.user_system import SystemBox, load_system_box, water_system_box
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.core.schemes import METHODS
from omm_axes.models.propane import (
    DEFAULT_TEMPERATURE,
    PAPER_TABLES,
    PropaneBox,
    PropaneModel,
    build_propane,
)
from omm_axes.units import BOLTZMANN, FEMTOSECOND

__all__ = [
    "CHECKPOINT_FILE",
    "DEFAULT_START_TIMESTEP_FS",
    "ENERGY_COLUMNS",
    "INTEGRATORS",
    "NPT_COLUMNS",
    "NPT_PLOT",
    "OUTPUT_FILES",
    "PropaneRun",
    "RunEngine",
    "RunInterrupted",
    "RunResult",
    "WATER_FRICTION",
    "energy_statistics",
    "ensemble_statistics",
    "leapfrog_start",
    "make_engine",
    "output_files",
    "paper_figures",
    "propane_model",
    "resume_propane",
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
#: Further columns of energies.csv in NPT: the box volume (nm^3) and the density (g/mL) of each report.
NPT_COLUMNS = ("volume_nm3", "density_g_ml")
#: Files of an output folder.
OUTPUT_FILES = ("topology.pdb", "trajectory.dcd", "energies.csv", "system.xml", "state0.xml", "summary.json")
#: The plot of volume and density against time of an NPT run (with matplotlib, extra ``plots``).
NPT_PLOT = "npt.png"
#: The default friction of a water box's thermostat, 1/ps: a minimized box started at T first cools by
#: about a third as its structure relaxes, and the bath must bring it back to T within the first fifth
#: of a short run (the relaxation takes about 3 / (2 friction), water's heat capacity being three
#: times its kinetic part).
WATER_FRICTION = 10.0
#: g/mL of one amu per nm^3.
_G_ML_PER_AMU_NM3 = 1.66053906660e-3
#: The last checkpoint of an in-progress folder (engine state and how far the files had got).
CHECKPOINT_FILE = "checkpoint.npz"
#: Files of an in-progress folder that a complete one does not keep.
INTERNAL_FILES = (LOCK_FILE, CHECKPOINT_FILE, CHECKPOINT_FILE + ".tmp")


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
    """Settings of a run of a propane box, a water box or a user's System: the options of ``omm-axes run``.

    MD units, timesteps in fs for readability. :meth:`validate` names the command line's flags
    in its messages.

    Attributes
    ----------
    integrator : str or None
        None: ``"paper"`` in NVE, ``"splitting"`` otherwise.
    start_timestep_fs : float or None
        RK5 start step of the paper scheme on the numpy platform; None: the paper's 0.52 fs. On
        OpenMM platforms the start is always RK5 substeps of a quarter of the timestep, and a
        value here is refused.
    outer_bond_length : float or None
        Unequal bonds (nm): OpenMM then uses CCMA instead of SETTLE.
    checkpoint_interval : int or None
        Steps between checkpoints of a run with an output folder (a multiple of
        ``report_interval``); None: none.
    ensemble : {"nve", "nvt", "npt"} or None
        NVT and NPT hold the heat bath at ``temperature`` (also the start's temperature). None:
        what the System does (NPT with a barostat in it, NVT with an ``AndersenThermostat``), else
        NVT for a water box and NVE otherwise; a given ensemble that the System contradicts is
        refused (:meth:`resolved`).
    thermostat : {"langevin", "csvr"} or None
        Langevin (friction ``friction`` on translation and rotation) or stochastic velocity
        rescaling (relaxation time 1 / ``friction``); OpenMM's integrator is Langevin only. None:
        Langevin (the System's ``AndersenThermostat`` where it has one).
    friction : float or None
        1/ps; None: 1/ps, for a water box :data:`WATER_FRICTION`.
    pressure : float or None
        NPT pressure (bar); None: the System's barostat's, else 1 bar.
    equilibration_steps : int or None
        Steps at the start left out of the NVT and NPT statistics; None: a fifth of ``steps`` in
        NVT and NPT, 0 in NVE (whose energy-conservation figures cover the whole run).
    blocks : int
        Blocks of the block-average errors of the NVT and NPT means.
    system, state, pdb : str or None
        A user's System instead of propane: ``XmlSerializer`` files of the System and the start
        State, and optionally a PDB for the trajectory's atom names
        (:func:`~omm_axes.app.user_system.load_system_box`). The propane options do not apply.
    water, molecules, ion_pairs : str or None, int, int
        A water box of this model instead of propane (:func:`~omm_axes.app.user_system.water_system_box`).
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
    integrator: str | None = None
    form: str = "lagrangian"
    correction: str | None = "paper"
    timestep_fs: float = 2.1
    start_timestep_fs: float | None = None
    constraint_tolerance: float = 1e-10
    steps: int = 1000
    report_interval: int = 10
    checkpoint_interval: int | None = None
    ensemble: str | None = None
    thermostat: str | None = None
    friction: float | None = None
    pressure: float | None = None
    equilibration_steps: int | None = None
    blocks: int = 5
    system: str | None = None
    state: str | None = None
    pdb: str | None = None
    water: str | None = None
    molecules: int = 216
    ion_pairs: int = 0

    def ensemble_settings(self) -> Ensemble:
        """The :class:`~omm_axes.app.engines.Ensemble` of the run; the thermostat's seed follows ``seed``."""
        s = self.resolved()
        return Ensemble(
            str(s.ensemble), s.thermostat or "langevin", s.temperature, s.friction or 1.0, s.pressure, s.seed + 1
        )

    def resolved(self, system: Any = None) -> PropaneRun:
        """These settings with the ensemble and its defaults filled in, from what ``system`` does where given.

        A barostat in the System makes the run NPT (its pressure the run's), an ``AndersenThermostat``
        NVT with that thermostat; an ``ensemble``, ``pressure``, ``temperature`` or ``thermostat`` that
        contradicts them is a one-line ValueError. Applied to settings already resolved, it changes nothing.
        """
        import openmm.unit as unit

        from omm_axes.app.as_run import system_ensemble_forces

        barostat, andersen = (None, None) if system is None else system_ensemble_forces(system)
        found = "npt" if barostat is not None else "nvt" if andersen is not None else None
        if found is not None and self.ensemble is not None and self.ensemble != found:
            holder = type(barostat if barostat is not None else andersen).__name__
            raise ValueError(
                f"--ensemble {self.ensemble} contradicts the System, whose {holder} makes the run {found.upper()}: "
                f"give --ensemble {found} (or none), or remove the {holder} from the System"
            )
        ensemble = self.ensemble or found or ("nvt" if self.water is not None else "nve")
        thermostat, friction, pressure = self.thermostat, self.friction, self.pressure
        if ensemble == "nve" and (thermostat is not None or friction is not None):
            raise ValueError("--thermostat and --friction apply to --ensemble nvt or npt: drop them, or choose one")
        if thermostat == "andersen" and andersen is None and system is not None:
            raise ValueError("--thermostat: choose langevin or csvr (andersen is a System's own AndersenThermostat)")
        for force in (barostat, andersen):
            if force is None:
                continue
            held = force.getDefaultTemperature().value_in_unit(unit.kelvin)
            if not math.isclose(held, self.temperature, rel_tol=1e-9):
                raise ValueError(
                    f"the System's {type(force).__name__} is at {held:g} K but --temperature is "
                    f"{self.temperature:g} K: give --temperature {held:g}"
                )
        if andersen is not None:
            if thermostat not in (None, "andersen") or (friction is not None and thermostat is None):
                raise ValueError(
                    "the System's AndersenThermostat is the run's heat bath: drop --thermostat and --friction, "
                    "or remove it from the System"
                )
            thermostat = "andersen"
            friction = andersen.getDefaultCollisionFrequency().value_in_unit(unit.picosecond**-1)
        if (
            barostat is not None
            and hasattr(barostat, "getDefaultPressure")
            and type(barostat).__name__ == ("MonteCarloBarostat")
        ):
            held = barostat.getDefaultPressure().value_in_unit(unit.bar)
            if pressure is not None and not math.isclose(pressure, held, rel_tol=1e-9):
                raise ValueError(
                    f"--pressure {pressure:g} bar differs from the {held:g} bar of the System's MonteCarloBarostat: "
                    "drop --pressure or change the System"
                )
            pressure = held
        if ensemble != "nve":
            thermostat = thermostat or "langevin"
            if friction is None:
                friction = WATER_FRICTION if self.water is not None else 1.0
        integrator = self.integrator or ("paper" if ensemble == "nve" else "splitting")
        equilibration = self.equilibration_steps
        if equilibration is None:
            equilibration = 0 if ensemble == "nve" else self.steps // 5
        return replace(
            self,
            ensemble=ensemble,
            thermostat=thermostat,
            friction=friction,
            pressure=pressure,
            integrator=integrator,
            equilibration_steps=equilibration,
        )

    def _validate_ensemble(self) -> None:
        """Checks of the ensemble options, on settings made concrete by :meth:`resolved`."""
        if self.ensemble not in ENSEMBLES:
            raise ValueError(f"--ensemble: unknown ensemble {self.ensemble!r}; choose one of: {', '.join(ENSEMBLES)}")
        if self.thermostat == "andersen" and self.system is None:
            raise ValueError("--thermostat: choose langevin or csvr (andersen is a System's own AndersenThermostat)")
        if self.thermostat not in (None, "andersen", *THERMOSTATS):
            raise ValueError(
                f"--thermostat: unknown thermostat {self.thermostat!r}; choose one of: {', '.join(THERMOSTATS)}"
            )
        if self.friction is not None and not self.friction > 0:
            raise ValueError(f"--friction must be positive, got {self.friction} /ps")
        if self.equilibration_steps is not None and not 0 <= self.equilibration_steps < self.steps:
            raise ValueError(
                f"--equilibration {self.equilibration_steps} must lie in 0 .. --steps {self.steps} minus 1"
            )
        if self.blocks < 2:
            raise ValueError(f"--blocks must be at least 2, got {self.blocks}")
        if self.pressure is not None and self.ensemble != "npt":
            raise ValueError(f"--pressure applies to --ensemble npt, not {self.ensemble}: drop it or use npt")
        if self.ensemble == "nve" or self.thermostat == "andersen":
            return
        if self.integrator == "verlet":
            if self.thermostat != "langevin":
                raise ValueError(
                    f"--integrator verlet is OpenMM's LangevinMiddleIntegrator in {self.ensemble}; "
                    "OpenMM has no stochastic velocity rescaling: use --thermostat langevin"
                )
            return
        if self.integrator != "splitting":
            raise ValueError(
                f"--ensemble {self.ensemble} with the principal-axis integrator uses the splitting scheme's "
                f"thermostats, not {self.integrator}: use --integrator splitting (or verlet)"
            )
        if self.ensemble == "npt" and self.platform == "numpy":
            raise ValueError(
                "--ensemble npt needs OpenMM's MonteCarloBarostat, which the numpy platform does not have: "
                "use --platform Reference or CPU"
            )

    @property
    def user_system(self) -> bool:
        """Whether the run is of a given System or a water box rather than propane."""
        return self.system is not None or self.water is not None

    def validate(self) -> None:
        """One-line ValueErrors for settings that cannot run, before anything is built.

        The ensemble is checked as :meth:`resolved` fills it in without a System; a run of a System
        checks it again against what the System holds.
        """
        self._validate_basic()
        self.resolved()._validate_ensemble()

    def _validate_basic(self) -> None:
        if self.system is not None and self.water is not None:
            raise ValueError("--system and a water box exclude each other: give one")
        if (self.system is None) != (self.state is None):
            raise ValueError("--system and --state go together: give the System's XML and a State's XML")
        if self.pdb is not None and self.system is None:
            raise ValueError("--pdb names the atoms of a --system: give --system and --state too")
        if self.user_system and self.platform == "numpy":
            raise ValueError(
                "a System runs with its own forces on an OpenMM platform: give --platform CPU (or another)"
            )
        if self.steps < 1:
            raise ValueError(f"--steps must be at least 1, got {self.steps}")
        if self.report_interval < 1:
            raise ValueError(f"--report-interval must be at least 1, got {self.report_interval}")
        if self.checkpoint_interval is not None and (
            self.checkpoint_interval < 1 or self.checkpoint_interval % self.report_interval
        ):
            raise ValueError(
                f"--checkpoint-interval {self.checkpoint_interval} must be a positive multiple of "
                f"--report-interval {self.report_interval}"
            )
        if self.integrator == "verlet":
            given = [("--form", self.form != "lagrangian"), ("--no-correction", self.correction != "paper")]
            flags = [flag for flag, changed in given if changed]
            if flags:
                raise ValueError(
                    f"{' and '.join(flags)} apply to the principal-axis integrators, not to --integrator verlet: "
                    "drop them"
                )
        if self.integrator is not None and self.integrator not in INTEGRATORS:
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
        numpy_forces_settings={
            "cutoff_nm": settings.cutoff,
            "switch_distance_nm": settings.switch_distance,
            "image_sum": settings.image_sum,
        },
    )


def make_engine(settings: PropaneRun, model: RunModel) -> RunEngine:
    """The engine of a run: NumPy backend, AxisIntegrator or OpenMM's Verlet, as ``settings`` say."""
    settings = settings.resolved()
    h = settings.timestep_fs * FEMTOSECOND
    ensemble = settings.ensemble_settings()
    if settings.platform == "numpy":
        start = DEFAULT_START_TIMESTEP_FS if settings.start_timestep_fs is None else settings.start_timestep_fs
        return NumpyEngine(
            model,
            str(settings.integrator),
            h,
            start * FEMTOSECOND,
            form=settings.form,
            correction=settings.correction,
            ensemble=ensemble,
        )
    if settings.integrator == "verlet":
        return VerletEngine(model, settings.platform, h, settings.constraint_tolerance, ensemble=ensemble)
    return AxisIntegratorEngine(
        model,
        settings.platform,
        str(settings.integrator),
        h,
        form=settings.form,
        correction=settings.correction,
        ensemble=ensemble,
    )


def paper_figures(settings: PropaneRun, molecules: int) -> dict[str, Any] | None:
    """The paper's published figures for a run of its protocol (Table 2 or 3), else None.

    The protocol: the paper scheme with its correction, the Table 1 model, NVE, and the size,
    length and timesteps of one of the tables.
    """
    settings = settings.resolved()
    if (
        settings.integrator != "paper"
        or settings.correction != "paper"
        or settings.ensemble != "nve"
        or settings.user_system
    ):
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
    #: Where the output folder went (``None`` without one).
    folder: Path | None = None
    #: Platform, forces, box and integrator as run, read from the Context (:meth:`RunEngine.as_run`).
    as_run: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary: the settings that apply to the run, the settings as run, versions, figures."""
        import mdtraj
        import openmm

        return {
            "complete": True,
            "settings": applicable_settings(self.settings),
            "as_run": self.as_run,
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


#: Settings that apply only to some runs: the propane box's, a water box's, a System's, the numpy platform's.
_PROPANE_ONLY = ("cells", "density", "outer_bond_length", "cutoff", "switch_distance", "image_sum")
_WATER_ONLY = ("water", "molecules", "ion_pairs")
_SYSTEM_ONLY = ("system", "state", "pdb")


def applicable_settings(settings: PropaneRun) -> dict[str, Any]:
    """The settings of a run without those that do not apply to it (a System's run has no propane cutoff)."""
    dropped: set[str] = set()
    if settings.user_system:
        dropped.update(_PROPANE_ONLY)
    if settings.water is None:
        dropped.update(_WATER_ONLY)
    if settings.system is None:
        dropped.update(_SYSTEM_ONLY)
    if settings.platform != "numpy":
        dropped.add("start_timestep_fs")
    if settings.integrator == "verlet":
        dropped.update(("form", "correction"))
    if settings.ensemble == "nve":
        dropped.update(("thermostat", "friction", "blocks"))
    if settings.ensemble != "npt":
        dropped.add("pressure")
    return {key: value for key, value in asdict(settings).items() if key not in dropped}


def output_files(settings: PropaneRun) -> tuple[str, ...]:
    """The files of a complete output folder of ``settings`` (resolved); NPT adds its plot where it can."""
    return OUTPUT_FILES + ((NPT_PLOT,) if settings.resolved().ensemble == "npt" else ())


class RunInterrupted(KeyboardInterrupt):
    """A run stopped by an interruption, with what it measured up to ``step`` (the files' last report)."""

    def __init__(
        self, result: RunResult, step: int, checkpoint_step: int | None, stopped_by: BaseException | None = None
    ):
        super().__init__(f"at step {step}")
        self.result = result
        self.step = step
        self.checkpoint_step = checkpoint_step
        #: The KeyboardInterrupt that stopped it (a signal handler's own subclass, say).
        self.stopped_by = stopped_by


def _prepare(settings: PropaneRun) -> tuple[PropaneRun, PropaneBox | SystemBox, str]:
    """The resolved settings, the box (or System) and where the ensemble came from; one-line ValueErrors."""
    settings._validate_basic()
    if settings.system is not None and settings.state is not None:
        loaded = load_system_box(settings.system, settings.state, settings.pdb, settings.temperature, settings.seed)
        resolved = settings.resolved(loaded.system)
        box: PropaneBox | SystemBox = loaded
    else:
        resolved = settings.resolved()
        resolved._validate_ensemble()
        if settings.water is not None:
            box = water_system_box(
                settings.water, settings.molecules, settings.ion_pairs, settings.temperature, settings.seed
            )
        else:
            box = _propane_box(settings)
    resolved._validate_ensemble()
    if settings.ensemble is not None:
        origin = "--ensemble"
    elif isinstance(box, SystemBox) and resolved.ensemble != "nve" and settings.system is not None:
        barostat, andersen = _system_forces(box.system)
        origin = f"the System's {type(barostat if barostat is not None else andersen).__name__}"
    else:
        origin = "the default of a water box" if settings.water is not None else "the default"
    return resolved, box, origin


def _system_forces(system: Any) -> tuple[Any, Any]:
    from omm_axes.app.as_run import system_ensemble_forces

    return system_ensemble_forces(system)


def _propane_box(settings: PropaneRun) -> PropaneBox:
    model = PropaneModel(number_density=settings.density, outer_bond_length=settings.outer_bond_length)
    box = build_propane(settings.cells, settings.temperature, seed=settings.seed, model=model)
    half_edge = float(box.box.min()) / 2
    if settings.cutoff > half_edge and not (settings.platform == "numpy" and settings.image_sum):
        remedy = ", or --image-sum on the numpy platform" if settings.platform == "numpy" else ""
        raise ValueError(
            f"--cutoff {settings.cutoff} nm exceeds half the box edge ({half_edge:.3f} nm) of this "
            f"{box.n_molecules}-molecule box; use a smaller --cutoff or more --cells{remedy}"
        )
    return box


def run_propane(
    settings: PropaneRun,
    output: Path | str | None = None,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> RunResult:
    """Build the propane box (water box, System) of ``settings``, run it and measure it; optionally write ``output``.

    The energy is sampled every ``report_interval`` steps (on the NumPy backend at one extra
    force evaluation each); the wall time, and so ``steps_per_s``, covers the whole loop,
    sampling and output included. The ensemble is that of :meth:`PropaneRun.resolved`, with the
    statistics that mean something in it (:func:`ensemble_statistics`).

    Parameters
    ----------
    settings : PropaneRun
    output : Path or str, optional
        The output folder; it must not exist or be empty. The run writes into a new folder
        ``<output>.partial-<random>`` beside it and renames that when complete; if ``output``
        was taken by another run meanwhile, the results go to ``<output>.1`` (or the next
        free number) and ``notify`` says so. :attr:`RunResult.folder` is where they went.
    progress : callable, optional
        ``(steps done, steps) -> None``, after each report.
    notify : callable, optional
        ``(line) -> None``: one-line notices (where a checkpointed run writes and how to resume
        it; where the results went if not to ``output``; a plot that could not be drawn).

    Raises
    ------
    KeyboardInterrupt
        On an interruption (SIGINT; the command line turns SIGTERM into one too). What was written
        is kept, cut back to the last whole report, in ``<output>.incomplete`` (or the next free
        ``.incomplete.N``), with a summary.json that says where the run stopped; the message (one
        line) says where it is and how to resume it if it saved a checkpoint. On any other failure
        nothing this run created is left behind.
    """
    resolved, box, origin = _prepare(settings)
    if output is None:
        return _run(resolved, box, None, progress, origin=origin)
    folder = OutputFolder(Path(output))
    try:
        folder.lock(json.dumps({"settings": asdict(settings), "output": str(Path(output).absolute())}, indent=2))
        if settings.checkpoint_interval is not None and notify is not None:
            notify(
                f"writing into {folder.partial}; if killed, continue with: omm-axes run --resume {folder.partial} "
                f"(interrupted, it moves to {folder.final}.incomplete and says so)"
            )
        return _run(resolved, box, folder, progress, notify=notify, origin=origin)
    except RunInterrupted as stop:
        _keep_incomplete(folder, stop)
        raise AssertionError("unreachable") from None  # _keep_incomplete raises
    except BaseException:
        folder.abandon()
        raise


def resume_propane(
    partial: Path | str,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> RunResult:
    """Continue a run with checkpoints from its in-progress folder, as if it had not stopped.

    ``partial`` is the folder ``<output>.partial-<random>`` that :func:`run_propane` named at the
    start, or the ``<output>.incomplete`` that an interrupted run was kept in. The settings come
    from its ``run.json``, the state from its last ``checkpoint.npz``; ``energies.csv`` and
    ``trajectory.dcd`` are cut back to the checkpoint and continued, and the folder is renamed to
    the run's output when complete, with the files of an uninterrupted run (on the Reference and
    numpy platforms bit-identical to one). The folder is never deleted.
    """
    partial = Path(partial)
    settings_path, checkpoint_path = partial / LOCK_FILE, partial / CHECKPOINT_FILE
    if not partial.is_dir():
        raise ValueError(f"--resume {partial}: no such folder; give the folder that the run named at its start")
    if not settings_path.is_file():
        raise ValueError(
            f"--resume {partial}: not an in-progress folder of omm-axes run (no {LOCK_FILE}); "
            "give the folder that the run named at its start"
        )
    recorded = json.loads(settings_path.read_text())
    folder = OutputFolder(Path(recorded["output"]), partial=partial)
    folder.lock()
    try:
        if not checkpoint_path.is_file():
            raise ValueError(
                f"--resume {partial}: the run stopped before its first checkpoint; "
                "start it again and remove this folder"
            )
        settings = PropaneRun(**recorded["settings"])
        with np.load(checkpoint_path) as stored:
            arrays = {key: stored[key] for key in stored.files}
        resolved, box, origin = _prepare(settings)
        return _run(resolved, box, folder, progress, notify=notify, checkpoint=arrays, origin=origin)
    except RunInterrupted as stop:
        _keep_incomplete(folder, stop)
        raise AssertionError("unreachable") from None
    finally:
        folder.unlock()


def _keep_incomplete(folder: OutputFolder, stop: RunInterrupted) -> None:
    """After an interruption: keep what was written under a name that says so, with its summary; raise the notice."""
    folder.path(CHECKPOINT_FILE + ".tmp").unlink(missing_ok=True)
    place = folder.keep_incomplete()
    settings = stop.result.settings
    resumable = (place / CHECKPOINT_FILE).is_file() and stop.checkpoint_step is not None
    summary = {
        **stop.result.summary(),
        "complete": False,
        "stopped_at_step": stop.step,
        "steps_requested": settings.steps,
        "checkpoint_step": stop.checkpoint_step if resumable else None,
        "resume": f"omm-axes run --resume {place}" if resumable else None,
    }
    (place / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    kept = (
        f"at step {stop.step} of {settings.steps}; the trajectory and energies to step {stop.step} are kept in {place}"
    )
    if resumable:
        how = f"; continue from its checkpoint at step {stop.checkpoint_step} with: omm-axes run --resume {place}"
    else:
        how = "; it saved no checkpoint to continue from (--checkpoint-interval N makes a run resumable)"
    raise KeyboardInterrupt(kept + how) from stop.stopped_by


def _save_checkpoint(folder: OutputFolder, engine: RunEngine, run: dict[str, Any]) -> None:
    """Write ``checkpoint.npz`` atomically: a temporary file, flushed to disk, then renamed over the old one."""
    arrays = {f"engine_{key}": value for key, value in engine.save_checkpoint().items()}
    arrays["run"] = np.array(json.dumps(run))
    temporary = folder.path(CHECKPOINT_FILE + ".tmp")
    with open(temporary, "wb") as stream:
        np.savez(stream, allow_pickle=False, **arrays)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, folder.path(CHECKPOINT_FILE))


def _read_rows(path: Path, size: int) -> list[dict[str, float]]:
    """The rows of energies.csv within its first ``size`` bytes (cutting the rest off the file)."""
    if not path.is_file() or path.stat().st_size < size:
        raise ValueError(f"{path} is shorter than at the checkpoint; the folder cannot be resumed")
    with open(path, "r+", newline="") as stream:
        stream.truncate(size)
        rows = list(csv.DictReader(stream))
    return [{key: (int(value) if key == "step" else float(value)) for key, value in row.items()} for row in rows]


def ensemble_statistics(
    settings: PropaneRun, steps: NDArray, times: NDArray, energies: dict[str, NDArray], dof: int, bodies: list
) -> dict[str, Any]:
    """The figures that mean something in the run's ensemble (``settings`` resolved).

    NVE: the energy-conservation figures of :func:`energy_statistics` over the whole run. NVT: the
    mean temperature, whole and by part (translation: 3 per body minus what a removed momentum
    takes; rotation the rest), with block errors (:func:`~omm_axes.analysis.statistics.block_average`,
    ``settings.blocks`` blocks) over the reports after ``equilibration_steps``. NPT: also the mean
    volume (nm^3) and density (g/mL) with theirs. ``statistics_from_step`` and ``statistics_samples``
    say which reports were used.
    """
    from omm_axes.analysis.statistics import block_average

    if settings.ensemble == "nve":
        return {"statistics": "energy conservation over the whole run", **energy_statistics(times, energies["total"])}
    equilibration = int(settings.equilibration_steps or 0)
    used = (steps >= equilibration) & (steps > 0)
    found: dict[str, Any] = {
        "statistics": (
            f"means with block errors ({settings.blocks} blocks) after {equilibration} steps of equilibration"
        ),
        "equilibration_steps": equilibration,
        "statistics_from_step": int(steps[used][0]) if used.any() else None,
        "statistics_samples": int(used.sum()),
    }
    body_set = RigidBodySet(bodies)
    translational_dof = 3 * body_set.n_bodies - (body_set.degrees_of_freedom - dof)
    rotational_dof = body_set.degrees_of_freedom - 3 * body_set.n_bodies
    series = {"temperature": energies["temperature"][used]}
    for part, count in (("translational", translational_dof), ("rotational", rotational_dof)):
        if count > 0:
            series[f"temperature_{part}"] = 2.0 * energies[f"kinetic_{part}"][used] / (count * BOLTZMANN)
    if settings.ensemble == "npt":
        series["volume_nm3"] = energies["volume_nm3"][used]
        series["density_g_ml"] = energies["density_g_ml"][used]
    for name, values in series.items():
        mean, error = block_average(values, settings.blocks)
        found[f"{name}_mean"], found[f"{name}_error"] = mean, error
    return found


@dataclass
class _RunFiles:
    """The open output of a run: the folder, energies.csv (a writer and its stream) and the trajectory."""

    folder: OutputFolder
    energies: csv.DictWriter
    stream: TextIO
    trajectory: TrajectoryWriter

    def write(self, row: dict[str, float], positions: NDArray, box: NDArray | None) -> None:
        """One row of energies.csv and one trajectory frame in its box (edges, nm)."""
        self.energies.writerow(row)
        self.trajectory.write(positions, box)

    def sizes(self) -> dict[str, int]:
        """The bytes written so far to the trajectory and to energies.csv (flushed), for a checkpoint."""
        self.stream.flush()
        return {"dcd_bytes": self.trajectory.size(), "csv_bytes": os.fstat(self.stream.fileno()).st_size}


def _plot_npt(path: Path, times: NDArray, energies: dict[str, NDArray]) -> bool:
    """Volume and density against time into ``path``; False where matplotlib is not installed."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        return False
    figure = Figure(figsize=(6.0, 5.0))
    volume, density = figure.subplots(2, 1, sharex=True)
    volume.plot(times, energies["volume_nm3"])
    volume.set_ylabel("volume (nm$^3$)")
    density.plot(times, energies["density_g_ml"])
    density.set_ylabel("density (g/mL)")
    density.set_xlabel("time (ps)")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    return True


def _run(
    settings: PropaneRun,
    box: PropaneBox | SystemBox,
    output: OutputFolder | None,
    progress,
    notify: Callable[[str], None] | None = None,
    checkpoint: dict[str, NDArray] | None = None,
    origin: str = "the default",
) -> RunResult:
    """Run resolved ``settings`` on ``box``; an interruption after the first report raises :class:`RunInterrupted`."""
    model = propane_model(box, settings) if isinstance(box, PropaneBox) else box.run_model()
    engine = make_engine(settings, model)
    npt = settings.ensemble == "npt"
    columns = ENERGY_COLUMNS + (NPT_COLUMNS if npt else ())
    total_mass = float(sum(body.masses.sum() for body in model.bodies))
    fixed_edges = np.asarray(box.box, dtype=float)

    def observe() -> dict[str, float]:
        row = engine.observe()
        if npt:
            edges = engine.box_edges()
            volume = float(np.prod(fixed_edges if edges is None else edges))
            row["volume_nm3"] = volume
            row["density_g_ml"] = total_mass / volume * _G_ML_PER_AMU_NM3
        return row

    resumed: list[int] = []
    run_state: dict[str, Any] = {}
    rows: list[dict[str, float]] = []
    # How far the files are whole: rows, energies.csv bytes and trajectory bytes after the last complete report.
    whole: dict[str, int] | None = None
    interrupted: KeyboardInterrupt | None = None
    start = time.perf_counter()
    stepping = 0.0  # time in the integrator alone, without sampling and output
    first_step = 0
    with contextlib.ExitStack() as files:
        out: _RunFiles | None = None
        if checkpoint is not None:
            run_state = json.loads(str(checkpoint["run"]))
            engine.load_checkpoint({key[7:]: value for key, value in checkpoint.items() if key.startswith("engine_")})
            if engine.step_count != run_state["step"]:
                raise ValueError("the checkpoint's step count does not match its run record; the folder is damaged")
            resumed = [*run_state["resumed"], engine.step_count]
        if output is not None:
            if checkpoint is None:
                engine.write_start(output.partial)
            trajectory = TrajectoryWriter(
                output.path("trajectory.dcd"),
                box.to_topology(),
                engine.timestep,
                settings.report_interval,
                np.concatenate([body.masses for body in model.bodies]),
                model.molecule_sizes or [body.n_sites for body in model.bodies],
                box.box,
                keep=None if checkpoint is None else (run_state["frames"], run_state["dcd_bytes"]),
            )
            files.callback(trajectory.close)
            energies_path = output.path("energies.csv")
            if checkpoint is not None:
                rows = _read_rows(energies_path, run_state["csv_bytes"])
            energies_stream = files.enter_context(open(energies_path, "a" if rows else "w", newline=""))
            out = _RunFiles(output, csv.DictWriter(energies_stream, fieldnames=columns), energies_stream, trajectory)
            if checkpoint is None:
                out.energies.writeheader()
            else:
                whole = {"rows": len(rows), **out.sizes()}
        try:
            if checkpoint is None:
                rows = [observe()]
                if out is not None:
                    out.write(rows[0], engine.positions_velocities()[0], engine.box_edges())
                    whole = {"rows": 1, **out.sizes()}
            first_step = engine.step_count
            start = time.perf_counter()
            interval = settings.checkpoint_interval
            while engine.step_count < settings.steps:
                begin = time.perf_counter()
                engine.step(min(settings.report_interval, settings.steps - engine.step_count))
                stepping += time.perf_counter() - begin
                rows.append(observe())
                if out is not None:
                    out.write(rows[-1], engine.positions_velocities()[0], engine.box_edges())
                    whole = {"rows": len(rows), **out.sizes()}
                    if (
                        interval is not None
                        and engine.step_count % interval == 0
                        and engine.step_count < settings.steps
                    ):
                        run_state = {"step": engine.step_count, "frames": len(rows), **whole, "resumed": resumed}
                        del run_state["rows"]
                        _save_checkpoint(out.folder, engine, run_state)
                if progress is not None:
                    progress(engine.step_count, settings.steps)
        except KeyboardInterrupt as stop:
            if out is None or whole is None:
                raise
            interrupted = stop
        wall = time.perf_counter() - start
    if interrupted is not None and output is not None and whole is not None:
        # Cut both files back to the last report written whole (an interruption may fall inside one).
        rows = rows[: whole["rows"]]
        os.truncate(output.path("energies.csv"), whole["csv_bytes"])
        truncate_dcd(output.path("trajectory.dcd"), whole["rows"], whole["dcd_bytes"], settings.report_interval)
    steps = np.array([row["step"] for row in rows], dtype=np.int64)
    done = int(steps[-1]) - first_step
    times = np.array([row["time_ps"] for row in rows])
    energies = {key: np.array([row[key] for row in rows]) for key in columns[2:]}
    diagnostics = engine.diagnostics()
    if settings.integrator == "verlet":
        diagnostics["max_constraint_deviation"] = float(energies["constraint_deviation"].max())
    result = RunResult(
        settings=settings,
        molecules=box.n_molecules,
        times=times,
        energies=energies,
        statistics=ensemble_statistics(settings, steps, times, energies, engine.dof, model.bodies),
        diagnostics=diagnostics,
        wall_time_s=wall,
        steps_per_s=done / wall if wall > 0 else float("nan"),
        extra={
            "ensemble": settings.ensemble,
            "ensemble_from": origin,
            "platform": settings.platform,
            "precision": engine.precision,
            "temperature_final": float(energies["temperature"][-1]),
            "stepping_steps_per_s": done / stepping if stepping > 0 else float("nan"),
            "paper": paper_figures(settings, box.n_molecules),
            **({"resumed_at_steps": resumed} if resumed else {}),
        },
        as_run=engine.as_run(),
    )
    if interrupted is not None:
        raise RunInterrupted(result, int(steps[-1]), run_state.get("step"), interrupted)
    if output is not None:
        if npt:
            drawn = _plot_npt(output.path(NPT_PLOT), times, energies)
            result.extra["plot"] = NPT_PLOT if drawn else None
            if not drawn and notify is not None:
                notify(f"matplotlib is not installed, so there is no {NPT_PLOT}: pip install 'omm_axes[plots]'")
        output.path("summary.json").write_text(json.dumps(result.summary(), indent=2, default=float))
        result.folder = output.finish(INTERNAL_FILES)
        if result.folder != output.final and notify is not None:
            if result.folder == output.partial:
                notify(f"could not rename {output.partial} to {output.final}; the results are in {output.partial}")
            else:
                notify(f"{output.final} was taken by another run meanwhile; this run's results are in {result.folder}")
    return result
