"""Result objects of the public API: typed views of the JSON objects the CLI prints.

Each result keeps the full JSON object of its command (``data``; the keys of
``docs/interface.md``) and exposes the main keys as typed attributes, vectors as numpy
arrays in SI units. ``to_json()`` is exactly what ``hybrid-casadi ... --json`` prints, and
``result["key"]`` reads any key of the object.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .jsonio import dumps


def _array(value) -> np.ndarray | None:
    return None if value is None else np.asarray(value, dtype=float)


def json_text(obj: dict, indent: int | None = None) -> str:
    """The one JSON encoding of every result (stdout, case files): `hybrid_casadi.jsonio.dumps`,
    RFC 8259 strict, so a non-finite number (a failed solve's NaN) is written as ``null``."""
    return dumps(obj, indent=indent)


@dataclass(frozen=True)
class Result:
    """Common behaviour: dict-style access, ``to_dict()`` and ``to_json()``."""

    data: dict = field(repr=False)

    def __getitem__(self, key: str):
        return self.data[key]

    def get(self, key: str, default=None):
        """``data.get(key, default)``."""
        return self.data.get(key, default)

    @property
    def status(self) -> str:
        """``solved``, ``failed``, ``unreachable`` (IK) or ``inaccurate``."""
        return self.data.get("status", "solved")

    @property
    def solved(self) -> bool:
        """True when ``status == "solved"``."""
        return self.status == "solved"

    def to_dict(self) -> dict:
        """A deep copy of the JSON object."""
        return copy.deepcopy(self.data)

    def to_json(self, indent: int | None = None) -> str:
        """The JSON text the CLI prints with ``--json`` (strict: non-finite numbers as null)."""
        return json_text(self.data, indent)


@dataclass(frozen=True, repr=False)
class ForwardResult(Result):
    """A forward solve (``hybrid-casadi forward --json``).

    Attributes: ``model``; ``tube_tip`` (3,) m; ``tube_tip_rotation`` (3, 3), columns the body
    axes in the world frame; ``centerline`` (n, 4) rows [s, x, y, z] m; ``balls`` and
    ``dipoles`` (N, 3), proximal first (None for a tube alone); ``tip`` (3,) m, the distal
    ball's centre (the tube tip for a tube alone); ``tip_direction`` (3,) unit; ``energy``
    (dict, J); ``stable`` (bool, None for the closed form); ``active_contacts``; ``solver``.
    """

    @property
    def model(self) -> str:
        return self.data["model"]

    @property
    def tube_tip(self) -> np.ndarray:
        return _array(self.data.get("tube_tip"))

    @property
    def tube_tip_rotation(self) -> np.ndarray:
        return _array(self.data.get("tube_tip_rotation"))

    @property
    def centerline(self) -> np.ndarray:
        return _array(self.data.get("centerline"))

    @property
    def balls(self) -> np.ndarray | None:
        return _array(self.data.get("balls"))

    @property
    def dipoles(self) -> np.ndarray | None:
        return _array(self.data.get("dipoles"))

    @property
    def tip(self) -> np.ndarray:
        return _array(self.data.get("tip"))

    @property
    def tip_direction(self) -> np.ndarray:
        return _array(self.data.get("tip_direction"))

    @property
    def energy(self) -> dict:
        return self.data.get("energy") or {}

    @property
    def stable(self) -> bool | None:
        return self.data.get("stable")

    @property
    def active_contacts(self) -> list:
        return self.data.get("active_contacts") or []

    @property
    def solver(self) -> dict:
        return self.data.get("solver") or {}

    def __repr__(self) -> str:
        tip = "None" if self.tip is None else "[" + ", ".join(f"{1e3 * c:.3f}" for c in self.tip) + "] mm"
        return f"ForwardResult(model={self.model!r}, status={self.status!r}, tip={tip}, stable={self.stable})"


@dataclass(frozen=True, repr=False)
class IKResult(Result):
    """An inverse-kinematics solve (``hybrid-casadi ik --json``).

    Attributes: ``model``; ``tendon_tensions`` (N, one per tendon); ``base_rotation`` (rad);
    ``field_direction`` (unit); ``magnet`` (dict ``position`` m, ``direction`` unit, or None);
    ``tip``, ``tip_direction``, ``position_error`` (m) and ``direction_error`` (rad) of the
    forward re-solve from the found inputs, whose full result is ``forward``; ``reason``.
    """

    @property
    def model(self) -> str:
        return self.data["model"]

    @property
    def tendon_tensions(self) -> np.ndarray | None:
        return _array(self.data.get("tendon_tensions"))

    @property
    def base_rotation(self) -> float | None:
        return self.data.get("base_rotation")

    @property
    def field_direction(self) -> np.ndarray | None:
        return _array(self.data.get("field_direction"))

    @property
    def magnet(self) -> dict | None:
        return self.data.get("magnet")

    @property
    def tip(self) -> np.ndarray | None:
        return _array(self.data.get("tip"))

    @property
    def tip_direction(self) -> np.ndarray | None:
        return _array(self.data.get("tip_direction"))

    @property
    def position_error(self) -> float | None:
        return self.data.get("position_error")

    @property
    def direction_error(self) -> float | None:
        return self.data.get("direction_error")

    @property
    def reason(self) -> str | None:
        return self.data.get("reason")

    @property
    def forward(self) -> ForwardResult | None:
        fwd = self.data.get("forward")
        return None if fwd is None else ForwardResult(fwd)

    def __repr__(self) -> str:
        err = self.position_error
        err_text = "None" if err is None else f"{1e3 * err:.4f} mm"
        return f"IKResult(model={self.model!r}, status={self.status!r}, position_error={err_text})"


@dataclass(frozen=True, repr=False)
class WorkspaceResult(Result):
    """The dexterous workspace (``hybrid-casadi workspace --json``, closed form, paper IV).

    Attributes: ``r_d`` (m), ``chain_length`` n d (m), ``dexterous_band`` [lo, hi] (m),
    ``r`` (m) and the angle ranges ``alpha_M``, ``beta_M`` (rad) on it.
    """

    @property
    def r_d(self) -> float:
        return self.data["r_d"]

    @property
    def chain_length(self) -> float:
        return self.data["chain_length"]

    @property
    def dexterous_band(self) -> np.ndarray:
        return _array(self.data["dexterous_band"])

    @property
    def r(self) -> np.ndarray:
        return _array(self.data["r"])

    @property
    def alpha_M(self) -> np.ndarray:  # noqa: N802 - the paper's symbol
        return _array(self.data["alpha_M"])

    @property
    def beta_M(self) -> np.ndarray:  # noqa: N802 - the paper's symbol
        return _array(self.data["beta_M"])

    def __repr__(self) -> str:
        return f"WorkspaceResult(r_d={1e3 * self.r_d:.3f} mm, chain_length={1e3 * self.chain_length:.3f} mm)"
