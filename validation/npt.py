"""NPT: the Monte Carlo barostat for rigid bodies, against the exact ideal gas and against OpenMM.

Three parts, each with its figures in ``npt.json`` and ``npt.md``:

* **ideal gas** (exact): N rigid molecules and free particles with no interactions at pressure
  P have p(V) ~ V^N exp(-PV/kT), a gamma distribution with <V> = (N + 1) kT / P and
  var V = (N + 1) (kT/P)^2. The barostat's volume moves (:class:`MonteCarloVolumeMove`) are run
  alone, with a fixed volume scale (an exact Markov chain) and with OpenMM's adaptive scale,
  which for so few molecules biases <V> (the part measures by how much).
* **propane density**: at temperature T and two pressures, after an equilibration with OpenMM's
  ``LangevinMiddleIntegrator`` + constraints + ``MonteCarloBarostat``, production with that
  same OpenMM setup and with the principal-axis integrator (``method="splitting"``) with a
  thermostat (``--thermostat andersen``: the System's ``AndersenThermostat`` as whole-body
  collisions; ``langevin``: ``AxisLangevinIntegrator`` where this version has it) and the same
  ``MonteCarloBarostat``. The mean densities, with block errors (standard error of the means
  of ``blocks`` contiguous blocks), agree when they differ by less than 2 combined errors.
* **ensemble consistency**: for each integrator, the volume samples at the two pressures obey
  ln p(V|P1) / p(V|P2) = c - (P1 - P2) V / kT. The slope is fitted by maximum likelihood (a
  logistic regression of which series a volume came from, no binning), its error the inverse
  Fisher information times the larger statistical inefficiency g of the two series (from their
  block means: the variance of the mean of correlated samples over var/n); it must match
  -(P1 - P2) / kT within 2 of its standard errors. This is the statistic of Shirts
  (J. Chem. Theory Comput. 9, 909 (2013)), written here; beside it, independently, the
  physical-validation package's own ``ensemble.check`` on the same two volume series (its
  burn-in detection, decorrelation with pymbar, 0.1 % tails cut, maximum-likelihood slope with
  its analytical error), the deviation of its slope in its standard errors.

Usage: omm-axes npt [--quick] [--output validation/results] [--thermostat andersen|langevin]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from omm_axes.models.propane import PropaneBox, build_propane
from omm_axes.units import BOLTZMANN

RESULTS = Path(__file__).parent / "results"
#: 1 bar in kJ/mol/nm^3 (OpenMM's AVOGADRO * 1e-25).
BAR = 6.02214076e23 * 1e-25
AVOGADRO = 6.02214076e23


@dataclasses.dataclass(frozen=True)
class Settings:
    """One NPT comparison: the propane box, the state point, the runs."""

    cells: int = 10  # 2 cells^3 molecules: 2000
    temperature: float = 300.0  # K
    pressures: tuple[float, float] = (1000.0, 1100.0)  # bar
    cutoff: float = 0.9  # nm
    switch: float | None = 0.6
    platform: str = "CPU"
    timestep_fs: float = 2.0
    friction: float = 1.0  # 1/ps, OpenMM's Langevin and AxisLangevinIntegrator
    collision_frequency: float = 5.0  # 1/ps, AndersenThermostat
    barostat_frequency: int = 25
    equilibration_ps: float = 50.0
    production_ps: float = 200.0
    blocks: int = 10
    thermostat: str = "andersen"
    seed: int = 1
    ideal_gas_attempts: int = 40000
    ideal_gases: tuple[tuple[int, int], ...] = ((4, 2), (100, 0))  # (rigid molecules, free particles)

    @property
    def molecules(self) -> int:
        return 2 * self.cells**3


QUICK = Settings(
    cells=2,
    pressures=(1000.0, 1500.0),
    cutoff=0.55,
    switch=None,
    platform="Reference",
    equilibration_ps=10.0,
    production_ps=4.0,
    blocks=4,
    ideal_gas_attempts=4000,
    ideal_gases=((4, 2),),
)


def block_mean(values: Any, blocks: int) -> tuple[float, float]:
    """Mean and standard error of the means of ``blocks`` contiguous blocks."""
    means = np.array([chunk.mean() for chunk in np.array_split(np.asarray(values, dtype=float), blocks)])
    return float(means.mean()), float(means.std(ddof=1) / math.sqrt(blocks))


def statistical_inefficiency(values: Any, blocks: int) -> float:
    """g >= 1: the variance of the mean of correlated samples over var / n (from block means)."""
    values = np.asarray(values, dtype=float)
    variance = values.var()
    if variance == 0:
        return 1.0
    _, error = block_mean(values, blocks)
    return max(1.0, float(error**2 * values.size / variance))


# -- the ideal gas -----------------------------------------------------------------------------------


def ideal_gas_system(n_molecules: int, n_free: int, pressure: float, temperature: float, seed: int):
    """Rigid three-site molecules and free particles, a Force that is zero everywhere, and a MonteCarloBarostat."""
    import openmm
    from openmm import unit

    system = openmm.System()
    n = n_molecules + n_free
    edge = ((n + 1) * BOLTZMANN * temperature / (pressure * BAR)) ** (1 / 3)  # start at <V>
    system.setDefaultPeriodicBoxVectors(openmm.Vec3(edge, 0, 0), openmm.Vec3(0, edge, 0), openmm.Vec3(0, 0, edge))
    rng = np.random.default_rng(seed)
    shape = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.0, 0.12, 0.03]])
    positions = []
    for _ in range(n_molecules):
        first = system.getNumParticles()
        for mass in (15.0, 14.0, 15.0):
            system.addParticle(mass)
        for i, j in ((0, 1), (0, 2), (1, 2)):
            system.addConstraint(first + i, first + j, float(np.linalg.norm(shape[i] - shape[j])))
        positions.extend(rng.uniform(0, edge, 3) + shape)
    for _ in range(n_free):
        system.addParticle(20.0)
        positions.append(rng.uniform(0, edge, 3))
    zero = openmm.CustomNonbondedForce("0")
    zero.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffPeriodic)
    zero.setCutoffDistance(min(0.02, 0.1 * edge))
    for _ in range(system.getNumParticles()):
        zero.addParticle([])
    system.addForce(zero)
    barostat = openmm.MonteCarloBarostat(pressure * unit.bar, temperature * unit.kelvin, 1)
    barostat.setRandomNumberSeed(seed)
    system.addForce(barostat)
    return system, np.array(positions), barostat


def ideal_gas(
    n_molecules: int, n_free: int, pressure: float, attempts: int, adaptive: bool, temperature: float = 300.0, seed=3
) -> dict:
    """The barostat's moves alone on the ideal gas: <V> and var V against the gamma distribution."""
    import openmm

    from omm_axes import AxisIntegrator
    from omm_axes.openmm.between_steps import MonteCarloVolumeMove

    system, positions, barostat = ideal_gas_system(n_molecules, n_free, pressure, temperature, seed)
    integrator = AxisIntegrator(0.002, "splitting", backend="python")  # reads its engine and variables
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocitiesToTemperature(temperature, seed)
    n = n_molecules + n_free
    kt_over_p = BOLTZMANN * temperature / (pressure * BAR)
    move = MonteCarloVolumeMove(barostat, context, integrator.dynamics, integrator, adaptive=adaptive)
    if not adaptive:
        # About the standard deviation of V: acceptance near one half, short correlation.
        integrator.setGlobalVariableByName("axes_barostat_volume_scale", math.sqrt(n + 1) * kt_over_p)
    volumes = np.empty(attempts)
    for k in range(attempts):
        move.attempt()
        volumes[k] = move.box_volume()
    volumes = volumes[attempts // 20 :]
    blocks = 20
    mean, error = block_mean(volumes, blocks)
    squares = (volumes - volumes.mean()) ** 2
    variance, variance_error = block_mean(squares, blocks)
    exact_mean, exact_variance = (n + 1) * kt_over_p, (n + 1) * kt_over_p**2
    return {
        "molecules": n_molecules,
        "free_particles": n_free,
        "pressure_bar": pressure,
        "adaptive_scale": adaptive,
        "attempts": attempts,
        "acceptance": integrator.getGlobalVariableByName("axes_barostat_total_accepted") / attempts,
        "mean_volume_nm3": [mean, error],
        "exact_mean_volume_nm3": exact_mean,
        "mean_sigmas": abs(mean - exact_mean) / error,
        "mean_relative_deviation": (mean - exact_mean) / exact_mean,
        "volume_variance_nm6": [variance, variance_error],
        "exact_volume_variance_nm6": exact_variance,
        "variance_sigmas": abs(variance - exact_variance) / variance_error,
    }


# -- propane --------------------------------------------------------------------------------------------


def _system(box: PropaneBox, settings: Settings, pressure: float, thermostat: bool):
    import openmm
    from openmm import unit

    system, topology, positions = box.to_openmm(settings.cutoff, settings.switch)
    barostat = openmm.MonteCarloBarostat(
        pressure * unit.bar, settings.temperature * unit.kelvin, settings.barostat_frequency
    )
    barostat.setRandomNumberSeed(settings.seed)
    system.addForce(barostat)
    if thermostat:
        andersen = openmm.AndersenThermostat(
            settings.temperature * unit.kelvin, settings.collision_frequency / unit.picosecond
        )
        andersen.setRandomNumberSeed(settings.seed + 1)
        system.addForce(andersen)
    return system, topology, positions


def _langevin_class() -> Any:
    """``omm_axes.AxisLangevinIntegrator`` (shaped like OpenMM's), or a one-line exit where this version lacks it."""
    import omm_axes

    try:
        return omm_axes.AxisLangevinIntegrator
    except AttributeError:
        raise SystemExit(
            "AxisLangevinIntegrator is not in this version of omm_axes: use --thermostat andersen"
        ) from None


def _axis_langevin(settings: Settings):
    integrator = _langevin_class()(settings.temperature, settings.friction, settings.timestep_fs * 1e-3)
    integrator.setRandomNumberSeed(settings.seed)
    return integrator


def _integrator(name: str, settings: Settings):
    import openmm

    from omm_axes import AxisIntegrator

    h = settings.timestep_fs * 1e-3
    if name == "openmm-langevin":
        integrator = openmm.LangevinMiddleIntegrator(settings.temperature, settings.friction, h)
        integrator.setRandomNumberSeed(settings.seed)
        integrator.setConstraintTolerance(1e-8)
        return integrator
    if name == "axes-langevin":
        return _axis_langevin(settings)
    return AxisIntegrator(h, "splitting", backend="python")


def equilibrate(box: PropaneBox, settings: Settings, pressure: float) -> dict:
    """OpenMM's Langevin + constraints + barostat from the BCC start: positions, velocities, box vectors."""
    import openmm

    system, _, positions = _system(box, settings, pressure, thermostat=False)
    integrator = _integrator("openmm-langevin", settings)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(settings.platform))
    context.setPositions(positions)
    context.setVelocities(box.velocities)
    integrator.step(int(round(settings.equilibration_ps / (settings.timestep_fs * 1e-3))))
    state = context.getState(getPositions=True, getVelocities=True)
    return {
        "positions": state.getPositions(asNumpy=True)._value,
        "velocities": state.getVelocities(asNumpy=True)._value,
        "box_vectors": state.getPeriodicBoxVectors(asNumpy=True)._value,
    }


def production(name: str, box: PropaneBox, start: dict, settings: Settings, pressure: float) -> dict:
    """Volumes after every barostat attempt of an NPT run with integrator ``name`` from ``start``."""
    import openmm

    andersen = name == "axes-andersen"
    system, _, _ = _system(box, settings, pressure, thermostat=andersen)
    integrator = _integrator(name, settings)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(settings.platform))
    context.setPeriodicBoxVectors(*start["box_vectors"])
    context.setPositions(start["positions"])
    context.setVelocities(start["velocities"])
    steps = int(round(settings.production_ps / (settings.timestep_fs * 1e-3)))
    chunk = settings.barostat_frequency
    volumes, temperatures = [], []
    began = time.perf_counter()
    for _ in range(steps // chunk):
        integrator.step(chunk)
        state = context.getState(getEnergy=True)
        volumes.append(state.getPeriodicBoxVolume()._value)
        if hasattr(integrator, "computeSystemTemperature"):
            temperatures.append(integrator.computeSystemTemperature()._value)
    elapsed = time.perf_counter() - began
    result: dict[str, Any] = {
        "integrator": name,
        "pressure_bar": pressure,
        "volumes_nm3": volumes,
        "steps": steps,
        "steps_per_s": steps / elapsed,
    }
    if temperatures:
        result["temperature_K"] = block_mean(temperatures, settings.blocks)
    if name.startswith("axes"):
        diagnostics = integrator.diagnostics()
        result["barostat_acceptance"] = diagnostics["barostat_accepted"] / max(1.0, diagnostics["barostat_attempted"])
        result["barostat_volume_scale_nm3"] = diagnostics["barostat_volume_scale"]
    return result


def density(volumes: Any, box: PropaneBox) -> np.ndarray:
    """Mass density (g/cm^3) of the box at each volume (nm^3)."""
    mass = box.n_molecules * box.model.molecule_mass  # g/mol
    return mass / AVOGADRO / (np.asarray(volumes, dtype=float) * 1e-21)


def _logistic_fit(first: np.ndarray, second: np.ndarray) -> tuple[float, float, float]:
    """Maximum-likelihood (a, b) of P(from the first | V) = 1 / (1 + exp(-(a + b V))); returns b, var b and a.

    For samples of p(V|P1) and p(V|P2), ln p(V|P1)/p(V|P2) = c + b V makes this the exact
    model of which series a volume came from (with a = c + ln(n1/n2)), so b needs no binning.
    Newton's method on the log-likelihood; the variance is the inverse Fisher information.
    """
    volumes = np.concatenate([first, second])
    labels = np.concatenate([np.ones(first.size), np.zeros(second.size)])
    centre, spread = volumes.mean(), volumes.std()
    design = np.vstack([np.ones_like(volumes), (volumes - centre) / spread]).T
    beta = np.array([math.log(first.size / second.size), 0.0])
    for _ in range(100):
        probability = 1.0 / (1.0 + np.exp(-(design @ beta)))
        gradient = design.T @ (labels - probability)
        hessian = design.T @ (design * (probability * (1 - probability))[:, None])
        change = np.linalg.solve(hessian, gradient)
        beta += change
        if np.abs(change).max() < 1e-12:
            break
    covariance = np.linalg.inv(hessian)
    slope = float(beta[1] / spread)
    return slope, float(covariance[1, 1] / spread**2), float(beta[0] - beta[1] * centre / spread)


def ensemble_check(first: Any, second: Any, pressures: tuple[float, float], temperature: float, blocks: int) -> dict:
    """The slope of ln p(V|P1)/p(V|P2) against -(P1 - P2)/kT (1/nm^3), by maximum likelihood.

    The error of the slope is the inverse Fisher information times the larger statistical
    inefficiency of the two series (correlated samples carry less information). The log ratio
    of the histograms on their common bins is returned too, for the figure.
    """
    first, second = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    expected = -(pressures[0] - pressures[1]) * BAR / (BOLTZMANN * temperature)
    low, high = max(first.min(), second.min()), min(first.max(), second.max())
    result: dict[str, Any] = {"expected_slope_per_nm3": expected}
    if not high > low:
        result.update(slope_per_nm3=None, agree=False, detail="the volume distributions do not overlap")
        return result
    g1, g2 = statistical_inefficiency(first, blocks), statistical_inefficiency(second, blocks)
    slope, variance, intercept = _logistic_fit(first, second)
    slope_error = math.sqrt(variance * max(g1, g2))
    sigmas = abs(slope - expected) / slope_error
    edges = np.linspace(low, high, 11)
    n1, _ = np.histogram(first, edges)
    n2, _ = np.histogram(second, edges)
    keep = (n1 > 0) & (n2 > 0)
    centres = 0.5 * (edges[1:] + edges[:-1])[keep]
    result.update(
        slope_per_nm3=[slope, slope_error],
        sigmas=sigmas,
        agree=bool(sigmas < 2.0),
        samples=[int(first.size), int(second.size)],
        statistical_inefficiency=[g1, g2],
        histogram={
            "centres_nm3": centres.tolist(),
            "log_ratio": (np.log(n1[keep] / first.size) - np.log(n2[keep] / second.size)).tolist(),
            "log_ratio_err": np.sqrt(g1 / n1[keep] + g2 / n2[keep]).tolist(),
            "fit_intercept": intercept - math.log(first.size / second.size),
        },
    )
    return result


def _reason(error: Exception) -> str:
    """The one-line reason of an exception (physical-validation's carry it in ``message``)."""
    text = " ".join(str(getattr(error, "message", error)).split())
    return text or type(error).__name__


def physical_validation_check(
    first: Any, second: Any, pressures: tuple[float, float], temperature: float, sites: int
) -> dict:
    """physical-validation's ``ensemble.check`` on the volumes (nm^3) at two pressures (bar), one temperature (K),
    of a box of ``sites`` particles.

    Returns ``sigmas``, the deviation of the package's maximum-likelihood slope of
    ln p(V|P2)/p(V|P1) from the exact one in its standard errors, or ``error`` with the package's
    one-line reason where it cannot judge (too few uncorrelated samples, no overlap).
    """
    try:
        import physical_validation as pv
    except ImportError:
        raise SystemExit("the ensemble check needs physical-validation: pip install -e '.[validation]'") from None

    def simulation(volumes: Any, pressure: float):
        return pv.data.SimulationData(
            units=pv.data.UnitData.units("GROMACS"),  # kJ/mol, nm^3, K, bar: OpenMM's
            ensemble=pv.data.EnsembleData("NPT", natoms=sites, pressure=pressure, temperature=temperature),
            observables=pv.data.ObservableData(volume=np.asarray(volumes, dtype=float)),
        )

    try:
        (sigmas,) = pv.ensemble.check(simulation(first, pressures[0]), simulation(second, pressures[1]), verbosity=0)
    except (pv.util.error.PhysicalValidationError, ValueError, FloatingPointError, np.linalg.LinAlgError) as error:
        return {"error": _reason(error), "agree": False}
    return {"sigmas": float(sigmas), "agree": bool(sigmas < 2.0)}


def run(settings: Settings) -> dict:
    """All three parts."""
    if settings.thermostat == "langevin":
        _langevin_class()  # before any run
    report: dict[str, Any] = {"settings": dataclasses.asdict(settings), "ideal_gas": []}
    for n_molecules, n_free in settings.ideal_gases:
        for adaptive in (False, True):
            report["ideal_gas"].append(
                ideal_gas(n_molecules, n_free, 100.0, settings.ideal_gas_attempts, adaptive, settings.temperature)
            )
    box = build_propane(settings.cells, settings.temperature, seed=settings.seed)
    names = ["openmm-langevin", "axes-" + settings.thermostat]
    runs: dict[str, dict[float, dict]] = {name: {} for name in names}
    for pressure in settings.pressures:
        start = equilibrate(box, settings, pressure)
        for name in names:
            result = production(name, box, start, settings, pressure)
            rho = density(result["volumes_nm3"], box)
            result["density_g_cm3"] = block_mean(rho, settings.blocks)
            runs[name][pressure] = result
    report["runs"] = {name: {str(p): r for p, r in by_pressure.items()} for name, by_pressure in runs.items()}
    agreement = {}
    for pressure in settings.pressures:
        (a, ea), (b, eb) = (runs[name][pressure]["density_g_cm3"] for name in names)
        sigmas = abs(a - b) / max(math.hypot(ea, eb), 1e-300)
        agreement[str(pressure)] = {"difference_g_cm3": a - b, "sigmas": sigmas, "agree": bool(sigmas < 2.0)}
    report["density_agreement"] = agreement
    report["ensemble"] = {
        name: ensemble_check(
            *(runs[name][p]["volumes_nm3"] for p in settings.pressures),
            settings.pressures,
            settings.temperature,
            settings.blocks,
        )
        for name in names
    }
    report["ensemble_physical_validation"] = {
        name: physical_validation_check(
            *(runs[name][p]["volumes_nm3"] for p in settings.pressures),
            settings.pressures,
            settings.temperature,
            box.n_sites,
        )
        for name in names
    }
    return report


def markdown(report: dict) -> str:
    """The figures as a Markdown page."""
    s = report["settings"]
    lines = [
        "# NPT: the Monte Carlo barostat for rigid bodies",
        "",
        "## Ideal gas (exact: <V> = (N+1) kT/P, var V = (N+1) (kT/P)^2), 300 K, 100 bar, barostat moves alone",
        "",
        "| molecules + free | scale | attempts | acceptance | <V> (nm^3) | exact | deviation | sigmas | var V "
        "| exact |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in report["ideal_gas"]:
        (m, e), (v, ve) = row["mean_volume_nm3"], row["volume_variance_nm6"]
        lines.append(
            f"| {row['molecules']} + {row['free_particles']} | {'adaptive' if row['adaptive_scale'] else 'fixed'} "
            f"| {row['attempts']} | {row['acceptance']:.2f} | {m:.4g} +- {e:.2g} | {row['exact_mean_volume_nm3']:.4g} "
            f"| {100 * row['mean_relative_deviation']:+.2f} % | {row['mean_sigmas']:.1f} | {v:.3g} +- {ve:.2g} "
            f"| {row['exact_volume_variance_nm6']:.3g} |"
        )
    lines += [
        "",
        f"## Propane, {2 * s['cells'] ** 3} molecules, {s['temperature']} K, {s['platform']} platform",
        "",
        f"Equilibration {s['equilibration_ps']} ps with OpenMM's LangevinMiddleIntegrator + constraints + "
        f"MonteCarloBarostat (every {s['barostat_frequency']} steps), then {s['production_ps']} ps of production "
        f"at {s['timestep_fs']} fs with each; errors from {s['blocks']} blocks. Principal-axis runs: "
        f'method="splitting", thermostat {s["thermostat"]} '
        f"({s['collision_frequency']}/ps collisions for Andersen, friction {s['friction']}/ps for Langevin).",
        "",
        "| integrator | P (bar) | density (g/cm^3) | T (K) | barostat acceptance | steps/s |",
        "|---|---|---|---|---|---|",
    ]
    for name, by_pressure in report["runs"].items():
        for pressure, row in by_pressure.items():
            rho, error = row["density_g_cm3"]
            temperature = row.get("temperature_K")
            t = "" if temperature is None else f"{temperature[0]:.1f} +- {temperature[1]:.1f}"
            acceptance = row.get("barostat_acceptance")
            a = "" if acceptance is None else f"{acceptance:.2f}"
            lines.append(f"| {name} | {pressure} | {rho:.4f} +- {error:.4f} | {t} | {a} | {row['steps_per_s']:.0f} |")
    lines += ["", "Density agreement (|difference| < 2 combined errors):", ""]
    for pressure, verdict in report["density_agreement"].items():
        word = "agree" if verdict["agree"] else "DISAGREE"
        lines.append(
            f"- {pressure} bar: difference {verdict['difference_g_cm3']:+.4f} g/cm^3, "
            f"{verdict['sigmas']:.2f} sigma: {word}"
        )
    lines += ["", "Volume distributions at the two pressures (slope of ln p(V|P1)/p(V|P2) against -(P1-P2)/kT):", ""]
    for name, check in report["ensemble"].items():
        if check.get("slope_per_nm3") is None:
            lines.append(f"- {name}: not measurable ({check['detail']})")
            continue
        slope, error = check["slope_per_nm3"]
        word = "consistent" if check["agree"] else "INCONSISTENT"
        lines.append(
            f"- {name}: slope {slope:.3g} +- {error:.2g} /nm^3, expected {check['expected_slope_per_nm3']:.3g}, "
            f"{check['sigmas']:.2f} sigma ({check['samples'][0]} + {check['samples'][1]} samples, statistical "
            f"inefficiencies {check['statistical_inefficiency'][0]:.1f}, {check['statistical_inefficiency'][1]:.1f}): "
            f"{word}"
        )
    checks = report.get("ensemble_physical_validation", {})
    if checks:
        lines += ["", "The same volumes through physical-validation's ensemble.check (its own slope and error):", ""]
    for name, check in checks.items():
        if "error" in check:
            lines.append(f"- {name}: not judged ({check['error']})")
        else:
            word = "consistent" if check["agree"] else "INCONSISTENT"
            lines.append(f"- {name}: {check['sigmas']:.2f} sigma: {word}")
    return "\n".join(lines) + "\n"


def write(output: Path, quick: bool = False, settings: Settings | None = None) -> int:
    """Run and write npt.json and npt.md into ``output``; returns 0."""
    settings = settings or (QUICK if quick else Settings())
    report = run(settings)
    output.mkdir(parents=True, exist_ok=True)
    (output / "npt.json").write_text(json.dumps(report, indent=2))
    page = markdown(report)
    (output / "npt.md").write_text(page)
    print(page)
    print(f"wrote {output / 'npt.json'} and {output / 'npt.md'}")
    return 0


def settings_from(args: argparse.Namespace) -> Settings:
    """Settings from the command line's options (the quick ones as the base with --quick)."""
    base = QUICK if args.quick else Settings()
    changes = {
        key: value
        for key, value in {
            "cells": args.cells,
            "production_ps": args.production_ps,
            "equilibration_ps": args.equilibration_ps,
            "platform": args.platform,
            "cutoff": args.cutoff,
            "timestep_fs": args.timestep_fs,
            "thermostat": args.thermostat,
            "pressures": None if args.pressures is None else tuple(args.pressures),
        }.items()
        if value is not None
    }
    return dataclasses.replace(base, **changes)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the ``npt`` command."""
    parser.add_argument("--quick", action="store_true", help="16 molecules, Reference platform, a few ps")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for npt.json and npt.md")
    parser.add_argument("--thermostat", choices=("andersen", "langevin"), default=None)
    parser.add_argument("--cells", type=int, default=None, help="2 cells^3 molecules (default 10: 2000)")
    parser.add_argument("--pressures", type=float, nargs=2, default=None, metavar=("P1", "P2"), help="bar")
    parser.add_argument("--production-ps", type=float, default=None)
    parser.add_argument("--equilibration-ps", type=float, default=None)
    parser.add_argument("--platform", default=None)
    parser.add_argument("--cutoff", type=float, default=None, help="nm (switched from 0.6 nm unless --quick)")
    parser.add_argument("--timestep-fs", type=float, default=None, help="both integrators (default 2 fs)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="NPT: the barostat for rigid bodies against the ideal gas and OpenMM")
    add_arguments(parser)
    args = parser.parse_args(argv)
    return write(args.output, args.quick, settings_from(args))


if __name__ == "__main__":
    raise SystemExit(main())
