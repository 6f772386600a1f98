"""Kinetic temperatures of rigid TIP4P-Ew under the rigid-body Langevin thermostat at 1-8 fs.

One box of TIP4P-Ew (:func:`omm_axes.models.water.build_water_box`, PME, CPU platform with one
thread), ``AxisLangevinIntegrator`` at 300 K with friction ``friction`` (1/ps, both translation and
rotation), from the minimized box with velocities at 300 K: ``equilibration_ps`` at each step,
then ``production_ps`` with a sample every ``sample_steps`` steps of ``diagnostics()``: the
translational and rotational temperatures of the half-step momenta (what the integrator reports,
:mod:`omm_axes.core.schemes.thermostatted`, eq. (1)) and of the step-boundary momenta, and the
step-size monitor's effective omega h. Means and block errors (standard error of ``blocks``
contiguous block means, :func:`omm_axes_validation.npt.block_mean`). Beside it, OpenMM's
``LangevinMiddleIntegrator`` + SETTLE at the same step and friction from the same start, its
kinetic temperature as ``StateDataReporter`` computes it (both parts together: OpenMM has no split).

The target: the half-step T_trans and T_rot within 1 K of 300 K at 2, 4 and 6 fs with block errors
below 0.5 K.

Run ``python -m omm_axes_validation.temperature --molecules 216 --production-ps 40`` (or
``python validation/temperature.py``); writes temperature.json and temperature.md.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
TIMESTEPS_FS = (1.0, 2.0, 4.0, 6.0, 8.0)


def _block_mean(values: Any, blocks: int) -> tuple[float, float]:
    means = np.array([chunk.mean() for chunk in np.array_split(np.asarray(values, dtype=float), blocks)])
    return float(means.mean()), float(means.std(ddof=1) / np.sqrt(blocks))


def run(
    molecules: int = 216,
    timesteps_fs: tuple[float, ...] = TIMESTEPS_FS,
    friction: float = 1.0,
    equilibration_ps: float = 10.0,
    production_ps: float = 40.0,
    sample_steps: int = 5,
    blocks: int = 10,
    seed: int = 7,
    openmm_reference: bool = True,
) -> dict[str, Any]:
    """The measurement of the module docstring; returns a JSON-ready dict."""
    import openmm
    import openmm.unit as unit

    from omm_axes import AxisLangevinIntegrator
    from omm_axes.models.water import build_water_box
    from omm_axes.units import BOLTZMANN

    box = build_water_box("tip4pew", molecules)
    cpu = openmm.Platform.getPlatformByName("CPU")
    rows = []
    for h_fs in timesteps_fs:
        h = h_fs * 1e-3
        integrator = AxisLangevinIntegrator(300.0, friction, h, seed=seed)
        context = openmm.Context(box.system, integrator, cpu, {"Threads": "1"})
        context.setPositions(box.positions)
        context.setVelocitiesToTemperature(300.0 * unit.kelvin, seed)
        start = time.perf_counter()
        integrator.step(int(round(equilibration_ps / h)))
        samples = []
        for _ in range(int(round(production_ps / h)) // sample_steps):
            integrator.step(sample_steps)
            d = integrator.diagnostics()
            samples.append(
                [
                    d["temperature_translational"],
                    d["temperature_rotational"],
                    d["temperature_boundary_translational"],
                    d["temperature_boundary_rotational"],
                ]
            )
        seconds = time.perf_counter() - start
        series = np.array(samples)
        names = ("half_translational", "half_rotational", "boundary_translational", "boundary_rotational")
        row: dict[str, Any] = {"timestep_fs": h_fs, "seconds": seconds}
        for k, name in enumerate(names):
            row[name], row[f"{name}_error"] = _block_mean(series[:, k], blocks)
        diagnostics = integrator.diagnostics()
        row["omega_h_translational"] = diagnostics["omega_h_translational"]
        row["omega_h_rotational"] = diagnostics["omega_h_rotational"]
        del context
        if openmm_reference:
            middle = openmm.LangevinMiddleIntegrator(300.0, friction, h)
            middle.setRandomNumberSeed(seed)
            context = openmm.Context(box.system, middle, cpu, {"Threads": "1"})
            context.setPositions(box.positions)
            context.setVelocitiesToTemperature(300.0 * unit.kelvin, seed)
            middle.step(int(round(equilibration_ps / h)))
            system = box.system
            masses = [system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(system.getNumParticles())]
            dof = 3 * sum(mass > 0 for mass in masses)
            dof -= system.getNumConstraints()
            dof -= 3 * any(isinstance(force, openmm.CMMotionRemover) for force in system.getForces())
            values = []
            for _ in range(int(round(production_ps / h)) // sample_steps):
                middle.step(sample_steps)
                kinetic = context.getState(getEnergy=True).getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
                values.append(2.0 * kinetic / (dof * BOLTZMANN))
            row["langevin_middle"], row["langevin_middle_error"] = _block_mean(values, blocks)
            del context
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {
        "molecules": molecules,
        "friction_per_ps": friction,
        "equilibration_ps": equilibration_ps,
        "production_ps": production_ps,
        "sample_steps": sample_steps,
        "blocks": blocks,
        "seed": seed,
        "rows": rows,
        "versions": {"openmm": openmm.__version__, "python": platform.python_version()},
    }


def markdown(result: dict[str, Any], command: str) -> str:
    """The table of :func:`run`'s result."""
    lines = [
        f"# Kinetic temperatures of TIP4P-Ew under AxisLangevinIntegrator ({result['molecules']} molecules)",
        "",
        f"300 K bath, friction {result['friction_per_ps']}/ps, {result['equilibration_ps']} ps equilibration and "
        f"{result['production_ps']} ps production per step, a sample every {result['sample_steps']} steps, "
        f"errors from {result['blocks']} blocks; CPU platform, one thread; OpenMM {result['versions']['openmm']}.",
        "Half step: what the integrator reports (Context velocities, computeSystemTemperature, diagnostics);",
        "boundary: the step-boundary momenta it reported before. omega h: the step-size monitor (warns above 0.8).",
        "",
        "| h (fs) | T_trans half (K) | T_rot half (K) | T_trans boundary (K) | T_rot boundary (K) "
        "| omega h trans | omega h rot | LangevinMiddle T (K) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        middle = (
            f"{row['langevin_middle']:.2f} ± {row['langevin_middle_error']:.2f}" if "langevin_middle" in row else "-"
        )
        lines.append(
            f"| {row['timestep_fs']:g} "
            f"| {row['half_translational']:.2f} ± {row['half_translational_error']:.2f} "
            f"| {row['half_rotational']:.2f} ± {row['half_rotational_error']:.2f} "
            f"| {row['boundary_translational']:.2f} ± {row['boundary_translational_error']:.2f} "
            f"| {row['boundary_rotational']:.2f} ± {row['boundary_rotational_error']:.2f} "
            f"| {row['omega_h_translational']:.3f} | {row['omega_h_rotational']:.3f} | {middle} |"
        )
    lines += ["", f"Made by `{command}`.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Kinetic temperatures of TIP4P-Ew under AxisLangevinIntegrator.")
    parser.add_argument("--molecules", type=int, default=216)
    parser.add_argument("--timesteps-fs", type=float, nargs="+", default=list(TIMESTEPS_FS))
    parser.add_argument("--friction", type=float, default=1.0, help="1/ps")
    parser.add_argument("--equilibration-ps", type=float, default=10.0)
    parser.add_argument("--production-ps", type=float, default=40.0)
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--no-openmm", action="store_true", help="leave out LangevinMiddleIntegrator")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    result = run(
        args.molecules,
        tuple(args.timesteps_fs),
        args.friction,
        args.equilibration_ps,
        args.production_ps,
        blocks=args.blocks,
        openmm_reference=not args.no_openmm,
    )
    options = [
        f"--molecules {args.molecules}",
        "--timesteps-fs " + " ".join(f"{h:g}" for h in args.timesteps_fs),
        f"--friction {args.friction:g}",
        f"--equilibration-ps {args.equilibration_ps:g}",
        f"--production-ps {args.production_ps:g}",
        f"--blocks {args.blocks}",
    ] + (["--no-openmm"] if args.no_openmm else [])
    command = "python validation/temperature.py " + " ".join(options)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "temperature.json").write_text(json.dumps(result, indent=2))
    (args.output / "temperature.md").write_text(markdown(result, command))
    print(markdown(result, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
