"""Alanine dipeptide (amber14, HBonds) through the hybrid step: RATTLE for the solute, rigid bodies for the water.

The System an ordinary OpenMM script builds (:func:`omm_axes.models.peptide.build_alanine_dipeptide`:
amber14-all + amber14/tip3p, PME, ``constraints=HBonds``, ``rigidWater=True``; the three methyl
groups are flexible constraint clusters, the N-H and CA-HA pairs rigid dumbbells, every water a
rigid body), CPU platform, and a mechanical swap of the integrator:

a. **NVE, solvated**: from one state (minimized, then ``nvt_start_ps`` of OpenMM's
   LangevinMiddleIntegrator at 300 K), ``AxisIntegrator(h)`` (the default: the splitting with
   RATTLE) beside ``VerletIntegrator(h)`` + SETTLE + CCMA, both at the constraint tolerance
   ``tolerance``, at 1 and 2 fs, and at 4 fs with ``hydrogenMass=4 amu``; ``nve_ps`` each.
   Total energy every 10 steps: range, standard deviation and drift (least-squares slope, with
   its standard error), the largest relative deviation of any constraint at the end and over the
   run, and the water geometry (largest error of the O-H and H-H distances against their
   constraint lengths) at the end.
   Verdict: the range within 1.5 times Verlet's and the drift within 2 of Verlet's |drift| plus
   2 combined standard errors; constraints within the tolerance; waters rigid to 1e-12 nm.
b. **What Context.applyConstraints would cost**: the same step with the flexible particles'
   positions projected along their drifted bonds (as ``Context.applyConstraints`` projects a
   state; ``method_options={"constraint_reference": "current"}``) instead of RATTLE's pre-drift
   bonds, in vacuum at 1 and 2 fs, ``projection_ps`` each, beside RATTLE and Verlet + CCMA.
c. **NVT 300 K**: ``AxisLangevinIntegrator`` against ``LangevinMiddleIntegrator`` (friction
   1/ps, 2 fs): in vacuum (no rigid bodies at all: the flexible path alone), ``vacuum_ps`` for
   the principal-axis run and ``reference_ps`` for OpenMM's; solvated, ``solvated_ps`` each.
   Temperature of the solute (3 N - constraints = 54 degrees of freedom) and of the solvent (6 per
   water) from the velocities, potential energy, and the populations of the phi/psi basins
   (C7eq/beta: phi < 0 and psi > 50 or psi < -150; alphaR: phi < 0, -150 <= psi <= 50;
   C7ax/alphaL: phi > 0; :func:`basins`), each as a mean with the standard error of ``blocks`` block means. Verdict:
   every figure of the two integrators within 2 combined block errors (and the temperatures
   within 2 errors of 300 K).

Usage: omm-axes validate-peptide [--quick] [--output DIR] (or python validation/peptide.py);
``--vacuum-only [--vacuum-ps T --reference-ps T]`` and ``--solvated-only [--solvated-ps T
--nvt-start-ps T]`` run one NVT comparison alone, longer (peptide_vacuum.*, peptide_solvated.*).
The quick form runs every part for a few hundred steps (a minute); the figures in
validation/results/ come from the full forms, whose command lines and run lengths they state.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform as python_platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from omm_axes_validation.npt import block_mean

import omm_axes
from omm_axes.models.peptide import PeptideSystem, build_alanine_dipeptide

RESULTS = Path(__file__).resolve().parent / "results"
TEMPERATURE = 300.0


@dataclasses.dataclass(frozen=True)
class Settings:
    n_waters: int = 650
    tolerance: float = 1e-8
    nvt_start_ps: float = 5.0
    nve_ps: float = 2.0
    nve_cases: tuple[tuple[float, float | None], ...] = ((1.0, None), (2.0, None), (4.0, 4.0))
    projection_ps: float = 10.0
    vacuum_ps: float = 60.0
    reference_ps: float = 600.0
    solvated_ps: float = 4.0
    blocks: int = 10
    threads: int = 1
    max_iterations: int = 1000  # of the energy minimization of each built System


QUICK = Settings(
    n_waters=150,
    nvt_start_ps=0.2,
    nve_ps=0.2,
    projection_ps=0.4,
    vacuum_ps=1.0,
    reference_ps=2.0,
    solvated_ps=0.2,
    blocks=5,
    max_iterations=100,
)


def _cpu(threads: int) -> tuple[Any, dict]:
    import openmm

    return openmm.Platform.getPlatformByName("CPU"), {"Threads": str(threads)}


def _context(peptide: PeptideSystem, integrator: Any, settings: Settings) -> Any:
    import openmm

    platform, properties = _cpu(settings.threads)
    return openmm.Context(peptide.system, integrator, platform, properties)


def _constraint_table(system: Any) -> tuple[np.ndarray, np.ndarray]:
    import openmm.unit as unit

    n = system.getNumConstraints()
    pairs = np.array([system.getConstraintParameters(k)[:2] for k in range(n)], dtype=int)
    distances = np.array([system.getConstraintParameters(k)[2].value_in_unit(unit.nanometer) for k in range(n)])
    return pairs, distances


def _masses(system: Any) -> np.ndarray:
    import openmm.unit as unit

    return np.array([system.getParticleMass(i).value_in_unit(unit.dalton) for i in range(system.getNumParticles())])


def _deviation(positions: np.ndarray, pairs: np.ndarray, distances: np.ndarray) -> float:
    lengths = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    return float(np.max(np.abs(lengths - distances) / distances))


def dihedral(positions: np.ndarray, atoms: tuple[int, int, int, int]) -> float:
    """The dihedral angle of four atoms (degrees, -180..180)."""
    p0, p1, p2, p3 = (positions[i] for i in atoms)
    b0, b1, b2 = p0 - p1, p2 - p1, p3 - p2
    b1 = b1 / np.linalg.norm(b1)
    v = b0 - (b0 @ b1) * b1
    w = b2 - (b2 @ b1) * b1
    return float(np.degrees(np.arctan2(np.cross(b1, v) @ w, v @ w)))


#: Basins of the Ramachandran plane of alanine dipeptide (degrees).
BASINS = ("C7eq/beta", "alphaR", "C7ax/alphaL")


def basins(phi: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Indicators (n, 3): C7eq/beta (phi < 0, psi > 50 or < -150), alphaR (phi < 0, -150 <= psi <= 50), phi > 0."""
    phi, psi = np.asarray(phi), np.asarray(psi)
    negative = phi < 0
    beta = negative & ((psi > 50) | (psi < -150))
    alpha = negative & ~beta
    return np.stack([beta, alpha, ~negative], axis=1).astype(float)


def _energy_figures(times: np.ndarray, energies: np.ndarray) -> dict[str, float]:
    slope, intercept = np.polyfit(times, energies, 1)
    residual = energies - (slope * times + intercept)
    # Standard error of the slope from the residuals, inflated by the residuals' correlation (block estimate).
    spread = float(np.sqrt(np.sum((times - times.mean()) ** 2)))
    blocks = max(2, min(10, residual.size // 4))
    g = max(1.0, float(block_mean(residual, blocks)[1] ** 2 * residual.size / max(residual.var(), 1e-300)))
    error = float(residual.std() * math.sqrt(g) / spread) if spread > 0 else float("nan")
    return {
        "range_kj_mol": float(np.ptp(energies)),
        "std_kj_mol": float(energies.std()),
        "drift_kj_mol_ps": float(slope),
        "drift_error_kj_mol_ps": error,
        "mean_kj_mol": float(energies.mean()),
    }


def _progress(what: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {what}", file=sys.stderr, flush=True)


def _nve(peptide: PeptideSystem, start: Any, integrator: Any, steps: int, settings: Settings) -> dict[str, Any]:
    import openmm.unit as unit

    _progress(f"NVE {type(integrator).__name__} {integrator.getStepSize()} {steps} steps")
    integrator.setConstraintTolerance(settings.tolerance)
    context = _context(peptide, integrator, settings)
    context.setState(start)
    pairs, distances = _constraint_table(peptide.system)
    h = integrator.getStepSize().value_in_unit(unit.picosecond)
    energies, worst = [], 0.0
    began = time.perf_counter()
    for _ in range(max(steps // 10, 3)):
        integrator.step(10)
        state = context.getState(getEnergy=True, getPositions=True)
        energies.append((state.getKineticEnergy() + state.getPotentialEnergy()).value_in_unit(unit.kilojoule_per_mole))
        worst = max(worst, _deviation(state.getPositions(asNumpy=True)._value, pairs, distances))
    seconds = time.perf_counter() - began
    x = context.getState(getPositions=True).getPositions(asNumpy=True)._value
    in_water = ~np.isin(pairs[:, 0], peptide.solute)
    figures = _energy_figures(10 * h * np.arange(1, len(energies) + 1), np.array(energies))
    figures.update(
        steps=10 * len(energies),
        constraint_deviation_end=_deviation(x, pairs, distances),
        constraint_deviation_max=worst,
        steps_per_s=10 * len(energies) / seconds,
    )
    if in_water.any():  # the waters' three distances, O-H and H-H, against the System's constraint lengths
        water_pairs, water_distances = pairs[in_water], distances[in_water]
        errors = np.abs(np.linalg.norm(x[water_pairs[:, 0]] - x[water_pairs[:, 1]], axis=1) - water_distances)
        figures["water_distance_error_nm"] = float(errors.max())
        solute_pairs, solute_distances = pairs[~in_water], distances[~in_water]
        figures["solute_constraint_deviation_end"] = _deviation(x, solute_pairs, solute_distances)
    return figures


def _equilibrated(peptide: PeptideSystem, settings: Settings, seed: int = 1) -> Any:
    import openmm
    import openmm.unit as unit

    integrator = openmm.LangevinMiddleIntegrator(TEMPERATURE * unit.kelvin, 1 / unit.picosecond, 0.002)
    integrator.setRandomNumberSeed(seed)
    context = _context(peptide, integrator, settings)
    context.setPositions(peptide.positions)
    context.setVelocitiesToTemperature(TEMPERATURE * unit.kelvin, seed)
    integrator.step(max(int(round(settings.nvt_start_ps / 0.002)), 10))
    return context.getState(getPositions=True, getVelocities=True)


def nve_verdict(axis: dict, verlet: dict, tolerance: float) -> dict[str, Any]:
    """The criteria of part (a) on one pair of runs."""
    drift_margin = 2.0 * math.hypot(axis["drift_error_kj_mol_ps"], verlet["drift_error_kj_mol_ps"])
    checks = {
        "range_within_1.5_verlet": axis["range_kj_mol"] <= 1.5 * verlet["range_kj_mol"],
        "drift_within_verlet": abs(axis["drift_kj_mol_ps"]) <= 2.0 * abs(verlet["drift_kj_mol_ps"]) + drift_margin,
        "constraints_within_tolerance": axis["constraint_deviation_max"] <= tolerance,
    }
    if "water_distance_error_nm" in axis:
        checks["waters_rigid_1e-12"] = axis["water_distance_error_nm"] < 1e-12
    return {"checks": checks, "pass": all(checks.values())}


def nve(settings: Settings) -> dict[str, Any]:
    import openmm
    import openmm.unit as unit

    results = []
    built: dict[float | None, tuple[PeptideSystem, Any]] = {}
    for step_fs, hydrogen_mass in settings.nve_cases:
        if hydrogen_mass not in built:
            peptide = build_alanine_dipeptide(
                "tip3p",
                n_waters=settings.n_waters,
                hydrogen_mass=hydrogen_mass,
                max_iterations=settings.max_iterations,
            )
            built[hydrogen_mass] = peptide, _equilibrated(peptide, settings)
        peptide, start = built[hydrogen_mass]
        steps = int(round(settings.nve_ps / (step_fs * 1e-3)))
        runs = {
            "axis": _nve(peptide, start, omm_axes.AxisIntegrator(step_fs * unit.femtoseconds), steps, settings),
            "verlet": _nve(peptide, start, openmm.VerletIntegrator(step_fs * unit.femtoseconds), steps, settings),
        }
        results.append(
            {
                "step_fs": step_fs,
                "hydrogen_mass": hydrogen_mass,
                "particles": peptide.system.getNumParticles(),
                "waters": peptide.n_waters,
                "runs": runs,
                "verdict": nve_verdict(runs["axis"], runs["verlet"], settings.tolerance),
            }
        )
    return {"cases": results}


def projection(settings: Settings) -> dict[str, Any]:
    """Part (b): RATTLE's projection against one along the drifted bonds, in vacuum."""
    import openmm
    import openmm.unit as unit

    peptide = build_alanine_dipeptide("vacuum", max_iterations=settings.max_iterations)
    start = _equilibrated(peptide, settings)
    cases = []
    for step_fs in (1.0, 2.0):
        steps = int(round(settings.projection_ps / (step_fs * 1e-3)))
        h = step_fs * unit.femtoseconds
        runs = {
            "rattle": _nve(peptide, start, omm_axes.AxisIntegrator(h, method="splitting"), steps, settings),
            "drifted_bonds": _nve(
                peptide,
                start,
                omm_axes.AxisIntegrator(h, method="splitting", method_options={"constraint_reference": "current"}),
                steps,
                settings,
            ),
            "verlet": _nve(peptide, start, openmm.VerletIntegrator(h), steps, settings),
        }
        cases.append({"step_fs": step_fs, "runs": runs})
    return {"cases": cases}


def _nvt_run(peptide: PeptideSystem, start: Any, integrator: Any, steps: int, settings: Settings) -> dict[str, Any]:
    import openmm.unit as unit

    _progress(f"NVT {type(integrator).__name__} {peptide.n_waters} waters {steps} steps")
    context = _context(peptide, integrator, settings)
    context.setState(start)
    masses = _masses(peptide.system)
    pairs, _ = _constraint_table(peptide.system)
    solute = np.zeros(len(masses), dtype=bool)
    solute[peptide.solute] = True
    solute_dof = 3 * solute.sum() - int(np.sum(solute[pairs[:, 0]]))
    solvent_dof = 6 * peptide.n_waters
    every = 50
    samples: dict[str, list] = {"t_solute": [], "t_solvent": [], "potential": [], "phi": [], "psi": []}
    kb = 0.0083144626
    began = time.perf_counter()
    for _ in range(max(steps // every, settings.blocks * 2)):
        integrator.step(every)
        state = context.getState(getEnergy=True, getPositions=True, getVelocities=True)
        v = state.getVelocities(asNumpy=True)._value
        kinetic = 0.5 * masses * np.sum(v**2, axis=1)
        samples["t_solute"].append(2 * kinetic[solute].sum() / (solute_dof * kb))
        if solvent_dof:
            samples["t_solvent"].append(2 * kinetic[~solute].sum() / (solvent_dof * kb))
        samples["potential"].append(state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole))
        x = state.getPositions(asNumpy=True)._value
        samples["phi"].append(dihedral(x, peptide.phi))
        samples["psi"].append(dihedral(x, peptide.psi))
    seconds = time.perf_counter() - began
    n = len(samples["potential"])
    populations = basins(samples["phi"], samples["psi"])
    figures: dict[str, Any] = {
        "length_ps": n * every * integrator.getStepSize().value_in_unit(unit.picosecond),
        "samples": n,
        "steps_per_s": n * every / seconds,
    }
    for name in ("t_solute", "t_solvent", "potential"):
        if samples[name]:
            figures[name] = block_mean(samples[name], settings.blocks)
    figures["basins"] = {name: block_mean(populations[:, k], settings.blocks) for k, name in enumerate(BASINS)}
    figures["phi_psi_histogram"] = np.histogram2d(
        samples["phi"], samples["psi"], bins=12, range=[[-180, 180], [-180, 180]]
    )[0].tolist()
    return figures


def _agree(a: tuple[float, float], b: tuple[float, float]) -> dict[str, Any]:
    error = math.hypot(a[1], b[1])
    sigmas = abs(a[0] - b[0]) / error if error > 0 else (0.0 if a[0] == b[0] else float("inf"))
    return {"difference": a[0] - b[0], "sigmas": sigmas, "agree": sigmas < 2.0}


def nvt_verdict(axis: dict, openmm_run: dict) -> dict[str, Any]:
    checks: dict[str, Any] = {}
    for name in ("t_solute", "t_solvent", "potential"):
        if name in axis:
            checks[name] = _agree(axis[name], openmm_run[name])
    for name in ("t_solute", "t_solvent"):
        if name in axis:
            checks[f"{name}_vs_300K"] = _agree(axis[name], (TEMPERATURE, 0.0))
    for name in BASINS:
        checks[f"basin {name}"] = _agree(axis["basins"][name], openmm_run["basins"][name])
    return {"checks": checks, "pass": all(check["agree"] for check in checks.values())}


def nvt(settings: Settings, solvents: tuple[str, ...] = ("vacuum", "tip3p")) -> dict[str, Any]:
    import openmm
    import openmm.unit as unit

    parts = {}
    lengths = {"vacuum": (settings.vacuum_ps, settings.reference_ps), "tip3p": (settings.solvated_ps,) * 2}
    for solvent in solvents:
        axis_ps, reference_ps = lengths[solvent]
        peptide = build_alanine_dipeptide(solvent, n_waters=settings.n_waters, max_iterations=settings.max_iterations)
        start = _equilibrated(peptide, settings)
        axis = omm_axes.AxisLangevinIntegrator(TEMPERATURE, 1.0, 0.002, seed=17)
        reference = openmm.LangevinMiddleIntegrator(TEMPERATURE * unit.kelvin, 1 / unit.picosecond, 0.002)
        reference.setRandomNumberSeed(17)
        runs = {
            "axis-langevin": _nvt_run(peptide, start, axis, int(round(axis_ps / 0.002)), settings),
            "openmm-langevin-middle": _nvt_run(peptide, start, reference, int(round(reference_ps / 0.002)), settings),
        }
        parts[solvent] = {
            "runs": runs,
            "verdict": nvt_verdict(runs["axis-langevin"], runs["openmm-langevin-middle"]),
        }
    return parts


def _header(settings: Settings) -> dict[str, Any]:
    import openmm

    return {
        "settings": dataclasses.asdict(settings),
        "versions": {
            "omm_axes": omm_axes.__version__,
            "openmm": openmm.__version__,
            "python": python_platform.python_version(),
        },
        "command": " ".join(["omm-axes validate-peptide", *sys.argv[2:]])
        if sys.argv[1:2] == ["validate-peptide"]
        else " ".join(sys.argv),
    }


def run_nvt(settings: Settings, solvents: tuple[str, ...]) -> dict[str, Any]:
    """The NVT part alone for ``solvents`` (vacuum: the flexible path without any rigid body)."""
    began = time.perf_counter()
    report = _header(settings)
    report["nvt"] = nvt(settings, solvents=solvents)
    report["seconds"] = time.perf_counter() - began
    return report


def run(settings: Settings) -> dict[str, Any]:
    import openmm

    began = time.perf_counter()
    report = {
        "settings": dataclasses.asdict(settings),
        "versions": {
            "omm_axes": omm_axes.__version__,
            "openmm": openmm.__version__,
            "python": python_platform.python_version(),
        },
        "command": " ".join(["omm-axes validate-peptide", *sys.argv[2:]])
        if sys.argv[1:2] == ["validate-peptide"]
        else " ".join(sys.argv),
        "nve": nve(settings),
        "projection": projection(settings),
        "nvt": nvt(settings),
    }
    report["seconds"] = time.perf_counter() - began
    return report


def _pm(pair: Any, digits: str = ".2f") -> str:
    return f"{pair[0]:{digits}} +- {pair[1]:{digits}}"


def markdown(report: dict) -> str:
    s = report["settings"]
    lines = [
        "# Alanine dipeptide (amber14, HBonds): RATTLE beside rigid water, against OpenMM",
        "",
        f"Command: `{report['command']}`; omm_axes {report['versions']['omm_axes']}, OpenMM "
        f"{report['versions']['openmm']}, CPU platform, {s['threads']} thread(s); {report['seconds']:.0f} s in all.",
    ]
    if "nve" in report:
        lines += _nve_lines(report)
    if "projection" in report:
        lines += _projection_lines(report)
    lines += _nvt_lines(report)
    return "\n".join(lines) + "\n"


def _nve_lines(report: dict) -> list[str]:
    s = report["settings"]
    lines = [
        "",
        f"## NVE, solvated ({s['n_waters']} TIP3P, PME), {s['nve_ps']} ps per run, tolerance {s['tolerance']:g}",
        "",
        "Same start for both (minimized, then OpenMM Langevin at 300 K). Drift: least-squares slope of E(t) "
        "with its standard error. Verdict: range <= 1.5 x Verlet's, |drift| <= 2 |Verlet's| + 2 errors, "
        "constraints within the tolerance, waters rigid to 1e-12 nm.",
        "",
        "| step | H mass | integrator | range (kJ/mol) | std | drift (kJ/mol/ps) | max constraint dev. | "
        "water O-H, H-H error (nm) | steps/s | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in report["nve"]["cases"]:
        for name, r in case["runs"].items():
            water = f"{r.get('water_distance_error_nm', float('nan')):.1e}"
            verdict = ("PASS" if case["verdict"]["pass"] else "FAIL") if name == "axis" else ""
            lines.append(
                f"| {case['step_fs']:g} fs | {case['hydrogen_mass'] or 'amber'} | {name} | {r['range_kj_mol']:.3f} | "
                f"{r['std_kj_mol']:.3f} | {r['drift_kj_mol_ps']:+.3f} +- {r['drift_error_kj_mol_ps']:.3f} | "
                f"{r['constraint_deviation_max']:.1e} | {water} | {r['steps_per_s']:.0f} | {verdict} |"
            )
    for case in report["nve"]["cases"]:
        failed = [name for name, ok in case["verdict"]["checks"].items() if not ok]
        if failed:
            lines.append(f"\n{case['step_fs']:g} fs: failed {', '.join(failed)}.")
    return lines


def _projection_lines(report: dict) -> list[str]:
    lines = [
        "",
        "## What projecting along the drifted bonds (as Context.applyConstraints does) costs: vacuum, "
        f"{report['settings']['projection_ps']} ps",
        "",
        "| step | projection | range (kJ/mol) | std | drift (kJ/mol/ps) | steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for case in report["projection"]["cases"]:
        for name, r in case["runs"].items():
            lines.append(
                f"| {case['step_fs']:g} fs | {name} | {r['range_kj_mol']:.3f} | {r['std_kj_mol']:.3f} | "
                f"{r['drift_kj_mol_ps']:+.4f} +- {r['drift_error_kj_mol_ps']:.4f} | {r['steps_per_s']:.0f} |"
            )
    return lines


def _nvt_lines(report: dict) -> list[str]:
    lines = [
        "",
        "## NVT 300 K, friction 1/ps, 2 fs: AxisLangevinIntegrator against LangevinMiddleIntegrator",
        "",
        f"Means with the standard error of {report['settings']['blocks']} block means. Verdict: every figure within "
        "2 combined errors of OpenMM's, and the temperatures within 2 errors of 300 K.",
        "",
        "| system | integrator | length (ps) | T solute (K) | T solvent (K) | potential (kJ/mol) | "
        + " | ".join(BASINS)
        + " | steps/s |",
        "|---|---|---|---|---|---|" + "---|" * len(BASINS) + "---|",
    ]
    for system, part in report["nvt"].items():
        for name, r in part["runs"].items():
            solvent = _pm(r["t_solvent"], ".1f") if "t_solvent" in r else ""
            basin_cells = " | ".join(_pm(r["basins"][b], ".3f") for b in BASINS)
            lines.append(
                f"| {system} | {name} | {r['length_ps']:.1f} | {_pm(r['t_solute'], '.1f')} | {solvent} | "
                f"{_pm(r['potential'], '.1f')} | {basin_cells} | {r['steps_per_s']:.0f} |"
            )
    lines.append("")
    for system, part in report["nvt"].items():
        verdict = part["verdict"]
        cells = ", ".join(f"{name} {check['sigmas']:.1f} sigma" for name, check in verdict["checks"].items())
        lines.append(f"- {system}: {'PASS' if verdict['pass'] else 'FAIL'} ({cells})")
    return lines


def write(
    output: Path,
    quick: bool = False,
    vacuum_only: bool = False,
    vacuum_ps: float | None = None,
    reference_ps: float | None = None,
    solvated_only: bool = False,
    solvated_ps: float | None = None,
    nvt_start_ps: float | None = None,
) -> int:
    """Run and write peptide.json and peptide.md (peptide_quick.* with ``quick``) into ``output``; returns 0.

    ``vacuum_only``: the vacuum NVT part alone (its lengths ``vacuum_ps``, ``reference_ps``), into peptide_vacuum.*.
    """
    settings = QUICK if quick else Settings()
    changes = {
        "vacuum_ps": vacuum_ps,
        "reference_ps": reference_ps,
        "solvated_ps": solvated_ps,
        "nvt_start_ps": nvt_start_ps,
    }
    settings = dataclasses.replace(settings, **{key: value for key, value in changes.items() if value is not None})
    if vacuum_only or solvated_only:
        report = run_nvt(settings, ("vacuum",) if vacuum_only else ("tip3p",))
        stem = "peptide_vacuum" if vacuum_only else "peptide_solvated"
    else:
        report, stem = run(settings), "peptide"
    report["quick"] = quick
    output.mkdir(parents=True, exist_ok=True)
    name = stem + ("_quick" if quick else "")
    (output / f"{name}.json").write_text(json.dumps(report, indent=2))
    page = markdown(report)
    (output / f"{name}.md").write_text(page)
    print(page)
    print(f"wrote {output / name}.json and {name}.md")
    return 0


def add_arguments(parser: argparse.ArgumentParser, output: Path = RESULTS) -> None:
    parser.add_argument("--quick", action="store_true", help="150 waters, a few hundred steps per run (a minute)")
    parser.add_argument("--output", type=Path, default=output, help="folder for peptide.json and peptide.md")
    parser.add_argument(
        "--vacuum-only", action="store_true", help="only the vacuum NVT comparison, into peptide_vacuum.json/.md"
    )
    parser.add_argument("--vacuum-ps", type=float, help="vacuum NVT of AxisLangevinIntegrator, ps (default 60)")
    parser.add_argument("--reference-ps", type=float, help="vacuum NVT of LangevinMiddleIntegrator, ps (default 600)")
    parser.add_argument(
        "--solvated-only", action="store_true", help="only the solvated NVT comparison, into peptide_solvated.*"
    )
    parser.add_argument("--solvated-ps", type=float, help="solvated NVT per integrator, ps (default 4)")
    parser.add_argument("--nvt-start-ps", type=float, help="OpenMM Langevin before every comparison, ps (default 5)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Alanine dipeptide through the hybrid step, against OpenMM.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    return write(
        args.output,
        args.quick,
        args.vacuum_only,
        args.vacuum_ps,
        args.reference_ps,
        args.solvated_only,
        args.solvated_ps,
        args.nvt_start_ps,
    )


if __name__ == "__main__":
    raise SystemExit(main())
