"""Rigid bodies of every kind and random rigid motions, shared by the tests."""

from __future__ import annotations

import numpy as np

from omm_axes import RigidBody


def _propane_like() -> tuple[np.ndarray, np.ndarray]:
    angle = np.radians(109.47)
    positions = np.array([[0.153, 0.0, 0.0], [0.0, 0.0, 0.0], [0.153 * np.cos(angle), 0.153 * np.sin(angle), 0.0]])
    return np.array([15.035, 14.027, 15.035]), positions


def _symmetric_top() -> tuple[np.ndarray, np.ndarray]:
    # Three equal masses on a ring around an apex: a prolate pyramid with two equal moments.
    ring = 0.1 * np.array([[np.cos(a), np.sin(a), 0.0] for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)])
    return np.array([1.0, 1.0, 1.0, 14.0]), np.vstack([ring, [0.0, 0.0, 0.04]])


#: Site sets of each body kind: name -> (masses, positions, expected kind).
BODY_SITES = {
    "linear2": (np.array([12.0, 16.0]), np.array([[0.0, 0.0, 0.0], [0.11, 0.02, -0.03]]), "linear"),
    "linear3": (
        np.array([16.0, 12.0, 16.0]),
        np.array([[-0.116, 0, 0], [0.0, 0, 0], [0.116, 0, 0]])
        @ np.array([[0.6, 0.8, 0.0], [-0.8, 0.6, 0.0], [0.0, 0.0, 1.0]]),
        "linear",
    ),
    "planar": (*_propane_like(), "planar"),
    "spatial": (
        np.array([1.0, 2.0, 3.0, 4.0]),
        np.array([[0.0, 0.0, 0.0], [0.12, 0.01, 0.0], [0.02, 0.15, 0.01], [0.03, 0.04, 0.11]]),
        "3d",
    ),
    "symmetric_top": (*_symmetric_top(), "3d"),
}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random proper rotation matrix."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def rigid_site_state(body: RigidBody, rng: np.random.Generator, speed: float = 1.0):
    """Random rigid placement and motion of ``body``: (positions, velocities, R, axes, V, omega).

    Built from a rotation and an angular velocity, independently of the package's projection.
    For linear bodies omega is perpendicular to the axis (the spin about it is not a degree of freedom).
    """
    rotation = random_rotation(rng)
    center = rng.normal(size=3)
    relative = (body.site_positions(body.center, body.axes) - body.center) @ rotation.T
    positions = center + relative
    velocity = speed * rng.normal(size=3)
    omega = speed * 10.0 * rng.normal(size=3)
    if body.kind == "linear":
        axis = relative[1] - relative[0]
        axis /= np.linalg.norm(axis)
        omega -= omega.dot(axis) * axis
    velocities = velocity + np.cross(omega, relative)
    return positions, velocities, center, body.axes @ rotation.T, velocity, omega


def mixed_system(**defaults):
    """Propane molecules in a Lennard-Jones field, plus a free point mass and a free linear body.

    Returns ``make(**options)``: a new :class:`~omm_axes.AxisDynamics` of the system at its start,
    built with ``defaults`` updated by ``options`` (``method``, ``timestep``, ``form``, ...).
    """
    from omm_axes import AxisDynamics
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=1, seed=7)
    bodies = box.rigid_bodies() + [RigidBody.point_mass(20.0), RigidBody.from_sites(*BODY_SITES["linear2"][:2])]
    rng = np.random.default_rng(3)
    extra_positions = np.vstack([[[0.2, 0.3, 0.4]], BODY_SITES["linear2"][1] + 0.5])
    positions = np.vstack([box.positions, extra_positions])
    velocities = np.vstack([box.velocities, 0.3 * rng.normal(size=(3, 3))])
    forces = box.lennard_jones(0.45)

    def all_forces(sites):
        energy, site_forces = forces.compute(sites[: box.n_sites])
        return energy, np.vstack([site_forces, np.zeros((3, 3))])

    def make(**options):
        dynamics = AxisDynamics(bodies, all_forces, **{**defaults, **options})
        dynamics.set_site_state(positions, velocities)
        return dynamics

    return make


def checkpoint_round_trip(make, split: int, steps: int = 15):
    """(straight, resumed, saved) of the dynamics ``make()`` builds: ``split + steps`` steps in one go;
    ``split`` steps and a checkpoint ``saved``, restored into a new dynamics that had first gone 3
    steps its own way (a different state and history, all to be replaced), then ``steps`` more."""
    straight = make()
    straight.step(split + steps)
    interrupted = make()
    interrupted.step(split)
    saved = interrupted.checkpoint()
    resumed = make()
    resumed.step(3)
    resumed.restore(saved)
    resumed.step(steps)
    return straight, resumed, saved
