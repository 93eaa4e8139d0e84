"""Batch figures (kept at this path for its importers): see `hybrid_casadi.plots.batch`."""

from __future__ import annotations

from .plots.batch import LOAD_COLORS, axis_label, plot_case, plot_summary

__all__ = ["LOAD_COLORS", "axis_label", "plot_case", "plot_summary"]
