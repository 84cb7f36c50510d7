"""Component styles that survive a refresh: for widgets redrawn many times a second."""

from __future__ import annotations

from rich.style import Style
from textual.widget import Widget

__all__ = ["StyledWidget"]


class StyledWidget(Widget):
    """A widget whose :meth:`component_style` keeps each component class's rich style
    until the styles change (CSS reloaded, theme, pseudo-class): textual's own cache of
    them is emptied by every ``refresh()``, and a lookup costs ~0.3 ms - a large part of a
    live chart's redraw at 20 Hz."""

    def component_style(self, name: str) -> Style:
        cache = self.__dict__.setdefault("_exoapp_rich_styles", {})
        style = cache.get(name)
        if style is None:
            style = cache[name] = self.get_component_rich_style(name)
        return style

    def notify_style_update(self) -> None:
        self.__dict__.pop("_exoapp_rich_styles", None)
        super().notify_style_update()
