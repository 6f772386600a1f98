"""The compiled OpenMM plugin of omm_axes (native/), installed here by ``pip install`` when it could be built.

Holds ``libOmmAxesPlugin.so``, ``libOmmAxesPluginReference.so``, the SWIG module ``omm_axes_native`` and
``build_info.txt`` (the OpenMM version it was built against); :mod:`omm_axes.openmm.native` loads them.
"""
