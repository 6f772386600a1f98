"""omm-axes validate --quick runs every part on tiny systems and writes a report with its figures."""

from __future__ import annotations

import json

from omm_axes.app.cli import main


def test_quick_validation_writes_the_report(tmp_path):
    assert main(["validate", "--quick", "--output", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    for section in ("Tables 2 and 3", "Section 3.3", "OpenMM's constraints", "Equilibrium agreement"):
        assert section in report
    for figure in ("section33.png", "compare_energy.png", "compare_divergence.png", "equilibrium.png"):
        assert f"]({figure})" in report and (tmp_path / figure).stat().st_size > 1000
    equilibrium = json.loads((tmp_path / "compare.json").read_text())["equilibrium"]
    assert set(equilibrium["runs"]) == {"paper", "verlet"}
    for run in equilibrium["runs"].values():
        translational, _ = run["temperature_translational_K"]
        assert 200 < translational < 450  # a liquid near the 300 K of the equilibration
    assert set(equilibrium["agreement"]) >= {"temperature_translational_K", "rdf_C1-C1", "orientational_c1"}
