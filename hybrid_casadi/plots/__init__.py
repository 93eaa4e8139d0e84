"""Figures and exports of solved robots.

One view convention for every figure (`views`): front = looking along +z (y right, x up),
side = z right, x up. Modules: `views` (the convention, the magnet outline, depth
markers), `robot` (one robot: `plot_robot`, `plot_view`), `workspace` (`plot_workspace`),
`batch` (`plot_case`, `plot_summary`), `dexterity` (`plot_dexterity`), `export` (`export_vtk`,
`export_html`).

Every plot function returns the matplotlib Figure, accepts axes to draw into (notebooks)
and writes a file when given a path. Nothing here imports matplotlib until a plot function
is called: the names below are loaded on first use.
"""

from __future__ import annotations

import importlib

_NAMES = {"plot_robot": "robot", "plot_view": "robot", "draw_3d": "robot", "_draw_view": "robot",
          "plot_workspace": "workspace", "plot_case": "batch", "plot_summary": "batch",
          "export_vtk": "export", "export_html": "export", "use_file_backend": "robot",
          "VIEWS": "views", "View": "views", "get_view": "views", "plot_dexterity": "dexterity"}

__all__ = sorted(n for n in _NAMES if not n.startswith("_"))


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(importlib.import_module(f"{__name__}.{_NAMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_NAMES))
