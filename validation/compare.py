"""Side by side with OpenMM's constraints: energy conservation, constraint quality, cost, divergence.

On the same propane System and the same start (the rigid state the builder makes, projected
onto rigid motion by each integrator), NVE:

* **timestep scan**: for the paper scheme, RK5, RK4 and OpenMM's ``VerletIntegrator`` with
  constraints (SETTLE for propane; tolerance 1e-10, and OpenMM's default 1e-5), from 0.25 fs up
  to where each fails (a non-finite state, an error, or a relative energy range above 10 %; the
  runs are the tasks of a sweep, :mod:`omm_axes.app.sweep`, on one worker by default):
  the relative energy range (max E - min E) / |mean E|, the relative drift per ns (slope of a
  line fitted to E(t), over |mean E|), the maximum constraint error over the run (axis deviation
  max |u_i.u_j - delta_ij| for this package; bond-length error in nm and angle error in rad for
  OpenMM), steps/s and ns/day;
* **cost**: each integrator at its largest timestep with a relative energy range below 1e-4;
* **CCMA**: the same on propane with unequal bonds, which OpenMM constrains with CCMA;
* **equilibrium agreement** (:mod:`equilibrium`): after Langevin equilibration, NVE with both;
* **short-time agreement**: the largest site-position difference between the paper scheme and
  Verlet from the same start at 0.25 fs, against time: the common trajectory, then the onset of
  chaotic divergence.

OpenMM's ``VerletIntegrator`` is a leapfrog scheme: its velocities are half a step behind its
positions, and the kinetic energy it reports is OpenMM's for that scheme; that is what is used.

Usage: python validation/compare.py [--quick] [--workers N] [--output validation/results]
       python validation/compare.py --speedup 1 2   (the 16-molecule scan's wall time on 1 and 2 workers)
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from omm_axes.app.runs import leapfrog_start
from omm_axes.app.simulation import make_simulation
from omm_axes.app.sweep import (
    IntegratorChoice,
    SweepSpec,
    local_cluster,
    measure_task,
    plot_energy,
    run_sweep,
    table_differences,
)

RESULTS = Path(__file__).parent / "results"
#: Integrators of the comparison: name -> (PropaneRun.integrator, Verlet constraint tolerance).
INTEGRATORS = {
    "paper": ("paper", None),
    "rk5": ("rk5", None),
    "rk4": ("rk4", None),
    "verlet": ("verlet", 1e-10),
    "verlet-default-tolerance": ("verlet", 1e-5),
}
TIMESTEPS_FS = (0.25, 0.5, 1.0, 2.1, 4.2, 6.3, 8.4, 10.5, 14.7, 21.0)
FAILED_RANGE = 0.1
COST_RANGE = 1e-4


def _choice(name: str) -> IntegratorChoice:
    integrator, tolerance = INTEGRATORS[name]
    overrides = {} if name == integrator else {"integrator": integrator}
    return IntegratorChoice(name, {**overrides, **({"constraint_tolerance": tolerance} if tolerance else {})})


def scan_spec(
    cells: int,
    platform: str,
    timesteps,
    time_ps: float,
    integrators=tuple(INTEGRATORS),
    outer_bond_length: float | None = None,
) -> SweepSpec:
    """The scan as a sweep: every integrator at every timestep, ``time_ps`` each, about 200 energy samples."""
    return SweepSpec(
        integrators=tuple(_choice(name) for name in integrators),
        timesteps_fs=tuple(timesteps),
        molecules=(2 * cells**3,),
        time_ps=time_ps,
        platform=platform,
        settings={} if outer_bond_length is None else {"outer_bond_length": outer_bond_length},
        run_files=False,
    )


def comparison_row(row: dict) -> dict:
    """A row of the sweep's table as a row of the comparison: ``failed`` also when its energy range exceeds 10 %."""
    row = dict(row)
    if row["failed"]:
        row["reason"] = row["error"]
        return row
    relative_range = row["rel_energy_range"]
    if not math.isfinite(relative_range) or relative_range > FAILED_RANGE:
        row["failed"] = True
        row["reason"] = f"relative energy range {relative_range:.3g} above {FAILED_RANGE}"
    return row


def scan_run(
    name: str, cells: int, platform: str, dt_fs: float, time_ps: float, outer_bond_length: float | None = None
) -> dict:
    """One NVE run of the scan in this process; ``failed`` when it blew up or its energy range exceeds 10 %."""
    (task,) = scan_spec(cells, platform, (dt_fs,), time_ps, (name,), outer_bond_length).tasks()
    return comparison_row(measure_task(task))


def timestep_scan(
    cells: int,
    platform: str,
    timesteps,
    time_ps: float,
    integrators=tuple(INTEGRATORS),
    log=print,
    sweep: dict | None = None,
    outer_bond_length: float | None = None,
    up_to_first_failure: bool = True,
):
    """Each integrator at each timestep, run as a sweep (:func:`omm_axes.app.sweep.run_sweep`).

    ``sweep`` holds the arguments of the sweep: ``workers`` (default 1, one task after another; 0:
    in this process, without dask), ``scheduler`` and ``folder`` (the sweep's folder, kept and
    resumable; default a temporary one). With ``up_to_first_failure`` the rows of an integrator stop
    at its first failure from the smallest timestep up (the larger ones are run all the same).
    """
    sweep = dict(sweep or {})
    spec = scan_spec(cells, platform, timesteps, time_ps, integrators, outer_bond_length)
    label = f"N{2 * cells**3}-{platform}" + ("" if outer_bond_length is None else f"-outer{outer_bond_length:g}")
    with contextlib.ExitStack() as stack:
        folder = sweep.get("folder")
        if folder is None:
            folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="compare-sweep-"))
        result = run_sweep(
            spec,
            Path(folder) / label,
            workers=None if sweep.get("scheduler") else sweep.get("workers", 1),
            scheduler=sweep.get("scheduler"),
            plots=False,
        )
    runs = []
    for name in integrators:
        for row in (comparison_row(r) for r in result.rows if r["integrator"] == name):
            runs.append(row)
            bonds = "" if outer_bond_length is None else " unequal bonds"
            measured = "failed" if row["failed"] else f"range {row['rel_energy_range']:.2e}"
            log(f"{name:>24} N={row['molecules']:5d}{bonds} dt={row['dt_fs']:5.2f} fs: {measured}")
            if row["failed"] and up_to_first_failure:
                break
    return runs


def ccma_scan(
    timesteps=(0.5, 1.0, 2.1, 4.2), time_ps: float = 1.0, log=print, sweep: dict | None = None
) -> list[dict]:
    """Propane with unequal bonds (C2-C3 0.160 nm), which OpenMM constrains with CCMA, not SETTLE.

    16 molecules, Reference platform; CCMA is iterative, so its tolerance (1e-10, and OpenMM's
    default 1e-5) matters here.
    """
    return timestep_scan(
        2,
        "Reference",
        timesteps,
        time_ps,
        ("paper", "verlet", "verlet-default-tolerance"),
        log=log,
        sweep=sweep,
        outer_bond_length=0.160,
        up_to_first_failure=False,
    )


def largest_stable(runs: list[dict], threshold: float = COST_RANGE) -> list[dict]:
    """Per integrator and size, the run with the largest timestep whose energy range is below ``threshold``."""
    best: dict[tuple[str, int], dict] = {}
    for row in runs:
        if row["failed"] or row["rel_energy_range"] >= threshold:
            continue
        key = (row["integrator"], row["molecules"])
        if key not in best or row["dt_fs"] > best[key]["dt_fs"]:
            best[key] = row
    return sorted(best.values(), key=lambda r: (r["molecules"], r["integrator"]))


def short_time_agreement(
    cells: int = 2, platform: str = "Reference", dt_fs: float = 0.25, time_ps: float = 4.0, interval: int = 20
) -> dict:
    """Largest site-position difference between the paper scheme and Verlet from the same start.

    Verlet gets the leapfrog start v(-h/2) of the same on-step state (:func:`leapfrog_start`).
    """
    import openmm
    from openmm import unit

    from omm_axes import AxisIntegrator
    from omm_axes.models.propane import build_propane

    box = build_propane(cells, 300.0, seed=0)
    system, topology, positions = box.to_openmm(0.9 if cells > 1 else 0.45, 0.6 if cells > 1 else 0.35)
    h = dt_fs * unit.femtoseconds
    axis = make_simulation(
        system, topology, AxisIntegrator(h, method="paper"), platform, positions=positions, velocities=box.velocities
    )
    axis.integrator.prepare()
    start = axis.context.getState(getPositions=True, getVelocities=True)
    verlet_integrator = openmm.VerletIntegrator(h)
    verlet_integrator.setConstraintTolerance(1e-10)
    verlet = make_simulation(
        system,
        topology,
        verlet_integrator,
        platform,
        positions=start.getPositions(asNumpy=True),
        velocities=start.getVelocities(asNumpy=True),
    )
    leapfrog_start(verlet.context, dt_fs * 1e-3, 1e-10)
    times, differences = [0.0], [0.0]
    for _ in range(int(round(time_ps * 1000 / dt_fs / interval))):
        axis.step(interval)
        verlet.step(interval)
        a = axis.context.getState(getPositions=True).getPositions(asNumpy=True)._value
        v = verlet.context.getState(getPositions=True).getPositions(asNumpy=True)._value
        times.append(axis.context.getState().getTime()._value)
        differences.append(float(np.abs(a - v).max()))
    return {
        "molecules": box.n_molecules,
        "platform": platform,
        "dt_fs": dt_fs,
        "times_ps": times,
        "max_site_difference_nm": differences,
    }


def plot(report: dict, output: Path) -> list[str]:
    """Energy range against timestep and against cost, and the divergence; returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_energy(report["runs"], output / "compare_energy.png", COST_RANGE)
    names = ["compare_energy.png"]
    agreement = report.get("short_time_agreement")
    if agreement:
        figure, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.semilogy(agreement["times_ps"][1:], agreement["max_site_difference_nm"][1:])
        ax.set_xlabel("time (ps)")
        ax.set_ylabel("max site-position difference (nm)")
        ax.set_title(f"paper scheme vs Verlet + SETTLE, {agreement['dt_fs']} fs, N = {agreement['molecules']}")
        ax.grid(True, which="both", alpha=0.3)
        figure.tight_layout()
        figure.savefig(output / "compare_divergence.png", dpi=120)
        plt.close(figure)
        names.append("compare_divergence.png")
    return names


def compare(
    quick: bool = False, log=print, workers: int | None = None, scheduler: str | None = None, folder=None
) -> dict:
    """The scan on 16 molecules (Reference, double precision) and 2000 (CPU); quick: 16 molecules only, short.

    The scans are sweeps (:func:`timestep_scan`) on ``workers`` local worker processes (default 1: one run
    at a time, so that the measured costs are those of a run alone; 0: in this process, without dask, the
    default of ``quick``, whose runs are too short to be worth a cluster), or on the dask scheduler at
    ``scheduler``; ``folder`` keeps their folders (rerunning resumes them).
    """
    if workers is not None and scheduler is not None:
        raise ValueError(
            "--workers sizes a local cluster; with --scheduler the cluster's workers run the scans: drop one"
        )
    if workers is None:
        workers = 0 if quick else 1
    with contextlib.ExitStack() as stack:
        if scheduler is None and workers > 0:
            scheduler = stack.enter_context(local_cluster(workers))  # one cluster for all the scans
        sweep = {"workers": workers, "scheduler": scheduler, "folder": folder}
        if quick:
            runs = timestep_scan(2, "Reference", (0.5, 2.1, 8.4), 0.05, log=log, sweep=sweep)
            ccma = ccma_scan((0.5, 2.1), 0.05, log=log, sweep=sweep)
        else:
            runs = timestep_scan(2, "Reference", TIMESTEPS_FS, 1.0, log=log, sweep=sweep)
            runs += timestep_scan(10, "CPU", TIMESTEPS_FS, 0.5, log=log, sweep=sweep)
            ccma = ccma_scan(log=log, sweep=sweep)
    agreement = short_time_agreement(time_ps=0.1 if quick else 4.0, interval=20)
    from omm_axes_validation import equilibrium

    return {
        "runs": runs,
        "largest_stable": largest_stable(runs),
        "ccma": ccma,
        "short_time_agreement": agreement,
        "equilibrium": equilibrium.run(quick),
        "quick": quick,
    }


def scan_speedup(
    worker_counts=(1, 2),
    cells: int = 2,
    platform: str = "Reference",
    timesteps=TIMESTEPS_FS,
    time_ps: float = 1.0,
    log=print,
) -> dict:
    """The timestep scan (every integrator at every timestep) as one sweep on each number of workers.

    Each sweep starts from an empty temporary folder, so every task runs; its wall time covers the
    whole :func:`~omm_axes.app.sweep.run_sweep` (the cluster's start and close included). The
    speed-up is over the first worker count, and each table is compared with the first one outside
    the measured times (:func:`~omm_axes.app.sweep.table_differences`). The load average of the machine
    before and after each sweep tells how much else ran meanwhile.
    """
    spec = scan_spec(cells, platform, timesteps, time_ps)
    runs, tables = [], {}
    for count in worker_counts:
        with tempfile.TemporaryDirectory(prefix="compare-speedup-") as folder:
            load = os.getloadavg()
            start = time.perf_counter()
            result = run_sweep(spec, Path(folder) / "sweep", workers=count, plots=False)
            wall = time.perf_counter() - start
        tables[count] = result.rows
        runs.append(
            {
                "workers": count,
                "wall_s": wall,
                "task_wall_s_sum": sum(row["wall_s"] for row in result.rows),
                "tasks": len(result.rows),
                "failed": len(result.failed),
                "load_average_1min_before_after": [load[0], os.getloadavg()[0]],
            }
        )
        log(f"{count} worker(s): {len(result.rows)} tasks in {wall:.1f} s")
    first = worker_counts[0]
    for run in runs:
        run["speedup"] = runs[0]["wall_s"] / run["wall_s"]
        run["differences_from_first"] = table_differences(tables[run["workers"]], tables[first])
    return {
        "molecules": 2 * cells**3,
        "platform": platform,
        "time_ps": time_ps,
        "timesteps_fs": list(timesteps),
        "integrators": list(INTEGRATORS),
        "cpu_count": os.cpu_count(),
        "runs": runs,
        "command": f"python validation/compare.py --speedup {' '.join(map(str, worker_counts))}"
        + f" --speedup-molecules {2 * cells**3}",
    }


def speedup_markdown(report: dict) -> str:
    lines = [
        f"Timestep scan of the comparison as a sweep: {report['molecules']} molecules, {report['platform']}, "
        f"{len(report['integrators'])} integrators x {len(report['timesteps_fs'])} timesteps, "
        f"{report['time_ps']} ps each; {report['cpu_count']} cores. Command: `{report['command']}`.",
        "",
        "| workers | wall time (s) | speed-up | sum of task times (s) | tasks (failed) | load before / after |"
        " table identical to the first |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in report["runs"]:
        load = " / ".join(f"{value:.1f}" for value in run["load_average_1min_before_after"])
        same = "yes" if not run["differences_from_first"] else f"no ({len(run['differences_from_first'])} values)"
        lines.append(
            f"| {run['workers']} | {run['wall_s']:.1f} | {run['speedup']:.2f} | {run['task_wall_s_sum']:.1f} | "
            f"{run['tasks']} ({run['failed']}) | {load} | {same} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Compare with OpenMM's constrained Verlet.")
    parser.add_argument("--quick", action="store_true", help="16 molecules, three timesteps, short runs")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument(
        "--workers",
        type=int,
        help="worker processes of the scans' sweeps (default 1; 0, the default of --quick: none)",
    )
    parser.add_argument("--scheduler", help="a running dask scheduler for the scans' sweeps")
    parser.add_argument("--sweep-folder", type=Path, help="keep the scans' sweeps here (rerunning resumes them)")
    parser.add_argument(
        "--speedup",
        type=int,
        nargs="+",
        metavar="WORKERS",
        help="only time the timestep scan as a sweep on each number of workers; writes sweep_speedup.json and .md",
    )
    parser.add_argument("--speedup-molecules", type=int, default=16, help="molecules of the --speedup scan (16)")
    args = parser.parse_args(argv)
    if args.speedup:
        cells = round((args.speedup_molecules / 2) ** (1 / 3))
        platform, time_ps = ("Reference", 1.0) if cells <= 2 else ("CPU", 0.5)  # as in the comparison
        report = scan_speedup(args.speedup, cells, platform, TIMESTEPS_FS, time_ps)
        args.output.mkdir(parents=True, exist_ok=True)
        (args.output / "sweep_speedup.json").write_text(json.dumps(report, indent=2))
        (args.output / "sweep_speedup.md").write_text(speedup_markdown(report))
        print(speedup_markdown(report), end="")
        return 0
    return write(args.output, args.quick, args.workers, args.scheduler, args.sweep_folder)


def write(
    output: Path,
    quick: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    sweep_folder: Path | None = None,
) -> int:
    """Run the comparison and write compare.json and its figures into ``output``; returns 0."""
    from omm_axes_validation import equilibrium

    report = compare(quick, workers=workers, scheduler=scheduler, folder=sweep_folder)
    output.mkdir(parents=True, exist_ok=True)
    (output / "compare.json").write_text(json.dumps(report, indent=2))
    figures = plot(report, output)
    figures.append(equilibrium.plot(report["equilibrium"], output))
    print("largest timestep with relative energy range < 1e-4:")
    for row in report["largest_stable"]:
        speed = f"{row['steps_per_s']:.0f} steps/s, {row['ns_per_day']:.2f} ns/day"
        print(f"  {row['integrator']:>24} N={row['molecules']:5d}: {row['dt_fs']} fs, {speed}")
    print(f"wrote {output / 'compare.json'} and {', '.join(figures)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
