"""Rigid water of every model openmm.app ships: largest stable step, energy conservation and O-O RDF.

For each water model (:func:`omm_axes.models.water.available_water_models`) one box is built with
Modeller (PME, rigid water), minimized, and equilibrated at 300 K with OpenMM's
``LangevinMiddleIntegrator`` and SETTLE; that state is the common start of every run. From it,
NVE runs of the paper scheme, the splitting scheme (``AxisIntegrator``, virtual sites as massless
body-fixed sites) and Verlet+SETTLE (``VerletIntegrator``, started at the leapfrog velocities of
the same state) climb a ladder of timesteps. A run counts as stable when it completes without
diverging and its total energy, sampled every ``SAMPLE`` steps, keeps

    (max E - min E) / |mean E| < STABLE_RANGE = 5e-3

(an energy scale of the liquid: |E| is about 40 kJ/mol per molecule, so 5e-3 is 0.2 kJ/mol per
molecule, a tenth of k_B T at 300 K; Verlet+SETTLE at 1-2 fs stays well below it). The largest
stable step of each scheme is the largest rung below which every rung is stable. The O-O radial
distribution function of each scheme's run at ``RDF_TIMESTEP_FS`` is compared with Verlet's at
the same step: the largest difference in units of the combined block-average error.

Usage: python validation/water.py [--quick] [--models tip3p tip4pew ...] [--output validation/results]
(``omm-axes validate-water`` does the same). The quick form (30 molecules, two rungs of 40 steps,
a short equilibration) shows the protocol in about a minute per model; the figures the README
quotes come from the full form (``--molecules 512`` waters, 5 ps per rung).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from omm_axes.app.runs import energy_statistics, leapfrog_start
from omm_axes.models.water import available_water_models, build_water_box

RESULTS = Path(__file__).parent / "results"
STABLE_RANGE = 5e-3
SAMPLE = 5
INTEGRATORS = ("paper", "splitting", "verlet")
RDF_TIMESTEP_FS = 1.0
FULL = {"molecules": 512, "ladder_fs": (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0), "run_ps": 5.0, "equilibration_ps": 10.0}
QUICK = {"molecules": 30, "ladder_fs": (1.0, 2.0), "run_ps": 0.04, "equilibration_ps": 0.2}


def _start(model: str, molecules: int, equilibration_ps: float, seed: int = 1) -> tuple[Any, Any]:
    """The common start: a minimized box of ``model`` after Langevin equilibration at 300 K (SETTLE)."""
    import openmm
    import openmm.unit as unit

    box = build_water_box(model, molecules)
    integrator = openmm.LangevinMiddleIntegrator(300 * unit.kelvin, 1 / unit.picosecond, 2 * unit.femtoseconds)
    integrator.setRandomNumberSeed(seed)
    context = openmm.Context(box.system, integrator, openmm.Platform.getPlatformByName("CPU"))
    context.setPositions(box.positions)
    context.setVelocitiesToTemperature(300 * unit.kelvin, seed)
    integrator.step(max(1, round(equilibration_ps / 0.002)))
    state = context.getState(getPositions=True, getVelocities=True)
    velocities = state.getVelocities(asNumpy=True).value_in_unit(unit.nanometer / unit.picosecond)
    masses = np.array([box.system.getParticleMass(i)._value for i in range(box.system.getNumParticles())])
    # Without net momentum, which Verlet's CMMotionRemover would take out at its first step.
    velocities = velocities - masses @ velocities / masses.sum()
    velocities[masses == 0] = 0.0
    return box, (state.getPositions(asNumpy=True).value_in_unit(unit.nanometer), velocities)


def nve_context(box: Any, start: tuple, integrator_name: str, timestep_fs: float) -> tuple[Any, Any]:
    """A CPU Context of ``integrator_name`` (a scheme of AxisIntegrator, or verlet) at the common start.

    Verlet+SETTLE (tolerance 1e-10) starts at the leapfrog velocities of the start. Returns
    ``(context, integrator)``.
    """
    import openmm

    from omm_axes import AxisIntegrator

    h = timestep_fs * 1e-3
    if integrator_name == "verlet":
        integrator = openmm.VerletIntegrator(h)
        integrator.setConstraintTolerance(1e-10)
    else:
        integrator = AxisIntegrator(h, method=integrator_name, backend="python")
    context = openmm.Context(box.system, integrator, openmm.Platform.getPlatformByName("CPU"))
    context.setPositions(start[0])
    context.setVelocities(start[1])
    if integrator_name == "verlet":
        context.applyConstraints(1e-10)
        context.applyVelocityConstraints(1e-10)
        leapfrog_start(context, h, 1e-10)
    return context, integrator


def _run(box: Any, start: tuple, integrator_name: str, timestep_fs: float, run_ps: float) -> dict[str, Any]:
    """One NVE run from the common start: energies every SAMPLE steps, O-O frames, divergence."""
    import openmm
    import openmm.unit as unit

    h = timestep_fs * 1e-3
    context, integrator = nve_context(box, start, integrator_name, timestep_fs)
    steps = max(SAMPLE, round(run_ps / h / SAMPLE) * SAMPLE)
    oxygens = [atom.index for atom in box.topology.atoms() if atom.name == "O"]
    times, energies, frames = [], [], []
    diverged = None
    begin = time.perf_counter()
    try:
        for chunk in range(steps // SAMPLE + 1):
            if chunk:
                integrator.step(SAMPLE)
            state = context.getState(getEnergy=True, getPositions=chunk % 4 == 0)
            energy = (state.getPotentialEnergy() + state.getKineticEnergy()).value_in_unit(unit.kilojoule_per_mole)
            if not np.isfinite(energy):
                diverged = f"non-finite energy at step {chunk * SAMPLE}"
                break
            times.append(state.getTime().value_in_unit(unit.picosecond))
            energies.append(energy)
            if chunk % 4 == 0:
                frames.append(state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)[oxygens])
    except (openmm.OpenMMException, FloatingPointError) as error:
        diverged = " ".join(str(error).split())[:200]
    wall = time.perf_counter() - begin
    result: dict[str, Any] = {"integrator": integrator_name, "timestep_fs": timestep_fs, "steps": steps}
    if diverged is None and len(energies) > 2:
        statistics = energy_statistics(np.array(times), np.array(energies))
        relative_range = statistics["energy_variation_percent"] / 100
        result.update(statistics, relative_range=relative_range, stable=relative_range < STABLE_RANGE)
        result["steps_per_s"] = steps / wall
        result["_frames"] = np.array(frames)
    else:
        result.update(stable=False, diverged=diverged or "too short to measure")
    return result


def _rdf(frames: np.ndarray, edge: float, n_bins: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """O-O g(r) with a 4-block standard error (independent minimum-image histogram, no mdtraj)."""
    r_max = 0.5 * edge
    bins = np.linspace(0.0, r_max, n_bins + 1)
    n = frames.shape[1]
    i, j = np.triu_indices(n, k=1)
    blocks = np.array_split(np.arange(len(frames)), min(4, len(frames)))
    values = []
    for block in blocks:
        d = frames[block][:, i] - frames[block][:, j]
        d -= edge * np.round(d / edge)
        counts, _ = np.histogram(np.linalg.norm(d, axis=-1), bins=bins)
        shell = 4.0 / 3.0 * np.pi * (bins[1:] ** 3 - bins[:-1] ** 3)
        ideal = len(block) * len(i) * shell / edge**3
        values.append(counts / ideal)
    values = np.array(values)
    error = values.std(axis=0, ddof=1) / np.sqrt(len(values)) if len(values) > 1 else np.zeros(n_bins)
    return 0.5 * (bins[1:] + bins[:-1]), values.mean(axis=0), error


def model_report(model: str, settings: dict) -> dict[str, Any]:
    """Every integrator and rung for one model, the largest stable steps and the RDF comparison."""
    box, start = _start(model, settings["molecules"], settings["equilibration_ps"])
    edge = float(box.box_vectors[0, 0])
    runs = []
    for name in INTEGRATORS:
        for timestep in settings["ladder_fs"]:
            run = _run(box, start, name, timestep, settings["run_ps"])
            runs.append(run)
            if not run["stable"]:
                break  # higher rungs are not tried once a rung fails
    largest = {}
    for name in INTEGRATORS:
        stable = [run["timestep_fs"] for run in runs if run["integrator"] == name and run["stable"]]
        largest[name] = max(stable) if stable else None
    rdf = {}
    reference = next((r for r in runs if r["integrator"] == "verlet" and r["timestep_fs"] == RDF_TIMESTEP_FS), None)
    if reference is not None and "_frames" in reference:
        radii, g_verlet, e_verlet = _rdf(reference["_frames"], edge)
        rdf["r_nm"] = radii.tolist()
        rdf["verlet"] = g_verlet.tolist()
        for name in ("paper", "splitting"):
            run = next((r for r in runs if r["integrator"] == name and r["timestep_fs"] == RDF_TIMESTEP_FS), None)
            if run is None or "_frames" not in run:
                continue
            _, g, e = _rdf(run["_frames"], edge)
            sigma = np.sqrt(e**2 + e_verlet**2)
            mask = sigma > 0
            rdf[name] = g.tolist()
            rdf[f"{name}_max_difference_sigma"] = float(np.max(np.abs(g - g_verlet)[mask] / sigma[mask]))
            rdf[f"{name}_max_difference"] = float(np.max(np.abs(g - g_verlet)))
    for run in runs:
        run.pop("_frames", None)
    return {
        "model": model,
        "molecules": box.n_molecules,
        "particles": box.system.getNumParticles(),
        "box_nm": edge,
        "largest_stable_fs": largest,
        "runs": runs,
        "rdf": rdf,
    }


def report(models: list[str] | None = None, quick: bool = False) -> dict[str, Any]:
    import openmm

    settings = dict(QUICK if quick else FULL)
    models = models or available_water_models()
    return {
        "quick": quick,
        "settings": {**settings, "stable_range": STABLE_RANGE, "sample_every": SAMPLE, "platform": "CPU"},
        "versions": {"openmm": openmm.__version__, "python": platform.python_version()},
        "models": [model_report(model, settings) for model in models],
    }


def markdown(result: dict[str, Any]) -> str:
    s = result["settings"]
    lines = [
        f"# Rigid water: largest stable steps{' (quick form)' if result['quick'] else ''}",
        "",
        f"{s['molecules']} molecules per box, PME, CPU platform; NVE runs of {s['run_ps']} ps per rung from one "
        f"state equilibrated {s['equilibration_ps']} ps at 300 K; stable: no divergence and "
        f"(max E - min E)/|mean E| < {s['stable_range']:g}. Rungs: {', '.join(map(str, s['ladder_fs']))} fs.",
        "",
        "| model | paper | splitting | Verlet+SETTLE | range at 1 fs (paper / splitting / Verlet) "
        "| O-O g(r) max diff / sigma (paper / splitting) |",
        "|---|---|---|---|---|---|",
    ]
    for m in result["models"]:
        largest = m["largest_stable_fs"]

        def at(name: str, step: float = RDF_TIMESTEP_FS, runs: list = m["runs"]) -> str:
            run = next((r for r in runs if r["integrator"] == name and r["timestep_fs"] == step), None)
            return "-" if run is None or "relative_range" not in run else f"{run['relative_range']:.2e}"

        rdf = m["rdf"]
        sigma = " / ".join(
            f"{rdf[k]:.1f}" if k in rdf else "-"
            for k in ("paper_max_difference_sigma", "splitting_max_difference_sigma")
        )
        cells = [f"{largest[n]} fs" if largest[n] is not None else "none" for n in INTEGRATORS]
        lines.append(
            f"| {m['model']} | {' | '.join(cells)} | {at('paper')} / {at('splitting')} / {at('verlet')} | {sigma} |"
        )
    lines += ["", "A scheme's largest stable step is a lower bound where it is the ladder's top rung."]
    return "\n".join(lines) + "\n"


def write(output: Path, quick: bool = False, models: list[str] | None = None) -> int:
    """Run the water validation and write water.json and water.md into ``output``; returns 0."""
    result = report(models, quick)
    output.mkdir(parents=True, exist_ok=True)
    name = "water_quick" if quick else "water"
    (output / f"{name}.json").write_text(json.dumps(result, indent=2))
    (output / f"{name}.md").write_text(markdown(result))
    print(markdown(result))
    print(f"wrote {output / (name + '.json')} and {output / (name + '.md')}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Rigid water: largest stable steps, energy, O-O RDF.")
    parser.add_argument("--quick", action="store_true", help="30 molecules, two rungs of 40 steps")
    parser.add_argument("--models", nargs="+", help="water models (default: all that OpenMM ships)")
    parser.add_argument("--molecules", type=int, help="water molecules per box (default 512, quick 30)")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.molecules is not None:
        (QUICK if args.quick else FULL)["molecules"] = args.molecules
    return write(args.output, args.quick, args.models)


if __name__ == "__main__":
    raise SystemExit(main())
