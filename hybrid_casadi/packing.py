"""Named blocks of a flat CasADi vector (NLP variables or parameters) and their numeric packing."""

from __future__ import annotations

import casadi as ca
import numpy as np


class Pack:
    """An ordered set of named symbolic blocks concatenated into one SX column.

    `add(name, n)` returns the SX block; `vector` is the concatenation;
    `pack(values)` builds the numeric vector from a dict of arrays (missing blocks
    take `default`), `unpack(x)` returns a dict of numpy arrays.
    """

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.blocks: dict[str, tuple[int, int]] = {}
        self._syms: list[ca.SX] = []
        self._size = 0

    def add(self, name: str, n: int) -> ca.SX:
        if name in self.blocks:
            raise KeyError(name)
        sym = ca.SX.sym(f"{self.prefix}_{name}", n)
        self.blocks[name] = (self._size, n)
        self._syms.append(sym)
        self._size += n
        return sym

    @property
    def size(self) -> int:
        return self._size

    @property
    def vector(self) -> ca.SX:
        return ca.vertcat(*self._syms) if self._syms else ca.SX(0, 1)

    def slice(self, name: str) -> slice:
        start, n = self.blocks[name]
        return slice(start, start + n)

    def pack(self, values: dict, default: float = 0.0) -> np.ndarray:
        out = np.full(self._size, default, dtype=float)
        for name, value in values.items():
            if name in self.blocks:
                out[self.slice(name)] = np.ravel(np.asarray(value, dtype=float))
        return out

    def unpack(self, x) -> dict[str, np.ndarray]:
        x = np.asarray(x, dtype=float).ravel()
        return {name: x[self.slice(name)].copy() for name in self.blocks}
