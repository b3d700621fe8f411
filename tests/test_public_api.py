"""Every advertised public name resolves (the top level re-exports lazily)."""

from __future__ import annotations

import importlib

import pytest

MODULES = (
    "choiceset",
    "choiceset.tasks",
    "choiceset.generators",
    "choiceset.learners",
    "choiceset.experiments",
)


@pytest.mark.parametrize("module", MODULES)
def test_all_names_resolve(module):
    mod = importlib.import_module(module)
    missing = [name for name in mod.__all__ if not hasattr(mod, name)]
    assert not missing, f"{module}.__all__ names that do not resolve: {missing}"


def test_unknown_attribute_is_an_attribute_error():
    import choiceset

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        choiceset.nope  # noqa: B018
