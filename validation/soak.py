"""Soak run: many steps of the paper scheme on 16 propane molecules, constraint deviation and energy drift.

Two runs from the same BCC start at 300 K (cutoff 0.9 nm, switched from 0.6 nm, 2.1 fs):

- ``numpy``: :class:`omm_axes.AxisDynamics` with the NumPy Lennard-Jones backend (double
  precision), 10^6 steps (2.1 ns) by default;
- ``cpu``: :class:`omm_axes.AxisIntegrator` in an ``openmm.app.Simulation`` on OpenMM's CPU
  platform (single-precision nonbonded forces), 10^5 steps by default.

Every ``--sample`` steps the total energy and the largest stored axis deviation
max |u_i.u_j - delta_ij| are recorded. The result (soak.json, soak.png) gives the largest stored
deviation over the whole run, the drift of the total energy (slope of a least-squares line, in
kJ/mol per ns and relative to |mean E| per ns) and its relative range.

Usage: python validation/soak.py [--steps-numpy 1000000] [--steps-cpu 100000] [--sample 1000]
       [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"
TIMESTEP_FS = 2.1
CUTOFF_NM = 0.9
SWITCH_NM = 0.6


def _figures(times_ps: np.ndarray, energies: np.ndarray, deviations: np.ndarray) -> dict:
    slope = float(np.polyfit(times_ps, energies, 1)[0])  # kJ/mol per ps
    scale = abs(float(energies.mean()))
    return {
        "samples": int(times_ps.size),
        "time_ps": float(times_ps[-1]),
        "energy_mean_kj_mol": float(energies.mean()),
        "energy_drift_kj_mol_per_ns": 1000.0 * slope,
        "relative_energy_drift_per_ns": 1000.0 * slope / scale,
        "relative_energy_range": float(energies.max() - energies.min()) / scale,
        "max_stored_axis_deviation": float(deviations.max()),
    }


def soak_numpy(steps: int, sample: int, log=print) -> dict:
    """AxisDynamics with the NumPy backend; ``steps`` steps, sampled every ``sample``."""
    from omm_axes import AxisDynamics
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=2, temperature=300.0, seed=0)
    forces = box.lennard_jones(cutoff=CUTOFF_NM, switch_distance=SWITCH_NM)
    dynamics = AxisDynamics(
        box.rigid_bodies(), forces, method="paper", timestep=TIMESTEP_FS * 1e-3, start_timestep=TIMESTEP_FS * 1e-3 / 4
    )
    dynamics.set_site_state(box.positions, box.velocities)
    times, energies, deviations = [], [], []
    start = time.perf_counter()
    for done in range(0, steps + 1, sample):
        if done:
            dynamics.step(sample)
        times.append(dynamics.time)
        energies.append(dynamics.energies()["total"])
        deviations.append(dynamics.diagnostics()["constraint_deviation"])
        if done and done % (sample * 100) == 0:
            log(f"numpy: {done}/{steps} steps, E = {energies[-1]:.6f} kJ/mol, max deviation {max(deviations):.1e}")
    result = _figures(np.array(times), np.array(energies), np.array(deviations))
    result.update(steps=steps, wall_time_s=time.perf_counter() - start, backend="numpy (double precision)")
    result["max_stored_axis_deviation_every_step"] = float(dynamics.diagnostics()["max_constraint_deviation"])
    return result | {"series": {"time_ps": times, "total_energy": energies}}


def soak_cpu(steps: int, sample: int, log=print) -> dict:
    """AxisIntegrator in a Simulation on the CPU platform; ``steps`` steps, sampled every ``sample``."""
    import openmm
    from openmm import unit
    from openmm.app import Simulation

    from omm_axes import AxisIntegrator
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=2, temperature=300.0, seed=0)
    system, topology, positions = box.to_openmm(cutoff=CUTOFF_NM, switch_distance=SWITCH_NM)
    integrator = AxisIntegrator(TIMESTEP_FS * unit.femtoseconds, method="paper")
    simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName("CPU"))
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    times, energies, deviations = [], [], []
    start = time.perf_counter()
    for done in range(0, steps + 1, sample):
        if done:
            simulation.step(sample)
        state = simulation.context.getState(getEnergy=True)
        times.append(state.getTime().value_in_unit(unit.picosecond))
        energies.append((state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole))
        deviations.append(integrator.diagnostics()["constraint_deviation"])
        if done and done % (sample * 20) == 0:
            log(f"cpu: {done}/{steps} steps, E = {energies[-1]:.6f} kJ/mol, max deviation {max(deviations):.1e}")
    result = _figures(np.array(times), np.array(energies), np.array(deviations))
    result.update(steps=steps, wall_time_s=time.perf_counter() - start, backend="OpenMM CPU platform (mixed)")
    result["max_stored_axis_deviation_every_step"] = float(integrator.diagnostics()["max_constraint_deviation"])
    return result | {"series": {"time_ps": times, "total_energy": energies}}


def plot(report: dict, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    figure, axes = plt.subplots(1, len(report["runs"]), figsize=(5 * len(report["runs"]), 3.5), squeeze=False)
    for axis, (name, run) in zip(axes[0], report["runs"].items(), strict=True):
        series = run["series"]
        energy = np.array(series["total_energy"])
        axis.plot(np.array(series["time_ps"]) / 1000.0, energy - energy[0], lw=0.6)
        axis.set_xlabel("time (ns)")
        axis.set_ylabel("E - E(0) (kJ/mol)")
        axis.set_title(f"{name}: drift {run['energy_drift_kj_mol_per_ns']:.2e} kJ/mol/ns")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write(output: Path, steps_numpy: int = 1_000_000, steps_cpu: int = 100_000, sample: int = 1000) -> int:
    """Run both soaks and write soak.json and soak.png into ``output``; returns 0."""
    output.mkdir(parents=True, exist_ok=True)
    runs = {}
    if steps_numpy:
        runs["numpy"] = soak_numpy(steps_numpy, sample)
    if steps_cpu:
        runs["cpu"] = soak_cpu(steps_cpu, sample)
    report = {
        "settings": {"molecules": 16, "timestep_fs": TIMESTEP_FS, "cutoff_nm": CUTOFF_NM, "switch_nm": SWITCH_NM},
        "runs": runs,
    }
    (output / "soak.json").write_text(json.dumps(report, indent=1))
    plot(report, output / "soak.png")
    for name, run in runs.items():
        print(
            f"{name}: {run['steps']} steps ({run['time_ps']:.1f} ps), max stored deviation "
            f"{run['max_stored_axis_deviation_every_step']:.2e}, drift {run['energy_drift_kj_mol_per_ns']:.3e} "
            f"kJ/mol/ns ({run['relative_energy_drift_per_ns']:.2e} relative per ns)"
        )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps-numpy", type=int, default=1_000_000)
    parser.add_argument("--steps-cpu", type=int, default=100_000)
    parser.add_argument("--sample", type=int, default=1000)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    return write(args.output, args.steps_numpy, args.steps_cpu, args.sample)


if __name__ == "__main__":
    raise SystemExit(main())
