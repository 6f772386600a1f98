"""omm_axes: principal-axis rigid-body molecular dynamics for OpenMM.

The orientation of each rigid molecule is carried by its orthonormal principal-axis
vectors u_k, following J. W. Perram and H. G. Petersen, "New rigid body equations of
motion for molecular dynamics", Molecular Simulation (1988).
"""

from omm_axes.core.dynamics import AxisDynamics, RigidState
from omm_axes.core.forms import FORMS
from omm_axes.core.rigidbody import BodyKind, RigidBody, RigidBodySet
from omm_axes.core.schemes import METHODS
from omm_axes.forces import CallableForces, ForceBackend, LennardJonesForces, NoForces

__version__ = "0.1.0"


def __getattr__(name: str):
    # The OpenMM adapter is imported on first use, so that the numerical core works without OpenMM.
    if name == "AxisIntegrator":
        from omm_axes.openmm.integrator import AxisIntegrator

        return AxisIntegrator
    if name in ("AxisLangevinIntegrator", "AxisCSVRIntegrator", "StepSizeWarning"):
        from omm_axes.openmm import thermostats

        return getattr(thermostats, name)
    raise AttributeError(f"module 'omm_axes' has no attribute {name!r}")


__all__ = [
    "FORMS",
    "METHODS",
    "AxisCSVRIntegrator",
    "AxisDynamics",
    "AxisIntegrator",
    "AxisLangevinIntegrator",
    "BodyKind",
    "CallableForces",
    "ForceBackend",
    "LennardJonesForces",
    "NoForces",
    "RigidBody",
    "RigidBodySet",
    "RigidState",
    "StepSizeWarning",
]
