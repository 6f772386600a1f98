"""The largest stable step of each scheme on three kinds of system, on OpenMM's CPU platform.

Systems (each from one start, minimized where it is not the builder's, velocities at 300 K):

* ``propane``: the 16-molecule propane box of the paper (Table 1, BCC start, cutoff 0.9 nm
  switched from 0.6 nm), rigid molecules (3 constraints each, SETTLE for Verlet);
* ``tip3p``: rigid TIP3P water with PME (``ForceField("tip3p.xml")``, ``Modeller.addSolvent`` in a
  cube of :data:`WATER_BOX_NM`, cutoff 0.8 nm, ``rigidWater=True``): rigid triangles;
* ``alanine-dipeptide``: ACE-ALA-NME in vacuum with amber14 (``amber14-all.xml``, no cutoff,
  ``constraints=None``): every atom a free particle, the X-H bonds flexible.

Schemes: ``AxisIntegrator`` with ``method`` ``"paper"``, ``"rk4"``, ``"rk5"`` and ``"splitting"``,
and OpenMM's ``VerletIntegrator`` with the System's constraints (tolerance 1e-10) as the reference.
No ``CMMotionRemover`` in any System, so that every integrator integrates the same equations.

Protocol: for each system and scheme, the steps of :data:`LADDER_FS` are walked upwards, one NVE
run of ``steps`` steps each from the same start, until the first unstable one. A run is
**stable** when it finishes without an error (``AxisIntegrationError``, OpenMM's NaN error) and
its energy range (max E - min E over E sampled every :data:`SAMPLE_INTERVAL` steps) is below
:data:`ENERGY_RANGE` times the mean kinetic energy. The kinetic energy is the scale, not |mean E|,
because a molecule in vacuum has a total energy near zero. The largest stable step is the largest
rung below the first unstable one; OpenMM's Verlet reports its own (time-centred) kinetic energy.

Usage: python validation/stability.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results"
SCHEMES = ("paper", "rk4", "rk5", "splitting", "verlet")
LADDER_FS = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.3, 8.4, 10.5, 14.7, 21.0)
QUICK_LADDER_FS = (0.5, 2.0, 8.4)
STEPS = 400
QUICK_STEPS = 40
SAMPLE_INTERVAL = 5
#: A run is stable when its energy range is below this fraction of its mean kinetic energy.
ENERGY_RANGE = 0.05
TEMPERATURE_K = 300.0
WATER_BOX_NM = 2.0
QUICK_WATER_BOX_NM = 1.7
PLATFORM = "CPU"
PROPERTIES = {"Threads": "1"}

# ACE-ALA-NME as AmberTools' tleap builds it (Angstrom).
ALANINE_DIPEPTIDE_PDB = """\
ATOM      1 1HH3 ACE     1       2.000   1.000  -0.000
ATOM      2  CH3 ACE     1       2.000   2.090   0.000
ATOM      3 2HH3 ACE     1       1.486   2.454   0.890
ATOM      4 3HH3 ACE     1       1.486   2.454  -0.890
ATOM      5  C   ACE     1       3.427   2.641  -0.000
ATOM      6  O   ACE     1       4.391   1.877  -0.000
ATOM      7  N   ALA     2       3.555   3.970  -0.000
ATOM      8  H   ALA     2       2.733   4.556  -0.000
ATOM      9  CA  ALA     2       4.853   4.614  -0.000
ATOM     10  HA  ALA     2       5.408   4.316   0.890
ATOM     11  CB  ALA     2       5.661   4.221  -1.232
ATOM     12 1HB  ALA     2       5.123   4.521  -2.131
ATOM     13 2HB  ALA     2       6.630   4.719  -1.206
ATOM     14 3HB  ALA     2       5.809   3.141  -1.241
ATOM     15  C   ALA     2       4.713   6.129   0.000
ATOM     16  O   ALA     2       3.601   6.653   0.000
ATOM     17  N   NME     3       5.846   6.835   0.000
ATOM     18  H   NME     3       6.737   6.359  -0.000
ATOM     19  CH3 NME     3       5.846   8.284   0.000
ATOM     20 1HH3 NME     3       4.819   8.648   0.000
ATOM     21 2HH3 NME     3       6.360   8.648   0.890
ATOM     22 3HH3 NME     3       6.360   8.648  -0.890
END
"""


@dataclass(frozen=True)
class Start:
    """A System and the state every run of it starts from (positions nm, velocities nm/ps)."""

    name: str
    description: str
    system: object
    topology: object
    positions: np.ndarray
    velocities: np.ndarray


def _thermalized(name: str, description: str, system, topology, positions, minimize: bool, seed: int) -> Start:
    """Minimize (optionally) and draw velocities at 300 K with OpenMM, constraints applied."""
    import openmm
    from openmm import unit

    context = openmm.Context(
        system, openmm.VerletIntegrator(0.001), openmm.Platform.getPlatformByName(PLATFORM), PROPERTIES
    )
    context.setPositions(positions)
    context.applyConstraints(1e-10)
    if minimize:
        openmm.LocalEnergyMinimizer.minimize(context, 1.0, 500)
    context.setVelocitiesToTemperature(TEMPERATURE_K * unit.kelvin, seed)
    context.applyVelocityConstraints(1e-10)
    state = context.getState(getPositions=True, getVelocities=True)
    return Start(
        name,
        description,
        system,
        topology,
        state.getPositions(asNumpy=True).value_in_unit(unit.nanometer),
        state.getVelocities(asNumpy=True).value_in_unit(unit.nanometer / unit.picosecond),
    )


def propane(quick: bool = False) -> Start:
    """16 rigid propane molecules, the paper's Table 3 box, at the builder's 300 K start."""
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=2, temperature=TEMPERATURE_K, seed=0)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
    _drop_motion_remover(system)
    description = f"{box.n_molecules} rigid propane molecules, cutoff 0.9 nm switched from 0.6 nm"
    return Start("propane", description, system, topology, np.asarray(positions), np.asarray(box.velocities))


def tip3p(quick: bool = False) -> Start:
    """Rigid TIP3P water with PME in a cube (smaller in the quick form)."""
    import openmm
    from openmm import app, unit

    edge = QUICK_WATER_BOX_NM if quick else WATER_BOX_NM
    forcefield = app.ForceField("tip3p.xml")
    modeller = app.Modeller(app.Topology(), [])
    modeller.addSolvent(forcefield, model="tip3p", boxSize=openmm.Vec3(edge, edge, edge) * unit.nanometer)
    cutoff = 0.8 if edge >= 1.7 else 0.7
    system = forcefield.createSystem(
        modeller.topology,
        nonbondedMethod=app.PME,
        nonbondedCutoff=cutoff * unit.nanometer,
        rigidWater=True,
        removeCMMotion=False,
    )
    n_waters = modeller.topology.getNumResidues()
    description = f"{n_waters} rigid TIP3P waters, PME, cutoff {cutoff} nm, {edge} nm cube"
    return _thermalized("tip3p", description, system, modeller.topology, modeller.positions, True, seed=1)


def alanine_dipeptide(quick: bool = False) -> Start:
    """ACE-ALA-NME in vacuum, amber14, no constraints: 22 free particles with flexible X-H bonds."""
    from openmm import app

    pdb = app.PDBFile(io.StringIO(ALANINE_DIPEPTIDE_PDB))
    forcefield = app.ForceField("amber14-all.xml")
    system = forcefield.createSystem(
        pdb.topology, nonbondedMethod=app.NoCutoff, constraints=None, rigidWater=False, removeCMMotion=False
    )
    description = "alanine dipeptide (22 atoms) in vacuum, amber14, no constraints: flexible X-H bonds"
    return _thermalized("alanine-dipeptide", description, system, pdb.topology, pdb.positions, True, seed=2)


SYSTEMS: dict[str, Callable[[bool], Start]] = {
    "propane": propane,
    "tip3p": tip3p,
    "alanine-dipeptide": alanine_dipeptide,
}


def _drop_motion_remover(system) -> None:
    import openmm

    for index in reversed(range(system.getNumForces())):
        if isinstance(system.getForce(index), openmm.CMMotionRemover):
            system.removeForce(index)


def _integrator(scheme: str, dt_fs: float):
    import openmm
    from openmm import unit

    from omm_axes import AxisIntegrator

    if scheme == "verlet":
        integrator = openmm.VerletIntegrator(dt_fs * unit.femtoseconds)
        integrator.setConstraintTolerance(1e-10)
        return integrator
    return AxisIntegrator(dt_fs * unit.femtoseconds, method=scheme, backend="python")


def run(start: Start, scheme: str, dt_fs: float, steps: int) -> dict:
    """One NVE run of ``steps`` steps; the row says whether it was stable and what was measured.

    ``stable``; ``diverged`` (an error or a non-finite energy); for a run that raised, ``failed_at_step``
    (OpenMM's step count after the error: the last good step, which the Context holds) and ``reason``
    (the error's message); otherwise ``energy_range_over_kinetic`` and ``mean_kinetic_kj_per_mol``.
    """
    import openmm

    from omm_axes.app.simulation import make_simulation

    simulation = make_simulation(
        start.system,
        start.topology,
        _integrator(scheme, dt_fs),
        PLATFORM,
        PROPERTIES,
        positions=start.positions,
        velocities=start.velocities,
    )
    context = simulation.context
    row: dict = {"system": start.name, "scheme": scheme, "dt_fs": dt_fs, "steps": steps}
    total, kinetic = [], []
    begin = time.perf_counter()
    try:
        for _ in range(steps // SAMPLE_INTERVAL + 1):
            state = context.getState(getEnergy=True)
            kinetic.append(state.getKineticEnergy()._value)
            total.append(state.getPotentialEnergy()._value + kinetic[-1])
            if context.getStepCount() >= steps:
                break
            simulation.step(SAMPLE_INTERVAL)
    except (FloatingPointError, openmm.OpenMMException) as error:
        return {
            **row,
            "stable": False,
            "diverged": True,
            "failed_at_step": context.getStepCount(),
            "reason": str(error).splitlines()[0],
        }
    wall = time.perf_counter() - begin
    energy_range = float(np.ptp(total))
    mean_kinetic = float(np.mean(kinetic))
    relative = energy_range / mean_kinetic if mean_kinetic > 0 else math.inf
    stable = bool(np.isfinite(total).all()) and relative < ENERGY_RANGE
    return {
        **row,
        "stable": stable,
        "diverged": not math.isfinite(relative),
        "energy_range_over_kinetic": relative if math.isfinite(relative) else None,
        "mean_kinetic_kj_per_mol": mean_kinetic,
        "wall_s": wall,
        **({} if stable else {"reason": f"energy range {relative:.3g} x mean kinetic energy"}),
    }


def ladder(start: Start, scheme: str, timesteps, steps: int, log=print) -> list[dict]:
    """The runs of ``scheme`` on ``start`` up the ladder, ending with the first unstable one."""
    rows = []
    for dt in timesteps:
        row = run(start, scheme, dt, steps)
        rows.append(row)
        measured = f"range {row['energy_range_over_kinetic']:.2e} x KE" if row.get("energy_range_over_kinetic") else ""
        log(f"{start.name:>18} {scheme:>9} {dt:5.2f} fs: {'stable' if row['stable'] else 'unstable'} {measured}")
        if not row["stable"]:
            break
    return rows


def largest_stable(rows: list[dict]) -> dict:
    """Per ``"system/scheme"``: the largest stable step below the first unstable one, that one, and what it did.

    Steps in fs, None where there is none; ``first_unstable_diverged`` tells a run that raised or went
    non-finite from one whose energy range passed the threshold.
    """
    found: dict[str, dict] = {}
    for row in rows:
        key = f"{row['system']}/{row['scheme']}"
        entry = found.setdefault(key, {"largest_stable_fs": None, "first_unstable_fs": None})
        if entry["first_unstable_fs"] is not None:
            continue
        if row["stable"]:
            entry["largest_stable_fs"] = row["dt_fs"]
        else:
            entry["first_unstable_fs"] = row["dt_fs"]
            entry["first_unstable_diverged"] = row["diverged"]
            entry["first_unstable_energy_range_over_kinetic"] = row.get("energy_range_over_kinetic")
    return found


def measure(quick: bool = False, systems=tuple(SYSTEMS), schemes=SCHEMES, log=print) -> dict:
    """Every system and scheme up the ladder (quick: a short ladder of short runs, a smaller water box)."""
    timesteps = QUICK_LADDER_FS if quick else LADDER_FS
    steps = QUICK_STEPS if quick else STEPS
    rows, descriptions = [], {}
    begin = time.perf_counter()
    for name in systems:
        start = SYSTEMS[name](quick)
        descriptions[name] = start.description
        for scheme in schemes:
            rows.extend(ladder(start, scheme, timesteps, steps, log=log))
    return {
        "protocol": {
            "platform": PLATFORM,
            "properties": PROPERTIES,
            "ladder_fs": list(timesteps),
            "steps": steps,
            "sample_interval": SAMPLE_INTERVAL,
            "energy_range_over_kinetic": ENERGY_RANGE,
            "temperature_K": TEMPERATURE_K,
        },
        "systems": descriptions,
        "runs": rows,
        "largest_stable": largest_stable(rows),
        "wall_s": time.perf_counter() - begin,
        "quick": quick,
    }


def format_table(report: dict) -> str:
    """Markdown: one row per scheme, one column per system, the largest stable step and what the next one did."""
    systems = list(report["systems"])
    schemes = list(dict.fromkeys(row["scheme"] for row in report["runs"]))
    lines = ["| scheme | " + " | ".join(systems) + " |", "|---" * (len(systems) + 1) + "|"]
    for scheme in schemes:
        cells = []
        for system in systems:
            entry = report["largest_stable"].get(f"{system}/{scheme}")
            if entry is None:
                cells.append("-")
                continue
            largest, unstable = entry["largest_stable_fs"], entry["first_unstable_fs"]
            text = "none" if largest is None else f"{largest:g} fs"
            if unstable is None:
                text += " (largest tried)"
            elif entry["first_unstable_diverged"]:
                text += f" (diverges at {unstable:g})"
            else:
                text += f" (range {entry['first_unstable_energy_range_over_kinetic']:.2g} KE at {unstable:g})"
            cells.append(text)
        lines.append(f"| {scheme} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write(output: Path, quick: bool = False) -> int:
    """Measure, then write stability.json and stability.md into ``output``; returns 0."""
    report = measure(quick, log=lambda line: print(line, flush=True))
    output.mkdir(parents=True, exist_ok=True)
    path = output / "stability.json"
    path.write_text(json.dumps(report, indent=2))
    protocol = report["protocol"]
    (output / "stability.md").write_text(
        f"Largest stable step, {protocol['steps']} steps per run on {protocol['platform']} {protocol['properties']}, "
        f"stable = no error and energy range < {protocol['energy_range_over_kinetic']} x mean kinetic energy; "
        f"ladder {protocol['ladder_fs']} fs.\n\n" + format_table(report) + "\n"
    )
    print(format_table(report))
    print(f"wrote {path} ({report['wall_s']:.0f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short ladder of short runs, a smaller water box")
    parser.add_argument("--output", type=Path, default=RESULTS, help="folder for stability.json and stability.md")
    args = parser.parse_args(argv)
    return write(args.output, args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
