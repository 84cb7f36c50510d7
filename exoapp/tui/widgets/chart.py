"""A live line chart (braille dots, numpy-rendered by :mod:`exoapp.tui.raster`).

Row 0 is the legend, the left gutter the y-axis labels; the series' colours come from the
component classes ``chart--series-0..3`` and ``chart--line`` (horizontal lines such as a
threshold) in the app's .tcss.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip

from exoapp.tui.raster import nice_limits, render
from exoapp.tui.widgets.styled import StyledWidget

__all__ = ["Chart"]

_GUTTER = 8


def _fmt(v: float) -> str:
    if not math.isfinite(v):
        return ""
    a = abs(v)
    if a >= 1000:
        s = f"{v:.0f}"
    elif a >= 100:
        s = f"{v:.0f}"
    elif a >= 10:
        s = f"{v:.1f}"
    else:
        s = f"{v:.3g}" if a >= 0.01 or v == 0 else f"{v:.0e}"
    return s[:_GUTTER - 1]


class Chart(StyledWidget):
    """Series over a shared x range; :meth:`set_data` replaces them and redraws."""

    COMPONENT_CLASSES = {"chart--series-0", "chart--series-1", "chart--series-2",
                         "chart--series-3", "chart--line", "chart--axis", "chart--legend"}

    def __init__(self, labels: Sequence[str] = (), line_labels: Sequence[str] = (), *,
                 ylim: tuple[float, float] | None = None, name: str | None = None,
                 id: str | None = None, classes: str | None = None) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.labels, self.line_labels = list(labels), list(line_labels)
        self.fixed_ylim = ylim
        self._series: list[tuple[np.ndarray, np.ndarray]] = []
        self._xlim: tuple[float, float] = (0.0, 1.0)
        self._hlines: list[float] = []
        self._lines: list[Strip] = []
        self._built_for: tuple | None = None
        self.ylim: tuple[float, float] = (-1.0, 1.0)
        self.updates = 0                       # set_data calls (tests: refresh rate)

    def set_data(self, series: Sequence[tuple[np.ndarray, np.ndarray]],
                 xlim: tuple[float, float], hlines: Sequence[float] = (),
                 labels: Sequence[str] | None = None) -> None:
        self._series = [(np.asarray(x, float), np.asarray(y, float)) for x, y in series]
        self._xlim = (float(xlim[0]), float(xlim[1]))
        self._hlines = [float(h) for h in hlines]
        if labels is not None:
            self.labels = list(labels)
        self._built_for = None
        self.updates += 1
        self.refresh()

    def _limits(self) -> tuple[float, float]:
        if self.fixed_ylim is not None:
            return self.fixed_ylim
        vals = [y[np.isfinite(y)] for _, y in self._series]
        vals = [v for v in vals if len(v)]
        hl = [h for h in self._hlines if math.isfinite(h)]
        if not vals and not hl:
            return -1.0, 1.0
        lo = min([float(v.min()) for v in vals] + hl)
        hi = max([float(v.max()) for v in vals] + hl)
        return nice_limits(lo, hi, min_span=1e-3 * max(1.0, abs(lo), abs(hi)))

    def _styles(self):
        """owner (:class:`~exoapp.tui.raster.Canvas`) -> style."""
        n, blank = len(self._series), Style()
        line = self.component_style("chart--line")
        series = [self.component_style(f"chart--series-{i}") for i in range(4)]

        def style(owner: int) -> Style:
            return blank if owner < 0 else line if owner >= n else series[owner % 4]
        return style

    def _build(self) -> None:
        w, h = self.size.width, self.size.height
        self._built_for = (w, h)
        lines: list[Strip] = []
        if w < _GUTTER + 4 or h < 2:
            self._lines = [Strip.blank(w) for _ in range(h)]
            return
        style = self._styles()
        n = len(self._series)
        legend: list[Segment] = []
        lst = self.component_style("chart--legend")
        for i, lab in enumerate(self.labels[:n] or self.labels):
            legend += [Segment("━ ", style(i)), Segment(lab + "  ", lst)]
        for j, lab in enumerate(self.line_labels):
            legend += [Segment("┄ ", style(n + j)), Segment(lab + "  ", lst)]
        lines.append(Strip(legend).crop_extend(0, w, None))
        ph = h - 1
        pw = w - _GUTTER
        self.ylim = lo, hi = self._limits()
        canvas = render(pw, ph, self._series, self._xlim, (lo, hi), self._hlines)
        axis = self.component_style("chart--axis")
        labels = {0: _fmt(hi), ph - 1: _fmt(lo)}
        if ph >= 5:
            labels[(ph - 1) // 2] = _fmt(0.5 * (lo + hi))
        for r in range(ph):
            lab = labels.get(r, "")
            segs = [Segment(lab.rjust(_GUTTER - 1) + ("┤" if lab else "│"), axis)]
            segs += [Segment(text, style(own)) for text, own in canvas.runs(r)]
            lines.append(Strip(segs).crop_extend(0, w, None))
        self._lines = lines

    def render_line(self, y: int) -> Strip:
        size = self.size
        if self._built_for != (size.width, size.height):
            self._build()
        return self._lines[y] if y < len(self._lines) else Strip.blank(size.width)

    def notify_style_update(self) -> None:
        self._built_for = None      # new colours for the drawn lines too (no new data)
        super().notify_style_update()

    def on_resize(self) -> None:
        self._built_for = None
        self.refresh()
