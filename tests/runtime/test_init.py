"""The package's lazy names: each served from the module that owns it."""
from __future__ import annotations

import pytest

import dmn_runtime
from dmn_runtime import contract, model, registry


@pytest.mark.parametrize("name, owner", [("load_model", model), ("DisparityModel", model),
                                         ("ModelMetadata", contract), ("BUNDLED", registry),
                                         ("DEFAULT_MODEL", registry)])
def test_lazy_name_is_the_owners(name, owner):
    assert getattr(dmn_runtime, name) is getattr(owner, name)


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="^module 'dmn_runtime' has no attribute 'nothing'$"):
        dmn_runtime.nothing
