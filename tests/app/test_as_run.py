"""What the command line says and keeps is what ran: the ensemble from the System, the settings read from the Context,
NPT's volume and density, and a water box that reaches its temperature."""

from __future__ import annotations

import csv
import json
import sys

import mdtraj
import numpy as np
import openmm
import pytest

from omm_axes.app.cli import main
from omm_axes.models.propane import build_propane

GAS_CONSTANT = openmm.unit.MOLAR_GAS_CONSTANT_R.value_in_unit(openmm.unit.kilojoule_per_mole / openmm.unit.kelvin)


def _write_system(folder, *forces):
    """16 propane molecules with a 0.8 nm unswitched cutoff (not the propane defaults), with ``forces`` added."""
    box = build_propane(2, 300.0, seed=3)
    system, _, positions = box.to_openmm(0.8, None)
    for force in forces:
        system.addForce(force)
    context = openmm.Context(system, openmm.VerletIntegrator(1e-3), openmm.Platform.getPlatformByName("Reference"))
    context.setPositions(positions)
    context.setVelocities(box.velocities)
    (folder / "system.xml").write_text(openmm.XmlSerializer.serialize(system))
    state = context.getState(getPositions=True, getVelocities=True)
    (folder / "state.xml").write_text(openmm.XmlSerializer.serialize(state))
    return ["run", "--system", str(folder / "system.xml"), "--state", str(folder / "state.xml")]


def _barostat(pressure=100.0, temperature=300.0):
    barostat = openmm.MonteCarloBarostat(pressure, temperature, 10)
    barostat.setRandomNumberSeed(7)
    return barostat


def _summary(folder):
    return json.loads((folder / "summary.json").read_text())


def _rows(folder):
    with open(folder / "energies.csv") as stream:
        return list(csv.DictReader(stream))


def test_a_barostat_in_the_system_makes_the_run_npt(tmp_path, capsys):
    arguments = _write_system(tmp_path, _barostat())
    folder = tmp_path / "run"
    assert main([*arguments, "--platform", "Reference", "--steps", "40", "--output", str(folder)]) == 0
    printed = capsys.readouterr().out
    assert "NPT at 300 K" in printed and "100 bar" in printed and "the System's MonteCarloBarostat" in printed
    assert "energy variation" not in printed  # NVE's figures mean nothing here
    summary = _summary(folder)
    assert (summary["ensemble"], summary["ensemble_from"]) == ("npt", "the System's MonteCarloBarostat")
    assert summary["settings"]["pressure"] == 100.0 and summary["settings"]["integrator"] == "splitting"
    barostats = [force for force in summary["as_run"]["forces"] if force["force"] == "MonteCarloBarostat"]
    assert barostats == [
        {"force": "MonteCarloBarostat", "pressure_bar": 100.0, "temperature_K": 300.0, "frequency_steps": 10}
    ]  # the System's own, and no second one
    assert summary["as_run"]["integrator"]["integrator"] == "AxisLangevinIntegrator"
    assert "volume_nm3_mean" in summary and "energy_variation_percent" not in summary


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--ensemble", "nve"], "--ensemble nve contradicts the System, whose MonteCarloBarostat makes the run NPT"),
        (["--ensemble", "nvt"], "give --ensemble npt (or none), or remove the MonteCarloBarostat from the System"),
        (["--pressure", "5"], "--pressure 5 bar differs from the 100 bar of the System's MonteCarloBarostat"),
        (
            ["--temperature", "310"],
            "MonteCarloBarostat is at 300 K but --temperature is 310 K: give --temperature 300",
        ),
        (["--cutoff", "1.0"], "--cutoff: propane options; a --system run takes its forces and size from the System"),
    ],
)
def test_what_contradicts_the_system_is_refused_in_one_line(tmp_path, capsys, extra, message):
    arguments = _write_system(tmp_path, _barostat())
    assert main([*arguments, "--platform", "Reference", "--steps", "10", *extra]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1


def test_an_andersen_thermostat_in_the_system_makes_the_run_nvt_with_it_alone(tmp_path, capsys):
    arguments = _write_system(tmp_path, openmm.AndersenThermostat(300.0, 5.0))
    folder = tmp_path / "run"
    assert main([*arguments, "--platform", "Reference", "--steps", "40", "--output", str(folder)]) == 0
    assert "NVT at 300 K (the System's AndersenThermostat, 5/ps)" in capsys.readouterr().out
    summary = _summary(folder)
    assert summary["ensemble"] == "nvt" and summary["settings"]["thermostat"] == "andersen"
    integrator = summary["as_run"]["integrator"]
    assert (integrator["integrator"], integrator["method"]) == ("AxisIntegrator", "splitting")  # no thermostat on top
    assert "temperature_error" in summary
    assert main([*arguments, "--platform", "Reference", "--steps", "10", "--thermostat", "csvr"]) == 2
    assert "the System's AndersenThermostat is the run's heat bath" in capsys.readouterr().err


def test_summary_records_the_settings_as_run_not_the_propane_defaults(tmp_path):
    arguments = _write_system(tmp_path)
    folder = tmp_path / "run"
    assert main([*arguments, "--platform", "Reference", "--steps", "20", "--output", str(folder)]) == 0
    summary = _summary(folder)
    assert summary["ensemble"] == "nve" and summary["molecules"] == 16
    for option in ("cutoff", "switch_distance", "density", "cells", "molecules", "water", "image_sum"):
        assert option not in summary["settings"]
    as_run = summary["as_run"]
    system = openmm.XmlSerializer.deserialize((tmp_path / "system.xml").read_text())
    (nonbonded,) = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)]
    (recorded,) = [f for f in as_run["forces"] if f["force"] == "NonbondedForce"]
    assert recorded["method"] == "CutoffPeriodic" and recorded["cutoff_nm"] == pytest.approx(0.8)
    assert recorded["cutoff_nm"] == pytest.approx(nonbonded.getCutoffDistance().value_in_unit(openmm.unit.nanometer))
    assert (
        recorded["switch_distance_nm"] is None and as_run["particles"] == 48 and as_run["constraints"] == 48
    )  # three per molecule
    assert (as_run["platform"], as_run["precision"]) == ("Reference", "double")
    vectors = [list(v.value_in_unit(openmm.unit.nanometer)) for v in system.getDefaultPeriodicBoxVectors()]
    np.testing.assert_allclose(as_run["box_vectors_nm"], vectors)
    integrator = as_run["integrator"]
    assert integrator["integrator"] == "AxisIntegrator" and integrator["timestep_ps"] == pytest.approx(0.0021)
    assert (integrator["method"], integrator["form"], integrator["correction"]) == ("paper", "lagrangian", "paper")


def test_npt_writes_volume_and_density_per_report_their_means_and_a_plot(tmp_path):
    folder = tmp_path / "npt"
    arguments = ["run", "--ensemble", "npt", "--platform", "Reference", "--pressure", "5000", "--steps", "200"]
    assert main([*arguments, "--report-interval", "20", "--output", str(folder)]) == 0
    rows = _rows(folder)
    volume = np.array([float(row["volume_nm3"]) for row in rows])
    density = np.array([float(row["density_g_ml"]) for row in rows])
    # Independently: the box of each DCD frame, and the System's masses.
    traj = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    np.testing.assert_allclose(volume, np.prod(traj.unitcell_lengths, axis=1), rtol=1e-6)  # DCD stores float32
    system = openmm.XmlSerializer.deserialize((folder / "system.xml").read_text())
    mass = sum(system.getParticleMass(i).value_in_unit(openmm.unit.dalton) for i in range(system.getNumParticles()))
    grams_per_ml = mass * 1.66053906660e-24 / (volume * 1e-21)
    np.testing.assert_allclose(density, grams_per_ml, rtol=1e-9)
    assert np.ptp(volume) > 0  # at 5000 bar the box moves
    summary = _summary(folder)
    steps = np.array([int(row["step"]) for row in rows])
    after = steps >= summary["equilibration_steps"]
    assert summary["equilibration_steps"] == 40 and after.sum() == summary["statistics_samples"] == 9
    assert summary["volume_nm3_mean"] == pytest.approx(volume[after].mean())
    assert summary["density_g_ml_mean"] == pytest.approx(density[after].mean())
    assert summary["volume_nm3_error"] > 0 and summary["density_g_ml_error"] > 0
    assert summary["plot"] == "npt.png" and (folder / "npt.png").read_bytes()[:4] == b"\x89PNG"


def test_npt_without_matplotlib_says_so_and_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    folder = tmp_path / "npt"
    arguments = ["run", "--ensemble", "npt", "--integrator", "verlet", "--platform", "Reference", "--steps", "20"]
    assert main([*arguments, "--output", str(folder)]) == 0
    captured = capsys.readouterr()
    assert captured.err.strip() == (
        "omm-axes run: matplotlib is not installed, so there is no npt.png: pip install 'omm_axes[plots]'"
    )
    assert not (folder / "npt.png").exists() and _summary(folder)["plot"] is None
    assert "volume_nm3" in _rows(folder)[0]


def test_water_runs_nvt_by_default_and_reaches_the_requested_temperature(tmp_path, capsys):
    # 30 rigid TIP3P waters minimized and started at 300 K fall to ~200 K within 0.1 ps as the structure relaxes
    # (in NVE they stay near 230-240 K). The default is NVT at 300 K, Langevin at 10/ps, with the first fifth left
    # out of the statistics. 177 degrees of freedom: T scatters by sqrt(2/177) = 11 % (32 K) per report; the
    # total energy relaxes in 3 / (2 gamma) = 0.15 ps (water's heat capacity is three times its kinetic part), so
    # the 3.2 ps after equilibration hold at least 16 independent samples (one per 0.2 ps): an error of at most
    # 8 K, and the mean lies within 4 of those (32 K) of 300 K.
    folder = tmp_path / "water"
    arguments = "water --model tip3p --molecules 30 --platform CPU --steps 2000 --report-interval 20".split()
    assert main([*arguments, "--output", str(folder)]) == 0
    rows = _rows(folder)
    after = [float(row["temperature"]) for row in rows if int(row["step"]) >= 400]
    assert abs(np.mean(after) - 300.0) < 32.0
    summary = _summary(folder)
    assert (summary["ensemble"], summary["ensemble_from"]) == ("nvt", "the default of a water box")
    assert summary["settings"]["friction"] == 10.0 and summary["as_run"]["integrator"]["friction_per_ps"] == 10.0
    assert summary["equilibration_steps"] == 400 and summary["temperature_mean"] == pytest.approx(np.mean(after))
    assert "mean temperature" in capsys.readouterr().out


def test_help_says_what_run_does(capsys):
    assert main(["--help"]) == 0
    overview = " ".join(capsys.readouterr().out.split())
    assert "NVE or NVT run of a BCC propane box" not in overview
    assert "NVE, NVT or NPT run of a BCC propane box, or of your own System" in overview
    assert "NVT (default), NPT or NVE run of a box of rigid water" in overview
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "propane: Lennard-Jones cutoff" in text and "OUTPUT.incomplete" in text
    assert "A System's own barostat makes the run npt" in text
