"""Deterministic random streams for the simulator, drawn in blocks.

Every random quantity of a plant run comes from a named stream derived from the run's seed
(``numpy.random.SeedSequence(seed, spawn_key=(crc32(name),))``): adding a stream never
changes the numbers of the others, and a given seed reproduces a run exactly.

:class:`NormalBlock` serves standard-normal floats to scalar hot paths: numbers are drawn
``block`` at a time with numpy and handed out from a Python list (indexing a list costs
~30 ns; drawing one numpy scalar ~1 us).
"""

from __future__ import annotations

import zlib

import numpy as np

__all__ = ["stream", "NormalBlock"]


def stream(seed: int | tuple[int, ...], name: str) -> np.random.Generator:
    """Independent generator ``name`` of the run seeded by ``seed`` (int or int tuple)."""
    entropy = list(seed) if isinstance(seed, tuple) else int(seed)
    ss = np.random.SeedSequence(entropy, spawn_key=(zlib.crc32(name.encode()),))
    return np.random.Generator(np.random.PCG64(ss))


class NormalBlock:
    """Standard-normal floats, ``block`` at a time. ``scale`` multiplies every value."""

    __slots__ = ("rng", "block", "scale", "buf", "i")

    def __init__(self, rng: np.random.Generator, scale: float = 1.0, block: int = 4096):
        self.rng = rng
        self.block = int(block)
        self.scale = float(scale)
        self.buf: list[float] = []
        self.i = 0
        self.refill()

    def refill(self) -> None:
        self.buf = (self.rng.standard_normal(self.block) * self.scale).tolist()
        self.i = 0

    def next(self) -> float:
        i = self.i
        if i >= self.block:
            self.refill()
            i = 0
        self.i = i + 1
        return self.buf[i]

    def array(self, n: int) -> np.ndarray:
        """``n`` values as an array (vectorized consumers)."""
        return self.rng.standard_normal(n) * self.scale
