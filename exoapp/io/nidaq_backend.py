"""``nidaq`` backend (NI USB-6229 through nidaqmx): placeholder until the hardware issue.

Choosing it without the driver raises :class:`~exoapp.errors.BackendUnavailable` with an
install hint (when the backend is built, never at import). With the driver present it still
refuses: the channel mapping is not written yet. It never falls back to ``sim``.
"""

from __future__ import annotations

from exoapp.errors import BackendUnavailable
from exoapp.io.bus import Backend

INSTALL_HINT = ("install the NI-DAQmx runtime from National Instruments and the Python "
                "driver with: pip install 'exoapp[nidaq]'")


class NidaqBackend(Backend):
    name = "nidaq"

    def __init__(self) -> None:
        try:
            import nidaqmx  # noqa: F401
        except ImportError as e:
            raise BackendUnavailable(f"backend 'nidaq' needs the nidaqmx driver: "
                                     f"{INSTALL_HINT}") from e
        raise BackendUnavailable("backend 'nidaq' is not implemented in this version "
                                 "(channel mapping pending); use --backend sim")
