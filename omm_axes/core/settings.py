"""The one check of a run's settings (method, form, correction, steps, scheme options).

:func:`validate_settings` is what both :class:`~omm_axes.core.dynamics.AxisDynamics` and the
OpenMM adapter call before they build anything; it returns the settings resolved (the
predictor-corrector variant chosen for the form) as a :class:`DynamicsSettings`, whose
:attr:`~DynamicsSettings.history_layout` sizes a checkpoint without building a scheme.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from omm_axes.core.checkpoint import HistoryLayout
from omm_axes.core.correction import CORRECTIONS
from omm_axes.core.forms import FORMS, scheme_options
from omm_axes.core.schemes import METHODS, history_layout

__all__ = ["DynamicsSettings", "validate_settings"]


@dataclass(frozen=True)
class DynamicsSettings:
    """Checked settings of a run (MD units).

    Attributes
    ----------
    method : str
        A name of :data:`~omm_axes.core.schemes.METHODS`.
    form : str
        A name of :data:`~omm_axes.core.forms.FORMS`.
    correction : str or None
        A name of :data:`~omm_axes.core.correction.CORRECTIONS`.
    timestep, start_timestep : float
        Steps of the main scheme and of the paper scheme's Runge-Kutta start (ps), positive.
    start_steps : int
        Number of start steps of the paper scheme.
    method_options : mapping
        The scheme's options, with the paper scheme's ``variant`` resolved for the form.
    history_layout : HistoryLayout
        The history the scheme will keep.
    """

    method: str
    form: str
    correction: str | None
    timestep: float
    start_timestep: float
    start_steps: int
    method_options: Mapping[str, Any] = field(default_factory=dict)
    history_layout: HistoryLayout = field(default_factory=HistoryLayout)

    @property
    def variant(self) -> str | None:
        """The predictor-corrector's variant, None for a method without one."""
        variant = self.method_options.get("variant")
        return None if variant is None else str(variant)

    def scheme_arguments(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~omm_axes.core.schemes.make_method` for these settings."""
        return dict(
            name=self.method,
            timestep=self.timestep,
            start_timestep=self.start_timestep,
            start_steps=self.start_steps,
            **self.method_options,
        )


def validate_settings(
    method: str,
    form: str,
    correction: str | None,
    timestep: float,
    start_timestep: float,
    start_steps: int,
    method_options: Mapping[str, Any] | None = None,
) -> DynamicsSettings:
    """Check a run's settings and resolve them; raises ValueError (TypeError for an unknown option) naming the fix.

    Parameters
    ----------
    method, form, correction : str, str, str or None
        Names in :data:`~omm_axes.core.schemes.METHODS`, :data:`~omm_axes.core.forms.FORMS`
        and :data:`~omm_axes.core.correction.CORRECTIONS`.
    timestep, start_timestep : float
        ps, positive.
    start_steps : int
    method_options : mapping, optional
        The scheme's options (``variant``, ``order``, ``corrector_iterations``, ...).

    Returns
    -------
    DynamicsSettings
        With the paper scheme's variant chosen for the form (Gear's for the Lagrangian form,
        Adams' for the Hamiltonian form) unless given.
    """
    if not (timestep > 0 and start_timestep > 0):
        raise ValueError(f"timesteps must be positive, got timestep={timestep} ps, start_timestep={start_timestep} ps")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of: {', '.join(METHODS)}")
    if form not in FORMS:
        raise ValueError(f"unknown form {form!r}; choose one of: {', '.join(FORMS)}")
    if correction not in CORRECTIONS:
        raise ValueError(f"unknown correction {correction!r}; choose one of: 'paper', 'exact', None")
    options = scheme_options(method, form, dict(method_options or {}))
    layout = history_layout(
        method, float(timestep), start_timestep=float(start_timestep), start_steps=int(start_steps), **options
    )
    return DynamicsSettings(
        method, form, correction, float(timestep), float(start_timestep), int(start_steps), options, layout
    )
