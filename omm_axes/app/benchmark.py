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
    A further suffix ``@K`` steps in calls of ``step(K)``, as ``Simulation.step`` does between
    reports every K steps (``paper@1``, ``paper_numpy@10``): the per-call overhead; without it one
    call makes all the timed steps.
``numpy``
    The NumPy Lennard-Jones backend alone (one force evaluation).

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

__all__ = [
    "CONTENDERS",
    "DEFAULT_MOLECULES",
    "INTEGRATORS",
    "markdown",
    "measure",
    "measure_compile_time",
    "parse_contender",
    "run_benchmark",
    "write_results",
]

#: The base contenders; the integrators also come as NAME_numpy and with @K (see the module docstring).
CONTENDERS = ("force", "verlet", "paper", "splitting", "rk5", "rk4", "numpy")
#: The contenders that are AxisIntegrator schemes.
INTEGRATORS = ("paper", "splitting", "rk5", "rk4")
DEFAULT_MOLECULES = (16, 250, 2000, 8192)


def parse_contender(contender: str) -> tuple[str, str, int | None]:
    """(scheme or base name, kernels ``"numba"``/``"numpy"``, steps per ``step()`` call or None) of a contender.

    Raises ValueError for a name that is not a contender.
    """
    name, at, interval = contender.partition("@")
    kernels = "numba"
    if name.endswith("_numpy") and name[: -len("_numpy")] in INTEGRATORS:
        name, kernels = name[: -len("_numpy")], "numpy"
    calls: int | None = None
    if at:
        if not interval.isdigit() or int(interval) < 1 or name not in INTEGRATORS:
            raise ValueError(f"unknown contenders [{contender!r}]; @K needs an integrator and a whole K >= 1")
        calls = int(interval)
    if name not in CONTENDERS:
        raise ValueError(f"unknown contenders [{contender!r}]; choose from: {', '.join(CONTENDERS)}")
    return name, kernels, calls


def _cells_for(molecules: int) -> int:
    """BCC cells per edge giving the molecule count nearest to ``molecules`` (2 cells^3)."""
    return max(1, round((molecules / 2) ** (1 / 3)))


def _stepper(contender: str, molecules: int, platform: str, cutoff: float, switch: float):
    """Build one contender; return a function that advances it by n steps, a counter of its force
    evaluations so far, and the number of molecules."""
    import numpy as np
    import openmm
    from openmm import unit

    from omm_axes.app.simulation import make_simulation
    from omm_axes.models.propane import build_propane
    from omm_axes.openmm.integrator import AxisIntegrator

    box = build_propane(_cells_for(molecules), 300.0, seed=0)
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
    h = 2.1 * unit.femtoseconds
    if contender in ("force", "verlet"):
        integrator = openmm.VerletIntegrator(h)
        integrator.setConstraintTolerance(1e-10)
    else:
        integrator = AxisIntegrator(h, method=contender, kernels=kernels)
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

    def evaluations() -> int:  # Verlet: one per step; ours: as counted by the dynamics
        if contender == "verlet":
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
) -> dict[str, Any]:
    """Time one contender in this process; returns steps/s, force evaluations/s and peak RSS."""
    advance, evaluations, n_molecules = _stepper(contender, molecules, platform, cutoff, switch)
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


def _measure_in_child(contender: str, molecules: int, platform: str, seconds: float) -> dict[str, Any]:
    command = [
        sys.executable,
        "-m",
        "omm_axes.app.benchmark",
        "--child",
        contender,
        str(molecules),
        platform,
        str(seconds),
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
) -> dict[str, Any]:
    """All measurements, interleaved, with the median and spread of each contender and size.

    With ``compile_time`` and a compiled contender, also :func:`measure_compile_time` (``"compile"``).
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
                sample = _measure_in_child(contender, n, platform, seconds)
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
        "settings": {"platform": platform, "seconds": seconds, "repetitions": repetitions},
    }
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
            if run is None or parse_contender(contender)[0] not in INTEGRATORS:
                continue
            if verlet:
                row[f"{contender}_over_verlet_steps_per_s"] = run["steps_per_s"] / verlet["steps_per_s"]
                row[f"{contender}_over_verlet_peak_rss"] = run["peak_rss_mb"] / verlet["peak_rss_mb"]
            if force:
                row[f"{contender}_time_over_force_time"] = force["steps_per_s"] / run["steps_per_s"]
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
    """Log-log plot of time per step against molecules, one line per contender."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def main(argv: list[str] | None = None) -> int:
    """``python -m omm_axes.app.benchmark --child CONTENDER MOLECULES PLATFORM SECONDS`` (one measurement),
    or ``--compile`` (the seconds of :func:`_first_use_of_kernels`)."""
    parser = argparse.ArgumentParser()
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--child", nargs=4)
    what.add_argument("--compile", action="store_true")
    args = parser.parse_args(argv)
    if args.compile:
        print(_first_use_of_kernels())
        return 0
    contender, molecules, platform, seconds = args.child
    print(json.dumps(measure(contender, int(molecules), platform, float(seconds))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
