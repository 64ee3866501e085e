"""What dmn-bench and dmn-eval write: the text table, CSV and JSON (valid JSON: NaN -> null), each atomically."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

from dmn_runtime.io.atomic import write_bytes
from dmn_runtime.validation.messages import one_line

TABLE = [("resolution", "{}", 10), ("variant", "{}", 8), ("model", "{}", 9), ("provider", "{}", 8),
         ("batch", "{}", 5), ("streams", "{}", 7), ("threads", "{}", 7), ("hz", "{:.2f}", 8), ("hz_end_to_end", "{:.2f}", 8),
         ("p50_ms", "{:.1f}", 8), ("p90_ms", "{:.1f}", 8), ("p99_ms", "{:.1f}", 8),
         ("gflop_per_frame", "{:.2f}", 7), ("gflops_achieved", "{:.1f}", 7), ("claim_hz", "{:g}", 5),
         ("ratio_to_claim", "{:.3f}", 6)]
HEADERS = {"hz_end_to_end": "e2e_hz", "gflop_per_frame": "GFLOP", "gflops_achieved": "GFLOP/s",
           "claim_hz": "paper", "ratio_to_claim": "ratio"}


def format_table(rows: list[dict]) -> str:
    """Rows -> aligned text table; missing values print as '-', control characters in a cell (a model's file name)
    escaped (``one_line``)."""
    def cell(row, key, fmt):
        return "-" if row.get(key) is None else one_line(fmt.format(row[key]))
    widths = [max(width, len(HEADERS.get(key, key))) for key, _, width in TABLE]
    lines = ["  ".join(HEADERS.get(key, key).rjust(w) for (key, _, _), w in zip(TABLE, widths))]
    lines += ["  ".join(cell(row, key, fmt).rjust(w) for (key, fmt, _), w in zip(TABLE, widths)) for row in rows]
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
