"""What dmn-bench and dmn-eval write: the one text-table printer, CSV and JSON (valid JSON: NaN -> null), each atomically."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from dataclasses import dataclass
from typing import Any, Sequence

from dmn_runtime.io.atomic import write_bytes
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Output

# The suffix each report's output must end in, so that a report never replaces a file of another kind (an image
# given to --json by mistake): every command's --json and --csv are these outputs (``report_output``).
REPORT_SUFFIXES = {"--json": (".json",), "--csv": (".csv",)}


def report_output(option: str, path: Path) -> Output:
    """--json or --csv and its path -> the Output a path plan checks (``validation.paths.check_paths``): its suffix,
    never an input, never over a file of another kind."""
    return Output(option, Path(path), suffixes=REPORT_SUFFIXES[option])


@dataclass(frozen=True)
class Column:
    """One column of a text table: the row's ``key``, its ``header`` (the key by default), the ``fmt`` of a value and
    the least ``width``."""
    key: str
    fmt: str = "{}"
    width: int = 0
    header: str = ""


def format_table(rows: list[dict], columns: Sequence[Column], *, gap: str = "  ") -> str:
    """Rows -> the aligned text table every command prints (dmn-bench's rows and profiles, dmn-eval's metrics):
    right-justified columns; a missing or non-finite value prints as '-', control characters in a cell (a model's
    file name) escaped (``one_line``)."""
    def cell(row: dict, column: Column) -> str:
        value = row.get(column.key)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "-"
        return one_line(column.fmt.format(value))

    headers = [column.header or column.key for column in columns]
    widths = [max(column.width, len(header)) for column, header in zip(columns, headers)]
    lines = [gap.join(header.rjust(width) for header, width in zip(headers, widths))]
    lines += [gap.join(cell(row, column).rjust(width) for column, width in zip(columns, widths)) for row in rows]
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict]) -> None:
    keys = [key for key in rows[0] if key != "extra"] if rows else []
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, keys, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_bytes(path, text.getvalue().encode())


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, inf) replaced by None, which JSON writes as null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    return value


def write_json(path: Path, report: dict) -> None:
    """``report`` -> strict JSON (non-finite numbers as null), written atomically."""
    write_bytes(path, (json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n").encode())
