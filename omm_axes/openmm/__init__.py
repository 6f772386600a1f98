"""The OpenMM adapter: the Context as a force backend, System -> rigid bodies, and the integrator.

Importing this subpackage imports OpenMM; the core (:mod:`omm_axes.core`) never does.
"""

from omm_axes.core.dynamics import IntegrationError
from omm_axes.openmm.integrator import AxisIntegrationError, AxisIntegrator
from omm_axes.openmm.state import load_state
from omm_axes.openmm.thermostats import AxisCSVRIntegrator, AxisLangevinIntegrator, StepSizeWarning

__all__ = [
    "AxisCSVRIntegrator",
    "AxisIntegrationError",
    "AxisIntegrator",
    "AxisLangevinIntegrator",
    "IntegrationError",
    "StepSizeWarning",
    "load_state",
]
