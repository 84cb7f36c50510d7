"""A one-line gauge: a value against a threshold (the EMG envelope against its gate)."""

from __future__ import annotations

import math

from rich.text import Text
from textual.widget import Widget

__all__ = ["ThresholdGauge"]


class ThresholdGauge(Widget):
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
            t.append("[" + " " * width + "]", self.get_component_rich_style("gauge--empty"))
            t.append(nums)
            return t
        full = self.scale * thr
        fill = int(round(min(max(v / full, 0.0), 1.0) * width))
        mark = min(width - 1, int(round(width / self.scale)))
        style = self.get_component_rich_style("gauge--above" if v >= thr else "gauge--below")
        empty = self.get_component_rich_style("gauge--empty")
        mark_style = self.get_component_rich_style("gauge--mark")
        t.append("[")
        for i in range(width):
            if i == mark:
                t.append("|", mark_style)
            elif i < fill:
                t.append("█", style)
            else:
                t.append("·", empty)
        t.append("]")
        t.append(nums)
        return t
