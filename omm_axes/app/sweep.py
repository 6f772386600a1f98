"""Sweeps: many independent NVE runs (integrator x timestep x molecules x seed) as dask.distributed tasks.

A sweep is described by a :class:`SweepSpec` (on the command line, or in a small TOML or JSON
file); :meth:`SweepSpec.tasks` expands it into :class:`SweepTask` objects, each one run of
:func:`~omm_axes.app.runs.run_propane` with its own :class:`~omm_axes.app.runs.PropaneRun`.
:func:`run_sweep` submits the tasks to a ``dask.distributed`` cluster (by default a
``LocalCluster`` of worker processes sized to the machine, one thread each) and gathers what they
measured into one table, ``sweep.json`` and ``sweep.csv``, with the energy figure of the
comparison (:func:`plot_energy`).

The output folder of a sweep::

    OUTPUT/
      spec.json              the description (``omm-axes sweep --resume OUTPUT`` reruns it)
      sweep.lock             held by the sweep that runs into OUTPUT
      tasks/KEY/result.json  one task's settings and row of the table
      tasks/KEY/run/         its run folder (energies.csv, trajectory.dcd, summary.json, ...)
      sweep.json, sweep.csv, sweep_energy.png

Each task writes only under ``tasks/KEY.partial-<random>`` and renames it to ``tasks/KEY`` when
done (:class:`~omm_axes.app.output.OutputFolder`), so a task folder with its final name is
complete, and a task stopped halfway leaves only a ``.partial-`` folder, which the next sweep into
OUTPUT removes. A run that blows up or raises is a task like any other: its row records
``failed`` and the one-line message, and the other tasks go on. Rerunning a sweep into the same
folder (or ``--resume``) runs only the tasks without a folder; a task folder whose settings differ
from the description is refused rather than mixed into the table.

Workers do not compete for cores: a local cluster has ``threads_per_worker=1`` and every task sets
OpenMM's CPU platform to one thread (``Threads=1``; dask already limits BLAS and OpenMP to one
thread in its worker processes). With ``--scheduler`` the workers (with omm_axes installed) write
into OUTPUT themselves, so it must lie on a file system that they share with this machine.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import math
import os
import re
import shutil
import sys
import time
import tomllib
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from omm_axes.app.output import LOCK_FILE, OutputFolder
from omm_axes.app.runs import INTEGRATORS, PropaneRun, RunResult, run_propane

__all__ = [
    "DEFAULT_SPEC",
    "DEFAULT_STEPS",
    "RESULT_FILE",
    "ROW_COLUMNS",
    "SPEC_FILE",
    "TIMING_COLUMNS",
    "IntegratorChoice",
    "SweepResult",
    "SweepSpec",
    "SweepTask",
    "add_command",
    "default_workers",
    "load_spec",
    "local_cluster",
    "measure_task",
    "plot_energy",
    "run_sweep",
    "run_task",
    "table_differences",
]

#: The description of a sweep in its output folder.
SPEC_FILE = "spec.json"
#: The record of one finished task in its folder.
RESULT_FILE = "result.json"
#: The lock a running sweep holds on its output folder.
SWEEP_LOCK = "sweep.lock"
#: Columns of the table, in order (energies kJ/mol, times ps, rates per ps or ns as named).
ROW_COLUMNS = (
    "task",
    "integrator",
    "molecules",
    "platform",
    "dt_fs",
    "seed",
    "steps",
    "outer_bond_length_nm",
    "failed",
    "error",
    "error_type",
    "rel_energy_range",
    "rel_energy_std",
    "rel_drift_per_ns",
    "energy_mean",
    "max_constraint_error",
    "max_constraint_error_before_correction",
    "max_angle_error_rad",
    "constraint_error_kind",
    "constraint_solver",
    "force_evaluations",
    "temperature_final",
    "precision",
    "steps_per_s",
    "ns_per_day",
    "wall_s_per_ps",
    "wall_s",
)
#: Columns that are measured times, different at every run; everything else is the same for the same seeds.
TIMING_COLUMNS = ("steps_per_s", "ns_per_day", "wall_s_per_ps", "wall_s")
#: Settings of :class:`PropaneRun` that the sweep's axes set; a description's ``settings`` cannot.
_AXIS_SETTINGS = ("cells", "seed", "timestep_fs", "steps", "platform", "integrator", "checkpoint_interval")
#: Evaluations of the forces per step, to submit the longest tasks first (an estimate, not a measurement).
_COST_PER_STEP = {"rk5": 6.0, "rk4": 4.0, "verlet": 0.3}
#: Steps of every run of a sweep given neither steps nor time_ps.
DEFAULT_STEPS = 500
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
_MISSING_DISTRIBUTED = (
    "omm-axes sweep needs dask.distributed: pip install 'omm_axes[sweeps]' "
    "(or --workers 0 to run the tasks one after another in this process)"
)


@dataclass(frozen=True)
class IntegratorChoice:
    """One entry of a sweep's integrators: a name for the table and the run settings it stands for.

    ``IntegratorChoice("paper")`` is the paper scheme; ``IntegratorChoice("verlet-loose", {"integrator":
    "verlet", "constraint_tolerance": 1e-5})`` is OpenMM's Verlet at its default tolerance.
    """

    name: str
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def integrator(self) -> str:
        return str(self.settings.get("integrator", self.name))

    @classmethod
    def parse(cls, entry: Any) -> IntegratorChoice:
        """A plain name, or a mapping ``{"name": ..., "integrator": ..., other PropaneRun settings}``."""
        if isinstance(entry, str):
            return cls(entry)
        if not isinstance(entry, Mapping) or "name" not in entry:
            raise ValueError(
                f"integrators: {entry!r} is neither a name nor a table with a name "
                '(e.g. {name = "verlet-loose", integrator = "verlet", constraint_tolerance = 1e-5})'
            )
        settings = {key: value for key, value in entry.items() if key != "name"}
        return cls(str(entry["name"]), settings)

    def to_json(self) -> str | dict[str, Any]:
        return self.name if not self.settings else {"name": self.name, **self.settings}


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: its key (the folder name), its place on the sweep's axes and its settings."""

    key: str
    integrator: str
    molecules: int
    dt_fs: float
    seed: int
    settings: PropaneRun
    run_files: bool = True

    def estimated_cost(self) -> float:
        """Force evaluations times molecules: the order in which to submit (longest first)."""
        return self.settings.steps * _COST_PER_STEP.get(str(self.settings.integrator), 1.0) * self.molecules


def _without_none_markers(settings: dict[str, Any]) -> dict[str, Any]:
    """TOML has no null: ``switch_distance = 0`` means no switching, ``correction = "none"`` no correction."""
    settings = dict(settings)
    if isinstance(settings.get("switch_distance"), int | float) and settings["switch_distance"] <= 0:
        settings["switch_distance"] = None
    if settings.get("correction") in ("none", False):
        settings["correction"] = None
    return settings


def _cells(molecules: int) -> int:
    cells = max(1, round((molecules / 2) ** (1 / 3)))
    if 2 * cells**3 != molecules:
        sizes = ", ".join(str(2 * c**3) for c in range(1, 9))
        raise ValueError(
            f"molecules: a BCC propane box holds 2*cells^3 molecules, not {molecules}; choose one of {sizes}, ..."
        )
    return cells


@dataclass(frozen=True)
class SweepSpec:
    """A sweep: every combination of integrators, timesteps, molecule counts and seeds, one run each.

    Attributes
    ----------
    integrators : tuple of IntegratorChoice
        Names of :data:`~omm_axes.app.runs.INTEGRATORS`, or named variants with their own settings.
    timesteps_fs : tuple of float
        fs.
    molecules : tuple of int
        Molecules per box, each 2 cells^3 (16, 54, 128, 250, ...).
    seeds : tuple of int
        Seeds of the start (orientations and velocities).
    steps : int or None
        Steps of every run (default 500, :data:`DEFAULT_STEPS`); or
    time_ps : float or None
        simulated time of every run, ps: ``max(10, round(time_ps / dt))`` steps (equal time at every timestep).
    platform : str
        ``numpy`` or an OpenMM platform, for every run.
    settings : mapping
        Other fields of :class:`~omm_axes.app.runs.PropaneRun`, the same in every run (``cutoff``,
        ``temperature``, ``report_interval``, ...). Without ``report_interval``, each run samples
        its energy about 200 times (every ``max(1, steps // 200)`` steps).
    run_files : bool
        Keep each run's folder (energies.csv, trajectory.dcd, ...) beside its row; else the row only.
    """

    integrators: tuple[IntegratorChoice, ...]
    timesteps_fs: tuple[float, ...]
    molecules: tuple[int, ...] = (16,)
    seeds: tuple[int, ...] = (0,)
    steps: int | None = None
    time_ps: float | None = None
    platform: str = "Reference"
    settings: Mapping[str, Any] = field(default_factory=dict)
    run_files: bool = True

    def __post_init__(self) -> None:
        if self.steps is None and self.time_ps is None:
            object.__setattr__(self, "steps", DEFAULT_STEPS)
        for name in ("integrators", "timesteps_fs", "molecules", "seeds"):
            if not getattr(self, name):
                raise ValueError(f"{name}: a sweep needs at least one value")
        if (self.steps is None) == (self.time_ps is None):
            raise ValueError("give either steps (every run) or time_ps (simulated time of every run), not both")
        if self.steps is not None and (not isinstance(self.steps, int) or isinstance(self.steps, bool)):
            raise ValueError(f"steps must be a whole number, got {self.steps!r}")
        if self.steps is not None and self.steps < 1:
            raise ValueError(f"steps must be at least 1, got {self.steps}")
        if self.time_ps is not None and not self.time_ps > 0:
            raise ValueError(f"time_ps must be positive, got {self.time_ps}")
        names = [choice.name for choice in self.integrators]
        for name in names:
            if not _NAME.match(name):
                raise ValueError(f"integrators: {name!r} cannot name a folder; use letters, digits and _.+-")
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise ValueError(f"integrators: {', '.join(repeated)} given twice; give each once")
        known = {f.name for f in fields(PropaneRun)}
        for where, given in [("settings", self.settings)] + [
            (f"integrator {choice.name}", choice.settings) for choice in self.integrators
        ]:
            unknown = sorted(set(given) - known)
            if unknown:
                raise ValueError(
                    f"{where}: unknown run setting {', '.join(unknown)}; known: {', '.join(sorted(known))}"
                )
            axes = sorted(set(given) & set(_AXIS_SETTINGS) - ({"integrator"} if where != "settings" else set()))
            if axes:
                raise ValueError(f"{where}: {', '.join(axes)} is set by the sweep's axes; give it there")
        for molecules in self.molecules:
            _cells(molecules)

    def steps_at(self, dt_fs: float) -> int:
        """Steps of a run at ``dt_fs``: ``steps``, or ``max(10, round(time_ps / dt))``."""
        if self.steps is not None:
            return self.steps
        assert self.time_ps is not None  # one of the two is set (__post_init__)
        return max(10, round(self.time_ps * 1000 / dt_fs))

    def tasks(self) -> list[SweepTask]:
        """Every run of the sweep, in the order of the table (integrator, molecules, seed, timestep).

        Each task's settings are checked (:meth:`PropaneRun.validate`); one that cannot run is a
        one-line ValueError naming the task, before anything runs.
        """
        tasks = []
        for choice in self.integrators:
            for molecules in self.molecules:
                for seed in self.seeds:
                    for dt in self.timesteps_fs:
                        steps = self.steps_at(dt)
                        settings = {
                            "report_interval": max(1, steps // 200),
                            **self.settings,
                            "integrator": choice.integrator,
                            **choice.settings,
                            "cells": _cells(molecules),
                            "seed": seed,
                            "timestep_fs": float(dt),
                            "steps": steps,
                            "platform": self.platform,
                        }
                        key = f"{choice.name}-n{molecules}-dt{dt:g}fs-seed{seed}"
                        run = PropaneRun(**_without_none_markers(settings))
                        try:
                            run.validate()
                        except (TypeError, ValueError) as error:
                            raise ValueError(f"task {key}: {error}") from None
                        tasks.append(SweepTask(key, choice.name, molecules, float(dt), seed, run, self.run_files))
        keys = [task.key for task in tasks]
        repeated = sorted({key for key in keys if keys.count(key) > 1})
        if repeated:
            raise ValueError(
                f"task {repeated[0]} comes twice (a timestep, molecule count or seed given twice, or timesteps "
                "alike to 6 digits); give each once"
            )
        return tasks

    def to_json(self) -> dict[str, Any]:
        """The description as a JSON-ready mapping; :meth:`from_mapping` reads it back."""
        description = {
            "integrators": [choice.to_json() for choice in self.integrators],
            "timesteps_fs": list(self.timesteps_fs),
            "molecules": list(self.molecules),
            "seeds": list(self.seeds),
            "platform": self.platform,
            "settings": dict(self.settings),
            "run_files": self.run_files,
        }
        if self.steps is not None:
            description["steps"] = self.steps
        else:
            description["time_ps"] = self.time_ps
        return description

    @classmethod
    def from_mapping(cls, description: Mapping[str, Any], source: str = "description") -> SweepSpec:
        """A sweep from a mapping with the keys of :meth:`to_json` (a TOML or JSON file's)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(description) - known)
        if unknown:
            raise ValueError(f"{source}: unknown key {', '.join(unknown)}; known: {', '.join(sorted(known))}")

        def values(key: str, kind: type) -> tuple:
            given = description[key]
            given = given if isinstance(given, list | tuple) else [given]
            try:
                return tuple(kind(value) for value in given)
            except (TypeError, ValueError):
                raise ValueError(f"{source}: {key} must be a list of {kind.__name__}, got {given!r}") from None

        arguments: dict[str, Any] = {}
        if "integrators" in description:
            entries = description["integrators"]
            entries = entries if isinstance(entries, list | tuple) else [entries]
            arguments["integrators"] = tuple(IntegratorChoice.parse(entry) for entry in entries)
        for key, kind in (("timesteps_fs", float), ("molecules", int), ("seeds", int)):
            if key in description:
                arguments[key] = values(key, kind)
        for key in ("steps", "time_ps", "platform", "settings", "run_files"):
            if key in description:
                arguments[key] = description[key]
        defaults = {"integrators": DEFAULT_SPEC.integrators, "timesteps_fs": DEFAULT_SPEC.timesteps_fs}
        return cls(**{**defaults, **arguments})


#: The sweep of ``omm-axes sweep`` without a description: every integrator at three timesteps, 16 molecules.
DEFAULT_SPEC = SweepSpec(
    integrators=tuple(IntegratorChoice(name) for name in INTEGRATORS),
    timesteps_fs=(1.0, 2.1, 4.2),
    molecules=(16,),
    seeds=(0,),
    platform="Reference",
)


def load_spec(path: Path | str) -> SweepSpec:
    """A sweep from a TOML (``.toml``) or JSON file with the keys of :meth:`SweepSpec.to_json`."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ValueError(f"cannot read sweep description {path}: {error.strerror or error}") from None
    try:
        description = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as error:
        kind = "TOML" if path.suffix == ".toml" else "JSON (name a TOML file *.toml)"
        raise ValueError(f"sweep description {path} is not valid {kind}: {error}") from None
    if not isinstance(description, dict):
        raise ValueError(f"sweep description {path} must be a table of keys, not {type(description).__name__}")
    return SweepSpec.from_mapping(description, source=str(path))


# --- one task, on a worker ------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _one_openmm_thread() -> Iterator[None]:
    """OpenMM's CPU platform with one thread while a task runs, so that workers do not compete for cores."""
    try:
        import openmm

        cpu = openmm.Platform.getPlatformByName("CPU")
    except Exception:  # no CPU platform: nothing to limit
        yield
        return
    before = cpu.getPropertyDefaultValue("Threads")
    cpu.setPropertyDefaultValue("Threads", "1")
    try:
        yield
    finally:
        cpu.setPropertyDefaultValue("Threads", before)


def _row(task: SweepTask) -> dict[str, Any]:
    settings = task.settings
    row: dict[str, Any] = dict.fromkeys(ROW_COLUMNS)
    row.update(
        task=task.key,
        integrator=task.integrator,
        molecules=task.molecules,
        platform=settings.platform,
        dt_fs=task.dt_fs,
        seed=task.seed,
        steps=settings.steps,
        outer_bond_length_nm=settings.outer_bond_length,
        failed=False,
    )
    return row


def _measured(task: SweepTask, result: RunResult) -> dict[str, Any]:
    row = _row(task)
    stats, found, extra = result.statistics, result.diagnostics, result.extra
    rate = extra["stepping_steps_per_s"]  # the stepping alone: sampling the energy is not part of a run's cost
    row.update(
        rel_energy_range=stats["energy_variation_percent"] / 100.0,
        rel_energy_std=stats["relative_std"],
        rel_drift_per_ns=stats["relative_drift_per_ps"] * 1000.0,
        energy_mean=stats["energy_mean"],
        max_constraint_error=found.get("max_constraint_deviation"),
        max_constraint_error_before_correction=found.get("max_constraint_deviation_before_correction"),
        max_angle_error_rad=found.get("max_angle_error_rad"),
        constraint_error_kind="bond length (nm)" if task.settings.integrator == "verlet" else "axis deviation",
        constraint_solver=found.get("constraint_solver"),
        force_evaluations=found.get("force_evaluations"),
        temperature_final=extra["temperature_final"],
        precision=extra["precision"],
        steps_per_s=rate,
        ns_per_day=rate * task.dt_fs * 1e-6 * 86400,
        wall_s_per_ps=1000.0 / (rate * task.dt_fs) if rate > 0 else math.inf,
    )
    return row


def _failure(task: SweepTask, error: BaseException) -> dict[str, Any]:
    row = _row(task)
    lines = str(error).strip().splitlines()
    row.update(failed=True, error=lines[0] if lines else type(error).__name__, error_type=type(error).__name__)
    return row


def _write_json(path: Path, content: Any) -> None:
    """``path`` written atomically: a temporary file beside it, flushed to disk, then renamed over it."""
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w") as stream:
        json.dump(content, stream, indent=2)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(temporary, path)


def _settings_json(settings: PropaneRun) -> dict[str, Any]:
    return json.loads(json.dumps(asdict(settings)))


def measure_task(task: SweepTask, run_folder: Path | None = None) -> dict[str, Any]:
    """Run one task in this process and return its row of the table; ``run_folder``: the run's output folder.

    Any exception of the run (a blow-up, an OpenMM error, settings that cannot run) is recorded
    in the row (``failed``, ``error`` (its first line), ``error_type``) instead of being raised.
    OpenMM's CPU platform runs with one thread meanwhile.
    """
    start = time.perf_counter()
    with _one_openmm_thread():
        try:
            result = run_propane(task.settings, run_folder)
        except Exception as error:  # a failed run is a result of the sweep, not an error of it
            row = _failure(task, error)
        else:
            row = _measured(task, result)
    row["wall_s"] = time.perf_counter() - start
    return row


def run_task(task: SweepTask, tasks_folder: Path | str) -> dict[str, Any]:
    """Run one task into ``tasks_folder/<key>`` (:func:`measure_task`) and return its row of the table.

    The folder is written as ``<key>.partial-<random>`` and renamed when done; it holds
    ``result.json`` (the settings and the row) and, with ``run_files``, the run's folder ``run/``.
    A failed run is a completed task whose row says so.
    """
    final = Path(tasks_folder) / task.key
    folder = OutputFolder(final)
    try:
        folder.lock(json.dumps({"task": task.key, "settings": _settings_json(task.settings)}))
        row = measure_task(task, folder.path("run") if task.run_files else None)
        _write_json(
            folder.path(RESULT_FILE), {"task": task.key, "settings": _settings_json(task.settings), "row": row}
        )
        place = folder.finish((LOCK_FILE,))
    except BaseException:
        folder.abandon()
        raise
    if place != final:  # another sweep finished this task first: keep its folder, drop this copy
        shutil.rmtree(place, ignore_errors=True)
    return row


# --- the sweep, on the machine that submits it ----------------------------------------------------------------------


@dataclass
class SweepResult:
    """A finished sweep: its rows in the order of :meth:`SweepSpec.tasks`, and what ran."""

    spec: SweepSpec
    folder: Path
    rows: list[dict[str, Any]]
    ran: list[str]
    reused: list[str]
    wall_s: float
    workers: int
    scheduler: str
    files: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [row for row in self.rows if row["failed"]]

    def to_json(self) -> dict[str, Any]:
        import openmm

        from omm_axes import __version__

        return {
            "spec": self.spec.to_json(),
            "rows": self.rows,
            "tasks": len(self.rows),
            "failed": len(self.failed),
            "ran": self.ran,
            "reused": self.reused,
            "wall_s": self.wall_s,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "versions": {"omm_axes": __version__, "openmm": openmm.__version__},
        }


def default_workers() -> int:
    """Workers of a local cluster: the cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def _stale_partials(tasks_folder: Path) -> None:
    """Remove the ``.partial-`` folders of tasks stopped halfway (their lock is free); leave those still written."""
    for partial in tasks_folder.glob("*.partial-*"):
        lock = partial / LOCK_FILE
        try:
            stream = open(lock)  # closed by the with block below
        except OSError:
            shutil.rmtree(partial, ignore_errors=True)  # stopped before it took its lock
            continue
        with stream:
            try:
                fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # a worker of an earlier sweep still writes it; its result will be found next time
            shutil.rmtree(partial, ignore_errors=True)


def _finished(tasks: list[SweepTask], tasks_folder: Path) -> dict[str, dict[str, Any]]:
    """Rows of the tasks already done in ``tasks_folder``; a folder with other settings is an error."""
    rows = {}
    for task in tasks:
        folder = tasks_folder / task.key
        if not folder.exists():
            continue
        try:
            record = json.loads((folder / RESULT_FILE).read_text())
        except (OSError, json.JSONDecodeError):
            raise ValueError(
                f"{folder} has no readable {RESULT_FILE} (not written by omm-axes sweep): remove it to rerun the task"
            ) from None
        if record.get("settings") != _settings_json(task.settings):
            stored = record.get("settings") or {}
            wanted = _settings_json(task.settings)
            changed = ", ".join(
                f"{k} {stored.get(k)!r} there, {wanted[k]!r} here" for k in wanted if stored.get(k) != wanted[k]
            )
            raise ValueError(
                f"{folder} holds task {task.key} with other settings ({changed}); "
                "choose another --output, or remove that folder to rerun it"
            )
        rows[task.key] = record["row"]
    return rows


@contextlib.contextmanager
def _sweep_lock(folder: Path) -> Iterator[None]:
    with open(folder / SWEEP_LOCK, "a") as stream:
        try:
            fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ValueError(
                f"{folder} is being written by another omm-axes sweep; wait for it to end or choose another --output"
            ) from None
        yield


def _prepare(output: Path) -> None:
    if output.exists() and not output.is_dir():
        raise ValueError(f"output {output} is a file, not a folder; choose another --output")
    ours = {"tasks", SWEEP_LOCK, SPEC_FILE + ".tmp"}  # what a sweep stopped before writing its description left
    if output.is_dir() and not (output / SPEC_FILE).is_file() and {p.name for p in output.iterdir()} - ours:
        raise ValueError(
            f"output folder {output} exists and holds no sweep ({SPEC_FILE}); choose another --output or empty it"
        )
    try:
        (output / "tasks").mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"cannot create output folder {output}: {error.strerror or error}") from None


def _distributed():
    try:
        import distributed
    except ImportError:
        raise RuntimeError(_MISSING_DISTRIBUTED) from None
    return distributed


@contextlib.contextmanager
def local_cluster(workers: int | None = None) -> Iterator[str]:
    """A dask ``LocalCluster`` of ``workers`` processes with one thread each; yields its scheduler's address.

    ``workers`` defaults to the cores of this machine (:func:`default_workers`). The workers' OpenMM
    CPU platform defaults to one thread (``OPENMM_CPU_THREADS=1``), and dask sets BLAS and OpenMP
    to one thread in them.
    """
    import logging

    distributed = _distributed()
    with _interrupts_ignored():  # the worker processes inherit it: a Ctrl-C stops the sweep, which closes them
        cluster = distributed.LocalCluster(
            n_workers=workers or default_workers(),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
            env={"OPENMM_CPU_THREADS": "1"},
        )
    with cluster:
        yield cluster.scheduler_address


@contextlib.contextmanager
def _interrupts_ignored() -> Iterator[None]:
    """SIGINT ignored meanwhile (in the main thread only; elsewhere nothing changes)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _client(workers: int | None, scheduler: str | None) -> Iterator[tuple[Any, int, str]]:
    """A dask client: of the scheduler at ``scheduler``, else of a new local cluster of ``workers`` processes."""
    distributed = _distributed()
    with contextlib.ExitStack() as stack:
        address = scheduler if scheduler is not None else stack.enter_context(local_cluster(workers))
        client = stack.enter_context(distributed.Client(address, timeout="30s"))
        if not client.nthreads():
            try:
                client.wait_for_workers(1, timeout=60)
            except TimeoutError:
                raise ValueError(
                    f"--scheduler {address}: no worker joined within 60 s; start some (dask worker {address})"
                ) from None
        yield client, len(client.nthreads()), "local" if scheduler is None else scheduler


def _run_tasks(
    missing: list[SweepTask],
    tasks_folder: Path,
    workers: int | None,
    scheduler: str | None,
    report: Callable[[SweepTask, dict[str, Any]], None],
) -> tuple[int, str]:
    """Run ``missing``, calling ``report`` as each ends; returns (workers, scheduler)."""
    order = sorted(missing, key=lambda task: -task.estimated_cost())  # longest first: the last ones end together
    if not order:
        return 0, "nothing: every task was done"
    if workers == 0 and scheduler is None:
        for task in order:
            report(task, run_task(task, tasks_folder))
        return 0, "this process"
    with _client(workers, scheduler) as (client, count, where):
        distributed = _distributed()
        futures = {}
        for rank, task in enumerate(order):
            future = client.submit(
                run_task,
                task,
                str(tasks_folder),
                key=f"omm-axes-sweep-{task.key}-{uuid.uuid4().hex[:8]}",
                priority=len(order) - rank,
                pure=False,
            )
            futures[future.key] = (future, task)
        try:
            for future in distributed.as_completed([future for future, _ in futures.values()]):
                task = futures[future.key][1]
                try:
                    row = future.result()
                except Exception as error:  # the worker died or the task could not write: not recorded on disk
                    row = _failure(task, error)
                    row["error"] = f"task did not complete on its worker: {row['error']}"
                report(task, row)
        except BaseException:
            client.cancel([future for future, _ in futures.values()])
            raise
        return count, where


def run_sweep(
    spec: SweepSpec,
    output: Path | str,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, int], None] | None = None,
    plots: bool = True,
) -> SweepResult:
    """Run the tasks of ``spec`` not yet done in ``output``; write the table and the figure.

    Parameters
    ----------
    spec : SweepSpec
    output : Path or str
        The sweep's folder: new, empty, or one this sweep (or one with overlapping tasks) ran into
        before; tasks found done there with the same settings are not run again.
    workers : int, optional
        Worker processes of the local cluster (default: the cores of this machine, :func:`default_workers`);
        0: the tasks one after another in this process, without dask.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``) to use instead of a local cluster.
    progress : callable, optional
        ``(tasks done, tasks, tasks failed) -> None``, at the start and after each task.
    plots : bool
        Draw ``sweep_energy.png`` (needs matplotlib).

    Returns
    -------
    SweepResult
        Its ``rows`` (also in ``sweep.json`` and ``sweep.csv``) follow :meth:`SweepSpec.tasks`.

    Raises
    ------
    KeyboardInterrupt
        When interrupted: the tasks done so far stay in ``output`` and rerunning the sweep runs the rest.
    """
    output = Path(output).absolute()
    if workers is not None and workers < 0:
        raise ValueError(f"--workers must be 0 or more, got {workers}")
    if workers is not None and scheduler is not None:
        raise ValueError(
            "--workers sizes a local cluster; with --scheduler the cluster's workers run the tasks: drop one"
        )
    tasks = spec.tasks()
    _prepare(output)
    tasks_folder = output / "tasks"
    start = time.perf_counter()
    with _sweep_lock(output):
        _write_json(output / SPEC_FILE, spec.to_json())
        _stale_partials(tasks_folder)
        rows = _finished(tasks, tasks_folder)
        reused = [task.key for task in tasks if task.key in rows]
        missing = [task for task in tasks if task.key not in rows]
        ran: list[str] = []
        failed = sum(row["failed"] for row in rows.values())
        if progress is not None:
            progress(len(rows), len(tasks), failed)

        def report(task: SweepTask, row: dict[str, Any]) -> None:
            nonlocal failed
            rows[task.key] = row
            ran.append(task.key)
            failed += bool(row["failed"])
            if progress is not None:
                progress(len(rows), len(tasks), failed)

        try:
            count, where = _run_tasks(missing, tasks_folder, workers, scheduler, report)
        except KeyboardInterrupt:
            left = len(tasks) - len(rows)
            raise KeyboardInterrupt(
                f"{len(rows)} of {len(tasks)} tasks are done in {output}; rerun the sweep into it "
                f"(or omm-axes sweep --resume --output {output}) to run the {left} left"
            ) from None
        result = SweepResult(
            spec, output, [rows[task.key] for task in tasks], ran, reused, time.perf_counter() - start, count, where
        )
        _write_json(output / "sweep.json", result.to_json())
        _write_csv(output / "sweep.csv", result.rows)
        result.files = ["sweep.json", "sweep.csv"]
        if plots and plot_energy(result.rows, output / "sweep_energy.png"):
            result.files.append("sweep_energy.png")
    return result


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=ROW_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    os.replace(temporary, path)


def table_differences(rows: Sequence[Mapping[str, Any]], other: Sequence[Mapping[str, Any]]) -> list[str]:
    """Where two tables differ, outside :data:`TIMING_COLUMNS` (floats compared exactly); empty if identical."""
    differences = []
    if [row["task"] for row in rows] != [row["task"] for row in other]:
        return ["the tables hold different tasks"]
    for row, twin in zip(rows, other, strict=True):
        for column in sorted((set(row) | set(twin)) - set(TIMING_COLUMNS)):
            a, b = row.get(column), twin.get(column)
            same = a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
            if not same:
                differences.append(f"{row['task']}: {column} {a!r} against {b!r}")
    return differences


def plot_energy(rows: Sequence[Mapping[str, Any]], path: Path, threshold: float = 1e-4) -> bool:
    """Energy range and drift against timestep, and the cost-accuracy front; False if matplotlib is missing.

    One line per integrator, molecule count (and seed, where there are several), over the runs
    that did not fail; ``threshold`` is drawn as a dotted line.
    """
    try:
        import matplotlib
    except ImportError:
        print("omm-axes: matplotlib is not installed, no figure drawn: pip install 'omm_axes[plots]'", file=sys.stderr)
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = len({row["seed"] for row in rows}) > 1
    curves: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        key = (row["molecules"], row["integrator"], row["seed"] if seeds else None)
        curves.setdefault(key, []).append(row)
    figure, axes = plt.subplots(1, 3, figsize=(16, 4.4))
    for (molecules, integrator, seed), members in sorted(curves.items(), key=lambda item: item[0][0]):
        passed = sorted((r for r in members if not r["failed"]), key=lambda r: r["dt_fs"])
        if not passed:
            continue
        label = f"{integrator}, N = {molecules}" + (f", seed {seed}" if seed is not None else "")
        dt = [r["dt_fs"] for r in passed]
        axes[0].loglog(dt, [r["rel_energy_range"] for r in passed], "o-", label=label)
        axes[1].loglog(dt, [abs(r["rel_drift_per_ns"]) for r in passed], "o-", label=label)
        axes[2].loglog(
            [r["wall_s_per_ps"] for r in passed], [r["rel_energy_range"] for r in passed], "o-", label=label
        )
    axes[0].set_xlabel("timestep (fs)")
    axes[1].set_xlabel("timestep (fs)")
    axes[2].set_xlabel("wall time per simulated ps (s)")
    for ax in (axes[0], axes[2]):
        ax.set_ylabel("relative energy range (max - min) / |mean|")
        ax.axhline(threshold, color="0.5", lw=0.8, ls=":")
    axes[1].set_ylabel("|relative energy drift| per ns")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    if curves:
        axes[0].legend(fontsize=7)
    axes[0].set_title("energy fluctuation against timestep")
    axes[1].set_title("energy drift against timestep")
    axes[2].set_title("cost-accuracy front")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return True


# --- the command line -----------------------------------------------------------------------------------------------


def add_command(commands) -> None:
    """Add ``omm-axes sweep`` to the command line's subparsers."""
    parser = commands.add_parser(
        "sweep",
        help="independent runs (integrators x timesteps x molecules x seeds) as dask.distributed tasks, one table",
        description="Run every combination of integrators, timesteps, molecule counts and seeds as one task each "
        "on a dask.distributed cluster, and gather the figures into OUTPUT/sweep.json, sweep.csv and "
        "sweep_energy.png. A failed run is a row with its message. Rerunning into the same OUTPUT (or --resume) "
        "runs only the tasks not done there.",
    )
    parser.add_argument(
        "description",
        nargs="?",
        type=Path,
        help="a TOML (*.toml) or JSON file with the keys integrators, timesteps_fs, molecules, seeds, steps or "
        "time_ps, platform, settings (other options of omm-axes run), run_files; the options below override it",
    )
    parser.add_argument("--integrators", nargs="+", help=f"any of {', '.join(INTEGRATORS)} (default: all)")
    parser.add_argument("--timesteps", nargs="+", type=float, metavar="FS", help="timesteps, fs (default 1.0 2.1 4.2)")
    parser.add_argument("--molecules", nargs="+", type=int, help="molecules per box, 2*cells^3 (default 16)")
    parser.add_argument("--seeds", nargs="+", type=int, help="seeds of the start (default 0)")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--steps", type=int, help="steps of every run (default 500)")
    length.add_argument("--time", type=float, metavar="PS", help="simulated time of every run, ps (steps = time/dt)")
    parser.add_argument("--platform", help="numpy or an OpenMM platform, for every run (default Reference)")
    parser.add_argument("--no-run-files", action="store_true", help="keep each task's row only, not its run folder")
    parser.add_argument("--output", type=Path, default=Path("sweep"), help="the sweep's folder (default ./sweep)")
    parser.add_argument(
        "--workers",
        type=int,
        help=f"worker processes of the local cluster (default: the machine's cores, here {default_workers()}); "
        "0: one task after another in this process, without dask",
    )
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running dask scheduler to use, e.g. tcp://host:8786")
    parser.add_argument(
        "--resume", action="store_true", help="run the tasks left of the sweep described in OUTPUT/spec.json"
    )
    parser.set_defaults(handler=_sweep_command)


def _spec_from_arguments(args) -> SweepSpec:
    options = {
        "integrators": args.integrators,
        "timesteps_fs": args.timesteps,
        "molecules": args.molecules,
        "seeds": args.seeds,
        "steps": args.steps,
        "time_ps": args.time,
        "platform": args.platform,
    }
    given = {key: value for key, value in options.items() if value is not None}
    if args.no_run_files:
        given["run_files"] = False
    if args.resume:
        if args.description is not None or given:
            raise ValueError(f"--resume takes the sweep's description from {args.output / SPEC_FILE}: drop the others")
        if not (args.output / SPEC_FILE).is_file():
            raise ValueError(f"--resume: {args.output} holds no sweep ({SPEC_FILE}); give the --output of one")
        return load_spec(args.output / SPEC_FILE)
    description: dict[str, Any] = {}
    if args.description is not None:
        description = load_spec(args.description).to_json()
    if "steps" in given or "time_ps" in given:
        description.pop("steps", None)
        description.pop("time_ps", None)
    return SweepSpec.from_mapping({**description, **given}, source="the options")


def _progress_printer(stream) -> Callable[[int, int, int], None] | None:
    if not stream.isatty():
        return None

    def show(done: int, total: int, failed: int) -> None:
        width = 30
        filled = int(width * done / total) if total else width
        stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} tasks, {failed} failed")
        if done == total:
            stream.write("\n")
        stream.flush()

    return show


def _sweep_command(args) -> int:
    spec = _spec_from_arguments(args)
    result = run_sweep(
        spec, args.output, workers=args.workers, scheduler=args.scheduler, progress=_progress_printer(sys.stderr)
    )
    print(f"{'task':<36} {'rel. energy range':>17} {'max constraint error':>20} {'steps/s':>9}")
    for row in result.rows:
        if row["failed"]:
            print(f"{row['task']:<36} failed: {row['error']}")
        else:
            print(
                f"{row['task']:<36} {row['rel_energy_range']:17.3e} {row['max_constraint_error']:20.3e} "
                f"{row['steps_per_s']:9.0f}"
            )
    where = f"on {result.workers} workers ({result.scheduler})" if result.workers else f"in {result.scheduler}"
    if not result.ran:
        where = "(nothing left to run)"
    print(
        f"{len(result.rows)} tasks, {len(result.failed)} failed; ran {len(result.ran)} {where} in "
        f"{result.wall_s:.1f} s, {len(result.reused)} done before; wrote {result.folder}/: {', '.join(result.files)}"
    )
    return 0
