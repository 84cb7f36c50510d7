"""Help: every key of the console (from :data:`exoapp.tui.keys.KEYMAP`)."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import DataTable, Static

from exoapp.tui.keys import KEYMAP

__all__ = ["HelpScreen"]


class HelpScreen(ModalScreen[None]):
    BINDINGS = [("escape,q,question_mark,f1", "dismiss", "Close")]

    def compose(self) -> ComposeResult:
        with Vertical(id="help"):
            yield Static("[b]exoapp console: keys[/b]   (escape closes)", id="help-title")
            table = DataTable(id="help-table", show_cursor=False, zebra_stripes=True)
            table.add_columns("where", "key", "does")
            for where, keys, what in KEYMAP:
                table.add_row(where, keys, what)
            yield table

    def action_dismiss(self) -> None:  # type: ignore[override]
        self.dismiss(None)
