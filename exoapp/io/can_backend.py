"""``can`` backend (actuator box on a CAN bus through python-can): placeholder.

Choosing it without python-can raises :class:`~exoapp.errors.BackendUnavailable` with an
install hint (when the backend is built, never at import). With python-can present it still
refuses: the message set is not written yet. It never falls back to ``sim``.
"""

from __future__ import annotations

from exoapp.errors import BackendUnavailable
from exoapp.io.bus import Backend

INSTALL_HINT = "install python-can (pip install 'python-can>=4.4') and an adapter driver"


class CanBackend(Backend):
    name = "can"

    def __init__(self) -> None:
        try:
            import can  # noqa: F401
        except ImportError as e:
            raise BackendUnavailable(f"backend 'can' needs python-can: {INSTALL_HINT}") from e
        raise BackendUnavailable("backend 'can' is not implemented in this version "
                                 "(actuator-box protocol pending); use --backend sim")
