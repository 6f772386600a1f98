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
is complete (:mod:`omm_axes.app.output`), so a folder with the final name is never half-written.
With ``checkpoint_interval`` the run saves a checkpoint every so many steps into that folder, and
:func:`resume_propane` continues it after a crash or a kill.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import platform as python_platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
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
from omm_axes.app.trajectory import TrajectoryWriter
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
    "OUTPUT_FILES",
    "PropaneRun",
    "RunEngine",
    "RunResult",
    "energy_statistics",
    "leapfrog_start",
    "make_engine",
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
#: Files of an output folder.
OUTPUT_FILES = ("topology.pdb", "trajectory.dcd", "energies.csv", "system.xml", "state0.xml", "summary.json")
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
    checkpoint_interval : int or None
        Steps between checkpoints of a run with an output folder (a multiple of
        ``report_interval``); None: none.
    ensemble : {"nve", "nvt", "npt"}
        NVT and NPT hold the heat bath at ``temperature`` (also the start's temperature).
    thermostat : {"langevin", "csvr"}
        Langevin (friction ``friction`` on translation and rotation) or stochastic velocity
        rescaling (relaxation time 1 / ``friction``); OpenMM's integrator is Langevin only.
    friction : float
        1/ps.
    pressure : float or None
        NPT pressure (bar); None: 1 bar.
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
    integrator: str = "paper"
    form: str = "lagrangian"
    correction: str | None = "paper"
    timestep_fs: float = 2.1
    start_timestep_fs: float | None = None
    constraint_tolerance: float = 1e-10
    steps: int = 1000
    report_interval: int = 10
    checkpoint_interval: int | None = None
    ensemble: str = "nve"
    thermostat: str = "langevin"
    friction: float = 1.0
    pressure: float | None = None
    system: str | None = None
    state: str | None = None
    pdb: str | None = None
    water: str | None = None
    molecules: int = 216
    ion_pairs: int = 0

    def ensemble_settings(self) -> Ensemble:
        """The :class:`~omm_axes.app.engines.Ensemble` of the run; the thermostat's seed follows ``seed``."""
        return Ensemble(self.ensemble, self.thermostat, self.temperature, self.friction, self.pressure, self.seed + 1)

    def _validate_ensemble(self) -> None:
        if self.ensemble not in ENSEMBLES:
            raise ValueError(f"--ensemble: unknown ensemble {self.ensemble!r}; choose one of: {', '.join(ENSEMBLES)}")
        if self.thermostat not in THERMOSTATS:
            raise ValueError(
                f"--thermostat: unknown thermostat {self.thermostat!r}; choose one of: {', '.join(THERMOSTATS)}"
            )
        if not self.friction > 0:
            raise ValueError(f"--friction must be positive, got {self.friction} /ps")
        if self.pressure is not None and self.ensemble != "npt":
            raise ValueError(f"--pressure applies to --ensemble npt, not {self.ensemble}: drop it or use npt")
        if self.ensemble == "nve":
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
        """One-line ValueErrors for settings that cannot run, before anything is built."""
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
        if self.integrator not in INTEGRATORS:
            raise ValueError(
                f"--integrator: unknown integrator {self.integrator!r}; choose one of: {', '.join(INTEGRATORS)}"
            )
        self._validate_ensemble()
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
    ensemble = settings.ensemble_settings()
    if settings.platform == "numpy":
        start = DEFAULT_START_TIMESTEP_FS if settings.start_timestep_fs is None else settings.start_timestep_fs
        return NumpyEngine(
            model,
            settings.integrator,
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
        settings.integrator,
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


def _box(settings: PropaneRun) -> PropaneBox | SystemBox:
    """The propane box (or System) of ``settings``, after checking that they can run (one-line ValueErrors)."""
    settings.validate()
    if settings.system is not None and settings.state is not None:
        return load_system_box(settings.system, settings.state, settings.pdb, settings.temperature, settings.seed)
    if settings.water is not None:
        return water_system_box(
            settings.water, settings.molecules, settings.ion_pairs, settings.temperature, settings.seed
        )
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
    """Build the propane box of ``settings``, run it NVE and measure it; optionally write ``output``.

    The energy is sampled every ``report_interval`` steps (on the NumPy backend at one extra
    force evaluation each); the wall time, and so ``steps_per_s``, covers the whole loop,
    sampling and output included.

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
        it; where the results went if not to ``output``).

    Raises
    ------
    KeyboardInterrupt
        On an interruption; with checkpoints, the in-progress folder is kept and the message
        says how to resume it. On any other failure nothing this run created is left behind.
    """
    box = _box(settings)
    if output is None:
        return _run(settings, box, None, progress)
    folder = OutputFolder(Path(output))
    try:
        folder.lock(json.dumps({"settings": asdict(settings), "output": str(Path(output).absolute())}, indent=2))
        if settings.checkpoint_interval is not None and notify is not None:
            notify(f"writing into {folder.partial}; if stopped, continue with: omm-axes run --resume {folder.partial}")
        return _run(settings, box, folder, progress, notify=notify)
    except KeyboardInterrupt:
        _keep_if_resumable(folder)
        raise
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
    start. The settings come from its ``run.json``, the state from its last ``checkpoint.npz``;
    ``energies.csv`` and ``trajectory.dcd`` are cut back to the checkpoint and continued, and
    the folder is renamed to the run's output when complete, with the files of an uninterrupted
    run (on the Reference and numpy platforms bit-identical to one). The folder is never deleted.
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
        return _run(settings, _box(settings), folder, progress, notify=notify, checkpoint=arrays)
    finally:
        folder.unlock()


def _keep_if_resumable(folder: OutputFolder) -> None:
    """After an interruption: keep a folder with a checkpoint (say how to resume), else remove what was made."""
    if (folder.partial / CHECKPOINT_FILE).is_file():
        folder.unlock()
        raise KeyboardInterrupt(
            f"the run is kept in {folder.partial}; continue it with: omm-axes run --resume {folder.partial}"
        ) from None
    folder.abandon()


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


def _temperature_means(energies: dict[str, NDArray], dof: int, bodies: list, settings: PropaneRun) -> dict[str, float]:
    """Mean temperatures over the rows after the first (the start), whole and by part, each with its own count.

    Translation has 3 per body minus what a removed momentum takes (the whole count's shortfall
    from the bodies'), rotation the rest.
    """
    if settings.ensemble == "nve" or energies["temperature"].size < 2:
        return {}
    body_set = RigidBodySet(bodies)
    translational_dof = 3 * body_set.n_bodies - (body_set.degrees_of_freedom - dof)
    rotational_dof = body_set.degrees_of_freedom - 3 * body_set.n_bodies
    means = {"temperature_mean": float(energies["temperature"][1:].mean())}
    for part, count in (("translational", translational_dof), ("rotational", rotational_dof)):
        if count > 0:
            kinetic = float(energies[f"kinetic_{part}"][1:].mean())
            means[f"temperature_{part}_mean"] = 2.0 * kinetic / (count * BOLTZMANN)
    return means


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


def _run(
    settings: PropaneRun,
    box: PropaneBox | SystemBox,
    output: OutputFolder | None,
    progress,
    notify: Callable[[str], None] | None = None,
    checkpoint: dict[str, NDArray] | None = None,
) -> RunResult:
    model = propane_model(box, settings) if isinstance(box, PropaneBox) else box.run_model()
    engine = make_engine(settings, model)
    resumed: list[int] = []
    run_state: dict[str, Any] = {}
    rows: list[dict[str, float]] = []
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
            out = _RunFiles(
                output, csv.DictWriter(energies_stream, fieldnames=ENERGY_COLUMNS), energies_stream, trajectory
            )
            if checkpoint is None:
                out.energies.writeheader()
        if checkpoint is None:
            rows = [engine.observe()]
            if out is not None:
                out.write(rows[0], engine.positions_velocities()[0], engine.box_edges())
        first_step = engine.step_count
        start = time.perf_counter()
        stepping = 0.0  # time in the integrator alone, without sampling and output
        interval = settings.checkpoint_interval
        while engine.step_count < settings.steps:
            begin = time.perf_counter()
            engine.step(min(settings.report_interval, settings.steps - engine.step_count))
            stepping += time.perf_counter() - begin
            rows.append(engine.observe())
            if out is not None:
                out.write(rows[-1], engine.positions_velocities()[0], engine.box_edges())
                if interval is not None and engine.step_count % interval == 0 and engine.step_count < settings.steps:
                    run_state = {"step": engine.step_count, "frames": len(rows), **out.sizes(), "resumed": resumed}
                    _save_checkpoint(out.folder, engine, run_state)
            if progress is not None:
                progress(engine.step_count, settings.steps)
        wall = time.perf_counter() - start
    done = settings.steps - first_step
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
        steps_per_s=done / wall if wall > 0 else float("nan"),
        extra={
            "platform": settings.platform,
            "precision": engine.precision,
            "temperature_final": float(energies["temperature"][-1]),
            **_temperature_means(energies, engine.dof, model.bodies, settings),
            "stepping_steps_per_s": done / stepping if stepping > 0 else float("nan"),
            "paper": paper_figures(settings, box.n_molecules),
            **({"resumed_at_steps": resumed} if resumed else {}),
        },
    )
    if output is not None:
        output.path("summary.json").write_text(json.dumps(result.summary(), indent=2, default=float))
        result.folder = output.finish(INTERNAL_FILES)
        if result.folder != output.final and notify is not None:
            if result.folder == output.partial:
                notify(f"could not rename {output.partial} to {output.final}; the results are in {output.partial}")
            else:
                notify(f"{output.final} was taken by another run meanwhile; this run's results are in {result.folder}")
    return result
