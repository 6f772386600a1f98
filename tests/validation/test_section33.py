"""The section 3.3 example (``validation`` run), solved three ways, and what its script measured."""

from __future__ import annotations

import json

import numpy as np
from omm_axes_validation import section33


def test_section33_script_writes_agreeing_solutions(validation):
    summary = json.loads((validation.folder / "section33.json").read_text())
    for key in ("lagrangian_generalized", "hamiltonian_generalized", "lagrangian_hamiltonian"):
        assert summary[f"max_difference_{key}"] < 1e-9
    assert (validation.folder / "section33.png").stat().st_size > 1000
    assert "Lagrangian (3.24) vs generalized coordinate (3.26)" in (validation.folder / "section33.md").read_text()


def test_section33_generalized_solution_is_the_pendulum_of_its_potential():
    """Its reference obeys (lambda_1 + lambda_2) w'' = -dphi/dw for phi = -a cos w - b sin^2 w: energy is conserved."""
    times = np.linspace(0.0, 5.0, 501)
    theta = section33.generalized_solution(0.3, 1.0, times)
    omega = np.gradient(theta, times, edge_order=2)
    energy = 0.5 * section33.LAMBDAS.sum() * omega**2 - section33.A_FIELD * np.cos(theta)
    energy -= section33.B_FIELD * np.sin(theta) ** 2
    assert np.ptp(energy[5:-5]) < 1e-3 * abs(energy.mean())
