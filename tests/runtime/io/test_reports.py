"""The text table dmn-bench prints."""
from dmn_runtime.io.reports import format_table


def test_a_table_cell_is_one_line_whatever_the_model_name_holds():
    table = format_table([{"resolution": "64x32", "model": "a\nb\x1b.onnx"}])
    assert table.splitlines()[1].split()[:3] == ["64x32", "-", "a\\nb\\x1b.onnx"]
    assert len(table.splitlines()) == 2
