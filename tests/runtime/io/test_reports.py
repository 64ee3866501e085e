"""The one text-table printer (dmn-bench's and dmn-eval's tables)."""
import pytest

from dmn_runtime.io.reports import Column, format_table

COLUMNS = (Column("resolution", width=10), Column("hz", "{:.2f}", 6, "Hz"), Column("model", width=5))


def test_a_table_cell_is_one_line_whatever_the_model_name_holds():
    table = format_table([{"resolution": "64x32", "model": "a\nb\x1b.onnx"}], COLUMNS)
    assert table.splitlines()[1].split() == ["64x32", "-", "a\\nb\\x1b.onnx"]
    assert len(table.splitlines()) == 2


@pytest.mark.parametrize("gap", ["  ", " "])
def test_columns_are_right_justified_to_their_width_or_header_and_non_finite_is_a_dash(gap):
    table = format_table([{"resolution": "8x8", "hz": 12.345, "model": "m"}, {"hz": float("nan")}], COLUMNS, gap=gap)
    assert table.splitlines() == [gap.join(["resolution", "    Hz", "model"]),
                                  gap.join(["       8x8", " 12.35", "    m"]),
                                  gap.join(["         -", "     -", "    -"])]
