"""The package's lazy names: each served from the module that owns it; the package and dmn-infer --help import
none of the heavy libraries."""
from __future__ import annotations

import subprocess
import sys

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


@pytest.mark.parametrize("code", ["import dmn_runtime", "from dmn_runtime.cli.infer import main\n"
                                  "try:\n    main(['--help'])\nexcept SystemExit:\n    pass"])
def test_the_package_and_dmn_infer_help_import_no_numpy_opencv_or_onnx_runtime(code):
    listed = "import sys\nprint(sorted({'numpy', 'cv2', 'onnxruntime', 'openvino', 'torch'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", f"{code}\n{listed}"], capture_output=True, text=True, check=True)
    assert result.stdout.splitlines()[-1] == "[]"
