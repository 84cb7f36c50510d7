"""Braille line charts with numpy (no textual): the live plots' renderer.

A character cell holds 2 x 4 braille dots, so a ``width x height`` chart has a
``2 width x 4 height`` dot canvas. Each series is drawn as a connected line: every dot
column gets the span between the lowest and highest sample in it, joined to the previous
column's last sample. Everything is vectorized, so a 10 s window of a 1 kHz loop (10 000
samples) renders in well under a millisecond per series; plotting cost does not depend on
the loop rate. Deterministic: the same data give the same characters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["Canvas", "render", "nice_limits"]

# dot (column, row) -> bit of U+2800 + mask
_BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]], dtype=np.int32)
_GLYPHS = np.array([" "] + [chr(0x2800 + v) for v in range(1, 256)])


class Canvas:
    """Rendered chart: ``chars[r][c]`` the character, ``owner[r][c]`` the index of the
    series drawn last in that cell (-1: empty, ``len(series)+i``: horizontal line i)."""

    def __init__(self, chars: list[str], owner: np.ndarray) -> None:
        self.chars, self.owner = chars, owner
        self._runs: list | None = None

    def runs(self, row: int) -> list[tuple[str, int]]:
        """(text, owner) runs of one row, for styling. A blank cell joins the run before
        it (a space looks the same in any colour), so a row has few runs."""
        if self._runs is None:
            self._runs = self._all_runs()
        return self._runs[row]

    def _all_runs(self) -> list[list[tuple[str, int]]]:
        own = self.owner
        h, w = own.shape
        if w == 0:
            return [[] for _ in range(h)]
        filled = own >= 0
        idx = np.where(filled, np.arange(w)[None, :], 0)
        np.maximum.accumulate(idx, axis=1, out=idx)
        o = np.take_along_axis(own, idx, axis=1)
        o[~filled & (idx == 0) & ~filled[:, :1]] = -1     # leading blanks stay blank
        rr, cc = np.nonzero(np.diff(o, axis=1))
        cuts: list[list[int]] = [[] for _ in range(h)]
        for r, c in zip(rr.tolist(), cc.tolist()):
            cuts[r].append(c + 1)
        out = []
        for r in range(h):
            text, orow = self.chars[r], o[r]
            b = [0, *cuts[r], w]
            out.append([(text[i:j], int(orow[i])) for i, j in zip(b[:-1], b[1:])])
        return out


def nice_limits(lo: float, hi: float, min_span: float = 1e-9) -> tuple[float, float]:
    """Padded limits (5 % each side) that always have a positive span."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -1.0, 1.0
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        half = max(abs(mid) * 0.05, min_span, 1e-6)
        return mid - half, mid + half
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def _dots(x: np.ndarray, y: np.ndarray, xlim, ylim, pw: int, ph: int) -> np.ndarray:
    """Boolean (ph, pw) dot grid of one series (NaN samples break the line)."""
    grid = np.zeros((ph, pw), dtype=bool)
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return grid
    x0, x1 = xlim
    y0, y1 = ylim
    px = np.floor((x - x0) / (x1 - x0) * pw).astype(np.int64, copy=False) if x1 > x0 \
        else np.zeros(len(x), np.int64)
    py = np.rint((y1 - np.clip(y, y0, y1)) / (y1 - y0) * (ph - 1))
    inside = ok & (x >= x0) & (x <= x1)
    px = np.clip(px, 0, pw - 1)
    py = np.where(ok, py, 0).astype(np.int64)
    lo = np.full(pw, ph, dtype=np.int64)
    hi = np.full(pw, -1, dtype=np.int64)
    np.minimum.at(lo, px[inside], py[inside])
    np.maximum.at(hi, px[inside], py[inside])
    # join each column to the previous sample (the line between samples)
    idx = np.flatnonzero(inside)
    if len(idx) > 1:
        prev, cur = idx[:-1], idx[1:]
        joined = (cur - prev == 1) & (px[cur] != px[prev])
        c = px[cur[joined]]
        pp = py[prev[joined]]
        np.minimum.at(lo, c, np.minimum(pp, py[cur[joined]]))
        np.maximum.at(hi, c, np.maximum(pp, py[cur[joined]]))
    rows = np.arange(ph)[:, None]
    grid |= (rows >= lo[None, :]) & (rows <= hi[None, :])
    return grid


def _densify(x: np.ndarray, y: np.ndarray, xlim, pw: int) -> tuple[np.ndarray, np.ndarray]:
    """Sparse series (fewer samples than dot columns): add linearly interpolated samples
    at every dot column between the first and the last sample, so the line has no gaps."""
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2 or ok.sum() >= pw or xlim[1] <= xlim[0]:
        return x, y
    xs, ys = x[ok], y[ok]
    order = np.argsort(xs, kind="stable")
    xs, ys = xs[order], ys[order]
    cols = xlim[0] + (np.arange(pw) + 0.5) * (xlim[1] - xlim[0]) / pw
    cols = cols[(cols > xs[0]) & (cols < xs[-1])]
    xx = np.concatenate([xs, cols])
    yy = np.concatenate([ys, np.interp(cols, xs, ys)])
    order = np.argsort(xx, kind="stable")
    return xx[order], yy[order]


def _cells(grid: np.ndarray, width: int, height: int) -> np.ndarray:
    g = grid.reshape(height, 4, width, 2).astype(np.int32)
    return np.einsum("hrwc,rc->hw", g, _BITS)


def render(width: int, height: int, series: Sequence[tuple[np.ndarray, np.ndarray]],
           xlim: tuple[float, float], ylim: tuple[float, float],
           hlines: Sequence[float] = ()) -> Canvas:
    """Draw ``series`` ((x, y) arrays) and horizontal lines ``hlines`` (y values, dashed)
    on a ``width x height`` cell canvas."""
    width, height = max(1, int(width)), max(1, int(height))
    pw, ph = 2 * width, 4 * height
    mask = np.zeros((height, width), dtype=np.int32)
    owner = np.full((height, width), -1, dtype=np.int32)
    n = len(series)
    for i, yv in enumerate(hlines):
        if not math.isfinite(yv) or not ylim[0] <= yv <= ylim[1]:
            continue
        grid = np.zeros((ph, pw), dtype=bool)
        r = int(round((ylim[1] - yv) / (ylim[1] - ylim[0]) * (ph - 1)))
        grid[r, :] = (np.arange(pw) // 2) % 3 != 2          # dashed
        m = _cells(grid, width, height)
        mask |= m
        owner[m > 0] = n + i
    for i, (x, y) in enumerate(series):
        x, y = _densify(np.asarray(x, float), np.asarray(y, float), xlim, pw)
        grid = _dots(x, y, xlim, ylim, pw, ph)
        m = _cells(grid, width, height)
        mask |= m
        owner[m > 0] = i
    cells = _GLYPHS[mask]
    chars = ["".join(row) for row in cells.tolist()]
    return Canvas(chars, owner)
