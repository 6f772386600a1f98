"""The omm_axes.analysis package offers every public function of its modules under one name."""

from __future__ import annotations

import pytest

from omm_axes import analysis
from omm_axes.analysis import orientation, rigidity, structure, temperature, transport

MODULES = (rigidity, orientation, transport, structure, temperature)


def test_package_exports_exactly_the_public_functions_of_its_modules():
    public = [name for module in MODULES for name in module.__all__]
    assert len(public) == len(set(public)), "a name is public in two modules"
    assert sorted(analysis.__all__) == sorted(public)


@pytest.mark.parametrize("module", MODULES, ids=lambda module: module.__name__.rsplit(".", 1)[-1])
def test_exported_names_are_the_module_functions(module):
    for name in module.__all__:
        assert callable(getattr(module, name))
        assert getattr(analysis, name) is getattr(module, name)
