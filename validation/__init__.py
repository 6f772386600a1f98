"""Validation of omm_axes against the paper and against OpenMM's constraint solver.

The modules here are the scripts behind ``omm-axes paper`` (and the other validation commands);
they install as ``omm_axes_validation`` and also run directly (``python validation/<name>.py``).
Their measured results are committed in ``validation/results/``.
"""
