"""Speed of the principal-axis integrator beside native OpenMM, measured in one run.

Contenders, all on the same propane System, platform and machine:

``force``
    A bare OpenMM force evaluation (set site positions, get forces, no energy, as the
    integrators ask for it): the floor of any Python-driven integrator.
``verlet``
    OpenMM's ``VerletIntegrator`` with the molecules' constraints (SETTLE).
``paper``, ``splitting``, ``rk5``, ``rk4``
    :class:`~omm_axes.openmm.integrator.AxisIntegrator` with each scheme and its compiled kernels
    (numba); with the suffix ``_numpy`` (``paper_numpy``, ...) the NumPy reference implementation.
    With the suffix ``_native`` (``splitting_native``, ``paper_native``, ``axis_langevin_native``,
    ``axis_csvr_native``) the native backend: the compiled OpenMM plugin steps inside OpenMM
    (:mod:`omm_axes.openmm.native`).
    A further suffix ``@K`` steps in calls of ``step(K)``, as ``Simulation.step`` does between
    reports every K steps (``paper@1``, ``paper_numpy@10``): the per-call overhead; without it one
    call makes all the timed steps.
``numpy``
    The NumPy Lennard-Jones backend alone (one force evaluation).
``langevin``, ``axis_langevin``, ``axis_csvr``
    NVT at :data:`TEMPERATURE` with friction :data:`FRICTION` (for CSVR the relaxation time
    1/:data:`FRICTION`): OpenMM's ``LangevinMiddleIntegrator`` with the constraints, and
    :class:`~omm_axes.openmm.thermostats.AxisLangevinIntegrator` and
    :class:`~omm_axes.openmm.thermostats.AxisCSVRIntegrator` (which take ``_numpy`` and ``@K`` like
    the schemes). With the suffix ``+npt`` (``langevin+npt``, ``axis_langevin+npt``) the System
    holds a ``MonteCarloBarostat`` at :data:`PRESSURE` every :data:`BAROSTAT_FREQUENCY` steps.
    :func:`openmm_equivalent` names the OpenMM contender each one is measured against.

Each measurement runs in its own process, so that its peak resident memory is its own and no
state carries over; the contenders are interleaved repetition by repetition, so that drifts in
machine speed hit them alike. A measurement warms up, calibrates the number of steps to last
about ``seconds`` and times them. :func:`measure_compile_time` times the compilation of the
kernels (first use in a fresh cache) and their loading from the cache, each in a new process.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CONTENDERS",
    "DEFAULT_MOLECULES",
    "INTEGRATORS",
    "THERMOSTATS",
    "ensemble_of",
    "markdown",
    "measure",
    "measure_compile_time",
    "openmm_equivalent",
    "parse_contender",
    "run_benchmark",
    "write_results",
]

#: The base contenders; the integrators also come as NAME_numpy and with @K (see the module docstring).
CONTENDERS = ("force", "verlet", "paper", "splitting", "rk5", "rk4", "numpy", "langevin", "axis_langevin", "axis_csvr")
#: The contenders that are AxisIntegrator schemes (NVE).
INTEGRATORS = ("paper", "splitting", "rk5", "rk4")
#: The thermostatted AxisIntegrators (the splitting scheme with a thermostat); they take _numpy and @K too.
THERMOSTATS = ("axis_langevin", "axis_csvr")
#: The contenders that also come as NAME_native: the native backend (the compiled plugin).
NATIVE = ("splitting", "paper", *THERMOSTATS)
#: The contenders that take the suffix +npt (a MonteCarloBarostat in the System).
BAROSTATTED = ("langevin", *THERMOSTATS)
DEFAULT_MOLECULES = (16, 250, 2000, 8192)
#: The state point of the NVT and NPT contenders: K, 1/ps (CSVR: relaxation time 1/FRICTION), bar, steps.
TEMPERATURE, FRICTION, PRESSURE, BAROSTAT_FREQUENCY = 300.0, 1.0, 1000.0, 25


def parse_contender(contender: str) -> tuple[str, str, int | None]:
    """(scheme or base name, kernels ``"numba"``/``"numpy"``/``"native"``, steps per ``step()`` call or None).

    The suffix ``+npt`` (before any ``@K``) is accepted on :data:`BAROSTATTED` and dropped from the
    name; :func:`ensemble_of` tells it. Raises ValueError for a name that is not a contender.
    """
    name, at, interval = contender.partition("@")
    if name.endswith("+npt"):
        name = name[: -len("+npt")]
        if name.removesuffix("_numpy").removesuffix("_native") not in BAROSTATTED:
            raise ValueError(f"unknown contenders [{contender!r}]; +npt needs one of: {', '.join(BAROSTATTED)}")
    kernels = "numba"
    if name.endswith("_numpy") and name[: -len("_numpy")] in (*INTEGRATORS, *THERMOSTATS):
        name, kernels = name[: -len("_numpy")], "numpy"
    elif name.endswith("_native") and name[: -len("_native")] in NATIVE:
        name, kernels = name[: -len("_native")], "native"
    calls: int | None = None
    if at:
        if not interval.isdigit() or int(interval) < 1 or name not in (*INTEGRATORS, *THERMOSTATS):
            raise ValueError(f"unknown contenders [{contender!r}]; @K needs an integrator and a whole K >= 1")
        calls = int(interval)
    if name not in CONTENDERS:
        raise ValueError(f"unknown contenders [{contender!r}]; choose from: {', '.join(CONTENDERS)}")
    return name, kernels, calls


def ensemble_of(contender: str) -> str:
    """``"nve"``, ``"nvt"`` or ``"npt"``: the ensemble a contender samples (``force`` and ``numpy``: ``"nve"``)."""
    name = parse_contender(contender)[0]
    if name not in BAROSTATTED:
        return "nve"
    return "npt" if contender.partition("@")[0].endswith("+npt") else "nvt"


def openmm_equivalent(contender: str) -> str | None:
    """The OpenMM contender an AxisIntegrator contender is measured against (None for the others).

    NVE: ``verlet``; NVT: ``langevin``; NPT: ``langevin+npt``, each with the molecules' constraints.
    """
    if parse_contender(contender)[0] not in (*INTEGRATORS, *THERMOSTATS):
        return None
    return {"nve": "verlet", "nvt": "langevin", "npt": "langevin+npt"}[ensemble_of(contender)]


def _cells_for(molecules: int) -> int:
    """BCC cells per edge giving the molecule count nearest to ``molecules`` (2 cells^3)."""
    return max(1, round((molecules / 2) ** (1 / 3)))


def _stepper(contender: str, molecules: int, platform: str, cutoff: float, switch: float, timestep_fs: float = 2.1):
    """Build one contender; return a function that advances it by n steps, a counter of its force
    evaluations so far, and the number of molecules."""
    import numpy as np
    import openmm
    from openmm import unit

    from omm_axes.app.simulation import make_simulation
    from omm_axes.models.propane import build_propane
    from omm_axes.openmm.integrator import AxisIntegrator
    from omm_axes.openmm.thermostats import AxisCSVRIntegrator, AxisLangevinIntegrator

    box = build_propane(_cells_for(molecules), 300.0, seed=0)
    barostat = ensemble_of(contender) == "npt"
    contender, kernels, per_call = parse_contender(contender)
    if contender == "numpy":
        forces = box.lennard_jones(cutoff, switch)
        positions = box.positions.copy()

        def run_numpy(n: int) -> None:
            for _ in range(n):
                positions[0, 0] += 1e-9  # new positions each call, as in a run
                forces.compute(positions)
            calls[0] += n

        calls = [0]
        return run_numpy, lambda: calls[0], box.n_molecules
    system, topology, positions = box.to_openmm(cutoff, switch)
    if barostat:
        force = openmm.MonteCarloBarostat(PRESSURE * unit.bar, TEMPERATURE * unit.kelvin, BAROSTAT_FREQUENCY)
        force.setRandomNumberSeed(1)
        system.addForce(force)
    h = timestep_fs * unit.femtoseconds
    if contender in ("force", "verlet", "langevin"):
        if contender == "langevin":
            integrator = openmm.LangevinMiddleIntegrator(TEMPERATURE, FRICTION, h)
            integrator.setRandomNumberSeed(1)
        else:
            integrator = openmm.VerletIntegrator(h)
        integrator.setConstraintTolerance(1e-10)
    else:
        # "native": the plugin; otherwise the Python backend with the compiled or the NumPy kernels.
        backend: dict[str, Any] = (
            {"backend": "native"} if kernels == "native" else {"backend": "python", "kernels": kernels}
        )
        if contender == "axis_langevin":
            integrator = AxisLangevinIntegrator(TEMPERATURE, FRICTION, h, seed=1, **backend)
        elif contender == "axis_csvr":
            integrator = AxisCSVRIntegrator(TEMPERATURE, 1.0 / FRICTION, h, seed=1, **backend)
        else:
            integrator = AxisIntegrator(h, method=contender, **backend)
    simulation = make_simulation(
        system, topology, integrator, platform, positions=positions, velocities=box.velocities
    )
    if contender == "force":
        sites = np.ascontiguousarray(box.positions)

        def run_force(n: int) -> None:
            context = simulation.context
            for _ in range(n):
                sites[0, 0] += 1e-9
                context.setPositions(sites)
                context.getState(getForces=True).getForces(asNumpy=True)
            calls[0] += n

        calls = [0]
        return run_force, lambda: calls[0], box.n_molecules

    def run_integrator(n: int) -> None:
        # The closure keeps the Simulation, and so the Context, alive.
        if per_call is None:
            simulation.integrator.step(n)
        else:
            for _ in range(n // per_call):
                simulation.integrator.step(per_call)
            if n % per_call:
                simulation.integrator.step(n % per_call)
        steps[0] += n

    def evaluations() -> int:  # OpenMM's and the plugin's: one per step; ours: as counted by the dynamics
        if contender in ("verlet", "langevin") or kernels == "native":
            return steps[0]
        return simulation.integrator.dynamics.diagnostics()["force_evaluations"]

    steps = [0]
    # Past the paper scheme's Runge-Kutta start: its steady state is what is measured.
    run_integrator(3)
    return run_integrator, evaluations, box.n_molecules


def peak_rss_mb() -> float:
    """Peak resident memory of this process (MB).

    From the kernel's high-water mark of this program's own memory (``VmHWM``) where there is
    one: ``getrusage`` also counts the parent's memory that a freshly started child inherits
    until it replaces itself with the new program, which would floor every child at the
    launching process's size.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure(
    contender: str,
    molecules: int,
    platform: str = "CPU",
    seconds: float = 2.0,
    cutoff: float = 0.9,
    switch: float = 0.6,
    timestep_fs: float = 2.1,
) -> dict[str, Any]:
    """Time one contender in this process; returns steps/s, force evaluations/s and peak RSS.

    The AxisIntegrators count the energy evaluations of a barostat's volume moves among their force
    evaluations; OpenMM's integrators are counted as one per step (their barostat's are not visible).
    """
    advance, evaluations, n_molecules = _stepper(contender, molecules, platform, cutoff, switch, timestep_fs)
    _, _, per_call = parse_contender(contender)
    quantum = per_call or 1
    advance(quantum)
    start = time.perf_counter()
    advance(quantum)
    once = max((time.perf_counter() - start) / quantum, 1e-6)
    steps = max(2, int(seconds / once))
    steps = quantum * max(1, round(steps / quantum))  # whole calls of step(K)
    evaluations_before = evaluations()
    start = time.perf_counter()
    advance(steps)
    elapsed = time.perf_counter() - start
    evaluations_per_step = (evaluations() - evaluations_before) / steps
    rate = steps / elapsed
    return {
        "contender": contender,
        "molecules": n_molecules,
        "platform": "NumPy" if contender == "numpy" else platform,
        "steps": steps,
        "seconds": elapsed,
        "steps_per_s": rate,
        "evaluations_per_step": evaluations_per_step,
        "force_evals_per_s": rate * evaluations_per_step,
        "peak_rss_mb": peak_rss_mb(),
    }


def _measure_in_child(
    contender: str, molecules: int, platform: str, seconds: float, timestep_fs: float = 2.1
) -> dict[str, Any]:
    command = [
        sys.executable,
        "-m",
        "omm_axes.app.benchmark",
        "--child",
        contender,
        str(molecules),
        platform,
        str(seconds),
        "--timestep-fs",
        str(timestep_fs),
    ]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"benchmark of {contender} at {molecules} molecules failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def run_benchmark(
    molecules=DEFAULT_MOLECULES,
    contenders=CONTENDERS,
    platform: str = "CPU",
    repetitions: int = 3,
    seconds: float = 2.0,
    progress=None,
    compile_time: bool = True,
    timestep_fs: float = 2.1,
) -> dict[str, Any]:
    """All measurements, interleaved, with the median and spread of each contender and size.

    With ``compile_time`` and a compiled contender, also :func:`measure_compile_time` (``"compile"``).
    ``timestep_fs`` is the step of every integrator.
    """
    for contender in contenders:
        parse_contender(contender)
    if repetitions < 1 or seconds <= 0:
        raise ValueError("repetitions must be at least 1 and seconds positive")
    samples: dict[tuple[str, int], list[dict[str, Any]]] = {}
    total = len(molecules) * len(contenders) * repetitions
    done = 0
    for n in molecules:
        for _ in range(repetitions):
            for contender in contenders:
                sample = _measure_in_child(contender, n, platform, seconds, timestep_fs)
                samples.setdefault((contender, n), []).append(sample)
                done += 1
                if progress is not None:
                    progress(done, total)
    runs = []
    for (contender, _), found in samples.items():
        rates = [s["steps_per_s"] for s in found]
        median = statistics.median(rates)
        runs.append(
            {
                "contender": contender,
                "molecules": found[0]["molecules"],
                "platform": found[0]["platform"],
                "steps_per_s": median,
                "evaluations_per_step": statistics.median(s["evaluations_per_step"] for s in found),
                "force_evals_per_s": median * statistics.median(s["evaluations_per_step"] for s in found),
                "time_per_step_ms": 1000.0 / median,
                "steps_per_s_min": min(rates),
                "steps_per_s_max": max(rates),
                "repetitions": len(rates),
                "peak_rss_mb": statistics.median(s["peak_rss_mb"] for s in found),
            }
        )
    result: dict[str, Any] = {
        "runs": runs,
        "ratios": _ratios(runs),
        "slopes": _slopes(runs),
        "settings": {"platform": platform, "seconds": seconds, "repetitions": repetitions, "timestep_fs": timestep_fs},
    }
    if any(ensemble_of(c) != "nve" for c in contenders):
        result["settings"].update(
            temperature_K=TEMPERATURE,
            friction_per_ps=FRICTION,
            pressure_bar=PRESSURE,
            barostat_frequency_steps=BAROSTAT_FREQUENCY,
        )
    compiled = [c for c in contenders if parse_contender(c)[0] in INTEGRATORS and parse_contender(c)[1] == "numba"]
    if compile_time and compiled:
        result["compile"] = measure_compile_time()
    return result


def measure_compile_time() -> dict[str, Any]:
    """Seconds to compile the kernels in a fresh cache, and to load them from it, each in a new process.

    Each child imports the kernels and takes the steps that call all of them (the paper scheme in
    both forms past its start, the splitting scheme) on a few molecules; the first child finds an
    empty cache (``NUMBA_CACHE_DIR`` set to a new folder), the second the cache the first wrote.
    """
    with tempfile.TemporaryDirectory() as cache:
        timings = [_compile_in_child(cache) for _ in range(2)]
    return {"compile_s": timings[0], "cached_s": timings[1]}


def _compile_in_child(cache: str) -> float:
    command = [sys.executable, "-m", "omm_axes.app.benchmark", "--compile"]
    environment = dict(os.environ, NUMBA_CACHE_DIR=cache)
    done = subprocess.run(command, capture_output=True, text=True, check=False, env=environment)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"timing the compilation of the kernels failed: {last}")
    return float(done.stdout.strip().splitlines()[-1])


def _first_use_of_kernels() -> float:
    """Seconds from importing the kernels to having run each compiled step once (this process)."""
    start = time.perf_counter()
    from omm_axes.core.dynamics import AxisDynamics
    from omm_axes.models.propane import build_propane

    box = build_propane(1, 300.0, seed=0)
    forces = box.lennard_jones(0.45, 0.35)
    for method, form in (("paper", "lagrangian"), ("paper", "hamiltonian"), ("splitting", "lagrangian")):
        dynamics = AxisDynamics(box.rigid_bodies(), forces, method=method, form=form, kernels="numba")
        dynamics.set_site_state(box.positions, box.velocities)
        dynamics.step(10)  # past the paper scheme's start: every kernel has run
        dynamics.site_velocities()
    return time.perf_counter() - start


def _slopes(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Log-log slope of time per step against molecules between consecutive sizes, per contender."""
    slopes = []
    for contender in dict.fromkeys(r["contender"] for r in runs):
        rows = sorted((r for r in runs if r["contender"] == contender), key=lambda r: r["molecules"])
        for small, large in itertools.pairwise(rows):
            slope = math.log(large["time_per_step_ms"] / small["time_per_step_ms"]) / math.log(
                large["molecules"] / small["molecules"]
            )
            slopes.append(
                {
                    "contender": contender,
                    "from_molecules": small["molecules"],
                    "to_molecules": large["molecules"],
                    "slope": slope,
                }
            )
    return slopes


def _ratios(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The targets' ratios per size and integrator contender: vs Verlet, vs a bare force evaluation,
    memory vs Verlet, and the compiled kernels' speed-up over NumPy (``X`` over ``X_numpy``)."""
    by = {(r["contender"], r["molecules"]): r for r in runs}
    ratios = []
    for n in sorted({r["molecules"] for r in runs}):
        row: dict[str, Any] = {"molecules": n}
        verlet, force = by.get(("verlet", n)), by.get(("force", n))
        for contender in dict.fromkeys(r["contender"] for r in runs):
            run = by.get((contender, n))
            if run is None or parse_contender(contender)[0] not in (*INTEGRATORS, *THERMOSTATS):
                continue
            if verlet and ensemble_of(contender) == "nve":
                row[f"{contender}_over_verlet_steps_per_s"] = run["steps_per_s"] / verlet["steps_per_s"]
                row[f"{contender}_over_verlet_peak_rss"] = run["peak_rss_mb"] / verlet["peak_rss_mb"]
            if force:
                row[f"{contender}_time_over_force_time"] = force["steps_per_s"] / run["steps_per_s"]
            equivalent = by.get((openmm_equivalent(contender), n))
            if equivalent:
                row[f"{contender}_over_openmm_steps_per_s"] = run["steps_per_s"] / equivalent["steps_per_s"]
            name, kernels, per_call = parse_contender(contender)
            suffix = "" if per_call is None else f"@{per_call}"
            reference = by.get((f"{name}_numpy{suffix}", n))
            if kernels == "numba" and reference:
                row[f"{contender}_over_numpy_steps_per_s"] = run["steps_per_s"] / reference["steps_per_s"]
        ratios.append(row)
    return ratios


def markdown(result: dict[str, Any]) -> str:
    """The benchmark as Markdown tables: steps/s per contender and size, the target ratios, the slopes."""
    sizes = sorted({run["molecules"] for run in result["runs"]})
    contenders = list(dict.fromkeys(r["contender"] for r in result["runs"]))
    by = {(r["contender"], r["molecules"]): r for r in result["runs"]}
    lines = [
        f"steps/s (median; {result['settings']['platform']} platform; `force` = one bare force evaluation)",
        "",
        "| contender | " + " | ".join(f"N = {n}" for n in sizes) + " |",
        "|---|" + "---|" * len(sizes),
    ]
    for contender in contenders:
        cells = [f"{by[(contender, n)]['steps_per_s']:.1f}" if (contender, n) in by else "" for n in sizes]
        lines.append(f"| {contender} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| N | contender | steps/s / verlet | time / force time | peak RSS / verlet | steps/s / its NumPy path |",
        "|---|---|---|---|---|---|",
    ]
    keys = ("over_verlet_steps_per_s", "time_over_force_time", "over_verlet_peak_rss", "over_numpy_steps_per_s")
    for row in result["ratios"]:
        for contender in contenders:
            values = [row.get(f"{contender}_{key}") for key in keys]
            if all(v is None for v in values):
                continue
            ratio_cells = " | ".join("" if v is None else f"{v:.3f}" for v in values)
            lines.append(f"| {row['molecules']} | {contender} | {ratio_cells} |")
    ensembles = [c for c in contenders if openmm_equivalent(c) is not None and ensemble_of(c) != "nve"]
    if ensembles:
        settings = result["settings"]
        lines += [
            "",
            f"Each ensemble against OpenMM's equivalent (with the constraints), {settings['timestep_fs']} fs: NVT at"
            f" {settings['temperature_K']} K, friction {settings['friction_per_ps']}/ps (CSVR: relaxation time"
            f" {1 / settings['friction_per_ps']:g} ps); NPT with a MonteCarloBarostat (pressure"
            f" {settings['pressure_bar']} bar, every {settings['barostat_frequency_steps']} steps).",
            "",
            "| N | ensemble | contender | OpenMM's equivalent | steps/s | its steps/s | ratio |",
            "|---|---|---|---|---|---|---|",
        ]
        for n in sizes:
            for contender in contenders:
                equivalent = openmm_equivalent(contender)
                if equivalent is None or (contender, n) not in by or (equivalent, n) not in by:
                    continue
                mine, theirs = by[(contender, n)]["steps_per_s"], by[(equivalent, n)]["steps_per_s"]
                lines.append(
                    f"| {n} | {ensemble_of(contender).upper()} | {contender} | {equivalent} | {mine:.1f} |"
                    f" {theirs:.1f} | {mine / theirs:.3f} |"
                )
    if result.get("compile"):
        compile_ = result["compile"]
        lines += [
            "",
            f"Compilation of the kernels (first use, empty cache): {compile_['compile_s']:.1f} s; "
            f"loading them from the cache: {compile_['cached_s']:.2f} s (each in a new process, "
            "import and the first steps of every compiled scheme included).",
        ]
    if result.get("slopes"):
        lines += ["", "| contender | from N | to N | log-log slope of time per step |", "|---|---|---|---|"]
        lines += [
            f"| {r['contender']} | {r['from_molecules']} | {r['to_molecules']} | {r['slope']:.2f} |"
            for r in result["slopes"]
        ]
    return "\n".join(lines) + "\n"


def write_results(result: dict[str, Any], folder: Path, name: str = "bench") -> list[Path]:
    """``name``.json, ``name``.md (the tables) and ``name``.png (the plot) in ``folder``."""
    paths = [folder / f"{name}.json", folder / f"{name}.md", folder / f"{name}.png"]
    paths[0].write_text(json.dumps(result, indent=2))
    paths[1].write_text(markdown(result))
    plot(result, paths[2])
    return paths


def plot(result: dict[str, Any], path: Path) -> None:
    """Log-log plot of time per step against molecules, one line per contender; with NVT or NPT
    contenders, bars of steps/s per contender, each with its ratio to OpenMM's equivalent."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if any(ensemble_of(r["contender"]) != "nve" for r in result["runs"]):
        _plot_ensembles(result, path)
        return
    figure, axes = plt.subplots(figsize=(6.4, 4.4))
    for contender in dict.fromkeys(r["contender"] for r in result["runs"]):
        rows = sorted((r for r in result["runs"] if r["contender"] == contender), key=lambda r: r["molecules"])
        if not rows:
            continue
        n = [r["molecules"] for r in rows]
        axes.errorbar(
            n,
            [r["time_per_step_ms"] for r in rows],
            yerr=[
                [r["time_per_step_ms"] - 1000 / r["steps_per_s_max"] for r in rows],
                [1000 / r["steps_per_s_min"] - r["time_per_step_ms"] for r in rows],
            ],
            marker="o",
            capsize=3,
            label=contender if contender != "force" else "bare force evaluation",
        )
    axes.set_xscale("log")
    axes.set_yscale("log")
    axes.set_xlabel("molecules (3 sites each)")
    axes.set_ylabel("time per step (ms)")
    axes.set_title(f"propane, {result['settings']['platform']} platform, median of repetitions")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def _plot_ensembles(result: dict[str, Any], path: Path) -> None:
    """Steps/s of each contender (median, min-max bars), grouped by ensemble, ratios to OpenMM's above the bars."""
    import matplotlib.pyplot as plt

    by = {(r["contender"], r["molecules"]): r for r in result["runs"]}
    sizes = sorted({r["molecules"] for r in result["runs"]})
    order = {"nve": 0, "nvt": 1, "npt": 2}
    contenders = sorted(dict.fromkeys(r["contender"] for r in result["runs"]), key=lambda c: order[ensemble_of(c)])
    figure, panels = plt.subplots(1, len(sizes), figsize=(max(6.4, 0.8 * len(contenders)) * len(sizes), 4.6))
    for axes, n in zip(np.atleast_1d(panels), sizes, strict=True):
        names = [c for c in contenders if (c, n) in by]
        rates = [by[(c, n)]["steps_per_s"] for c in names]
        spread = [[r - by[(c, n)]["steps_per_s_min"] for c, r in zip(names, rates, strict=True)]]
        spread.append([by[(c, n)]["steps_per_s_max"] - r for c, r in zip(names, rates, strict=True)])
        colours = [f"C{order[ensemble_of(c)]}" for c in names]
        axes.bar(range(len(names)), rates, yerr=spread, color=colours, capsize=3)
        for i, contender in enumerate(names):
            equivalent = by.get((openmm_equivalent(contender), n))
            if equivalent:
                ratio = rates[i] / equivalent["steps_per_s"]
                axes.annotate(f"{ratio:.2f}x", (i, rates[i]), ha="center", va="bottom", fontsize=8)
        axes.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        axes.set_ylabel("steps/s (ratio: to OpenMM's equivalent)")
        axes.set_title(
            f"propane, {n} molecules, {result['settings']['platform']}, {result['settings']['timestep_fs']} fs"
            "\nblue NVE, orange NVT, green NPT; median of repetitions",
            fontsize=9,
        )
        axes.grid(True, axis="y", alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    """``python -m omm_axes.app.benchmark --child CONTENDER MOLECULES PLATFORM SECONDS [--timestep-fs H]``
    (one measurement), or ``--compile`` (the seconds of :func:`_first_use_of_kernels`)."""
    parser = argparse.ArgumentParser()
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--child", nargs=4)
    what.add_argument("--compile", action="store_true")
    parser.add_argument("--timestep-fs", type=float, default=2.1)
    args = parser.parse_args(argv)
    if args.compile:
        print(_first_use_of_kernels())
        return 0
    contender, molecules, platform, seconds = args.child
    print(json.dumps(measure(contender, int(molecules), platform, float(seconds), timestep_fs=args.timestep_fs)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
