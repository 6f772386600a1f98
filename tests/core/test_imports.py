"""The numerical core imports without OpenMM: no module of omm_axes.core pulls it in."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import omm_axes.core


def _core_modules() -> list[str]:
    return [info.name for info in pkgutil.walk_packages(omm_axes.core.__path__, "omm_axes.core.")]


def test_the_core_and_all_its_modules_import_without_openmm():
    modules = _core_modules()
    assert {"omm_axes.core.dynamics", "omm_axes.core.schemes.predictor_corrector", "omm_axes.core.checkpoint"} <= set(
        modules
    )
    script = (
        "import importlib, sys\n"
        f"for name in {['omm_axes.core', *modules]!r}:\n"
        "    importlib.import_module(name)\n"
        "print(sorted(m for m in sys.modules if m == 'openmm' or m.startswith('openmm.')))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


def test_the_check_sees_openmm_when_it_is_imported():
    """The same probe reports OpenMM once the adapter is imported, so an empty list above means something."""
    script = "import sys, omm_axes.openmm.integrator\nprint('openmm' in sys.modules)\n"
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "True"
