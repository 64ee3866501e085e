import subprocess
import sys

import pytest


@pytest.mark.parametrize("statement", [
    "import dmn_runtime",
    "import numpy; from dmn_runtime import load_model; load_model('kitti2015', backend='onnxruntime').predict("
    "*[numpy.zeros((16, 16), 'uint8')] * 2)",
    "import dmn_runtime.cli.infer",
])
def test_the_runtime_never_imports_torch_ray_nor_openvino(statement):  # OpenVINO: only where it runs the model
    code = f"import sys; {statement}; print(*(name in sys.modules for name in ('torch', 'ray', 'openvino')))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False False False"


@pytest.mark.bf16
def test_bf16_imports_openvino_but_not_torch():
    code = ("import sys; from dmn_runtime import load_model; load_model('sintel', precision='bf16'); "
            "print('torch' in sys.modules, 'openvino' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False True"
