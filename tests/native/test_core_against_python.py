"""The plugin's C++ core (native/core) against the Python core, function by function and over whole runs.

The C++ core is driven through its test library (``native/core/tests/CoreTestLibrary.cpp``) with ctypes;
the library is built here with cmake into a temporary folder (or taken from ``OMM_AXES_CORE_TESTLIB``),
and the module is skipped when neither a build tool nor a built library is available.

Agreement is to 1e-12 relative for single functions (only the order of floating-point sums differs) and
to 1e-12 nm (positions) after 200 steps of each scheme with the force of ``CoreTestForces.h``, written
again here in NumPy. The thermostats draw from one random stream in both languages: Philox4x64-10 keyed
by the seed with the step in the counter (``numpy.random.Philox`` itself on the Python side), normals by
Box-Muller and gamma draws by Marsaglia & Tsang; :class:`PhiloxDraws` puts that stream in place of the
Python core's ``step_generator`` for these tests only. The statistical tests at the end check the C++
draws and thermostats alone, with tolerances derived from the sampling statistics.
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from omm_axes import RigidBody
from omm_axes.core import splitting as sp
from omm_axes.core import thermostats as th
from omm_axes.core.correction import complete_axes
from omm_axes.core.rigidbody import RigidBodySet
from omm_axes.units import BOLTZMANN
from tests.bodies import BODY_SITES, random_rotation

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "native" / "core"
LIBRARY_NAME = "libomm_axes_core_testlib.so"
RELATIVE = 1e-12
#: The test force: tether k (kJ/mol/nm^2), pair amplitude A (kJ/mol), pair width w (nm).
FORCE = (50.0, 20.0, 0.25)
#: The paper scheme's steps in the comparison (ps): Gear's h and the Runge-Kutta start's h0 = h / 4. The
#: test bodies spin fast (up to 36 rad/ps): at h = 2 fs Gear's scheme diverges on them, at 1 fs it is near
#: its stability bound and amplifies round-off in u-dot tenfold every 20 steps (in both languages alike).
PAPER_STEP, PAPER_START_STEP = 0.0005, 0.000125
#: No force at all: free bodies.
FREE = (0.0, 0.0, 0.25)

_double_p = ctypes.POINTER(ctypes.c_double)
_int_p = ctypes.POINTER(ctypes.c_int)
_u64_p = ctypes.POINTER(ctypes.c_uint64)


def _build(folder: Path) -> Path | str:
    """The test library built into ``folder``, or the reason it could not be."""
    cmake = shutil.which("cmake")
    if cmake is None:
        return "cmake is not installed (pip install cmake), so the C++ core's test library cannot be built"
    if shutil.which("g++") is None and shutil.which("c++") is None and shutil.which("clang++") is None:
        return "no C++ compiler (g++) found, so the C++ core's test library cannot be built"
    steps = (
        [cmake, "-S", str(CORE), "-B", str(folder), "-DCMAKE_BUILD_TYPE=Release"],
        [cmake, "--build", str(folder), "--target", "omm_axes_core_testlib", "-j", "2"],
    )
    for command in steps:
        result = subprocess.run(command, capture_output=True, text=True, timeout=300)
        if result.returncode != 0:
            pytest.fail(f"building the C++ core failed: {' '.join(command)}\n{result.stdout}\n{result.stderr}")
    found = sorted(folder.rglob(LIBRARY_NAME))
    return found[0] if found else f"the build made no {LIBRARY_NAME}"


@pytest.fixture(scope="session")
def core_build(tmp_path_factory) -> Path:
    """The C++ core's test library (built here unless ``OMM_AXES_CORE_TESTLIB`` names one)."""
    given = os.environ.get("OMM_AXES_CORE_TESTLIB")
    path = Path(given) if given else _build(tmp_path_factory.mktemp("corebuild"))
    if isinstance(path, str):
        pytest.skip(path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("program", ["TestSplittingPhysics", "TestPaperScheme"])
def test_core_physics_programs(core_build, program):
    """The core's own physics checks (the ctest programs of native/core/tests) pass.

    Slow for their compilation (the runs take well under a second); ``ctest`` runs them too.
    """
    if os.environ.get("OMM_AXES_CORE_TESTLIB"):
        pytest.skip("OMM_AXES_CORE_TESTLIB names a library built elsewhere; run ctest in its build folder")
    folder = core_build.parent
    while not (folder / "CMakeCache.txt").exists():
        folder = folder.parent
    build = subprocess.run(
        ["cmake", "--build", str(folder), "--target", program, "-j", "2"], capture_output=True, text=True, timeout=300
    )
    assert build.returncode == 0, build.stdout + build.stderr
    result = subprocess.run([str(next(folder.rglob(program)))], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.fixture(scope="session")
def core(core_build):
    """The C++ core's test library, loaded with ctypes."""
    path = core_build
    lib = ctypes.CDLL(str(path))
    lib.oac_last_error.restype = ctypes.c_char_p
    lib.oac_kinetic_energy.restype = ctypes.c_double
    lib.oac_csvr_scale.restype = ctypes.c_double
    lib.oac_csvr_scale.argtypes = [ctypes.c_double, ctypes.c_double, ctypes.c_int, ctypes.c_double]
    lib.oac_csvr_scale.argtypes += [ctypes.c_double, ctypes.c_uint64, ctypes.c_uint64]
    lib.oac_body_normals.argtypes = [ctypes.c_uint64, ctypes.c_uint64, ctypes.c_int, _double_p]
    lib.oac_stream.argtypes = [ctypes.c_uint64, ctypes.c_uint64, ctypes.c_uint64, ctypes.c_int, ctypes.c_double]
    lib.oac_stream.argtypes += [ctypes.c_int, _double_p, _u64_p]
    lib.oac_run.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double, _double_p, _double_p, ctypes.c_uint64]
    lib.oac_run.argtypes += [ctypes.c_uint64] + [_double_p] * 5
    for name in ("oac_kick", "oac_translate", "oac_rotor_flow"):
        getattr(lib, name).argtypes = None
    return lib


def _p(array: np.ndarray):
    """A ctypes pointer to a C-contiguous array (float64, int32 or uint64), which the caller keeps alive."""
    assert array.flags.c_contiguous
    kind = {np.dtype(np.float64): _double_p, np.dtype(np.int32): _int_p, np.dtype(np.uint64): _u64_p}
    return array.ctypes.data_as(kind[array.dtype])


def _d(value: float) -> ctypes.c_double:
    return ctypes.c_double(value)


# -- bodies of every kind, massless sites included ---------------------------------------------------------


def _bodies() -> list[RigidBody]:
    """Free particles, linear, planar and 3-D bodies, with massless sites on lines, in and off planes."""
    linear2 = RigidBody.from_sites(*BODY_SITES["linear2"][:2])
    linear3 = RigidBody.from_sites(*BODY_SITES["linear3"][:2])
    planar = RigidBody.from_sites(*BODY_SITES["planar"][:2])
    spatial = RigidBody.from_sites(*BODY_SITES["spatial"][:2])
    top = RigidBody.from_sites(*BODY_SITES["symmetric_top"][:2])
    on_line = linear2.center + 0.4 * (linear2.axes[0] * 0.1)
    in_plane = planar.center + 0.03 * planar.axes[0] - 0.02 * planar.axes[1]
    off_plane = planar.center + 0.04 * planar.axes[0] + 0.05 * planar.axes[2]
    return [
        RigidBody.point_mass(20.0),
        linear2.with_massless_sites([on_line]),
        linear3,
        planar,
        planar.with_massless_sites([in_plane]),
        planar.with_massless_sites([off_plane, 2 * planar.center - off_plane]),  # TIP5P-like lone pairs
        spatial,
        spatial.with_massless_sites([spatial.center + np.array([0.01, -0.02, 0.03])]),
        top,
        RigidBody.point_mass(7.0),
    ]


@pytest.fixture(scope="module")
def bodies() -> RigidBodySet:
    return RigidBodySet(_bodies())


def _load(core, bodies: RigidBodySet) -> None:
    starts = np.ascontiguousarray(np.append(bodies.site_start, bodies.n_sites), dtype=np.int32)
    arrays = (
        np.ascontiguousarray(bodies.masses, dtype=float),
        np.ascontiguousarray(bodies.n_axes, dtype=np.int32),
        np.ascontiguousarray(bodies.lambdas, dtype=float),
        starts,
        np.ascontiguousarray(bodies.body_coordinates, dtype=float),
        np.ascontiguousarray(bodies.site_masses, dtype=float),
    )
    if core.oac_set_bodies(bodies.n_bodies, *(_p(a) for a in arrays)) != 0:
        raise ValueError(core.oac_last_error().decode())


@pytest.fixture
def loaded(core, bodies):
    _load(core, bodies)
    return core


def _state(bodies: RigidBodySet, seed: int, speed: float = 1.0):
    """Random (R, P, U, L): right-handed axes, L_1 = 0 for linear bodies, L = 0 for free particles."""
    rng = np.random.default_rng(seed)
    n = bodies.n_bodies
    centers = rng.uniform(-0.4, 0.4, (n, 3))
    momenta = speed * rng.normal(size=(n, 3)) * np.sqrt(bodies.masses)[:, None]
    axes = np.array([body.axes @ random_rotation(rng).T for body in bodies.bodies])
    axes[bodies.n_axes == 0] = np.eye(3)
    angular = speed * rng.normal(size=(n, 3)) * np.sqrt(bodies.moments_of_inertia) * 3.0
    angular[bodies.n_axes == 1, 0] = 0.0
    angular[bodies.n_axes == 0] = 0.0
    return centers, momenta, axes, angular


def _close(actual, expected, relative: float = RELATIVE, scale: float | None = None) -> None:
    """|actual - expected| <= relative * max|expected| (or * scale), elementwise."""
    expected = np.asarray(expected, dtype=float)
    bound = relative * (np.abs(expected).max(initial=0.0) if scale is None else scale)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=max(bound, 1e-300))


# -- the test force, as CoreTestForces.h ---------------------------------------------------------------------


def _site_forces(bodies: RigidBodySet, tether: float, amplitude: float, width: float):
    """f_i = -k r_i + sum_{b(j) != b(i)} (A / w^2) exp(-|r_ij|^2 / (2 w^2)) r_ij."""
    other = bodies.site_body[:, None] != bodies.site_body[None, :]

    def forces(sites: np.ndarray) -> np.ndarray:
        separation = sites[:, None, :] - sites[None, :, :]
        weight = np.where(other, amplitude / width**2 * np.exp(-(separation**2).sum(-1) / (2 * width**2)), 0.0)
        return -tether * sites + np.einsum("ij,ijd->id", weight, separation)

    return forces


# -- geometry --------------------------------------------------------------------------------------------


def test_site_positions_and_velocities(loaded, bodies):
    centers, momenta, axes, angular = _state(bodies, 1)
    sites = np.zeros((bodies.n_sites, 3))
    loaded.oac_site_positions(_p(centers), _p(axes), _p(sites))
    _close(sites, bodies.site_positions(centers, axes))
    # Indexed output: site s written at particle index[s].
    index = np.ascontiguousarray(np.random.default_rng(2).permutation(bodies.n_sites), dtype=np.int32)
    scattered = np.zeros_like(sites)
    loaded.oac_site_positions_indexed(_p(centers), _p(axes), _p(index), _p(scattered))
    _close(scattered[index], sites, relative=0.0)
    rates = np.random.default_rng(3).normal(size=(bodies.n_bodies, 3))
    axes_velocity = sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia)
    velocities = np.zeros_like(sites)
    loaded.oac_site_velocities(_p(rates), _p(np.ascontiguousarray(axes_velocity)), _p(velocities))
    _close(velocities, bodies.site_velocities(rates, axes_velocity))


def test_generalized_forces_and_torques(loaded, bodies):
    centers, _, axes, _ = _state(bodies, 4)
    site_forces = np.random.default_rng(5).normal(size=(bodies.n_sites, 3)) * 30.0
    center_forces, axis_forces = np.zeros((bodies.n_bodies, 3)), np.zeros((bodies.n_bodies, 3, 3))
    loaded.oac_generalized_forces(_p(axes), _p(site_forces), _p(center_forces), _p(axis_forces))
    expected_center, expected_axis = bodies.generalized_forces(site_forces, axes)
    assert bodies.off_plane_bodies.size == 1  # the chain rule through u_3 = u_1 x u_2 is exercised
    _close(center_forces, expected_center)
    _close(axis_forces, expected_axis)
    index = np.ascontiguousarray(np.random.default_rng(6).permutation(bodies.n_sites), dtype=np.int32)
    by_particle = np.zeros_like(site_forces)
    by_particle[index] = site_forces
    center_indexed, axis_indexed = np.zeros_like(center_forces), np.zeros_like(axis_forces)
    loaded.oac_generalized_forces_indexed(_p(axes), _p(by_particle), _p(index), _p(center_indexed), _p(axis_indexed))
    _close(center_indexed, center_forces, relative=0.0)
    _close(axis_indexed, axis_forces, relative=0.0)
    tau = np.zeros((bodies.n_bodies, 3))
    loaded.oac_torques(bodies.n_bodies, _p(axes), _p(axis_forces), _p(tau))
    _close(tau, sp.torques(axes, expected_axis))


def test_complete_axes_and_linear_frame(loaded, bodies):
    _, _, axes, angular = _state(bodies, 7)
    velocity = np.ascontiguousarray(sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia))
    rng = np.random.default_rng(8)
    spoiled = axes + 0.01 * rng.normal(size=axes.shape)
    spoiled[:, 0] = axes[:, 0]
    spoiled[bodies.n_axes >= 2, 1] = axes[bodies.n_axes >= 2, 1]
    spoiled_velocity = velocity + 0.01 * rng.normal(size=velocity.shape)
    expected_axes, expected_velocity = complete_axes(spoiled, bodies.n_axes, spoiled_velocity)
    got_axes, got_velocity = spoiled.copy(), spoiled_velocity.copy()
    loaded.oac_complete_axes(_p(got_axes), _p(got_velocity))
    _close(got_axes, expected_axes)
    _close(got_velocity, expected_velocity)
    # A frame from u_1 alone: complete_axes on a frame whose u_2 is lost takes the least aligned axis.
    lone = np.zeros((bodies.n_bodies, 3, 3))
    lone[:, 0] = axes[:, 0]
    expected, _ = complete_axes(lone, np.ones(bodies.n_bodies, dtype=int))
    got = lone.copy()
    loaded.oac_linear_frame(bodies.n_bodies, _p(got))
    _close(got, expected)


def test_project_site_state(loaded, bodies):
    centers, momenta, axes, angular = _state(bodies, 9)
    positions = bodies.site_positions(centers, axes)
    axes_velocity = sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia)
    velocities = bodies.site_velocities(momenta / bodies.masses[:, None], axes_velocity)
    velocities += 0.05 * np.random.default_rng(10).normal(size=velocities.shape)  # not rigid: projected
    expected_centers, expected_axes, expected_rates, expected_axes_velocity = bodies.project_site_state(
        positions, velocities
    )
    got_centers, got_axes = np.zeros_like(centers), np.zeros_like(axes)
    got_momenta, got_angular = np.zeros_like(momenta), np.zeros_like(angular)
    loaded.oac_project_site_state(
        _p(positions), _p(velocities), _p(got_centers), _p(got_axes), _p(got_momenta), _p(got_angular)
    )
    _close(got_centers, expected_centers)
    dynamical = bodies.n_axes >= 2
    _close(got_axes[dynamical], expected_axes[dynamical], relative=1e-11)
    _close(got_axes[bodies.n_axes == 1, 0], expected_axes[bodies.n_axes == 1, 0], relative=1e-11)
    # The rigid placement is recovered; a linear body's frame is rebuilt from u_1 alone.
    _close(got_axes[bodies.n_axes != 1], axes[bodies.n_axes != 1], relative=1e-11, scale=1.0)
    _close(got_axes[bodies.n_axes == 1, 0], axes[bodies.n_axes == 1, 0], relative=1e-11, scale=1.0)
    _close(got_momenta, expected_rates * bodies.masses[:, None])
    expected_angular = sp.angular_momenta_from_velocities(expected_axes, expected_axes_velocity, bodies.lambdas)
    # A linear body's L_j are components in its frame, whose u_2, u_3 are a choice: compare L in space.
    _close(
        sp.space_angular_momenta(got_axes, got_angular),
        sp.space_angular_momenta(expected_axes, expected_angular),
        relative=1e-11,
    )
    _close(got_angular[bodies.n_axes != 1], expected_angular[bodies.n_axes != 1], relative=1e-11)


# -- velocities, angular momenta, energy -------------------------------------------------------------------


def test_angular_momenta_velocities_and_energy(loaded, bodies):
    centers, momenta, axes, angular = _state(bodies, 11)
    rng = np.random.default_rng(12)
    axes_velocity = np.ascontiguousarray(rng.normal(size=axes.shape))
    got = np.zeros_like(angular)
    loaded.oac_angular_momenta_from_velocities(_p(axes), _p(axes_velocity), _p(got))
    _close(got, sp.angular_momenta_from_velocities(axes, axes_velocity, bodies.lambdas))
    velocity = np.zeros_like(axes)
    loaded.oac_velocities_from_angular_momenta(_p(axes), _p(angular), _p(velocity))
    _close(velocity, sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia))
    state = sp.SplittingState(centers, momenta, axes, angular, np.zeros_like(centers), np.zeros_like(axes))
    energy = loaded.oac_kinetic_energy(_p(momenta), _p(angular))
    assert abs(energy - sp.kinetic_energy(state, bodies).sum()) <= RELATIVE * energy


# -- the sub-flows --------------------------------------------------------------------------------------


def test_kick_translate_rotor_flow(loaded, bodies):
    centers, momenta, axes, angular = _state(bodies, 13)
    rng = np.random.default_rng(14)
    center_forces = rng.normal(size=centers.shape) * 50.0
    _, axis_forces = bodies.generalized_forces(rng.normal(size=(bodies.n_sites, 3)) * 50.0, axes)
    axis_forces = np.ascontiguousarray(axis_forces)
    expected_p, expected_l = sp.kick(momenta, angular, axes, center_forces, axis_forces, bodies, 0.0013)
    got_p, got_l = momenta.copy(), angular.copy()
    loaded.oac_kick(_p(axes), _p(center_forces), _p(axis_forces), _d(0.0013), _p(got_p), _p(got_l))
    _close(got_p, expected_p)
    _close(got_l, expected_l)
    got_r = centers.copy()
    loaded.oac_translate(_d(0.0021), _p(momenta), _p(got_r))
    _close(got_r, sp.translate(centers, momenta, bodies.masses, 0.0021))
    for duration in (0.002, -0.0035, 0.05):
        expected_u, expected_l = sp.rotor_flow(axes, angular, bodies, duration)
        got_u, got_l = axes.copy(), angular.copy()
        loaded.oac_rotor_flow(_d(duration), _p(got_u), _p(got_l))
        _close(got_u, expected_u, scale=1.0)
        _close(got_l, expected_l)


def test_principal_and_linear_rotations(loaded, bodies):
    _, _, axes, angular = _state(bodies, 15)
    rotors = bodies.n_axes >= 2
    u, ell = np.ascontiguousarray(axes[rotors]), np.ascontiguousarray(angular[rotors])
    inertia = np.ascontiguousarray(bodies.moments_of_inertia[rotors])
    for axis in range(3):
        expected_u, expected_l = sp.principal_axis_rotation(u, ell, inertia, axis, 0.0071)
        got_u, got_l = u.copy(), ell.copy()
        loaded.oac_principal_axis_rotation(len(u), _p(inertia), axis, _d(0.0071), _p(got_u), _p(got_l))
        _close(got_u, expected_u, scale=1.0)
        _close(got_l, expected_l)
    linear = bodies.n_axes == 1
    u, ell = np.ascontiguousarray(axes[linear]), np.ascontiguousarray(angular[linear])
    lambdas = np.ascontiguousarray(bodies.lambdas[linear, 0])
    expected = sp.linear_rotor_rotation(u, ell, lambdas, 0.013)
    got = u.copy()
    loaded.oac_linear_rotor_rotation(len(u), _p(lambdas), _p(ell), _d(0.013), _p(got))
    _close(got, expected, scale=1.0)


# -- whole runs -----------------------------------------------------------------------------------------


def _run(
    core, scheme: int, steps: int, timestep: float, state, thermostat=(0.0, 0.0, 0.0, 1.0, 1.0), seed=0, force=FORCE
):
    """``steps`` steps of scheme 0 (NVE), 1 (Langevin) or 2 (CSVR) in C++; (R, P, U, L, (V, K) per step)."""
    centers, momenta, axes, angular = (np.ascontiguousarray(a, dtype=float).copy() for a in state)
    force = np.array(force, dtype=float)
    settings = np.array(thermostat, dtype=float)
    energies = np.zeros((steps, 2))
    status = core.oac_run(
        scheme,
        steps,
        timestep,
        _p(force),
        _p(settings),
        seed,
        0,
        _p(centers),
        _p(momenta),
        _p(axes),
        _p(angular),
        _p(energies),
    )
    if status != 0:
        raise ValueError(core.oac_last_error().decode())
    return centers, momenta, axes, angular, energies


def _python_run(bodies, steps: int, timestep: float, state, thermostat=None):
    generalized = sp.generalized_forces_from_sites(bodies, _site_forces(bodies, *FORCE))
    centers, momenta, axes, angular = (np.array(a, dtype=float) for a in state)
    center_forces, axis_forces = generalized(centers, axes)
    current = sp.SplittingState(centers, momenta, axes, angular, center_forces, axis_forces)
    for step in range(steps):
        if thermostat is None:
            current = sp.splitting_step(current, generalized, bodies, timestep)
        else:
            current = th.thermostatted_step(current, generalized, bodies, timestep, thermostat, step)
    return current


def _compare_runs(got, expected: sp.SplittingState) -> None:
    centers, momenta, axes, angular, _ = got
    np.testing.assert_allclose(centers, expected.centers, rtol=0, atol=1e-12)  # nm
    _close(axes, expected.axes, scale=1.0)
    _close(momenta, expected.center_momenta, relative=1e-11)
    _close(angular, expected.body_angular_momenta, relative=1e-11)


def test_nve_run_matches_python(loaded, bodies):
    state = _state(bodies, 16)
    got = _run(loaded, 0, 200, 0.002, state)
    _compare_runs(got, _python_run(bodies, 200, 0.002, state))
    # The run is not trivial: the bodies moved and the energy is conserved to the splitting's accuracy.
    assert np.abs(got[0] - state[0]).max() > 0.05
    total = got[4].sum(axis=1)
    assert np.ptp(total) < 1e-3 * np.abs(got[4]).max()


class PhiloxDraws:
    """The thermostats' random stream of the C++ core (BodyThermostats.h), in NumPy, as ``step_generator`` gives.

    Langevin: ``standard_normal((n, 3))`` twice returns the translational then the rotational normals of
    each body from its raw words 8 b .. 8 b + 5 of ``Philox(key=seed, counter=[0, step, 0, 0])``, by
    Box-Muller. CSVR: ``standard_normal()`` and ``standard_gamma(shape)`` read the sequential stream of
    ``Philox(key=seed, counter=[0, step, 0, 1])``, Box-Muller normals and Marsaglia-Tsang gamma draws.
    """

    def __init__(self, seed: int, step: int):
        self.seed, self.step = seed, step
        self._body_normals: np.ndarray | None = None
        self._half = 0
        self._stream = np.random.Philox(key=seed, counter=[0, step, 0, 1])
        self._spare: float | None = None

    @staticmethod
    def box_muller(first: np.ndarray, second: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u1 = ((first >> np.uint64(11)) + np.uint64(1)).astype(float) * 2.0**-53
        u2 = (second >> np.uint64(11)).astype(float) * 2.0**-53
        radius = np.sqrt(-2.0 * np.log(u1))
        angle = 6.283185307179586 * u2
        return radius * np.cos(angle), radius * np.sin(angle)

    @classmethod
    def body_normals(cls, seed: int, step: int, n_bodies: int) -> np.ndarray:
        words = np.random.Philox(key=seed, counter=[0, step, 0, 0]).random_raw(8 * n_bodies).reshape(n_bodies, 8)
        normals = np.empty((n_bodies, 6))
        for pair in range(3):
            normals[:, 2 * pair], normals[:, 2 * pair + 1] = cls.box_muller(words[:, 2 * pair], words[:, 2 * pair + 1])
        return normals

    def standard_normal(self, shape=None):
        if shape is not None:
            if self._body_normals is None:
                self._body_normals = self.body_normals(self.seed, self.step, shape[0])
            half = self._body_normals[:, 3 * self._half : 3 * self._half + 3]
            self._half += 1
            return half.copy()
        if self._spare is not None:
            value, self._spare = self._spare, None
            return value
        first, second = self._stream.random_raw(2)
        z0, z1 = self.box_muller(np.array([first]), np.array([second]))
        self._spare = float(z1[0])
        return float(z0[0])

    def uniform(self) -> float:
        return float(((int(self._stream.random_raw()) >> 11) + 1) * 2.0**-53)

    def standard_gamma(self, shape: float) -> float:
        if shape < 1.0:
            return self.standard_gamma(shape + 1.0) * self.uniform() ** (1.0 / shape)
        d = shape - 1.0 / 3.0
        c = 1.0 / math.sqrt(9.0 * d)
        while True:
            x = self.standard_normal()
            v = 1.0 + c * x
            while v <= 0.0:
                x = self.standard_normal()
                v = 1.0 + c * x
            v = v * v * v
            u = self.uniform()
            if u < 1.0 - 0.0331 * x**4 or math.log(u) < 0.5 * x * x + d * (1.0 - v + math.log(v)):
                return d * v


def test_philox_words_are_numpys(core):
    key = np.array([0x452821E638D01377, 0xBE5466CF34E90C6C], dtype=np.uint64)
    counter = np.array(
        [0x243F6A8885A308D3, 0x13198A2E03707344, 0xA4093822299F31D0, 0x082EFA98EC4E6C89], dtype=np.uint64
    )
    out = np.zeros(4, dtype=np.uint64)
    core.oac_philox(_p(counter), _p(key), _p(out))
    # NumPy advances the counter before its first block; words above 2^63 go in as uint64 arrays.
    shifted = counter.copy()
    shifted[0] -= np.uint64(1)
    np.testing.assert_array_equal(out, np.random.Philox(key=key, counter=shifted).random_raw(4))
    # Random123's known answer for these words (kat_vectors, philox4x64 10).
    known = [0xA528F45403E61D95, 0x38C72DBD566E9788, 0xA5A1610E72FD18B5, 0x57BD43B5E52B7FE6]
    np.testing.assert_array_equal(out, np.array(known, dtype=np.uint64))
    words = np.zeros(11, dtype=np.uint64)
    core.oac_stream(123, 45, 1, 0, 0.0, 11, None, _p(words))
    np.testing.assert_array_equal(words, np.random.Philox(key=123, counter=[0, 45, 0, 1]).random_raw(11))


def test_draws_match_the_numpy_stream(core):
    normals = np.zeros(6)
    expected = PhiloxDraws.body_normals(2024, 17, 5)
    for body in range(5):
        core.oac_body_normals(2024, 17, body, _p(normals))
        _close(normals, expected[body], relative=1e-14, scale=1.0)
    for shape in (0.4, 1.0, 2.5, 300.0):
        got = np.zeros(20)
        core.oac_stream(99, 3, 1, 3, shape, 20, _p(got), None)
        draws = PhiloxDraws(99, 3)
        _close(got, [draws.standard_gamma(shape) for _ in range(20)], relative=1e-13)


def test_ornstein_uhlenbeck_matches_python(loaded, bodies):
    _, momenta, _, angular = _state(bodies, 18)
    draws = PhiloxDraws(5, 9)
    expected_p, expected_l = th.ornstein_uhlenbeck(momenta, angular, bodies, 0.002, 300.0, 1.3, 4.0, draws)
    normals = PhiloxDraws.body_normals(5, 9, bodies.n_bodies)
    got_p, got_l = momenta.copy(), angular.copy()
    inertia = np.ascontiguousarray(bodies.moments_of_inertia)
    for b in range(bodies.n_bodies):
        row = np.ascontiguousarray(normals[b])
        p, ell = got_p[b].copy(), got_l[b].copy()
        loaded.oac_ornstein_uhlenbeck(
            _d(bodies.masses[b]),
            _p(inertia[b].copy()),
            _d(0.002),
            _d(300.0),
            _d(1.3),
            _d(4.0),
            _p(row),
            _p(p),
            _p(ell),
        )
        got_p[b], got_l[b] = p, ell
    _close(got_p, expected_p)
    _close(got_l, expected_l)


def test_csvr_scale_matches_python(core):
    for kinetic, dof, step in ((12.0, 40, 0), (3.5, 7, 11), (250.0, 601, 3), (1.0, 1, 5)):
        draws = PhiloxDraws(77, step)
        target = 0.5 * dof * BOLTZMANN * 300.0
        decay = math.exp(-0.002 / 0.1)
        expected = math.sqrt(max(th.rescaled_kinetic_energy(kinetic, target, dof, decay, draws), 0.0) / kinetic)
        got = core.oac_csvr_scale(kinetic, 300.0, dof, 0.002, 0.1, 77, step)
        assert abs(got - expected) <= 1e-13 * expected


@pytest.mark.parametrize("kind", ["langevin", "csvr"])
def test_thermostatted_run_matches_python(loaded, bodies, kind, monkeypatch):
    state = _state(bodies, 19)
    monkeypatch.setattr(th, "step_generator", PhiloxDraws)
    if kind == "langevin":
        thermostat = th.LangevinThermostat(300.0, friction=2.0, rotational_friction=5.0, seed=31)
        got = _run(loaded, 1, 200, 0.002, state, (300.0, 2.0, 5.0, 1.0, 1.0), seed=31)
    else:
        dof = bodies.degrees_of_freedom
        thermostat = th.CSVRThermostat(300.0, relaxation_time=0.05, seed=31, degrees_of_freedom=dof)
        got = _run(loaded, 2, 200, 0.002, state, (300.0, 0.0, 0.0, 0.05, float(dof)), seed=31)
    _compare_runs(got, _python_run(bodies, 200, 0.002, state, thermostat))


# -- the C++ draws and thermostats alone (statistics) ---------------------------------------------------


def test_normal_and_gamma_moments(core):
    n = 200_000
    normals = np.zeros(n)
    core.oac_stream(8, 1, 1, 2, 0.0, n, _p(normals), None)
    # Standard errors: mean 1/sqrt(n), variance sqrt(2/n), fourth moment sqrt(96/n); 5 of them allowed.
    assert abs(normals.mean()) < 5 / math.sqrt(n)
    assert abs(normals.var() - 1.0) < 5 * math.sqrt(2 / n)
    assert abs((normals**4).mean() - 3.0) < 5 * math.sqrt(96 / n)
    for shape in (0.3, 2.0, 50.0):
        draws = np.zeros(50_000)
        core.oac_stream(9, 2, 1, 3, shape, draws.size, _p(draws), None)
        # Gamma(a, 1): mean a, variance a; the sample mean's error sqrt(a / n), the variance's
        # sqrt((mu_4 - a^2) / n) with mu_4 = 3 a^2 + 6 a.
        assert abs(draws.mean() - shape) < 5 * math.sqrt(shape / draws.size)
        assert abs(draws.var() - shape) < 5 * math.sqrt((2 * shape**2 + 6 * shape) / draws.size)


def _free_bodies(count: int) -> RigidBodySet:
    base = _bodies()
    return RigidBodySet([base[i % len(base)] for i in range(count)])


def test_langevin_equipartition(core):
    """Free bodies (no force): every P_j^2 / m and L_k^2 / I_k averages to kT, eq. (2)."""
    bodies = _free_bodies(400)
    _load(core, bodies)
    kt = BOLTZMANN * 300.0
    state = _state(bodies, 20, speed=0.0)
    squares_p, squares_l = [], []
    current = state
    inertia = bodies.moments_of_inertia
    for block in range(30):
        settings = (300.0, 10.0, 10.0, 1.0, 1.0)
        centers, momenta, axes, angular, _ = _run(core, 1, 50, 0.002, current, settings, 7 + block, FREE)
        current = (centers, momenta, axes, angular)
        if block >= 5:  # after 0.5 ps = 5 / gamma
            squares_p.append(momenta**2 / bodies.masses[:, None])
            squares_l.append(np.where(inertia > 0, angular**2 / np.where(inertia > 0, inertia, 1.0), np.nan))
    translational = np.array(squares_p).ravel() / kt
    rotational = np.array(squares_l).ravel()
    rotational = rotational[np.isfinite(rotational)] / kt
    # Each sample is chi-square(1) (variance 2); blocks 0.1 ps = 1 / gamma apart are correlated by e^-1 at
    # most, so the effective count is at least n / 3: the standard error is below sqrt(6 / n).
    for values in (translational, rotational):
        assert abs(values.mean() - 1.0) < 5 * math.sqrt(6 / values.size)


def test_csvr_kinetic_energy_distribution(core):
    """Free bodies with CSVR: K samples the gamma density of N_f / 2 and scale kT (mean and variance)."""
    bodies = _free_bodies(30)
    _load(core, bodies)
    dof = bodies.degrees_of_freedom
    kt = BOLTZMANN * 300.0
    state = _state(bodies, 21, speed=0.3)
    *_, energies = _run(core, 2, 20_000, 0.002, state, (300.0, 0.0, 0.0, 0.002, float(dof)), 3, FREE)
    kinetic = energies[1000:, 1]
    mean, variance = 0.5 * dof * kt, 0.5 * dof * kt**2
    # tau = h: successive K are correlated by c = e^-1, the effective count n (1 - c) / (1 + c) > n / 3.
    n = kinetic.size / 3
    assert abs(kinetic.mean() - mean) < 5 * math.sqrt(variance / n)
    assert abs(kinetic.var() - variance) < 5 * variance * math.sqrt((2 + 12 / dof) / n)


# -- the paper scheme (Lagrangian form) ------------------------------------------------------------------


def _per_body(y: np.ndarray, n: int) -> np.ndarray:
    """The Python state (R, R-dot, U, U-dot), blocks over all bodies, in the core's layout (24 per body)."""
    centers, rates, axes, axes_rates = y[: 3 * n], y[3 * n : 6 * n], y[6 * n : 15 * n], y[15 * n :]
    blocks = (centers.reshape(n, 3), rates.reshape(n, 3), axes.reshape(n, 9), axes_rates.reshape(n, 9))
    return np.ascontiguousarray(np.concatenate(blocks, axis=1).ravel())


def _dynamics(bodies: RigidBodySet, **options):
    from omm_axes import AxisDynamics

    forces = _site_forces(bodies, *FORCE)
    settings = {"method": "paper", "timestep": PAPER_STEP, "start_timestep": PAPER_START_STEP, "kernels": "numpy"}
    settings.update(options)
    return AxisDynamics(bodies, lambda sites: (0.0, forces(sites)), **settings)


def _lagrangian_start(bodies: RigidBodySet, seed: int):
    """A Lagrangian state y of random (R, R-dot, U, U-dot) with u_k-dot = omega x u_k, and its AxisDynamics."""
    from omm_axes.core.dynamics import RigidState

    centers, momenta, axes, angular = _state(bodies, seed, speed=0.3)
    axes_velocity = sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia)
    dynamics = _dynamics(bodies)
    dynamics.set_state(RigidState(0.0, centers, momenta / bodies.masses[:, None], axes, axes_velocity))
    return dynamics


def test_lagrangian_derivative_matches_python(loaded, bodies):
    dynamics = _lagrangian_start(bodies, 22)
    y = dynamics._y.copy()
    rng = np.random.default_rng(23)
    y[6 * bodies.n_bodies :] += 1e-3 * rng.normal(size=y.size - 6 * bodies.n_bodies)  # off the constraints too
    expected = _per_body(dynamics.form.derivative(y), bodies.n_bodies)
    state = _per_body(y, bodies.n_bodies)
    sites = np.zeros((bodies.n_sites, 3))
    loaded.oac_paper_sites(_p(state), _p(sites))
    _close(sites, bodies.site_positions(*dynamics.form.unpack(y)[::2]))
    site_forces = np.ascontiguousarray(_site_forces(bodies, *FORCE)(sites))
    got = np.zeros_like(state)
    loaded.oac_lagrangian_derivative(_p(state), _p(site_forces), _p(got))
    _close(got, expected)


def test_finish_matches_python_correction(loaded, bodies):
    from omm_axes.core import correction as corr

    dynamics = _lagrangian_start(bodies, 24)
    old = dynamics._y.copy()
    rng = np.random.default_rng(25)
    raw = old + 1e-6 * rng.normal(size=old.size)  # a step's raw result: off the constraints by ~1e-6

    def paper(axes, pairs, gram):
        return corr.correct_axes_to_round_off(axes, pairs, gram)

    n = bodies.n_bodies
    for correct, position_correction in ((1, paper), (0, None)):
        expected = _per_body(dynamics.form.correct(raw.copy(), position_correction), n)
        got, figures = np.zeros(24 * n), np.zeros(6)
        loaded.oac_finish(_p(_per_body(raw, n)), _p(_per_body(old, n)), correct, _p(got), _p(figures))
        _close(got, expected)
        assert figures[0] == 1.0 and figures[5] == 1.0
        assert 1e-7 < figures[3] < 1e-4
        assert figures[4] <= (1e-15 if correct else figures[3])


def test_paper_run_matches_python(loaded, bodies):
    """200 steps (7 RK5 start steps of h0, then Gear's at h), each corrected: 1e-12 nm."""
    dynamics = _lagrangian_start(bodies, 26)
    n = bodies.n_bodies
    y = _per_body(dynamics._y, n)
    start = y.copy()
    history, deviations = np.zeros(96 * n), np.zeros((200, 2))
    status = loaded.oac_paper_run(
        200, _d(PAPER_STEP), _d(PAPER_START_STEP), 7, 1, _p(np.array(FORCE)), _p(y), _p(history), _p(deviations)
    )
    assert status == 0, loaded.oac_last_error().decode()
    dynamics.step(200)
    expected = _per_body(dynamics._y, n)
    got, want = y.reshape(n, 24), expected.reshape(n, 24)
    np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=0, atol=1e-12)  # centres, nm
    _close(got[:, 6:15], want[:, 6:15], scale=1.0)  # axes
    _close(got[:, 3:6], want[:, 3:6])
    _close(got[:, 15:], want[:, 15:])
    assert np.abs(got[:, :3] - start.reshape(n, 24)[:, :3]).max() > 0.05  # the bodies moved
    # Gear's history agrees as well: rows 0, 1 are the corrected state; rows 2..7 enter the next prediction
    # as a sum, so each is measured against the largest, row 2 (h^2 a / 2).
    python_history = dynamics._method.get_history().nordsieck  # (8, 12 n): R at 3 b, U at 3 n + 9 b
    ours = history.reshape(n, 8, 12)
    theirs = np.concatenate(
        [python_history[:, : 3 * n].reshape(8, n, 3), python_history[:, 3 * n :].reshape(8, n, 9)], axis=2
    ).transpose(1, 0, 2)
    _close(ours[:, :2], theirs[:, :2])
    for row in range(2, 8):
        _close(ours[:, row], theirs[:, row], scale=np.abs(theirs[:, 2]).max())
    assert deviations[:, 1].max() <= 1e-15 and deviations[7:, 0].max() > 1e-15


def test_splitting_dynamics_matches_python(loaded, bodies):
    """200 steps as ``AxisDynamics(method="splitting")`` takes them (frames rebuilt, axes corrected): 1e-12 nm."""
    from omm_axes.core.dynamics import RigidState

    centers, momenta, axes, angular = _state(bodies, 27)
    axes_velocity = sp.velocities_from_angular_momenta(axes, angular, bodies.moments_of_inertia)
    dynamics = _dynamics(bodies, method="splitting", timestep=0.002)
    dynamics.set_state(RigidState(0.0, centers, momenta / bodies.masses[:, None], axes, axes_velocity))
    start = dynamics.state
    r, rates, u, u_dot = (
        np.array(a, dtype=float) for a in (start.centers, start.center_velocities, start.axes, start.axes_velocity)
    )
    p, ell = np.zeros_like(r), np.zeros_like(r)
    status = loaded.oac_dynamics_splitting_run(
        200, _d(0.002), _p(np.array(FORCE)), _p(r), _p(rates), _p(u), _p(u_dot), _p(p), _p(ell)
    )
    assert status == 0, loaded.oac_last_error().decode()
    dynamics.step(200)
    end = dynamics.state
    np.testing.assert_allclose(r, end.centers, rtol=0, atol=1e-12)  # nm
    _close(u, end.axes, scale=1.0)  # every row: the completions are rebuilt alike
    _close(p / bodies.masses[:, None], end.center_velocities)
    expected_velocity = sp.velocities_from_angular_momenta(u, ell, bodies.moments_of_inertia)
    _close(expected_velocity, end.axes_velocity, relative=1e-11)
    assert np.abs(r - start.centers).max() > 0.05
