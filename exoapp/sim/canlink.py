"""Host-adapter faults for the CAN emulator: a python-can bus wrapper with a transmit queue.

:class:`JammedBus` wraps the *host's* bus (any python-can bus, typically ``virtual``) and
models what a real adapter does when the bus is jammed: frames handed to ``send`` wait in a
transmit queue of ``queue_size`` frames; when the queue is full ``send`` raises
``can.CanOperationError("Transmit buffer full", ENOBUFS)`` (as SocketCAN does), or with
``bus_off=True`` ``can.CanOperationError(..., ENETDOWN)``. When the jam ends
(:meth:`unjam`), queued frames go out *first*, before anything new -- the stale-setpoint
hazard -- unless the host called :meth:`flush_tx_buffer` meanwhile (``flushable=False``
models an interface that cannot flush: ``NotImplementedError``). ``stale_delivered`` counts
frames that went out after the jam ended but had been queued during it.
"""

from __future__ import annotations

import collections
import errno

import can

__all__ = ["JammedBus"]


class JammedBus(can.BusABC):
    def __init__(self, inner: can.BusABC, *, queue_size: int = 8,
                 flushable: bool = True) -> None:
        super().__init__(channel=inner.channel_info)
        self.inner = inner
        self.queue_size = queue_size
        self.flushable = flushable
        self.jammed = False
        self.bus_off = False
        self.queue: collections.deque = collections.deque()
        self.stale_delivered = 0
        self.stale_frames: list[can.Message] = []
        self.flushes = 0
        self.channel_info = f"jammed({inner.channel_info})"

    def jam(self, *, bus_off: bool = False) -> None:
        self.jammed, self.bus_off = True, bus_off

    def unjam(self) -> None:
        self.jammed = self.bus_off = False
        while self.queue:
            msg = self.queue.popleft()
            self.inner.send(msg)
            self.stale_frames.append(msg)
            self.stale_delivered += 1

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.jammed:
            if self.bus_off:
                raise can.CanOperationError("Failed to transmit: Network is down",
                                            errno.ENETDOWN)
            if len(self.queue) >= self.queue_size:
                raise can.CanOperationError("Transmit buffer full", errno.ENOBUFS)
            self.queue.append(msg)
            return
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False

    def flush_tx_buffer(self) -> None:
        if not self.flushable:
            raise NotImplementedError("this interface cannot flush its transmit buffer")
        self.queue.clear()
        self.flushes += 1

    def shutdown(self) -> None:
        if not self._is_shutdown:
            super().shutdown()
            self.inner.shutdown()
