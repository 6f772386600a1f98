"""Side by side with OpenMM's constraints: energy conservation, constraint quality, cost, divergence.

On the same propane System and the same start (the rigid state the builder makes, projected
onto rigid motion by each integrator), NVE:

* **timestep scan**: for the paper scheme, RK5, RK4 and OpenMM's ``VerletIntegrator`` with
  constraints (SETTLE for propane; tolerance 1e-10, and OpenMM's default 1e-5), from 0.25 fs up
  to where each fails (a non-finite state, an error, or a relative energy range above 10 %):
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

Usage: python validation/compare.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from omm_axes.app.runs import PropaneRun, leapfrog_start, run_propane
from omm_axes.app.simulation import make_simulation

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


def scan_run(
    name: str, cells: int, platform: str, dt_fs: float, time_ps: float, outer_bond_length: float | None = None
) -> dict:
    """One NVE run of the scan; ``failed`` when it blew up or its energy range exceeds 10 %."""
    integrator, tolerance = INTEGRATORS[name]
    steps = max(10, round(time_ps * 1000 / dt_fs))
    settings = PropaneRun(
        cells=cells,
        platform=platform,
        integrator=integrator,
        timestep_fs=dt_fs,
        constraint_tolerance=tolerance or 1e-10,
        outer_bond_length=outer_bond_length,
        steps=steps,
        report_interval=max(1, steps // 200),
    )
    row = {
        "integrator": name,
        "molecules": 2 * cells**3,
        "platform": platform,
        "dt_fs": dt_fs,
        "steps": steps,
        "outer_bond_length_nm": outer_bond_length,
    }
    try:
        result = run_propane(settings)
    except (FloatingPointError, ValueError, RuntimeError, ArithmeticError) as error:
        return {**row, "failed": True, "reason": str(error).splitlines()[0]}
    except Exception as error:  # OpenMM reports NaN particle coordinates as its own exception
        if type(error).__name__ != "OpenMMException":
            raise
        return {**row, "failed": True, "reason": str(error).splitlines()[0]}
    stats = result.statistics
    relative_range = stats["energy_variation_percent"] / 100.0
    failed = not math.isfinite(relative_range) or relative_range > FAILED_RANGE
    return {
        **row,
        "failed": failed,
        "rel_energy_range": relative_range,
        "rel_energy_std": stats["relative_std"],
        "rel_drift_per_ns": stats["relative_drift_per_ps"] * 1000.0,
        "max_constraint_error": result.diagnostics.get("max_constraint_deviation"),
        "max_angle_error_rad": result.diagnostics.get("max_angle_error_rad"),
        "constraint_error_kind": "bond length (nm)" if integrator == "verlet" else "axis deviation",
        # Cost of the stepping alone: sampling the energy (every few steps here) is not part of a run's cost.
        "constraint_solver": result.diagnostics.get("constraint_solver"),
        "steps_per_s": result.extra["stepping_steps_per_s"],
        "ns_per_day": result.extra["stepping_steps_per_s"] * dt_fs * 1e-6 * 86400,
        "wall_s_per_ps": 1000.0 / (result.extra["stepping_steps_per_s"] * dt_fs),
        "precision": result.extra["precision"],
    }


def timestep_scan(cells: int, platform: str, timesteps, time_ps: float, integrators=tuple(INTEGRATORS), log=print):
    """Each integrator from the smallest timestep up, stopping after its first failure."""
    runs = []
    for name in integrators:
        for dt in timesteps:
            row = scan_run(name, cells, platform, dt, time_ps)
            runs.append(row)
            log(
                f"{name:>24} N={row['molecules']:5d} dt={dt:5.2f} fs: "
                + ("failed" if row["failed"] else f"range {row['rel_energy_range']:.2e}")
            )
            if row["failed"]:
                break
    return runs


def ccma_scan(timesteps=(0.5, 1.0, 2.1, 4.2), time_ps: float = 1.0, log=print) -> list[dict]:
    """Propane with unequal bonds (C2-C3 0.160 nm), which OpenMM constrains with CCMA, not SETTLE.

    16 molecules, Reference platform; CCMA is iterative, so its tolerance (1e-10, and OpenMM's
    default 1e-5) matters here.
    """
    runs = []
    for name in ("paper", "verlet", "verlet-default-tolerance"):
        for dt in timesteps:
            row = scan_run(name, 2, "Reference", dt, time_ps, outer_bond_length=0.160)
            runs.append(row)
            measured = "failed" if row["failed"] else f"range {row['rel_energy_range']:.2e}"
            log(f"{name:>24} unequal bonds dt={dt:5.2f} fs: {measured}")
    return runs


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

    names = []
    sizes = sorted({r["molecules"] for r in report["runs"]})
    figure, axes = plt.subplots(1, 3, figsize=(16, 4.4))
    for n in sizes:
        for name in INTEGRATORS:
            rows = [r for r in report["runs"] if r["integrator"] == name and r["molecules"] == n and not r["failed"]]
            if rows:
                label = f"{name}, N = {n}"
                dt = [r["dt_fs"] for r in rows]
                axes[0].loglog(dt, [r["rel_energy_range"] for r in rows], "o-", label=label)
                axes[1].loglog(dt, [abs(r["rel_drift_per_ns"]) for r in rows], "o-", label=label)
                axes[2].loglog(
                    [r["wall_s_per_ps"] for r in rows], [r["rel_energy_range"] for r in rows], "o-", label=label
                )
    axes[0].set_xlabel("timestep (fs)")
    axes[1].set_xlabel("timestep (fs)")
    axes[2].set_xlabel("wall time per simulated ps (s)")
    for ax in (axes[0], axes[2]):
        ax.set_ylabel("relative energy range (max - min) / |mean|")
        ax.axhline(COST_RANGE, color="0.5", lw=0.8, ls=":")
    axes[1].set_ylabel("|relative energy drift| per ns")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[0].set_title("energy fluctuation against timestep")
    axes[1].set_title("energy drift against timestep")
    axes[2].set_title("cost-accuracy front")
    figure.tight_layout()
    figure.savefig(output / "compare_energy.png", dpi=120)
    plt.close(figure)
    names.append("compare_energy.png")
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


def compare(quick: bool = False, log=print) -> dict:
    """The scan on 16 molecules (Reference, double precision) and 2000 (CPU); quick: 16 molecules only, short."""
    if quick:
        runs = timestep_scan(2, "Reference", (0.5, 2.1, 8.4), 0.05, log=log)
        ccma = ccma_scan((0.5, 2.1), 0.05, log=log)
        agreement = short_time_agreement(time_ps=0.1, interval=20)
    else:
        runs = timestep_scan(2, "Reference", TIMESTEPS_FS, 1.0, log=log)
        runs += timestep_scan(10, "CPU", TIMESTEPS_FS, 0.5, log=log)
        ccma = ccma_scan(log=log)
        agreement = short_time_agreement(time_ps=4.0, interval=20)
    from omm_axes_validation import equilibrium

    return {
        "runs": runs,
        "largest_stable": largest_stable(runs),
        "ccma": ccma,
        "short_time_agreement": agreement,
        "equilibrium": equilibrium.run(quick),
        "quick": quick,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Compare with OpenMM's constrained Verlet.")
    parser.add_argument("--quick", action="store_true", help="16 molecules, three timesteps, short runs")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    return write(args.output, args.quick)


def write(output: Path, quick: bool = False) -> int:
    """Run the comparison and write compare.json and its figures into ``output``; returns 0."""
    from omm_axes_validation import equilibrium

    report = compare(quick)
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
