"""A one-line gauge: a value against a threshold (the EMG envelope against its gate)."""

from __future__ import annotations

import math

from rich.text import Text

from exoapp.tui.widgets.styled import StyledWidget

__all__ = ["ThresholdGauge"]


class ThresholdGauge(StyledWidget):
    """``label [#####|....] value / threshold``; full scale = ``scale`` x threshold.
    Styles: ``gauge--below``, ``gauge--above``, ``gauge--mark`` component classes."""

    COMPONENT_CLASSES = {"gauge--below", "gauge--above", "gauge--mark", "gauge--empty"}

    def __init__(self, label: str = "EMG", scale: float = 3.0, *, id: str | None = None,
                 classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.label, self.scale = label, scale
        self.value = self.threshold = math.nan

    def set_value(self, value: float, threshold: float) -> None:
        self.value, self.threshold = value, threshold
        self.refresh()

    def render(self) -> Text:
        v, thr = self.value, self.threshold
        nums = (f" {v:.3f} / {thr:.3f}" if math.isfinite(v) and math.isfinite(thr)
                else " -- / --")
        head = f"{self.label} "
        width = max(4, self.size.width - len(head) - len(nums) - 2)
        t = Text(head)
        if not (math.isfinite(v) and math.isfinite(thr)) or thr <= 0:
            t.append("[" + " " * width + "]", self.component_style("gauge--empty"))
            t.append(nums)
            return t
        full = self.scale * thr
        fill = int(round(min(max(v / full, 0.0), 1.0) * width))
        mark = min(width - 1, int(round(width / self.scale)))
        style = self.component_style("gauge--above" if v >= thr else "gauge--below")
        empty = self.component_style("gauge--empty")
        mark_style = self.component_style("gauge--mark")
        # a few runs, not a span per cell (one per cell cost ~6 ms a refresh)
        t.append("[")
        t.append("█" * min(fill, mark), style)
        t.append("·" * (mark - fill), empty)
        t.append("|", mark_style)
        t.append("█" * (fill - mark - 1), style)
        t.append("·" * (width - max(fill, mark + 1)), empty)
        t.append("]")
        t.append(nums)
        return t
