"""omm-axes run in NVT and NPT: the thermostatted engines, their options and their refusals."""

from __future__ import annotations

import json

import mdtraj
import numpy as np
import openmm
import pytest

from omm_axes.app.cli import main
from omm_axes.app.runs import PropaneRun, run_propane


@pytest.mark.parametrize(
    "changes",
    [
        {"platform": "numpy", "thermostat": "langevin"},
        {"platform": "numpy", "thermostat": "csvr", "friction": 20.0},
        {"platform": "Reference", "thermostat": "langevin"},
        {"platform": "Reference", "integrator": "verlet"},
    ],
)
def test_nvt_runs_hold_the_bath_temperature(changes):
    # 16 molecules started at the bath's 400 K (without a bath the lattice start drifts by tens of K:
    # the README's NVE run goes from 300 K to 370 K) with friction 10-20/ps: the mean
    # over the second half of 2 ps is near 400 K. 96 dof, T relaxes in ~0.1 ps, ~25 independent samples
    # of 14% spread: standard error ~3%; the bound 12% is 4 of those.
    settings = PropaneRun(
        temperature=400.0,
        ensemble="nvt",
        integrator=changes.pop("integrator", "splitting"),
        friction=changes.pop("friction", 10.0),
        timestep_fs=4.0,
        steps=500,
        report_interval=5,
        **changes,
    )
    result = run_propane(settings)
    second_half = result.energies["temperature"][len(result.energies["temperature"]) // 2 :]
    assert np.mean(second_half) == pytest.approx(400.0, rel=0.12)
    # The statistics leave out the stated equilibration (a fifth of the steps by default) and give block errors.
    statistics = result.statistics
    assert statistics["equilibration_steps"] == 100 and statistics["statistics_from_step"] == 100
    after = result.energies["temperature"][1:][np.arange(5, 501, 5) >= 100]
    assert statistics["statistics_samples"] == after.size == 81
    assert statistics["temperature_mean"] == pytest.approx(np.mean(after))
    assert 0 < statistics["temperature_error"] < 0.12 * 400.0
    assert statistics["temperature_translational_mean"] > 0 and statistics["temperature_rotational_mean"] > 0
    assert "energy_variation_percent" not in statistics  # energy conservation means nothing under a thermostat


def test_thermostatted_numpy_run_is_reproducible_and_follows_the_seed():
    settings = PropaneRun(ensemble="nvt", integrator="splitting", steps=40, report_interval=10, timestep_fs=4.0)
    first, again = run_propane(settings), run_propane(settings)
    np.testing.assert_array_equal(first.energies["total"], again.energies["total"])
    other = run_propane(PropaneRun(**{**settings.__dict__, "seed": 5}))
    assert not np.array_equal(first.energies["total"][1:], other.energies["total"][1:])


def test_cli_nvt_prints_the_temperatures_and_records_the_ensemble(tmp_path, capsys):
    folder = tmp_path / "nvt"
    arguments = ["run", "--ensemble", "nvt", "--thermostat", "csvr", "--friction", "10", "--steps", "20"]
    assert main([*arguments, "--output", str(folder)]) == 0
    printed = capsys.readouterr().out
    assert "splitting (lagrangian)" in printed and "NVT at 300 K (csvr, friction 10/ps)" in printed
    assert "mean temperature" in printed and "rotational" in printed
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["settings"]["ensemble"] == "nvt" and summary["settings"]["thermostat"] == "csvr"


def test_cli_npt_with_openmm_langevin_and_barostat(capsys):
    arguments = ["run", "--ensemble", "npt", "--integrator", "verlet", "--platform", "Reference", "--steps", "30"]
    assert main([*arguments, "--pressure", "100"]) == 0
    assert "LangevinMiddleIntegrator + constraints, NPT at 300 K (1/ps) and 100 bar (MonteCarloBarostat)" in (
        capsys.readouterr().out
    )


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["--ensemble", "nvx"], "unknown ensemble 'nvx'"),
        (["--ensemble", "nvt", "--thermostat", "nose"], "unknown thermostat 'nose'"),
        (["--ensemble", "nvt", "--friction", "0"], "--friction must be positive"),
        (["--thermostat", "csvr", "--friction", "5"], "--thermostat and --friction apply to --ensemble nvt or npt"),
        (["--ensemble", "nvt", "--integrator", "paper"], "use --integrator splitting"),
        (["--ensemble", "npt"], "--ensemble npt needs OpenMM's MonteCarloBarostat"),
        (["--pressure", "10"], "--pressure applies to --ensemble npt"),
        (
            ["--ensemble", "nvt", "--integrator", "verlet", "--platform", "Reference", "--thermostat", "csvr"],
            "use --thermostat langevin",
        ),
    ],
)
def test_bad_ensemble_options_get_one_line_errors(arguments, message, capsys):
    assert main(["run", "--steps", "5", *arguments]) == 2
    error = capsys.readouterr().err.strip()
    assert message in error and "\n" not in error and "Traceback" not in error


@pytest.mark.parametrize("platform, thermostat", [("numpy", "langevin"), ("Reference", "csvr")])
def test_an_interrupted_nvt_run_resumes_bit_identically(tmp_path, monkeypatch, platform, thermostat):
    # The thermostat's draws are keyed by its seed (from --seed) and the step count, both restored,
    # so the resumed run's energies.csv is byte for byte that of an uninterrupted run.
    import omm_axes.app.runs as runs

    arguments = ["run", "--cells", "1", "--cutoff", "0.45", "--switch-distance", "0.3", "--report-interval", "10"]
    arguments += ["--ensemble", "nvt", "--thermostat", thermostat, "--friction", "5", "--platform", platform]
    arguments += ["--steps", "60", "--timestep", "4"]
    original = runs._save_checkpoint

    def interrupt_after_saving(*args):
        original(*args)
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "_save_checkpoint", interrupt_after_saving)
    assert main([*arguments, "--checkpoint-interval", "30", "--output", str(tmp_path / "run")]) == 130
    monkeypatch.setattr(runs, "_save_checkpoint", original)
    partial = tmp_path / "run.incomplete"
    assert main(["run", "--resume", str(partial)]) == 0
    assert main([*arguments, "--output", str(tmp_path / "whole")]) == 0
    resumed, whole = (tmp_path / name / "energies.csv" for name in ("run", "whole"))
    assert resumed.read_bytes() == whole.read_bytes()
    assert resumed.read_text().count("\n") == 8  # header + steps 0, 10, ..., 60


def test_add_barostat_puts_openmm_barostat_with_the_ensemble_settings_into_npt_systems():
    import openmm

    from omm_axes.app.engines import Ensemble, add_barostat

    system = openmm.System()
    add_barostat(system, Ensemble("npt", temperature=310.0, pressure=50.0, seed=3))
    add_barostat(system, Ensemble("nvt"))  # no barostat outside NPT
    (barostat,) = system.getForces()
    assert isinstance(barostat, openmm.MonteCarloBarostat)
    assert barostat.getDefaultPressure().value_in_unit(openmm.unit.bar) == 50.0
    assert barostat.getDefaultTemperature().value_in_unit(openmm.unit.kelvin) == 310.0
    assert barostat.getRandomNumberSeed() == 3


def test_principal_axis_npt_runs_with_the_barostat():
    settings = PropaneRun(platform="Reference", integrator="splitting", ensemble="npt", pressure=100.0, steps=40)
    result = run_propane(settings)
    assert result.statistics["temperature_mean"] > 0


def test_npt_trajectory_frames_carry_the_box_of_their_step(tmp_path):
    # The barostat changes the box; each DCD frame must carry the box of its own step (not the start's),
    # with every molecule's centre wrapped into that frame's box.
    settings = PropaneRun(
        platform="Reference", integrator="splitting", ensemble="npt", pressure=5000.0, steps=200, report_interval=25
    )
    folder = tmp_path / "npt"
    run_propane(settings, output=folder)
    traj = mdtraj.load(str(folder / "trajectory.dcd"), top=str(folder / "topology.pdb"))
    edges = traj.unitcell_lengths
    assert len(np.unique(np.round(edges[:, 0], 5))) > 1  # at 5000 bar the box moves within 200 steps
    assert np.allclose(edges[:, 0], edges[:, 1]) and np.allclose(edges[:, 0], edges[:, 2])  # isotropic moves
    system = openmm.XmlSerializer.deserialize((folder / "system.xml").read_text())
    masses = np.array([system.getParticleMass(i)._value for i in range(system.getNumParticles())]).reshape(-1, 3)
    sites = traj.xyz.reshape(traj.n_frames, -1, 3, 3)  # propane: 3 sites per molecule
    centres = (masses[None, :, :, None] * sites).sum(axis=2) / masses.sum(axis=1)[None, :, None]
    assert np.all(centres >= -1e-5) and np.all(centres < edges[:, None, :] + 1e-5)
