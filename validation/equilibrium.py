"""Equilibrium agreement: the paper scheme and OpenMM's constrained Verlet sample the same liquid.

Protocol: the BCC box is equilibrated with OpenMM's ``LangevinMiddleIntegrator`` (with the
molecules' constraints, SETTLE) at the target temperature; from that one state, NVE production
runs with the paper scheme and with ``VerletIntegrator`` + constraints. From each run (frames
every ``frame_ps``), with error bars from ``blocks`` contiguous blocks (standard error of the
block means):

* site-site RDFs C1-C1 (CH3-CH3) and C2-C2 (CH2-CH2) (mdtraj);
* translational and rotational temperature (equipartition over OpenMM's degrees of freedom: 3N
  each, the System having no CMMotionRemover);
* the orientational autocorrelation C_1(t) of the principal axis u_1 (the C1-C3 direction);
* the centre-of-mass mean squared displacement and the diffusion coefficient (MSD = 6 D t).

Two figures agree when they differ by less than twice their combined standard error.

Usage: python validation/equilibrium.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import mdtraj
import numpy as np

from omm_axes import analysis
from omm_axes.app.runs import PropaneRun, make_engine, propane_model
from omm_axes.models.propane import PropaneBox, build_propane
from omm_axes.units import BOLTZMANN

RESULTS = Path(__file__).parent / "results"


def equilibrate(
    box: PropaneBox, temperature: float, time_ps: float, platform: str, cutoff: float, switch: float
) -> PropaneBox:
    """The box after ``time_ps`` of Langevin dynamics with constraints (friction 1/ps, 2 fs)."""
    import openmm
    from openmm import unit

    system, _, positions = box.to_openmm(cutoff, switch)
    integrator = openmm.LangevinMiddleIntegrator(temperature * unit.kelvin, 1.0 / unit.picosecond, 0.002)
    integrator.setRandomNumberSeed(1)
    context = openmm.Context(system, integrator, openmm.Platform.getPlatformByName(platform))
    context.setPositions(positions)
    context.setVelocities(box.velocities)
    integrator.step(int(round(time_ps / 0.002)))
    state = context.getState(getPositions=True, getVelocities=True)
    return dataclasses.replace(
        box, positions=state.getPositions(asNumpy=True)._value, velocities=state.getVelocities(asNumpy=True)._value
    )


def production(
    box: PropaneBox,
    integrator: str,
    time_ps: float,
    frame_ps: float,
    platform: str,
    cutoff: float,
    switch: float,
    dt_fs: float = 2.1,
) -> dict:
    """NVE from ``box``; returns frames (positions, nm) and per-frame translational/rotational kinetic energy."""
    settings = PropaneRun(
        cells=round((box.n_molecules / 2) ** (1 / 3)),
        platform=platform,
        integrator=integrator,
        cutoff=cutoff,
        switch_distance=switch,
        timestep_fs=dt_fs,
        steps=1,
    )
    engine = make_engine(settings, propane_model(box, settings))
    interval = max(1, round(frame_ps * 1000 / dt_fs))
    frames, translational, rotational, total = [], [], [], []
    for _ in range(int(round(time_ps / (interval * dt_fs * 1e-3)))):
        engine.step(interval)
        row = engine.observe()
        positions, _ = engine.positions_velocities()
        frames.append(positions.astype(np.float32))
        translational.append(row["kinetic_translational"])
        rotational.append(row["kinetic_rotational"])
        total.append(row["total"])
    return {
        "xyz": np.array(frames),
        "frame_ps": interval * dt_fs * 1e-3,
        "kinetic_translational": np.array(translational),
        "kinetic_rotational": np.array(rotational),
        "total": np.array(total),
    }


def _block_mean(values: np.ndarray, blocks: int) -> tuple[float, float]:
    means = np.array([chunk.mean() for chunk in np.array_split(np.asarray(values), blocks)])
    return float(means.mean()), float(means.std(ddof=1) / np.sqrt(blocks)) if blocks > 1 else 0.0


def properties(box: PropaneBox, run: dict, blocks: int) -> dict:
    """RDFs, temperatures, orientational correlation and diffusion, with block errors."""
    topology = mdtraj.Topology.from_openmm(box.to_topology())
    n_frames = run["xyz"].shape[0]
    trajectory = mdtraj.Trajectory(
        run["xyz"],
        topology,
        time=np.arange(n_frames) * run["frame_ps"],
        unitcell_lengths=np.tile(box.box, (n_frames, 1)),
        unitcell_angles=np.full((n_frames, 3), 90.0),
    )
    n = box.n_molecules
    result: dict = {"frames": n_frames, "frame_ps": run["frame_ps"]}
    half_box = float(box.box.min()) / 2
    for pair in ("C1-C1", "C2-C2"):
        r, g, error = analysis.compute_site_rdf(
            trajectory, pair, r_range=(0.0, min(1.2, half_box)), n_bins=60, n_blocks=blocks
        )
        result[f"rdf_{pair}"] = {
            "r_nm": r.tolist(),
            "g": g.tolist(),
            "g_err": None if error is None else error.tolist(),
        }
    t_trans = 2 * run["kinetic_translational"] / (3 * n * BOLTZMANN)
    t_rot = 2 * run["kinetic_rotational"] / (3 * n * BOLTZMANN)
    result["temperature_translational_K"] = _block_mean(t_trans, blocks)
    result["temperature_rotational_K"] = _block_mean(t_rot, blocks)
    result["energy_relative_range"] = float(np.ptp(run["total"]) / abs(run["total"].mean()))
    masses = box.model.site_masses()
    block_frames = n_frames // blocks
    correlations, diffusion = [], []
    for b in range(blocks):
        part = trajectory[b * block_frames : (b + 1) * block_frames]
        lags, c1 = analysis.compute_orientational_autocorrelation(
            part, axis=0, order=1, masses=masses, max_lag=block_frames // 2, timestep=run["frame_ps"]
        )
        correlations.append(c1)
        lags_msd, msd = analysis.compute_msd(part, masses=masses, max_lag=block_frames // 2, timestep=run["frame_ps"])
        diffusion.append(analysis.compute_diffusion_coefficient(lags_msd, msd)[0])
    correlations = np.array(correlations)
    result["orientational_c1"] = {
        "lag_ps": lags.tolist(),
        "c1": correlations.mean(axis=0).tolist(),
        "c1_err": (correlations.std(axis=0, ddof=1) / np.sqrt(blocks)).tolist() if blocks > 1 else None,
    }
    result["diffusion_nm2_per_ps"] = _block_mean(np.array(diffusion), blocks)
    return result


def agreement(first: dict, second: dict) -> dict:
    """For each scalar figure, the difference over its combined standard error, and whether it is < 2."""
    verdicts = {}
    for key in ("temperature_translational_K", "temperature_rotational_K", "diffusion_nm2_per_ps"):
        (a, ea), (b, eb) = first[key], second[key]
        z = abs(a - b) / max(np.hypot(ea, eb), 1e-300)
        verdicts[key] = {"difference": a - b, "sigmas": float(z), "agree": bool(z < 2.0)}
    for key in ("rdf_C1-C1", "rdf_C2-C2"):
        g1, g2 = np.array(first[key]["g"]), np.array(second[key]["g"])
        e1, e2 = np.array(first[key]["g_err"]), np.array(second[key]["g_err"])
        z = np.abs(g1 - g2) / np.maximum(np.hypot(e1, e2), 1e-12)
        significant = g1 + g2 > 0.2  # ignore the empty core
        fraction = float(np.mean(z[significant] < 2.0))
        verdicts[key] = {"fraction_of_bins_within_2_sigma": fraction, "agree": fraction >= 0.9}
    c1, c2 = np.array(first["orientational_c1"]["c1"]), np.array(second["orientational_c1"]["c1"])
    e1, e2 = np.array(first["orientational_c1"]["c1_err"]), np.array(second["orientational_c1"]["c1_err"])
    fraction = float(np.mean(np.abs(c1 - c2) / np.maximum(np.hypot(e1, e2), 1e-12) < 2.0))
    verdicts["orientational_c1"] = {"fraction_of_lags_within_2_sigma": fraction, "agree": fraction >= 0.9}
    return verdicts


def plot(report: dict, output: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for name, props in report["runs"].items():
        rdf = props["rdf_C1-C1"]
        axes[0].errorbar(rdf["r_nm"], rdf["g"], yerr=rdf["g_err"], lw=1, capsize=1.5, label=name)
        c1 = props["orientational_c1"]
        axes[1].errorbar(c1["lag_ps"], c1["c1"], yerr=c1["c1_err"], lw=1, capsize=1.5, label=name)
    axes[0].set_xlabel("r (nm)")
    axes[0].set_ylabel("g(r), C1-C1 (CH3-CH3)")
    axes[1].set_xlabel("lag (ps)")
    axes[1].set_ylabel("C_1(t) of the axis u_1")
    names = list(report["runs"])
    for i, key in enumerate(("temperature_translational_K", "temperature_rotational_K")):
        values = [report["runs"][n][key] for n in names]
        axes[2].errorbar(
            np.arange(len(names)) + 0.1 * i,
            [v[0] for v in values],
            yerr=[v[1] for v in values],
            fmt="o",
            capsize=3,
            label=key.split("_")[1],
        )
    axes[2].set_xticks(range(len(names)), names)
    axes[2].set_ylabel("temperature (K)")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    figure.suptitle(f"NVE after Langevin equilibration, {report['molecules']} molecules")
    figure.tight_layout()
    figure.savefig(output / "equilibrium.png", dpi=120)
    plt.close(figure)
    return "equilibrium.png"


def run(quick: bool = False, platform: str = "CPU") -> dict:
    """Full: 2000 molecules, 20 ps equilibration, 100 ps production each; quick: 16 molecules, short."""
    cells, equilibration_ps, production_ps, frame_ps, blocks = (
        (2, 2.0, 4.0, 0.05, 4) if quick else (10, 20.0, 100.0, 0.5, 5)
    )
    cutoff, switch, temperature = 0.9, 0.6, 300.0
    box = equilibrate(
        build_propane(cells, temperature, seed=0), temperature, equilibration_ps, platform, cutoff, switch
    )
    report = {
        "molecules": box.n_molecules,
        "platform": platform,
        "temperature_K": temperature,
        "blocks": blocks,
        "equilibration_ps": equilibration_ps,
        "production_ps": production_ps,
        "runs": {},
    }
    for integrator in ("paper", "verlet"):
        trajectory = production(box, integrator, production_ps, frame_ps, platform, cutoff, switch)
        report["runs"][integrator] = properties(box, trajectory, blocks)
    report["agreement"] = agreement(report["runs"]["paper"], report["runs"]["verlet"])
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Equilibrium properties: paper scheme vs Verlet + constraints.")
    parser.add_argument("--quick", action="store_true", help="16 molecules, short runs")
    parser.add_argument("--platform", default="CPU")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    report = run(args.quick, args.platform)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / "equilibrium.json").write_text(json.dumps(report, indent=2))
    figure = plot(report, args.output)
    for key, verdict in report["agreement"].items():
        print(f"{key}: {'agree' if verdict['agree'] else 'DISAGREE'} {verdict}")
    print(f"wrote {args.output / 'equilibrium.json'} and {figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
