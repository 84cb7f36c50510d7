"""The top line of every screen: what it is, and the emergency stop key, always visible."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Static

__all__ = ["TitleBar"]


class TitleBar(Horizontal):
    def __init__(self, text: str = "", *, id: str | None = None) -> None:
        super().__init__(id=id, classes="titlebar")
        self._text = text

    def compose(self) -> ComposeResult:
        yield Static(self._text, classes="title-text")
        yield Static(" E-STOP: ctrl+e or ! ", classes="estop-hint")

    def update(self, text: str) -> None:
        if text == self._text and self.is_mounted:
            return
        self._text = text
        if self.is_mounted:
            self.query_one(".title-text", Static).update(text, layout=False)
