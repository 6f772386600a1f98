"""NVE energy of rigid water with the splitting scheme's two free-rotor flows: composition against exact.

The splitting scheme (``AxisIntegrator(method="splitting")``) integrates the free rotor either by the
symmetric 1-2-3-2-1 composition of rotations about the principal axes (``rotation="composition"``,
the default) or by the exact elliptic-function flow of :mod:`omm_axes.core.rotor`
(``method_options={"rotation": "exact"}``). Both are symplectic and time-reversible; the exact flow
removes the splitting error of the rotor, not that of the kick against the free flow.

One box of water (:func:`omm_axes.models.water.build_water_box`, PME, CPU platform, one thread) is
brought to 300 K by ``AxisLangevinIntegrator`` (2 fs, friction 1/ps, ``equilibration_ps``); from that
one state (positions and velocities), each step h and each rotation runs ``duration_ps`` of NVE with a
sample of the total energy (Context potential + kinetic) every ``sample_steps`` steps. Reported per
run: the standard deviation of the total energy and its drift (least-squares slope, with the
standard error of a fit to ``blocks`` block means), both per molecule,
and the wall time per step; the cost per step again with both rotations interleaved. Beside it, the cost
of the free flow alone on ``flow_bodies`` water bodies
(NumPy: ``splitting.rotor_flow`` against ``rotor.exact_rotor_flow``, best of ``flow_repeats``).

Run ``python -m omm_axes_validation.rotation`` (or ``python validation/rotation.py``); writes
rotation.json and rotation.md to validation/results.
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
TIMESTEPS_FS = (2.0, 4.0, 6.0)
ROTATIONS = ("composition", "exact")


def _flow_cost(bodies: Any, repeats: int, timestep: float) -> dict[str, float]:
    """Seconds per call of each NumPy free flow on ``bodies`` (best of ``repeats``)."""
    from omm_axes.core import splitting as sp
    from omm_axes.core.rotor import exact_rotor_flow

    rng = np.random.default_rng(1)
    axes = np.array([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(bodies.n_bodies)])
    axes[np.linalg.det(axes) < 0, 2] *= -1
    momenta = rng.normal(size=(bodies.n_bodies, 3)) * np.sqrt(bodies.moments_of_inertia * 2.5)
    costs = {}
    for name, flow in (("composition", sp.rotor_flow), ("exact", exact_rotor_flow)):
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            flow(axes, momenta, bodies, timestep)
            best = min(best, time.perf_counter() - start)
        costs[name] = best
    return costs


def run(
    model: str = "tip4pew",
    molecules: int = 216,
    timesteps_fs: tuple[float, ...] = TIMESTEPS_FS,
    equilibration_ps: float = 5.0,
    duration_ps: float = 10.0,
    sample_steps: int = 5,
    blocks: int = 10,
    seed: int = 7,
    flow_bodies: int = 4096,
    flow_repeats: int = 5,
    cost_steps: int = 100,
    cost_rounds: int = 5,
) -> dict[str, Any]:
    """The measurement of the module docstring; returns a JSON-ready dict."""
    import openmm
    import openmm.unit as unit

    from omm_axes import AxisIntegrator, AxisLangevinIntegrator, RigidBody
    from omm_axes.core.rigidbody import RigidBodySet
    from omm_axes.models.water import build_water_box

    box = build_water_box(model, molecules)
    cpu = openmm.Platform.getPlatformByName("CPU")
    bath = AxisLangevinIntegrator(300.0, 1.0, 0.002, seed=seed)
    context = openmm.Context(box.system, bath, cpu, {"Threads": "1"})
    context.setPositions(box.positions)
    context.setVelocitiesToTemperature(300.0 * unit.kelvin, seed)
    bath.step(int(round(equilibration_ps / 0.002)))
    start_state = context.getState(getPositions=True, getVelocities=True)
    positions, velocities = start_state.getPositions(asNumpy=True), start_state.getVelocities(asNumpy=True)
    del context
    rows = []
    for h_fs in timesteps_fs:
        h = h_fs * 1e-3
        for rotation in ROTATIONS:
            integrator = AxisIntegrator(h, method="splitting", method_options={"rotation": rotation})
            context = openmm.Context(box.system, integrator, cpu, {"Threads": "1"})
            context.setPositions(positions)
            context.setVelocities(velocities)
            energies = []
            steps = int(round(duration_ps / h))
            started = time.perf_counter()
            for _ in range(steps // sample_steps + 1):
                state = context.getState(getEnergy=True)
                energies.append(
                    (state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole)
                )
                integrator.step(sample_steps)
            seconds = time.perf_counter() - started
            energies_array = np.array(energies)
            times = np.arange(energies_array.size) * sample_steps * h
            slope = float(np.polyfit(times, energies_array, 1)[0])
            # The drift's uncertainty from the fit to block means (correlated samples: the scatter of the blocks).
            block_times = np.array([chunk.mean() for chunk in np.array_split(times, blocks)])
            block_energies = np.array([chunk.mean() for chunk in np.array_split(energies_array, blocks)])
            _, covariance = np.polyfit(block_times, block_energies, 1, cov=True)
            slope_error = float(np.sqrt(covariance[0, 0]))
            row = {
                "timestep_fs": h_fs,
                "rotation": rotation,
                "steps": energies_array.size * sample_steps,
                "energy_std_per_molecule": float(energies_array.std() / molecules),
                "energy_drift_per_molecule_per_ns": slope * 1000.0 / molecules,
                "energy_drift_error_per_molecule_per_ns": slope_error * 1000.0 / molecules,
                "energy_range_per_molecule": float(np.ptp(energies_array) / molecules),
                "ms_per_step": 1000.0 * seconds / (energies_array.size * sample_steps),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            del context
    # The cost per step, both rotations interleaved on the same state so that the machine's load hits both alike.
    cost_h = 0.001 * timesteps_fs[len(timesteps_fs) // 2]
    contexts = {}
    for rotation in ROTATIONS:
        integrator = AxisIntegrator(cost_h, method="splitting", method_options={"rotation": rotation})
        contexts[rotation] = (openmm.Context(box.system, integrator, cpu, {"Threads": "1"}), integrator)
        contexts[rotation][0].setPositions(positions)
        contexts[rotation][0].setVelocities(velocities)
        integrator.step(cost_steps)
    best = dict.fromkeys(ROTATIONS, np.inf)
    for _ in range(cost_rounds):
        for rotation in ROTATIONS:
            started = time.perf_counter()
            contexts[rotation][1].step(cost_steps)
            best[rotation] = min(best[rotation], (time.perf_counter() - started) / cost_steps)
    del contexts
    step_cost = {"timestep_fs": 1000.0 * cost_h, "steps": cost_steps, "rounds": cost_rounds}
    step_cost.update({f"ms_per_step_{rotation}": 1000.0 * best[rotation] for rotation in ROTATIONS})
    print(json.dumps(step_cost), flush=True)
    # The cost of the free flow alone, on copies of the first molecule.
    masses = [box.system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(3)]
    body = RigidBody.from_sites(masses, positions.value_in_unit(unit.nanometer)[:3])  # O, H, H of the first water
    bodies = RigidBodySet([body] * flow_bodies)
    flow = _flow_cost(bodies, flow_repeats, 0.004)
    return {
        "model": model,
        "molecules": molecules,
        "equilibration_ps": equilibration_ps,
        "duration_ps": duration_ps,
        "sample_steps": sample_steps,
        "blocks": blocks,
        "seed": seed,
        "rows": rows,
        "step_cost": step_cost,
        "flow_bodies": flow_bodies,
        "flow_seconds": flow,
        "versions": {"openmm": openmm.__version__, "python": platform.python_version(), "numpy": np.__version__},
    }


def markdown(result: dict[str, Any], command: str) -> str:
    """The table of :func:`run`'s result."""
    lines = [
        f"# NVE energy of {result['model']} ({result['molecules']} molecules): composition against exact rotation",
        "",
        f"From one state at 300 K ({result['equilibration_ps']} ps of AxisLangevinIntegrator at 2 fs), "
        f"{result['duration_ps']} ps NVE per run with AxisIntegrator(method='splitting'), total energy every "
        f"{result['sample_steps']} steps; PME, CPU platform, one thread; OpenMM {result['versions']['openmm']}.",
        "Per molecule: standard deviation and range of the total energy, least-squares drift (± the standard "
        f"error of a fit to {result['blocks']} block means); wall time per step of the single run.",
        "",
        "| h (fs) | rotation | std E (kJ/mol) | range E (kJ/mol) | drift (kJ/mol/ns) | ms/step |",
        "|---|---|---|---|---|---|",
    ]
    for row in result["rows"]:
        lines.append(
            f"| {row['timestep_fs']:g} | {row['rotation']} | {row['energy_std_per_molecule']:.2e} "
            f"| {row['energy_range_per_molecule']:.2e} | {row['energy_drift_per_molecule_per_ns']:+.2f} "
            f"± {row['energy_drift_error_per_molecule_per_ns']:.2f} "
            f"| {row['ms_per_step']:.2f} |"
        )
    by_step: dict[float, dict[str, dict[str, Any]]] = {}
    for row in result["rows"]:
        by_step.setdefault(row["timestep_fs"], {})[row["rotation"]] = row
    ratios = [
        f"{h:g} fs {runs['exact']['energy_std_per_molecule'] / runs['composition']['energy_std_per_molecule']:.3f}"
        for h, runs in by_step.items()
        if set(runs) == set(ROTATIONS)
    ]
    lines += ["", "std E exact / std E composition: " + ", ".join(ratios) + "."]
    flow, cost = result["flow_seconds"], result["step_cost"]
    lines += [
        "",
        f"Cost per step at {cost['timestep_fs']:g} fs, both rotations interleaved on the same state (best of "
        f"{cost['rounds']} rounds of {cost['steps']} steps; the wall times of the table above are single runs on a "
        f"shared machine): composition {cost['ms_per_step_composition']:.2f} ms, "
        f"exact {cost['ms_per_step_exact']:.2f} ms.",
        f"Free flow alone on {result['flow_bodies']} water bodies (NumPy, best of repeats): composition "
        f"{1e3 * flow['composition']:.2f} ms, exact {1e3 * flow['exact']:.2f} ms per call.",
        "",
        f"Made by `{command}`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="NVE energy of rigid water: composition against exact rotation.")
    parser.add_argument("--model", default="tip4pew")
    parser.add_argument("--molecules", type=int, default=216)
    parser.add_argument("--timesteps-fs", type=float, nargs="+", default=list(TIMESTEPS_FS))
    parser.add_argument("--equilibration-ps", type=float, default=5.0)
    parser.add_argument("--duration-ps", type=float, default=10.0)
    parser.add_argument("--sample-steps", type=int, default=5)
    parser.add_argument("--blocks", type=int, default=10)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    result = run(
        args.model,
        args.molecules,
        tuple(args.timesteps_fs),
        args.equilibration_ps,
        args.duration_ps,
        args.sample_steps,
        args.blocks,
    )
    options = [
        f"--model {args.model}",
        f"--molecules {args.molecules}",
        "--timesteps-fs " + " ".join(f"{h:g}" for h in args.timesteps_fs),
        f"--equilibration-ps {args.equilibration_ps:g}",
        f"--duration-ps {args.duration_ps:g}",
        f"--sample-steps {args.sample_steps}",
        f"--blocks {args.blocks}",
    ]
    command = "python -m omm_axes_validation.rotation " + " ".join(options)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "rotation.json").write_text(json.dumps(result, indent=2))
    (args.output / "rotation.md").write_text(markdown(result, command))
    print(markdown(result, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
