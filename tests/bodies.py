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
