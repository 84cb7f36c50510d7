"""Help: every key of the console (from :data:`exoapp.tui.keys.KEYMAP`)."""

from __future__ import annotations

from rich.table import Table
from textual.app import ComposeResult
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

from exoapp.tui.keys import KEYMAP

__all__ = ["HelpScreen", "key_table"]


def key_table() -> Table:
    t = Table(box=None, expand=True, padding=(0, 1), show_edge=False)
    t.add_column("where", style="bold", no_wrap=True)
    t.add_column("key", style="bold cyan", no_wrap=True)
    t.add_column("does", ratio=1)
    for where, keys, what in KEYMAP:
        t.add_row(where, keys, what)
    return t


class HelpScreen(ModalScreen[None]):
    BINDINGS = [("escape,q,question_mark,f1", "dismiss", "Close")]

    def compose(self) -> ComposeResult:
        with Vertical(id="help"):
            yield Static("[b]exoapp console: keys[/b]   (escape closes)", id="help-title")
            with VerticalScroll(id="help-body"):
                yield Static(key_table(), id="help-table")

    def action_dismiss(self) -> None:  # type: ignore[override]
        self.dismiss(None)
