"""TIP4P-Ew at 298.15 K and 1 bar: density, energy conservation, O-O g(r), self-diffusion and speed.

The first check of the principal-axis integrator against physics computed elsewhere: the
published density and self-diffusion of the model (Horn et al., J. Chem. Phys. 120, 9665 (2004):
0.995 g/cm^3 and 2.4e-5 cm^2/s at 298 K and 1 bar). One box of TIP4P-Ew built with
:func:`omm_axes.models.water.build_water_box` (PME, rigid water; the charge site M is a
massless body-fixed site of each rigid body), CPU platform throughout:

a. **NPT**: equilibration with OpenMM's ``LangevinMiddleIntegrator`` (1/ps, 2 fs) + SETTLE +
   ``MonteCarloBarostat``, then production with ``AxisLangevinIntegrator`` (the splitting with
   the rigid-body Langevin thermostat) + the same barostat and with the OpenMM setup. Mean
   densities with block errors (standard error of ``blocks`` contiguous block means); they agree
   with each other within 2 combined errors, and with the published 0.995 g/cm^3 (taken as
   exact) within 2 of their own.
b. **Common NVE start**: the last state of the OpenMM run, its molecular centres of mass scaled
   to the run's mean volume (each molecule moves rigidly), a short NVT run at that volume
   (OpenMM's Langevin + SETTLE), the net momentum removed. Verlet starts from it at the
   leapfrog velocities, as in :mod:`water`.
c. **Energy ladder**: paper scheme, splitting and Verlet+SETTLE (``VerletIntegrator``,
   tolerance 1e-10) at ``ladder_fs``, ``ladder_ps`` each, with the stability rule of
   :mod:`water` (no divergence and (max E - min E)/|mean E| < ``water.STABLE_RANGE``); a
   scheme stops at its first unstable rung. Relative range and drift per ns from
   :func:`omm_axes.app.runs.energy_statistics`.
d. **Production NVE**, ``nve_ps`` per contender at its own step (``nve_timesteps_fs``): frames of
   the oxygens and the molecular centres of mass every ``frame_ps``. O-O g(r)
   (:func:`omm_axes.analysis.compute_site_rdf`, errors from ``blocks`` blocks; agreement with
   Verlet's: at least 90 % of the bins where g > 0.1 within 2 combined errors, as in
   :mod:`equilibrium`) and D from the mean square displacement of the centres
   (:func:`~omm_axes.analysis.compute_msd`, :func:`~omm_axes.analysis.compute_diffusion_coefficient`
   on each of ``blocks`` blocks, fitted from 10 % to 50 % of the block; D and its error from the
   block values), each against Verlet's within 2 combined errors. D is also corrected for the
   box size (:func:`~omm_axes.analysis.finite_size_corrected_diffusion`, Yeh & Hummer 2004)
   with the *experimental* shear viscosity of water at 298 K, 0.890 mPa s (no TIP4P-Ew value
   was at hand to cite), and compared with the published 2.4e-5 cm^2/s.
e. **Speed**: the three NVE contenders live side by side, stepped in alternating chunks of
   ``speed_chunk_steps``; the median over ``speed_repetitions`` rounds.

Usage: omm-axes validate-tip4pew [--quick] [--molecules N] [--nve-ps T] [--ladder-ps T] [--npt-ps T]
[--equilibration-ps T] [--nve-timesteps-fs PAPER SPLITTING VERLET] [--output DIR]
(or python validation/tip4pew.py ...). The quick form (64 molecules, a few hundred steps per run)
shows the protocol in seconds; the figures come from the full form (2000 molecules, 100 ps per
NVE and NPT run).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import platform as python_platform
import time
from pathlib import Path
from typing import Any

import numpy as np
from omm_axes_validation.npt import block_mean

from omm_axes.models.water import WaterBox, build_water_box

RESULTS = Path(__file__).parent / "results"
MODEL = "tip4pew"
#: Horn et al., J. Chem. Phys. 120, 9665 (2004), 298 K and 1 bar.
PUBLISHED_DENSITY_G_CM3 = 0.995
PUBLISHED_DIFFUSION_CM2_S = 2.4e-5
#: Shear viscosity of real water at 298.15 K (experiment, not the model's), Pa s.
EXPERIMENTAL_VISCOSITY_PA_S = 0.890e-3
#: 1 nm^2/ps in cm^2/s.
CM2_S_PER_NM2_PS = 1e-2
AVOGADRO = 6.02214076e23
NPT_INTEGRATORS = ("axes-langevin", "openmm-langevin")
LADDER_SCHEMES = ("paper", "splitting", "verlet")
#: Bins of g(r) that count in the comparison (the empty core is left out), and the share within 2 sigma.
RDF_SIGNIFICANT = 0.1
RDF_AGREEING_SHARE = 0.9


@dataclasses.dataclass(frozen=True)
class Settings:
    """One TIP4P-Ew validation: the box, the state point and the runs (MD units; steps in fs)."""

    molecules: int = 2000
    temperature: float = 298.15  # K
    pressure: float = 1.0  # bar
    friction: float = 1.0  # 1/ps, both Langevin integrators
    npt_timestep_fs: float = 2.0
    barostat_frequency: int = 25
    equilibration_ps: float = 20.0  # NPT, OpenMM's Langevin + barostat
    npt_ps: float = 100.0  # NPT production per integrator
    nvt_ps: float = 10.0  # NVT at the mean volume before the NVE start
    ladder_fs: tuple[float, ...] = (1.0, 2.0, 4.0)
    ladder_ps: float = 2.0
    nve_ps: float = 100.0
    nve_timesteps_fs: tuple[tuple[str, float], ...] = (("paper", 1.0), ("splitting", 2.0), ("verlet", 2.0))
    frame_ps: float = 0.2
    blocks: int = 10
    rdf_bins: int = 100
    rdf_max_nm: float = 1.0
    speed_chunk_steps: int = 50
    speed_repetitions: int = 5
    viscosity_pa_s: float = EXPERIMENTAL_VISCOSITY_PA_S
    seed: int = 1


QUICK = Settings(
    molecules=64,
    barostat_frequency=10,
    equilibration_ps=0.4,
    npt_ps=0.4,
    nvt_ps=0.2,
    ladder_fs=(1.0, 2.0),
    ladder_ps=0.2,
    nve_ps=0.4,
    frame_ps=0.01,
    blocks=4,
    rdf_bins=30,
    speed_chunk_steps=10,
    speed_repetitions=3,
)


def agreement(a: float, error_a: float, b: float, error_b: float) -> dict[str, Any]:
    """|a - b| in combined standard errors, and whether that is below 2 (b exact: error_b = 0)."""
    sigmas = abs(a - b) / max(math.hypot(error_a, error_b), 1e-300)
    return {"difference": a - b, "sigmas": float(sigmas), "agree": bool(sigmas < 2.0)}


# -- the box and its states ------------------------------------------------------------------------


def _cpu() -> Any:
    import openmm

    return openmm.Platform.getPlatformByName("CPU")


def _with_barostat(system: Any, settings: Settings) -> Any:
    import openmm
    import openmm.unit as unit

    system = copy.deepcopy(system)
    barostat = openmm.MonteCarloBarostat(
        settings.pressure * unit.bar, settings.temperature * unit.kelvin, settings.barostat_frequency
    )
    barostat.setRandomNumberSeed(settings.seed)
    system.addForce(barostat)
    return system


def _openmm_langevin(settings: Settings, seed: int) -> Any:
    import openmm

    integrator = openmm.LangevinMiddleIntegrator(
        settings.temperature, settings.friction, settings.npt_timestep_fs * 1e-3
    )
    integrator.setRandomNumberSeed(seed)
    integrator.setConstraintTolerance(1e-8)
    return integrator


def _state(context: Any) -> dict[str, np.ndarray]:
    state = context.getState(getPositions=True, getVelocities=True)
    return {
        "positions": state.getPositions(asNumpy=True)._value,
        "velocities": state.getVelocities(asNumpy=True)._value,
        "box_vectors": state.getPeriodicBoxVectors(asNumpy=True)._value,
    }


def _masses(system: Any) -> np.ndarray:
    return np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())])


def _molecule_of(box: WaterBox) -> np.ndarray:
    """The residue (water molecule) of every particle."""
    return np.array([atom.residue.index for atom in box.topology.atoms()])


def centres_of_mass(positions: np.ndarray, molecule_of: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """Centre of mass of every molecule, shape (n_molecules, 3), nm (massless sites weigh nothing)."""
    totals = np.bincount(molecule_of, weights=masses)
    return (
        np.stack([np.bincount(molecule_of, weights=masses * positions[:, k]) for k in range(3)], axis=1)
        / (totals[:, None])
    )


def scale_to_volume(state: dict, volume: float, molecule_of: np.ndarray, masses: np.ndarray) -> dict:
    """``state`` with its box scaled to ``volume`` (nm^3) and every molecule moved rigidly with its centre of mass."""
    factor = (volume / abs(np.linalg.det(state["box_vectors"]))) ** (1.0 / 3.0)
    centres = centres_of_mass(state["positions"], molecule_of, masses)
    shift = (factor - 1.0) * centres[molecule_of]
    return {**state, "positions": state["positions"] + shift, "box_vectors": factor * state["box_vectors"]}


def _temperature(kinetic: np.ndarray, box: WaterBox) -> np.ndarray:
    """T (K) from kinetic energies (kJ/mol): 6 degrees of freedom per rigid water, minus 3 (CMMotionRemover)."""
    from omm_axes.units import BOLTZMANN

    return 2.0 * kinetic / ((6 * box.n_molecules - 3) * BOLTZMANN)


def density(volumes: Any, mass: float) -> np.ndarray:
    """Mass density (g/cm^3) of ``mass`` (g/mol) in each volume (nm^3)."""
    return mass / AVOGADRO / (np.asarray(volumes, dtype=float) * 1e-21)


# -- a. NPT ----------------------------------------------------------------------------------------------


def npt_equilibrate(box: WaterBox, settings: Settings) -> dict:
    """OpenMM's Langevin + SETTLE + barostat from the minimized box: positions, velocities, box vectors."""
    import openmm

    integrator = _openmm_langevin(settings, settings.seed)
    context = openmm.Context(_with_barostat(box.system, settings), integrator, _cpu())
    context.setPositions(box.positions)
    context.setVelocitiesToTemperature(settings.temperature, settings.seed)
    integrator.step(max(1, round(settings.equilibration_ps / (settings.npt_timestep_fs * 1e-3))))
    return _state(context)


def npt_production(name: str, box: WaterBox, start: dict, settings: Settings) -> dict:
    """Volumes after every barostat attempt of an NPT run of ``name`` from ``start``; the last state too."""
    import openmm

    from omm_axes import AxisLangevinIntegrator

    h = settings.npt_timestep_fs * 1e-3
    if name == "axes-langevin":
        integrator = AxisLangevinIntegrator(
            settings.temperature, settings.friction, h, seed=settings.seed + 1, backend="python"
        )
    else:
        integrator = _openmm_langevin(settings, settings.seed + 1)
    context = openmm.Context(_with_barostat(box.system, settings), integrator, _cpu())
    context.setPeriodicBoxVectors(*start["box_vectors"])
    context.setPositions(start["positions"])
    context.setVelocities(start["velocities"])
    chunk = settings.barostat_frequency
    chunks = max(2 * settings.blocks, round(settings.npt_ps / h / chunk))
    volumes, kinetic, potential = [], [], []
    diverged = None
    began = time.perf_counter()
    try:
        for _ in range(chunks):
            integrator.step(chunk)
            state = context.getState(getEnergy=True)
            volumes.append(state.getPeriodicBoxVolume()._value)
            kinetic.append(state.getKineticEnergy()._value)
            potential.append(state.getPotentialEnergy()._value / box.n_molecules)
    except (openmm.OpenMMException, FloatingPointError) as error:
        if name == "openmm-langevin":
            raise  # the reference of everything after it
        diverged = " ".join(str(error).split())[:200]
    elapsed = time.perf_counter() - began
    result: dict[str, Any] = {
        "integrator": name,
        "timestep_fs": settings.npt_timestep_fs,
        "steps": len(volumes) * chunk,
        "steps_per_s": len(volumes) * chunk / elapsed,
        "volumes_nm3": volumes,
    }
    if diverged is not None:
        result["diverged"] = diverged
        return result
    rho = density(volumes, float(_masses(box.system).sum()))
    result["mean_volume_nm3"] = block_mean(volumes, settings.blocks)
    result["density_g_cm3"] = block_mean(rho, settings.blocks)
    # OpenMM's Langevin reports velocities half a step off the positions: its T is close, not exact.
    result["temperature_K"] = block_mean(_temperature(np.array(kinetic), box), settings.blocks)
    result["potential_kJ_per_mol_per_molecule"] = block_mean(potential, settings.blocks)
    if name == "axes-langevin":
        diagnostics = integrator.diagnostics()
        result["barostat_acceptance"] = diagnostics["barostat_accepted"] / max(1.0, diagnostics["barostat_attempted"])
    result["_state"] = _state(context)
    return result


def npt_verdicts(runs: dict[str, dict]) -> dict[str, Any]:
    """The two densities against each other and each against the published value."""
    verdicts: dict[str, Any] = {}
    if all("density_g_cm3" in runs[name] for name in NPT_INTEGRATORS):
        (a, ea), (b, eb) = (runs[name]["density_g_cm3"] for name in NPT_INTEGRATORS)
        verdicts["axes_vs_openmm"] = agreement(a, ea, b, eb)
        (a, ea), (b, eb) = (runs[name]["potential_kJ_per_mol_per_molecule"] for name in NPT_INTEGRATORS)
        verdicts["potential_axes_vs_openmm"] = agreement(a, ea, b, eb)
    for name in NPT_INTEGRATORS:
        if "density_g_cm3" in runs[name]:
            rho, error = runs[name]["density_g_cm3"]
            verdicts[f"{name}_vs_published"] = agreement(rho, error, PUBLISHED_DENSITY_G_CM3, 0.0)
    return verdicts


# -- b. the common NVE start ------------------------------------------------------------------------


def nve_start(box: WaterBox, npt_state: dict, mean_volume: float, settings: Settings) -> tuple[WaterBox, tuple]:
    """The NVE box (no barostat, box at ``mean_volume``) and the start (positions, velocities) after NVT there."""
    import openmm

    masses = _masses(box.system)
    scaled = scale_to_volume(npt_state, mean_volume, _molecule_of(box), masses)
    system = copy.deepcopy(box.system)
    system.setDefaultPeriodicBoxVectors(*(openmm.Vec3(*row) for row in scaled["box_vectors"]))
    integrator = _openmm_langevin(settings, settings.seed + 2)
    context = openmm.Context(system, integrator, _cpu())
    context.setPositions(scaled["positions"])
    context.setVelocities(scaled["velocities"])
    context.applyConstraints(1e-10)
    integrator.step(max(1, round(settings.nvt_ps / (settings.npt_timestep_fs * 1e-3))))
    state = _state(context)
    velocities = state["velocities"] - masses @ state["velocities"] / masses.sum()
    velocities[masses == 0] = 0.0
    nve_box = dataclasses.replace(box, system=system, positions=state["positions"])
    return nve_box, (state["positions"], velocities)


# -- c. the energy ladder -----------------------------------------------------------------------------


def ladder(box: WaterBox, start: tuple, settings: Settings) -> list[dict]:
    """Every scheme up the rungs until its first unstable one (the runs and rule of :mod:`water`)."""
    from omm_axes_validation.water import _run

    runs = []
    for name in LADDER_SCHEMES:
        for timestep in settings.ladder_fs:
            run = _run(box, start, name, timestep, settings.ladder_ps)
            run.pop("_frames", None)
            if "relative_drift_per_ps" in run:
                run["relative_drift_per_ns"] = 1000.0 * run["relative_drift_per_ps"]
            runs.append(run)
            if not run["stable"]:
                break
    return runs


# -- d. production NVE -------------------------------------------------------------------------------


def _point_trajectory(frames: np.ndarray, box_vectors: np.ndarray, frame_ps: float) -> Any:
    """An mdtraj Trajectory of one oxygen-named site per molecule (oxygens or centres of mass)."""
    import mdtraj as md

    topology = md.Topology()
    chain = topology.add_chain()
    for _ in range(frames.shape[1]):
        topology.add_atom("O", md.element.oxygen, topology.add_residue("HOH", chain))
    n = frames.shape[0]
    cell = np.repeat(np.asarray(box_vectors, dtype=np.float32)[None], n, axis=0)
    trajectory = md.Trajectory(frames.astype(np.float32), topology, time=np.arange(n) * frame_ps)
    trajectory.unitcell_vectors = cell
    return trajectory


def nve_production(box: WaterBox, start: tuple, name: str, timestep_fs: float, settings: Settings) -> dict:
    """One NVE run: energies, oxygen and centre-of-mass frames every ``frame_ps``."""
    import openmm
    import openmm.unit as unit
    from omm_axes_validation.water import nve_context

    context, integrator = nve_context(box, start, name, timestep_fs)
    h = timestep_fs * 1e-3
    # Frames every frame_ps, or closer where the run is short: at least 10 a block, so that the MSD fit
    # from 10 % to 50 % of a block's longest lag has 4 points or more.
    every = max(1, min(round(settings.frame_ps / h), int(settings.nve_ps / h / (10 * settings.blocks))))
    n_frames = max(10 * settings.blocks, round(settings.nve_ps / (every * h)))
    masses = _masses(box.system)
    molecule_of = _molecule_of(box)
    oxygens = np.array([atom.index for atom in box.topology.atoms() if atom.name == "O"])
    times, energies, kinetic, oxygen_frames, centre_frames = [], [], [], [], []
    diverged = None
    began = time.perf_counter()
    try:
        for frame in range(n_frames + 1):
            if frame:
                integrator.step(every)
            state = context.getState(getEnergy=True, getPositions=True)
            potential = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
            kinetic_energy = state.getKineticEnergy().value_in_unit(unit.kilojoule_per_mole)
            if not np.isfinite(potential + kinetic_energy):
                diverged = f"non-finite energy at step {frame * every}"
                break
            positions = state.getPositions(asNumpy=True)._value
            times.append(state.getTime().value_in_unit(unit.picosecond))
            energies.append(potential + kinetic_energy)
            kinetic.append(kinetic_energy)
            oxygen_frames.append(positions[oxygens])
            centre_frames.append(centres_of_mass(positions, molecule_of, masses))
    except (openmm.OpenMMException, FloatingPointError) as error:
        diverged = " ".join(str(error).split())[:200]
    elapsed = time.perf_counter() - began
    result: dict[str, Any] = {
        "integrator": name,
        "timestep_fs": timestep_fs,
        "steps": (len(times) - 1) * every,
        "frame_ps": every * h,
    }
    if diverged is not None or len(times) < 2 * settings.blocks:
        result["diverged"] = diverged or "too short to measure"
        return result
    from omm_axes.app.runs import energy_statistics

    statistics = energy_statistics(np.array(times), np.array(energies))
    temperatures = _temperature(np.array(kinetic), box)
    result.update(
        relative_range=statistics["energy_variation_percent"] / 100,
        relative_drift_per_ns=1000.0 * statistics["relative_drift_per_ps"],
        temperature_K=block_mean(temperatures, settings.blocks),
        steps_per_s=result["steps"] / elapsed,
        times_ps=times,
        energy_relative=((np.array(energies) - energies[0]) / abs(np.mean(energies))).tolist(),
    )
    frames = np.array(oxygen_frames), np.array(centre_frames)
    result.update(_structure_and_transport(*frames, box.box_vectors, every * h, settings))
    return result


def _structure_and_transport(
    oxygen_frames: np.ndarray, centre_frames: np.ndarray, box_vectors: np.ndarray, frame_ps: float, settings: Settings
) -> dict[str, Any]:
    """O-O g(r) with block errors; MSD of the centres; D per block, its mean and error, and D_0."""
    from omm_axes.analysis import (
        compute_diffusion_coefficient,
        compute_msd,
        compute_site_rdf,
        finite_size_corrected_diffusion,
    )

    edge = float(np.min(np.diag(box_vectors)))
    r_max = min(settings.rdf_max_nm, 0.499 * edge)
    oxygens = _point_trajectory(oxygen_frames, box_vectors, frame_ps)
    radii, g, g_error = compute_site_rdf(
        oxygens, "O-O", r_range=(0.0, r_max), n_bins=settings.rdf_bins, n_blocks=settings.blocks
    )
    centres = _point_trajectory(centre_frames, box_vectors, frame_ps)
    lags, msd = compute_msd(centres, max_lag=centres.n_frames // 2, timestep=frame_ps)
    per_block = []
    for frames in np.array_split(np.arange(centres.n_frames), settings.blocks):
        block_lags, block_msd = compute_msd(centres[frames], timestep=frame_ps)
        per_block.append(compute_diffusion_coefficient(block_lags, block_msd)[0])
    d, d_error = float(np.mean(per_block)), float(np.std(per_block, ddof=1) / math.sqrt(len(per_block)))
    corrected = finite_size_corrected_diffusion(d, edge, settings.temperature, settings.viscosity_pa_s)
    return {
        "rdf": {"r_nm": radii.tolist(), "g": g.tolist(), "g_err": (0 * g if g_error is None else g_error).tolist()},
        "msd": {"lag_ps": lags.tolist(), "msd_nm2": msd.tolist()},
        "diffusion_blocks_nm2_per_ps": per_block,
        "diffusion_nm2_per_ps": [d, d_error],
        "diffusion_corrected_nm2_per_ps": [corrected, d_error],
        "block_ps": centres.n_frames / settings.blocks * frame_ps,
    }


def rdf_agreement(run: dict, reference: dict) -> dict[str, Any]:
    """Share of the g(r) bins (where either g > RDF_SIGNIFICANT) within 2 combined errors, and the largest z."""
    g1, g2 = np.array(run["rdf"]["g"]), np.array(reference["rdf"]["g"])
    e1, e2 = np.array(run["rdf"]["g_err"]), np.array(reference["rdf"]["g_err"])
    z = np.abs(g1 - g2) / np.maximum(np.hypot(e1, e2), 1e-12)
    significant = np.maximum(g1, g2) > RDF_SIGNIFICANT
    share = float(np.mean(z[significant] < 2.0)) if significant.any() else 0.0
    return {
        "fraction_of_bins_within_2_sigma": share,
        "max_sigmas": float(z[significant].max()) if significant.any() else float("nan"),
        "max_difference": float(np.abs(g1 - g2)[significant].max()) if significant.any() else float("nan"),
        "agree": bool(share >= RDF_AGREEING_SHARE),
    }


def nve_verdicts(runs: dict[str, dict]) -> dict[str, Any]:
    """Each contender's g(r) and D against Verlet's; every contender's D and D_0 against the published D."""
    verdicts: dict[str, Any] = {}
    reference = runs.get("verlet")
    published = PUBLISHED_DIFFUSION_CM2_S / CM2_S_PER_NM2_PS
    for name, run in runs.items():
        if "diffusion_nm2_per_ps" not in run:
            continue
        d, error = run["diffusion_nm2_per_ps"]
        corrected, _ = run["diffusion_corrected_nm2_per_ps"]
        entry: dict[str, Any] = {
            "diffusion_vs_published": agreement(d, error, published, 0.0),
            "diffusion_corrected_vs_published": agreement(corrected, error, published, 0.0),
        }
        if name != "verlet" and reference is not None and "diffusion_nm2_per_ps" in reference:
            entry["diffusion_vs_verlet"] = agreement(d, error, *reference["diffusion_nm2_per_ps"])
            entry["temperature_vs_verlet"] = agreement(*run["temperature_K"], *reference["temperature_K"])
            entry["rdf_vs_verlet"] = rdf_agreement(run, reference)
        verdicts[name] = entry
    return verdicts


# -- e. speed -----------------------------------------------------------------------------------------


def interleaved_speed(box: WaterBox, start: tuple, settings: Settings) -> list[dict]:
    """Steps/s of the NVE contenders, stepped in alternating chunks; median over the rounds."""
    from omm_axes_validation.water import nve_context

    live = [(name, fs, *nve_context(box, start, name, fs)) for name, fs in settings.nve_timesteps_fs]
    for _, _, _, integrator in live:
        integrator.step(settings.speed_chunk_steps)  # first steps: compilation, buffers
    rates: dict[str, list[float]] = {name: [] for name, *_ in live}
    for _ in range(settings.speed_repetitions):
        for name, _, _, integrator in live:
            began = time.perf_counter()
            integrator.step(settings.speed_chunk_steps)  # synchronous on the CPU platform
            rates[name].append(settings.speed_chunk_steps / (time.perf_counter() - began))
    rows = []
    for name, fs, _, _ in live:
        median = float(np.median(rates[name]))
        rows.append(
            {
                "integrator": name,
                "timestep_fs": fs,
                "steps_per_s": median,
                "steps_per_s_all": rates[name],
                "ns_per_day": median * fs * 1e-6 * 86400,
            }
        )
    return rows


# -- the whole ----------------------------------------------------------------------------------------


def run(settings: Settings) -> dict[str, Any]:
    """Sections a-e; the report as a dict (JSON-ready)."""
    import openmm

    edge = (settings.molecules / 33.4) ** (1.0 / 3.0)  # the Modeller box's density, 33.4 waters/nm^3
    began = time.perf_counter()
    box = build_water_box(MODEL, settings.molecules, cutoff=min(0.9, 0.45 * edge))
    timings: dict[str, float] = {}

    def lap(name: str, start: float) -> float:
        now = time.perf_counter()
        timings[name] = round(now - start, 1)
        print(f"tip4pew: {name} took {timings[name]} s", flush=True)
        return now

    mark = lap("build", began)
    equilibrated = npt_equilibrate(box, settings)
    mark = lap("npt_equilibration", mark)
    npt_runs = {name: npt_production(name, box, equilibrated, settings) for name in NPT_INTEGRATORS}
    mark = lap("npt_production", mark)
    reference = npt_runs["openmm-langevin"]
    nve_box, start = nve_start(box, reference.pop("_state"), reference["mean_volume_nm3"][0], settings)
    npt_runs["axes-langevin"].pop("_state", None)
    mark = lap("nvt", mark)
    ladder_runs = ladder(nve_box, start, settings)
    mark = lap("ladder", mark)
    nve_runs = {name: nve_production(nve_box, start, name, fs, settings) for name, fs in settings.nve_timesteps_fs}
    mark = lap("nve_production", mark)
    speed = interleaved_speed(nve_box, start, settings)
    lap("speed", mark)
    largest = {}
    for name in LADDER_SCHEMES:
        stable = [r["timestep_fs"] for r in ladder_runs if r["integrator"] == name and r["stable"]]
        largest[name] = max(stable) if stable else None
    return {
        "settings": {**dataclasses.asdict(settings), "model": MODEL, "platform": "CPU"},
        "versions": {"openmm": openmm.__version__, "python": python_platform.python_version()},
        "box": {
            "molecules": box.n_molecules,
            "particles": box.system.getNumParticles(),
            "cutoff_nm": min(0.9, 0.45 * edge),
            "mass_g_per_mol": float(_masses(box.system).sum()),
            "nve_edge_nm": float(nve_box.box_vectors[0, 0]),
        },
        "published": {
            "density_g_cm3": PUBLISHED_DENSITY_G_CM3,
            "diffusion_cm2_per_s": PUBLISHED_DIFFUSION_CM2_S,
            "reference": "H. W. Horn et al., J. Chem. Phys. 120, 9665 (2004)",
            "viscosity_pa_s": settings.viscosity_pa_s,
            "viscosity_source": "experiment on real water at 298 K; no TIP4P-Ew value cited",
        },
        "npt": {"runs": npt_runs, "verdicts": npt_verdicts(npt_runs)},
        "ladder": {"runs": ladder_runs, "largest_stable_fs": largest},
        "nve": {"runs": nve_runs, "verdicts": nve_verdicts(nve_runs)},
        "speed": speed,
        "timings_s": timings,
    }


# -- output -------------------------------------------------------------------------------------------


def _pm(pair: Any, digits: str = ".4f", scale: float = 1.0) -> str:
    return "-" if pair is None else f"{pair[0] * scale:{digits}} +- {pair[1] * scale:{digits}}"


def _word(verdict: dict | None) -> str:
    if verdict is None:
        return "-"
    return f"{verdict['sigmas']:.1f} sigma: {'agree' if verdict['agree'] else 'DISAGREE'}"


def markdown(report: dict, figure: str | None) -> str:
    """The tables and verdicts as a Markdown page."""
    s, box = report["settings"], report["box"]
    quick = bool(report.get("quick"))
    lines = [
        f"# TIP4P-Ew at {s['temperature']} K and {s['pressure']:g} bar{' (quick form)' if quick else ''}",
        "",
        f"{box['molecules']} molecules ({box['particles']} particles with the charge sites M), PME, cutoff"
        f" {box['cutoff_nm']:.3g} nm, CPU platform. Published figures: {report['published']['reference']}."
        + (
            " Quick form: a small box and runs of a few hundred steps show the protocol; its figures are far from"
            " equilibrium and its verdicts against the published values mean nothing."
            if quick
            else ""
        ),
        "",
    ]
    if figure:
        lines += [f"![TIP4P-Ew: g(r), MSD, energy, density]({figure})", ""]
    npt = report["npt"]
    lines += [
        "## Density (NPT)",
        "",
        f"Equilibration {s['equilibration_ps']} ps with OpenMM's LangevinMiddleIntegrator + SETTLE +"
        f" MonteCarloBarostat (every {s['barostat_frequency']} steps), then {s['npt_ps']} ps with each at"
        f" {s['npt_timestep_fs']} fs, friction {s['friction']}/ps; errors from {s['blocks']} blocks.",
        "",
        "| integrator | density (g/cm^3) | T (K) | U per molecule (kJ/mol) | barostat acceptance | steps/s"
        " | vs published 0.995 |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, row in npt["runs"].items():
        if "density_g_cm3" not in row:
            lines.append(f"| {name} | diverged after {row['steps']} steps: {row.get('diverged')} | | | | | |")
            continue
        acceptance = row.get("barostat_acceptance")
        lines.append(
            f"| {name} | {_pm(row['density_g_cm3'])} | {_pm(row['temperature_K'], '.1f')} |"
            f" {_pm(row['potential_kJ_per_mol_per_molecule'], '.3f')} |"
            f" {'' if acceptance is None else f'{acceptance:.2f}'} | {row['steps_per_s']:.0f} |"
            f" {_word(npt['verdicts'][f'{name}_vs_published'])} |"
        )
    v, u = npt["verdicts"].get("axes_vs_openmm"), npt["verdicts"].get("potential_axes_vs_openmm")
    lines += [
        "",
        "AxisLangevinIntegrator against OpenMM: "
        + (
            "no comparison (a run diverged)."
            if v is None or u is None
            else f"density difference {v['difference']:+.4f} g/cm^3, {_word(v)}; potential energy"
            f" {u['difference']:+.3f} kJ/mol per molecule, {_word(u)}."
        ),
        "",
        "## Energy ladder (NVE from the common start)",
        "",
        f"Box at the OpenMM run's mean volume (edge {box['nve_edge_nm']:.4f} nm), {s['nvt_ps']} ps NVT, then"
        f" {s['ladder_ps']} ps per rung; stable: no divergence and relative range below the water part's limit.",
        "",
        "| scheme | dt (fs) | steps | relative range | drift per ns | stable |",
        "|---|---|---|---|---|---|",
    ]
    for row in report["ladder"]["runs"]:
        if "relative_range" in row:
            measured = f"{row['relative_range']:.2e} | {row['relative_drift_per_ns']:.2e}"
        else:
            measured = "diverged: " + row.get("diverged", "-").split(":")[0] + " | -"
        lines.append(f"| {row['integrator']} | {row['timestep_fs']} | {row['steps']} | {measured} | {row['stable']} |")
    largest = report["ladder"]["largest_stable_fs"]
    frames = ", ".join(sorted({f"{r['frame_ps']:.3g}" for r in report["nve"]["runs"].values()}))
    lines += [
        "",
        "Largest stable step: " + ", ".join(f"{k} {v if v is not None else 'none'} fs" for k, v in largest.items()),
        "",
        "## Production NVE: structure and self-diffusion",
        "",
        f"{s['nve_ps']} ps per contender, frames every {frames} ps; errors from {s['blocks']} blocks of"
        f" {s['nve_ps'] / s['blocks']:g} ps (D: a fit of each block's MSD from 10 % to 50 % of its length)."
        f" D_0: Yeh-Hummer correction with eta = {1000 * report['published']['viscosity_pa_s']:.3g} mPa s"
        f" ({report['published']['viscosity_source']}); published D = 2.4e-5 cm^2/s. g(r): share of the bins"
        f" (g > {RDF_SIGNIFICANT}) within 2 sigma of Verlet's (agree at {RDF_AGREEING_SHARE:.0%}).",
        "",
        "| contender | dt (fs) | T (K) | relative range | drift per ns | D (1e-5 cm^2/s) | D_0 (1e-5 cm^2/s)"
        " | D vs Verlet | D_0 vs published | g(r) vs Verlet |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    to_units = CM2_S_PER_NM2_PS / 1e-5
    for name, row in report["nve"]["runs"].items():
        if "diffusion_nm2_per_ps" not in row:
            lines.append(f"| {name} | {row['timestep_fs']} | diverged: {row.get('diverged')} | | | | | | | |")
            continue
        verdict = report["nve"]["verdicts"][name]
        rdf = verdict.get("rdf_vs_verlet")
        lines.append(
            f"| {name} | {row['timestep_fs']} | {_pm(row['temperature_K'], '.1f')} | {row['relative_range']:.2e} |"
            f" {row['relative_drift_per_ns']:.2e} | {_pm(row['diffusion_nm2_per_ps'], '.3f', to_units)} |"
            f" {_pm(row['diffusion_corrected_nm2_per_ps'], '.3f', to_units)} |"
            f" {_word(verdict.get('diffusion_vs_verlet'))} | {_word(verdict['diffusion_corrected_vs_published'])} |"
            + (
                " - |"
                if rdf is None
                else f" {rdf['fraction_of_bins_within_2_sigma']:.0%} (max {rdf['max_sigmas']:.1f} sigma):"
                f" {'agree' if rdf['agree'] else 'DISAGREE'} |"
            )
        )
    lines += [
        "",
        "## Speed (interleaved)",
        "",
        f"The contenders live side by side and take turns of {s['speed_chunk_steps']} steps;"
        f" median of {s['speed_repetitions']} rounds.",
        "",
        "| contender | dt (fs) | steps/s | ns/day |",
        "|---|---|---|---|",
    ]
    for row in report["speed"]:
        lines.append(
            f"| {row['integrator']} | {row['timestep_fs']} | {row['steps_per_s']:.1f} | {row['ns_per_day']:.2f} |"
        )
    lines += ["", f"Wall time per section (s): {report['timings_s']}.", ""]
    return "\n".join(lines)


def plot(report: dict, path: Path) -> str | None:
    """g(r), MSD, NVE energy and NPT density traces; None without matplotlib (the plots extra)."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    for name, run in report["nve"]["runs"].items():
        if "rdf" not in run:
            continue
        label = f"{name} {run['timestep_fs']} fs"
        rdf = run["rdf"]
        axes[0, 0].errorbar(rdf["r_nm"], rdf["g"], yerr=rdf["g_err"], lw=1, capsize=1, label=label)
        axes[0, 1].plot(run["msd"]["lag_ps"], run["msd"]["msd_nm2"], lw=1, label=label)
        axes[1, 0].plot(run["times_ps"], run["energy_relative"], lw=1, label=label)
    axes[0, 0].set(xlabel="r (nm)", ylabel="g_OO(r)")
    axes[0, 1].set(xlabel="lag (ps)", ylabel="MSD of the centres of mass (nm^2)")
    axes[1, 0].set(xlabel="t (ps)", ylabel="(E(t) - E(0)) / |<E>|")
    for name, run in report["npt"]["runs"].items():
        if not run["volumes_nm3"]:
            continue
        every = run["timestep_fs"] * 1e-3 * report["settings"]["barostat_frequency"]
        rho = density(run["volumes_nm3"], report["box"]["mass_g_per_mol"])
        axes[1, 1].plot(every * np.arange(1, rho.size + 1), rho, lw=0.8, label=name)
    axes[1, 1].axhline(PUBLISHED_DENSITY_G_CM3, color="k", ls="--", lw=1, label="Horn et al. 2004")
    axes[1, 1].set(xlabel="t (ps)", ylabel="density (g/cm^3)")
    for ax in axes.flat:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    figure.suptitle(f"TIP4P-Ew, {report['box']['molecules']} molecules, {report['settings']['temperature']} K")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path.name


def write(
    output: Path,
    quick: bool = False,
    molecules: int | None = None,
    nve_ps: float | None = None,
    ladder_ps: float | None = None,
    npt_ps: float | None = None,
    equilibration_ps: float | None = None,
    nve_timesteps_fs: list[float] | None = None,
) -> int:
    """Run and write tip4pew.json, .md and .png (tip4pew_quick.* with ``quick``) into ``output``; returns 0."""
    changes = {
        key: value
        for key, value in {
            "molecules": molecules,
            "nve_ps": nve_ps,
            "ladder_ps": ladder_ps,
            "npt_ps": npt_ps,
            "equilibration_ps": equilibration_ps,
            "nvt_ps": None if equilibration_ps is None else equilibration_ps / 2,
            "nve_timesteps_fs": None
            if nve_timesteps_fs is None
            else tuple(zip(("paper", "splitting", "verlet"), map(float, nve_timesteps_fs), strict=True)),
        }.items()
        if value is not None
    }
    settings = dataclasses.replace(QUICK if quick else Settings(), **changes)
    report = run(settings)
    report["quick"] = quick
    output.mkdir(parents=True, exist_ok=True)
    name = "tip4pew_quick" if quick else "tip4pew"
    (output / f"{name}.json").write_text(json.dumps(report, indent=2))
    figure = plot(report, output / f"{name}.png")
    page = markdown(report, figure)
    (output / f"{name}.md").write_text(page)
    print(page)
    print(f"wrote {output / name}.json, {name}.md" + (f" and {figure}" if figure else ""))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="TIP4P-Ew: density, energy, g(r), diffusion and speed.")
    add_arguments(parser)
    args = parser.parse_args(argv)
    options = ("molecules", "nve_ps", "ladder_ps", "npt_ps", "equilibration_ps", "nve_timesteps_fs")
    return write(args.output, args.quick, **{name: getattr(args, name) for name in options})


def add_arguments(parser: argparse.ArgumentParser, output: Path = RESULTS) -> None:
    """The options of ``validate-tip4pew``."""
    parser.add_argument("--quick", action="store_true", help="64 molecules, a few hundred steps per run (seconds)")
    parser.add_argument("--molecules", type=int, help="water molecules (default 2000; quick 64)")
    parser.add_argument("--nve-ps", type=float, help="production NVE per contender, ps (default 100)")
    parser.add_argument("--ladder-ps", type=float, help="energy-ladder run per rung, ps (default 2)")
    parser.add_argument("--npt-ps", type=float, help="NPT production per integrator, ps (default 100)")
    parser.add_argument(
        "--equilibration-ps",
        type=float,
        help="NPT equilibration, ps (default 20); the NVT one at the mean volume takes half",
    )
    parser.add_argument(
        "--nve-timesteps-fs",
        type=float,
        nargs=3,
        metavar=("PAPER", "SPLITTING", "VERLET"),
        help="production NVE steps of the paper scheme, the splitting and Verlet+SETTLE, fs (default 1 2 2)",
    )
    parser.add_argument("--output", type=Path, default=output, help="folder for tip4pew.json, .md and .png")


if __name__ == "__main__":
    raise SystemExit(main())
