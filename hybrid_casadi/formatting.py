"""Text forms of input values and numbers for CSV cells, tables and plot labels."""

from __future__ import annotations

from typing import Any

from .jsonio import csv_cell


def format_value(v: Any) -> str:
    """An axis value for the CSV: numbers as written, vectors as "[0, 1, 0]"."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(format_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def num(x: Any) -> str:
    """A measured or computed number for a CSV cell (m, s): empty when None or non-finite."""
    return csv_cell(x)
