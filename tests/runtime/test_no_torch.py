import subprocess
import sys

import pytest


@pytest.mark.parametrize("statement", [
    "import dmn_runtime",
    "import numpy; from dmn_runtime import load_model; load_model('kitti2015').predict(*[numpy.zeros((16, 16), "
    "'uint8')] * 2)",
    "import dmn_runtime.cli",
])
def test_the_runtime_never_imports_torch_nor_ray(statement):
    code = f"import sys; {statement}; print('torch' in sys.modules, 'ray' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False False"


def test_the_distributed_module_imports_ray_but_not_torch():
    pytest.importorskip("ray")
    code = "import sys; import dmn_runtime.distributed; print('torch' in sys.modules, 'ray' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False True"
