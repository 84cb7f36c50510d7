"""A checkbox whose box is empty until it is ticked.

Textual's :class:`~textual.widgets.Checkbox` draws the same ``X`` ticked and unticked and
tells them apart by colour only: on a monochrome terminal (or to a colour-blind operator)
both read as ticked. Here the mark is there only when the box is ticked."""

from __future__ import annotations

from textual.content import Content
from textual.widgets import Checkbox

__all__ = ["TickBox"]


class TickBox(Checkbox):
    """:class:`~textual.widgets.Checkbox` with ``[X]`` ticked and ``[ ]`` unticked."""

    BUTTON_INNER = "X"
    BUTTON_INNER_OFF = " "

    @property
    def _button(self) -> Content:
        # the base class draws BUTTON_INNER in the box: swap it for the unticked state
        if self.value:
            return super()._button
        self.BUTTON_INNER = self.BUTTON_INNER_OFF
        try:
            return super()._button
        finally:
            del self.BUTTON_INNER
