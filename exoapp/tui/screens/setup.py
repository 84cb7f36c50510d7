"""Set-up screen: subject, protocol, device, backend, controller; errors shown in place.

Enter (or the button) validates in a worker (the protocol file with the chosen overrides,
feasibility included: :func:`exoapp.tui.link.load_console_protocol`; the data folder it
records into must be creatable and writable); a one-line error goes under the field it
names, else the calibration screen opens. Editing a field clears its error.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from textual import on, work
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.markup import escape
from textual.screen import Screen
from textual.widgets import Button, Footer, Input, Label, Select, Static

from exoapp.tui import messages as M

from exoapp.tui.widgets.titlebar import TitleBar

__all__ = ["SetupScreen", "data_dir_problem", "field_of_error"]

_SUBJECT_RE = re.compile(r"^[A-Za-z0-9_.-]{1,32}$")
FIELDS = ("subject", "protocol", "device", "backend", "controller", "out")
#: what an edited field's error depends on (the data folder may be the protocol's)
_CLEARS = {"protocol": ("protocol", "out")}


def data_dir_problem(path: Path) -> str | None:
    """Why the data folder ``path`` cannot be used (None: it can). It, or else the nearest
    existing folder above it (where it would be made), must be a directory this process
    can write to. Creates nothing."""
    cur = Path(path)
    try:
        while not cur.exists():
            if cur.parent == cur:
                break
            cur = cur.parent
        if not cur.is_dir():
            return f"{cur} is not a folder"
        if not os.access(cur, os.W_OK | os.X_OK):
            return "not writable" if cur == path else f"{cur} is not writable"
    except OSError as e:
        return f"{type(e).__name__}: {e.strerror or e}"
    return None


def field_of_error(key: str | None, message: str) -> str:
    """Which form field a ConfigError belongs to (by its key, else its text)."""
    k = (key or "").split(".")[0].split("[")[0]
    if k in ("device", "backend", "controller"):
        return k
    low = message.lower()
    if low.startswith("backend ") or "unknown backend" in low:
        return "backend"
    return "protocol"


def _choices():
    from exoapp.control.controller import available_controllers
    from exoapp.io.registry import available_backends
    from exoapp.model.device import list_devices

    return list_devices(), available_backends(), available_controllers()


class SetupScreen(Screen):
    """The first screen (module doc)."""

    BINDINGS = [("enter", "submit", "Check and continue")]

    def compose(self) -> ComposeResult:
        cfg = self.app.config
        devices, backends, controllers = _choices()
        yield TitleBar("exoapp operator console: set-up")
        with VerticalScroll(id="setup-form"):
            yield from self._field("subject", "Subject ID",
                                   Input(cfg.subject, id="subject",
                                         placeholder="e.g. S01 (letters, digits, _ . -)"))
            yield from self._field("protocol", "Protocol",
                                   Input(cfg.protocol, id="protocol",
                                         placeholder="file.toml or shipped name "
                                                     "(quick_demo, thesis_table4)"))
            yield from self._field("device", "Device", Select(
                [("as in the protocol", "")] + [(d, d) for d in devices],
                value=cfg.device or "", allow_blank=False, id="device"))
            yield from self._field("backend", "Backend", Select(
                [("as in the protocol", "")] + [(b, b) for b in backends],
                value=cfg.backend or "", allow_blank=False, id="backend"))
            yield from self._field("controller", "Controller", Select(
                [("as in the protocol", "")] + [(c, c) for c in controllers],
                value=cfg.controller or "", allow_blank=False, id="controller"))
            with Vertical(classes="field", id="field-out"):     # no widget: --out
                yield Label("", id="error-out", classes="field-error")
            yield Static("", id="protocol-info")
            with Horizontal(id="setup-buttons"):
                yield Button("Check and continue", id="continue", variant="primary")
        yield Footer()

    def _field(self, name: str, label: str, widget) -> ComposeResult:
        with Vertical(classes="field", id=f"field-{name}"):
            with Horizontal(classes="field-row"):
                yield Label(label, classes="field-label")
                yield widget
            yield Label("", id=f"error-{name}", classes="field-error")

    def on_mount(self) -> None:
        self.query_one("#subject", Input).focus()

    # ------------------------------------------------------------------ actions
    def _values(self) -> dict:
        def sel(i):
            v = self.query_one(f"#{i}", Select).value
            return v if isinstance(v, str) and v else None
        return {"subject": self.query_one("#subject", Input).value.strip(),
                "protocol": self.query_one("#protocol", Input).value.strip(),
                "device": sel("device"), "backend": sel("backend"),
                "controller": sel("controller")}

    def _clear_errors(self) -> None:
        for f in FIELDS:
            self.show_error(f, "")

    def show_error(self, field: str, text: str) -> None:
        lab = self.query_one(f"#error-{field}", Label)
        lab.update(escape(text))
        lab.set_class(bool(text), "shown")
        self.query_one(f"#field-{field}").set_class(bool(text), "invalid")

    @on(Input.Changed)
    @on(Select.Changed)
    def _edited(self, event: Input.Changed | Select.Changed) -> None:
        """The operator changed a field: its error (checked for the old value) goes."""
        name = event.control.id
        for f in _CLEARS.get(name, (name,)):
            if f in FIELDS:
                self.show_error(f, "")

    @on(Input.Submitted)
    @on(Button.Pressed, "#continue")
    def action_submit(self) -> None:
        v = self._values()
        self._clear_errors()
        if not _SUBJECT_RE.match(v["subject"]):
            self.show_error("subject", "1-32 letters, digits, '_', '.' or '-' (it names "
                                       "the data folder)")
            self.query_one("#subject", Input).focus()
            return
        if not v["protocol"]:
            self.show_error("protocol", "give a protocol file or a shipped name")
            return
        self.query_one("#protocol-info", Static).update("checking the protocol...")
        self._check(v)

    @work(thread=True, exclusive=True, group="setup-check")
    def _check(self, v: dict) -> None:
        from exoapp.errors import ExoError
        from exoapp.tui.link import load_console_protocol

        from exoapp.errors import BackendUnavailable

        try:
            p = load_console_protocol(v["protocol"], backend=v["backend"],
                                      device=v["device"], controller=v["controller"])
            if p.backend != "sim":  # its driver is there: known now, not after calibrating
                from exoapp.io.registry import backend_class

                backend_class(p.backend)()      # built only (no device is opened)
            if p.recording.enabled:
                out = self.app.data_dir_for(p)
                why = data_dir_problem(out)
                if why:
                    fix = "quit and give another --out" if self.app.config.out_dir \
                        else "the protocol's recording.directory; or start with --out DIR"
                    self.post_message(M.ProtocolChecked(
                        error=f"data folder {out}: {why} ({fix})", field="out"))
                    return
        except BackendUnavailable as e:
            self.post_message(M.ProtocolChecked(error=str(e), field="backend"))
            return
        except ExoError as e:
            self.post_message(M.ProtocolChecked(
                error=str(e), field=field_of_error(getattr(e, "key", None), str(e))))
            return
        except Exception as e:   # a bug in a plugin, say: still one line, in place
            self.post_message(M.ProtocolChecked(error=f"{type(e).__name__}: {e}",
                                                field="protocol"))
            return
        self.post_message(M.ProtocolChecked(protocol=(p, v)))

    def on_protocol_checked(self, message: M.ProtocolChecked) -> None:
        info = self.query_one("#protocol-info", Static)
        if message.error:
            info.update("")
            self.show_error(message.field or "protocol", message.error)
            return
        p, v = message.protocol
        app = self.app
        app.protocol = p
        app.update_config(subject=v["subject"], protocol=v["protocol"], device=v["device"],
                          backend=v["backend"], controller=v["controller"])
        from exoapp.tui.screens.calibration import CalibrationScreen

        app.switch_to(CalibrationScreen())
