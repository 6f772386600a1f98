"""Section 3.3: a planar rigid body in a potential of its angle, three ways.

The paper shows that the constrained Lagrangian equations (3.24), the Hamiltonian equations
(3.27) and the generalized-coordinate equation (3.26) describe the same motion of a 2-D rigid
body with axes u_1 = (cos w, sin w), u_2 = (-sin w, cos w). Here the potential is

    phi = -a u_1.e_1 - b (u_2.e_1)^2 = -a cos(w) - b sin(w)^2,

so F_1 = -dphi/du_1 = a e_1 and F_2 = -dphi/du_2 = 2 b (u_2.e_1) e_1. The two axis forms are
integrated with the package's RK5 and section-4 correction in d = 2; the angle equation
(lambda_1 + lambda_2) w'' = F_1.u_2 - F_2.u_1 with SciPy's DOP853 at tight tolerances, an
independent solver. The figure overlays the three angles and plots their differences.

Usage: python validation/section33.py [--t-end 40] [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from omm_axes.core import correction as corr
from omm_axes.core import equations as eq
from omm_axes.core.schemes import RK5, RungeKutta

RESULTS = Path(__file__).parent / "results"
LAMBDAS = np.array([0.7, 0.3])  # dalton nm^2
A_FIELD, B_FIELD = 2.0, 1.5  # kJ/mol


def axis_forces(axes: NDArray) -> NDArray:
    """F_k = -dphi/du_k for axes of shape (1, 2, 2)."""
    forces = np.zeros_like(axes)
    forces[:, 0, 0] = A_FIELD
    forces[:, 1, 0] = 2 * B_FIELD * axes[:, 1, 0]
    return forces


def angle_acceleration(theta: float) -> float:
    """w'' from (3.26): (F_1.u_2 - F_2.u_1) / (lambda_1 + lambda_2) = -dphi/dw / (lambda_1 + lambda_2)."""
    return (-A_FIELD * np.sin(theta) + 2 * B_FIELD * np.sin(theta) * np.cos(theta)) / LAMBDAS.sum()


def integrate_axes(form: str, theta0: float, omega0: float, h: float, t_end: float) -> NDArray:
    """Angle w(t) at t = 0, h, 2h, ... from the Lagrangian (3.24) or Hamiltonian (3.27) axis equations."""
    lambdas, dynamical = LAMBDAS[None], np.ones((1, 2), dtype=bool)
    axes = np.array([[[np.cos(theta0), np.sin(theta0)], [-np.sin(theta0), np.cos(theta0)]]])
    velocity = omega0 * np.array([[[-np.sin(theta0), np.cos(theta0)], [-np.cos(theta0), -np.sin(theta0)]]])
    second = velocity if form == "lagrangian" else eq.momenta_from_velocities(velocity, lambdas)

    def derivative(y):
        u, s = y[:4].reshape(1, 2, 2), y[4:].reshape(1, 2, 2)
        if form == "lagrangian":
            acceleration = eq.lagrangian_axes_acceleration(u, s, lambdas, axis_forces(u), dynamical)
            return np.concatenate([s.ravel(), acceleration.ravel()])
        rates = eq.hamiltonian_rates(u, s, lambdas, axis_forces(u), dynamical)
        return np.concatenate([r.ravel() for r in rates])

    scheme = RungeKutta(RK5, h)
    y = np.concatenate([axes.ravel(), second.ravel()])
    angles = [theta0]
    for _ in range(int(round(t_end / h))):
        y = scheme.advance(derivative, y)
        u, s = y[:4].reshape(1, 2, 2), y[4:].reshape(1, 2, 2)
        u = corr.correct_axes_to_round_off(u, dynamical)
        if form == "lagrangian":
            s = corr.correct_axes_velocity(u, s, dynamical)
        y = np.concatenate([u.ravel(), s.ravel()])
        angles.append(np.arctan2(u[0, 0, 1], u[0, 0, 0]))
    return np.unwrap(angles)


def generalized_solution(theta0: float, omega0: float, times: NDArray) -> NDArray:
    """w(t) from (3.26) with DOP853 (rtol = atol = 1e-13)."""
    solution = solve_ivp(
        lambda t, z: [z[1], angle_acceleration(z[0])],
        (times[0], times[-1]),
        [theta0, omega0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        t_eval=times,
    )
    if not solution.success:
        raise RuntimeError(f"reference solution failed: {solution.message}")
    return solution.y[0]


def compare(theta0: float = 0.3, omega0: float = 1.0, h: float = 0.005, t_end: float = 40.0) -> dict:
    """The three solutions on one time grid and their largest differences (rad)."""
    times = np.arange(int(round(t_end / h)) + 1) * h
    reference = generalized_solution(theta0, omega0, times)
    lagrangian = integrate_axes("lagrangian", theta0, omega0, h, t_end)
    hamiltonian = integrate_axes("hamiltonian", theta0, omega0, h, t_end)
    return {
        "times": times,
        "generalized": reference,
        "lagrangian": lagrangian,
        "hamiltonian": hamiltonian,
        "max_difference_lagrangian_generalized": float(np.abs(lagrangian - reference).max()),
        "max_difference_hamiltonian_generalized": float(np.abs(hamiltonian - reference).max()),
        "max_difference_lagrangian_hamiltonian": float(np.abs(lagrangian - hamiltonian).max()),
        "settings": {
            "theta0_rad": theta0,
            "omega0_rad_per_ps": omega0,
            "rk5_step_ps": h,
            "t_end_ps": t_end,
            "lambdas": LAMBDAS.tolist(),
            "a": A_FIELD,
            "b": B_FIELD,
        },
    }


def plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result["times"]
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True, height_ratios=(2, 1))
    top.plot(t, result["generalized"], lw=3, color="0.7", label="generalized coordinate (3.26), DOP853")
    top.plot(t, result["lagrangian"], lw=1.2, label="Lagrangian axes (3.24), RK5")
    top.plot(t, result["hamiltonian"], lw=1.0, ls="--", label="Hamiltonian axes (3.27), RK5")
    top.set_ylabel("angle w (rad)")
    top.legend(loc="upper right", fontsize=8)
    for key, label in (("lagrangian", "Lagrangian - generalized"), ("hamiltonian", "Hamiltonian - generalized")):
        bottom.semilogy(t[1:], np.abs(result[key] - result["generalized"])[1:] + 1e-18, lw=0.8, label=label)
    bottom.set_xlabel("time (ps)")
    bottom.set_ylabel("|difference| (rad)")
    bottom.legend(fontsize=8)
    top.set_title("Section 3.3: a planar rigid body in a potential of its angle")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write(output: Path, t_end: float = 40.0) -> int:
    """Solve the example over ``t_end`` ps and write section33.png, section33.json and section33.md into ``output``."""
    result = compare(t_end=t_end)
    output.mkdir(parents=True, exist_ok=True)
    plot(result, output / "section33.png")
    summary = {key: value for key, value in result.items() if not isinstance(value, np.ndarray)}
    (output / "section33.json").write_text(json.dumps(summary, indent=2))
    rows = [
        ("Lagrangian (3.24) vs generalized coordinate (3.26)", "max_difference_lagrangian_generalized"),
        ("Hamiltonian (3.27) vs generalized coordinate (3.26)", "max_difference_hamiltonian_generalized"),
        ("Lagrangian vs Hamiltonian", "max_difference_lagrangian_hamiltonian"),
    ]
    table = "| pair of solutions | max abs difference (rad) |\n|---|---|\n"
    table += "".join(f"| {label} | {summary[key]:.2e} |\n" for label, key in rows)
    (output / "section33.md").write_text(table)
    print(table)
    print(f"wrote {output / 'section33.png'}, section33.json and section33.md")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Section 3.3: three solutions of a 2-D rigid body.")
    parser.add_argument("--output", type=Path, default=RESULTS)
    parser.add_argument("--t-end", type=float, default=40.0, help="length of the run, ps")
    args = parser.parse_args(argv)
    return write(args.output, args.t_end)


if __name__ == "__main__":
    raise SystemExit(main())
