"""The OpenMM force backend: site forces and energy from an ``openmm.Context``.

:class:`OpenMMForces` is a :class:`~omm_axes.forces.ForceBackend`: every call of
:meth:`OpenMMForces.compute` copies the site positions into a Context, asks OpenMM for the
potential energy and forces in one ``getState`` and copies the forces back into a fresh float64
array.  The Context is driven by a plain ``VerletIntegrator`` that never steps; it only exists
because OpenMM needs one to build a Context.  Constraints of the System therefore play no part:
``Context.setPositions`` stores the positions as given (OpenMM applies constraints only when an
integrator steps or ``applyConstraints`` is called) and the forces are evaluated at exactly those
positions.  The periodic box is the Context's, i.e. the System's default box vectors; the System
itself is never modified.

Transfer cost
-------------
This is called every MD step (four times per RK4 step), so moving data between NumPy and OpenMM
must cost little next to OpenMM's own force evaluation.  OpenMM 8.6's Python wrappers offer

* ``Context.setPositions``: a C-contiguous (n, 3) float64 ndarray is copied with one ``memcpy``
  (openmm/openmm#2305); anything else, a Fortran-ordered or strided array or a list of ``Vec3``,
  goes through the per-element sequence protocol, ~0.4 us per site (plus ~0.6 us per site to
  build a ``Vec3`` list).  A Quantity-wrapped array first pays for ``value_in_unit``.
* ``State.getForces(asNumpy=True)``: a ``memcpy`` into a new array (openmm/openmm#1746), but it
  first scans ``dir(state)`` for a cached copy and wraps the result in a Quantity, a fixed
  12-15 us per call; ``State._getVectorAsNumpy(State.Forces, out)``, the wrapper's own copy
  routine, is the bare ``memcpy`` (1 us for 48 sites, 17 us for 24576).  Without ``asNumpy`` a list
  of ``Vec3`` is built, ~1.5 us per site.  Nothing faster exists in 8.6 (no zero-copy view).

The backend therefore sends a C-contiguous float64 array (no copy when it is given one), reads the
forces with ``State._getVectorAsNumpy`` into an array it allocates (falling back to the public
``getForces(asNumpy=True)`` should a future OpenMM drop that method) and the energy from the
Quantity's value, which the wrapper always builds in kJ/mol.  Energy and forces come from one
``getState`` (one force evaluation).

Measured on 2 CPU cores (OpenMM 8.6.1, CPU platform with its default 2 threads), propane boxes of
:func:`~omm_axes.models.propane.build_propane` with cutoff 0.9 nm and switch 0.8 nm, positions changing
between calls; medians in microseconds of the pieces inside :meth:`OpenMMForces.compute` ("out":
forces and energy into NumPy), and of whole calls done with public API only (Quantity positions,
``getForces(asNumpy=True).value_in_unit``) or with ``Vec3`` lists:

=========  =====  =====  ============  ========  ===  =========  ==============  ===========  =========
platform   sites  check  setPositions  getState  out  compute()  getState share  public path  Vec3 path
=========  =====  =====  ============  ========  ===  =========  ==============  ===========  =========
Reference  48     5      2             130       5    142        92 %            167          299
Reference  6000   59     27            35100     59   35300      99.6 %          35600        53700
Reference  24576  109    133           157000    75   158000     99.8 %          160000       310000
CPU        48     5      2             72        5    86         84 %            120          325
CPU        6000   43     26            2390      30   2490       96 %            2540         28300
CPU        24576  117    127           6920      55   7260       95 %            6890         111000
=========  =====  =====  ============  ========  ===  =========  ==============  ===========  =========

``getState`` is OpenMM's force computation (plus its own copies).  CPU-platform totals vary by
about 5 % from run to run (its threads share the two cores with Python), so the public-API path
is not measurably slower there beyond 6000 sites; its fixed ~30 us per call matters for small
systems.  ``Vec3`` lists cost up to 15 times OpenMM's own work.

Precision
---------
:attr:`OpenMMForces.precision` reports the platform's arithmetic (see :func:`platform_precision`):

* ``Reference``: ``"double"``; everything is computed and accumulated in double precision.
* ``CPU``: ``"mixed"``, its only mode (OpenMM maintainers, openmm/openmm#2104 and #2635).  Bonded
  forces and integration use double precision, the nonbonded kernels single precision: the
  positions are wrapped into the box and rounded to float32, pair forces are accumulated in
  per-thread float32 buffers, summed in float32 and only then added to the double force array;
  pair energies are accumulated in double.  For the Lennard-Jones propane System (only a
  NonbondedForce) the forces are thus single-precision values, ~1e-6 relative to Reference.
  With more than one thread the float32 summation order varies from call to call, so repeated
  evaluations at the same positions differ in the last bits (measured with OpenMM 8.6.1 even with
  ``DeterministicForces="true"``); ``{"Threads": 1}`` makes them bitwise reproducible.
* ``CUDA``, ``OpenCL`` (and plugins such as HIP): the Context's ``"Precision"`` property,
  ``"single"``, ``"mixed"`` or ``"double"``; in mixed mode forces are single precision.

The System is copied into the Context when the backend is built: later changes to the System
need ``force.updateParametersInContext(backend.context)`` or a new backend.

References
----------
.. [1] OpenMM User Guide, "Platform-Specific Properties",
   https://docs.openmm.org/latest/userguide/library/04_platform_specifics.html
.. [2] P. Eastman on the precision of the Reference and CPU platforms,
   https://github.com/openmm/openmm/issues/2635 and https://github.com/openmm/openmm/issues/2104
.. [3] The NumPy fast paths of ``setPositions`` and ``getForces(asNumpy=True)``,
   https://github.com/openmm/openmm/pull/2305 and https://github.com/openmm/openmm/pull/1746
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import openmm
from numpy.typing import NDArray

from omm_axes.units import to_md_array

__all__ = [
    "OpenMMForces",
    "available_platforms",
    "platform_precision",
]

# Platforms whose arithmetic is fixed (no "Precision" property).
_FIXED_PRECISION = {"Reference": "double", "CPU": "mixed"}
_STATE_FORCES = openmm.State.Forces
_FORCE_UNIT = openmm.unit.kilojoule_per_mole / openmm.unit.nanometer
# The asNumpy wrapper's own memcpy; see the module docstring for why it is called directly.
_HAS_DIRECT_COPY = callable(getattr(openmm.State, "_getVectorAsNumpy", None))


def available_platforms() -> list[str]:
    """Names of the OpenMM platforms available in this installation, e.g. ``["Reference", "CPU"]``."""
    return [openmm.Platform.getPlatform(i).getName() for i in range(openmm.Platform.getNumPlatforms())]


def _platform_by_name(name: str) -> openmm.Platform:
    """The platform called ``name`` (case-insensitive), or a one-line ValueError listing the available ones."""
    names = available_platforms()
    matches = [candidate for candidate in names if candidate.lower() == str(name).lower()]
    if not matches:
        raise ValueError(f"unknown OpenMM platform {name!r}; available platforms: {', '.join(names)}")
    return openmm.Platform.getPlatformByName(matches[0])


def platform_precision(context_or_platform: openmm.Context | openmm.Platform | str) -> str:
    """The floating-point precision a Context (or a platform's new Contexts) computes forces with.

    Parameters
    ----------
    context_or_platform : openmm.Context, openmm.Platform or str
        A Context gives the precision it actually uses; a Platform or platform name gives the
        default a new Context would get without a ``"Precision"`` property.

    Returns
    -------
    str
        ``"double"`` for Reference; ``"mixed"`` for CPU (nonbonded forces in single, bonded forces
        and integration in double precision; it has no other mode); for platforms with a
        ``"Precision"`` property (CUDA, OpenCL, HIP) its value, ``"single"``, ``"mixed"`` or
        ``"double"``; ``"unknown"`` for a platform that reports neither.

    Raises
    ------
    ValueError
        For an unknown platform name.
    """
    context = None
    if isinstance(context_or_platform, str):
        platform = _platform_by_name(context_or_platform)
    elif isinstance(context_or_platform, openmm.Platform) or not callable(
        getattr(context_or_platform, "getPlatform", None)
    ):
        # (Platform has a static getPlatform(index) too, so it is recognised by type first.)
        platform = context_or_platform
    else:
        context = context_or_platform
        platform = context.getPlatform()
    name = platform.getName()
    if name in _FIXED_PRECISION:
        return _FIXED_PRECISION[name]
    if "Precision" in platform.getPropertyNames():
        if context is not None:
            return str(platform.getPropertyValue(context, "Precision")).lower()
        return str(platform.getPropertyDefaultValue("Precision")).lower()
    return "unknown"


def _read_forces(state: openmm.State, forces: NDArray[np.float64]) -> None:
    """Copy the State's forces (kJ/mol/nm) into ``forces``, a C-contiguous float64 (n_sites, 3) array."""
    if _HAS_DIRECT_COPY:
        # A bare memcpy without checks: ``forces`` must have exactly the Context's particle count.
        state._getVectorAsNumpy(_STATE_FORCES, forces)
    else:
        forces[...] = state.getForces(asNumpy=True).value_in_unit(_FORCE_UNIT)


class OpenMMForces:
    """ForceBackend that evaluates site forces with an ``openmm.Context``.

    Parameters
    ----------
    system : openmm.System or None
        The System whose forces are evaluated; one particle per site, in site order.  Its
        constraints are irrelevant (see the module docstring), its default periodic box vectors
        are used, and it is not modified.  May be ``None`` when ``context`` is given.
    platform : str, openmm.Platform or None, default "Reference"
        Platform name (case-insensitive), a Platform, or ``None`` to let OpenMM pick the fastest
        available one.  Ignored when ``context`` is given.
    properties : dict, optional
        Platform properties, e.g. ``{"Threads": 4}`` for CPU or ``{"Precision": "double"}`` for
        CUDA; values are converted to strings.  Ignored when ``context`` is given.
    context : openmm.Context, optional
        Use this existing Context instead of building one.  Its positions are overwritten on
        every :meth:`compute`; its box vectors, parameters and integrator are left alone.

    Raises
    ------
    ValueError
        For an unknown platform name, a Context that cannot be created (e.g. an unknown
        property), a System without particles, or a ``system`` whose particle count differs from
        the ``context``'s.
    TypeError
        If ``platform`` or ``context`` is of the wrong type.

    Notes
    -----
    Virtual sites. ``setPositions`` does not recompute virtual sites from their parents: the
    positions given are used as they are, so they must put each virtual site where its definition
    does (the rigid bodies of :func:`~omm_axes.openmm.system.bodies_from_system` do). OpenMM adds
    the force on a virtual site to its parents by the chain rule of its definition (every
    platform's ``distributeForces``, e.g. ``ReferenceVirtualSites.cpp``) and still returns the
    undistributed force in the virtual site's own row of ``getForces`` (measured with OpenMM 8.6.1:
    rows of several hundred kJ/mol/nm for TIP4P-Ew's M sites). The parents' rows are then the
    complete gradient of the energy as a function of the massive particles alone; the backend sets
    the virtual sites' rows to zero, so that any sum over all sites (a body's generalized forces)
    counts each force once.

    Examples
    --------
    >>> from omm_axes.models.propane import build_propane
    >>> box = build_propane(cells=2, seed=1)
    >>> system, _, _ = box.to_openmm(cutoff=0.9, switch_distance=0.8)
    >>> backend = OpenMMForces(system, "Reference")
    >>> energy, forces = backend.compute(box.positions)
    >>> forces.shape, backend.precision
    ((48, 3), 'double')
    """

    def __init__(
        self,
        system: openmm.System | None,
        platform: str | openmm.Platform | None = "Reference",
        properties: Mapping[str, Any] | None = None,
        *,
        context: openmm.Context | None = None,
    ) -> None:
        if context is None:
            if system is None:
                raise ValueError("OpenMMForces needs an openmm.System (or an existing context=...)")
            self._context = self._make_context(system, platform, properties)
        else:
            if not isinstance(context, openmm.Context):
                raise TypeError(f"context must be an openmm.Context, got {type(context).__name__}")
            n_context = context.getSystem().getNumParticles()
            if system is not None and system.getNumParticles() != n_context:
                raise ValueError(
                    f"system has {system.getNumParticles()} particles but the context's System has {n_context}"
                )
            self._context = context
        context_system = self._context.getSystem()
        self._n_sites = int(context_system.getNumParticles())
        if self._n_sites == 0:
            raise ValueError("the OpenMM System has no particles")
        self._virtual_sites = np.array(
            [i for i in range(self._n_sites) if context_system.isVirtualSite(i)], dtype=np.intp
        )
        self._virtual_sites.setflags(write=False)
        self._platform_name = self._context.getPlatform().getName()

    @staticmethod
    def _make_context(
        system: openmm.System, platform: str | openmm.Platform | None, properties: Mapping[str, Any] | None
    ) -> openmm.Context:
        resolved: openmm.Platform | None
        if isinstance(platform, str):
            resolved = _platform_by_name(platform)
        elif platform is not None and not isinstance(platform, openmm.Platform):
            raise TypeError(f"platform must be a name, an openmm.Platform or None, got {type(platform).__name__}")
        else:
            resolved = platform
        if properties and resolved is None:
            raise ValueError("platform properties need an explicit platform (got platform=None)")
        # Never stepped: OpenMM only needs an integrator to build the Context.
        integrator = openmm.VerletIntegrator(1.0e-3)
        args: list[Any] = [system, integrator]
        if resolved is not None:
            args.append(resolved)
            if properties:
                args.append({str(key): str(value) for key, value in properties.items()})
        try:
            return openmm.Context(*args)
        except openmm.OpenMMException as exc:
            where = "the fastest platform" if resolved is None else f"platform {resolved.getName()}"
            message = " ".join(str(exc).split())
            raise ValueError(f"cannot create an OpenMM Context on {where}: {message}") from None

    # ----------------------------------------------------------------- read-only attributes
    @property
    def context(self) -> openmm.Context:
        """The Context the forces are evaluated with."""
        return self._context

    @property
    def n_sites(self) -> int:
        """Number of sites (particles of the System)."""
        return self._n_sites

    @property
    def virtual_sites(self) -> NDArray[np.intp]:
        """Indices of the System's virtual sites, whose force rows are returned as zero (see Notes)."""
        return self._virtual_sites

    @property
    def platform_name(self) -> str:
        """Name of the Context's platform, e.g. ``"Reference"`` or ``"CPU"``."""
        return self._platform_name

    @property
    def precision(self) -> str:
        """Force arithmetic: ``"double"``, ``"mixed"`` or ``"single"`` (see :func:`platform_precision`)."""
        return platform_precision(self._context)

    def __repr__(self) -> str:
        return f"OpenMMForces(n_sites={self._n_sites}, platform={self._platform_name!r}, precision={self.precision!r})"

    # ----------------------------------------------------------------- energy and forces
    def _check_positions(self, positions: Any) -> NDArray[np.float64]:
        """``positions`` as a C-contiguous float64 (n_sites, 3) array in nm (no copy if it is one)."""
        if isinstance(positions, np.ndarray):
            positions = np.ascontiguousarray(positions, dtype=np.float64)
        else:
            positions = np.ascontiguousarray(to_md_array(positions, "length", "positions"))
        if positions.shape != (self._n_sites, 3):
            raise ValueError(
                f"positions must have shape ({self._n_sites}, 3) for this OpenMM System, got {positions.shape}"
            )
        # One reduction instead of an elementwise mask: the sum is NaN or inf if any entry is.
        if not math.isfinite(positions.sum()):
            bad_sites = np.flatnonzero(~np.isfinite(positions).all(axis=1))
            if bad_sites.size:
                raise ValueError(
                    f"positions contain NaN or inf at {bad_sites.size} of {self._n_sites} sites "
                    f"(first bad site index {bad_sites[0]})"
                )
        return positions

    def compute(self, positions: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Potential energy and site forces from OpenMM at ``positions``.

        Parameters
        ----------
        positions : ndarray, shape=(n_sites, 3), dtype=float64
            Site positions in nm (or an openmm.unit quantity, or a list of ``Vec3``); need not be
            wrapped into the box.  Not modified.

        Returns
        -------
        energy : float
            Potential energy in kJ/mol.
        forces : ndarray, shape=(n_sites, 3), dtype=float64
            Site forces in kJ/mol/nm; a new array on every call. Rows of virtual sites are zero,
            their forces being in their parents' rows (see Notes).

        Raises
        ------
        ValueError
            If positions do not have shape (n_sites, 3) or contain NaN or inf.
        """
        positions = self._check_positions(positions)
        context = self._context
        context.setPositions(positions)
        state = context.getState(forces=True, energy=True)
        forces = np.empty((self._n_sites, 3), dtype=np.float64)
        _read_forces(state, forces)
        if self._virtual_sites.size:
            forces[self._virtual_sites] = 0.0  # already distributed to their parents
        # The wrapper builds this Quantity in kJ/mol, so its value needs no conversion.
        energy = float(state.getPotentialEnergy()._value)
        return energy, forces

    def compute_forces(self, positions: NDArray[np.float64]) -> NDArray[np.float64]:
        """Site forces alone (kJ/mol/nm), as :meth:`compute` but without asking OpenMM for the energy."""
        positions = self._check_positions(positions)
        context = self._context
        context.setPositions(positions)
        forces = np.empty((self._n_sites, 3), dtype=np.float64)
        _read_forces(context.getState(forces=True), forces)
        if self._virtual_sites.size:
            forces[self._virtual_sites] = 0.0  # already distributed to their parents
        return forces
