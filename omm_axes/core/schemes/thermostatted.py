"""The thermostatted splitting of :mod:`omm_axes.core.thermostats` as a :class:`~omm_axes.core.schemes.Scheme`.

It keeps the state and history of :class:`~omm_axes.core.schemes.splitting.SplittingScheme`
(one row: the forces and the angular momenta at the end of the last step), so checkpoints,
restarts and step changes work as for the NVE splitting. Its random draws are keyed by the
thermostat's seed and the step number that :meth:`ThermostattedSplittingScheme.begin_step`
announces before each step (the dynamics' step count), so a restored run draws what the
uninterrupted run drew.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from omm_axes.core import splitting as sp
from omm_axes.core.schemes.protocol import Derivative
from omm_axes.core.schemes.splitting import SplittingScheme, SplittingSystem
from omm_axes.core.thermostats import Thermostat, thermostatted_step

__all__ = ["ThermostattedSplittingScheme"]


class ThermostattedSplittingScheme(SplittingScheme):
    """B(h/2) A(h/2) O(h) A(h/2) B(h/2) with the O of ``thermostat``; one force evaluation per step.

    Parameters
    ----------
    timestep : float
        h (ps).
    system : SplittingSystem
        The Lagrangian form.
    thermostat : Thermostat
        The middle factor; read at every step, so changes to its parameters take effect at the next one.
    """

    #: The compiled stages of the splitting run this scheme's step too, with the thermostat's
    #: NumPy update of the momenta between them (:meth:`advance`).
    compiled_kernels = True

    def __init__(self, timestep: float, system: SplittingSystem, thermostat: Thermostat):
        super().__init__(timestep, system)
        self.thermostat = thermostat
        self._step_number: int | None = None

    def begin_step(self, step_number: int) -> None:
        """The number of the step the next :meth:`advance` takes (the counter of its random draws)."""
        self._step_number = int(step_number)

    def advance(self, derivative: Derivative, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """y one step ahead; without :meth:`begin_step` the draws are keyed by the steps this scheme took."""
        step = self._steps_taken if self._step_number is None else self._step_number
        self._step_number = None
        compiled = getattr(self.system, "compiled", None)
        if compiled is not None and self._row is not None:
            # The same factors as thermostatted_step, each stage one compiled pass over the bodies.
            def middle(buffers) -> None:
                momenta, angular = self.thermostat.apply(
                    buffers.momenta, buffers.angular, self.bodies, self.timestep, step
                )
                buffers.momenta[...] = momenta
                buffers.angular[...] = angular

            raw_y, self._pending_row = compiled.splitting_step(y, self._row, self.timestep, self._sequence, middle)
            self._raw = None
            return raw_y
        raw = thermostatted_step(
            self._state(y), self.system.generalized_forces, self.bodies, self.timestep, self.thermostat, step
        )
        self._raw = raw
        center_velocities, axes_velocity = sp.state_velocities(raw, self.bodies)
        return self.system.pack(raw.centers, center_velocities, raw.axes, axes_velocity)
