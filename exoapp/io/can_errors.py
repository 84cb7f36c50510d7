"""Classifying what a CAN adapter reports: error frames and python-can exceptions.

Error frames follow the Linux SocketCAN layout (``linux/can/error.h``), which python-can
delivers as ``Message(is_error_frame=True)`` with the error class in ``arbitration_id`` and
details in ``data`` (other interfaces that report error frames mostly follow it):

=================  ======================================  =============================
class bit (id)     meaning                                 classified as
=================  ======================================  =============================
0x040 BUSOFF       the controller went bus-off              ``bus_off`` (fault)
0x100 RESTARTED    the controller restarted after bus-off   ``restarted``
0x004 CRTL         data[1]: 0x10/0x20 RX/TX passive         ``error_passive``
                   0x40 back to error active                ``error_active``
                   0x01/0x02 RX/TX overflow                 ``overflow``
                   0x04/0x08 RX/TX warning                  ``warning``
others             arbitration lost, protocol, ACK, ...     ``bus_error``
=================  ======================================  =============================

Exceptions (:func:`classify_exception`): ``tx_full`` (transmit buffer full, ENOBUFS,
EAGAIN, :class:`can.CanTimeoutError` on send), ``bus_off`` (ENETDOWN: the interface is down,
as SocketCAN reports a bus-off controller; or "bus-off"/"bus off" in the message),
``closed`` (EBADF, the bus was shut down), ``other``.
"""

from __future__ import annotations

import errno

import can

__all__ = ["ERR_CLASSES", "error_frame", "classify_error_frame", "classify_exception"]

CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

ERR_CLASSES = ("bus_off", "restarted", "error_passive", "error_active", "overflow",
               "warning", "bus_error")

_FRAMES = {
    "bus_off": (CAN_ERR_BUSOFF, 0),
    "restarted": (CAN_ERR_RESTARTED, 0),
    "error_passive": (CAN_ERR_CRTL, CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE),
    "error_active": (CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE),
    "overflow": (CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW),
    "warning": (CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING),
    "bus_error": (CAN_ERR_PROT | CAN_ERR_BUSERROR, 0),
}


def error_frame(kind: str) -> can.Message:
    """A SocketCAN-style error frame of class ``kind`` (one of :data:`ERR_CLASSES`): what a
    host adapter reports, e.g. injected by the actuator-box emulator on a virtual bus."""
    cls, ctrl = _FRAMES[kind]
    data = bytearray(8)
    data[1] = ctrl
    return can.Message(arbitration_id=cls, is_error_frame=True, is_extended_id=False,
                       data=data, dlc=8)


def classify_error_frame(msg: can.Message) -> str:
    """The class of an error frame (the most severe bit wins; see the module doc)."""
    cls = msg.arbitration_id
    data = msg.data if msg.data is not None else b""
    ctrl = data[1] if len(data) > 1 else 0
    if cls & CAN_ERR_BUSOFF:
        return "bus_off"
    if cls & CAN_ERR_RESTARTED:
        return "restarted"
    if cls & CAN_ERR_CRTL:
        if ctrl & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            return "error_passive"
        if ctrl & CAN_ERR_CRTL_ACTIVE:
            return "error_active"
        if ctrl & (CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW):
            return "overflow"
        if ctrl & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
            return "warning"
    return "bus_error"


def classify_exception(exc: BaseException) -> str:
    """``tx_full``, ``bus_off``, ``closed`` or ``other`` for an exception from
    ``bus.send``/``bus.recv`` (see the module doc)."""
    code = getattr(exc, "error_code", None)
    if code is None:
        code = getattr(exc, "errno", None)
    text = str(exc).lower()
    if isinstance(exc, can.CanTimeoutError) or code in (errno.ENOBUFS, errno.EAGAIN) \
            or "buffer full" in text or "queue full" in text:
        return "tx_full"
    if code == errno.ENETDOWN or "bus-off" in text or "bus off" in text or "busoff" in text:
        return "bus_off"
    if code == errno.EBADF or "closed" in text or "shut down" in text:
        return "closed"
    return "other"
