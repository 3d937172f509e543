"""Thin SocketCAN adapter: ``can.Bus(interface="socketcan", channel=...)`` for a bench PC.

SocketCAN needs kernel support (``AF_CAN``; modules ``can``, ``can_raw`` and, for a virtual
interface, ``vcan``) and an interface that is up, e.g.::

    ip link add dev vcan0 type vcan && ip link set up vcan0          # virtual
    ip link set can0 type can bitrate 500000 && ip link set up can0   # real adapter

The bitrate of a real interface is set there, not here. Where the kernel lacks ``AF_CAN``,
python-can raises a plain ``OSError`` (errno 97, EAFNOSUPPORT), not a ``CanError``;
:func:`open_socketcan` turns that and a missing interface into :class:`SocketCanUnavailable`
with the reason.
"""
from __future__ import annotations

import errno

from monitor.errors import import_extra
from monitor.acquisition.can_source import CRANK_EDGE_FILTERS, CanEdgeSource, CanSourceError


class SocketCanUnavailable(CanSourceError):
    """SocketCAN cannot be used here (no kernel support, or no such interface).

    ``errno`` is the OS error number when there was one (97 = no AF_CAN), ``reason`` the text.
    """

    def __init__(self, errno_: int | None, reason: str):
        self.errno = errno_
        self.reason = reason
        super().__init__(reason)


def _explain(exc: OSError, channel: str) -> str:
    if exc.errno == errno.EAFNOSUPPORT:
        return (f"SocketCAN is not supported by this kernel (AF_CAN: {exc.strerror or exc}, errno {exc.errno}); "
                "load the can/can_raw (and vcan) modules or use interface 'virtual'")
    if exc.errno in (errno.ENODEV, errno.ENXIO):
        return (f"no CAN interface named {channel!r} ({exc.strerror or exc}); create it, e.g. "
                f"'ip link add dev {channel} type vcan && ip link set up {channel}'")
    if exc.errno == errno.ENETDOWN:
        return f"CAN interface {channel!r} is down; 'ip link set up {channel}'"
    return f"cannot open SocketCAN interface {channel!r}: {exc}"


def open_socketcan(channel: str = "vcan0", *, crank_edge_only: bool = True, receive_own_messages: bool = False,
                   fd: bool = False, ignore_rx_error_frames: bool = False, **kwargs):
    """Open a SocketCAN bus; ``crank_edge_only`` installs a kernel filter for CrankEdge frames
    (error frames still arrive unless ``ignore_rx_error_frames``)."""
    can = import_extra("can", "live", "a CAN bus")

    if crank_edge_only and "can_filters" not in kwargs:
        kwargs["can_filters"] = CRANK_EDGE_FILTERS
    try:
        return can.Bus(interface="socketcan", channel=channel, receive_own_messages=receive_own_messages, fd=fd,
                       ignore_rx_error_frames=ignore_rx_error_frames, **kwargs)
    except OSError as exc:
        raise SocketCanUnavailable(exc.errno, _explain(exc, channel)) from exc
    except can.CanError as exc:
        inner = exc.__cause__ or exc.__context__
        if isinstance(inner, OSError):
            raise SocketCanUnavailable(inner.errno, _explain(inner, channel)) from exc
        raise SocketCanUnavailable(None, f"cannot open SocketCAN interface {channel!r}: {exc}") from exc


def socketcan_available(channel: str = "vcan0") -> tuple[bool, str]:
    """(True, "") if ``channel`` opens as a SocketCAN bus, else (False, why)."""
    try:
        bus = open_socketcan(channel)
    except SocketCanUnavailable as exc:
        return False, exc.reason
    bus.shutdown()
    return True, ""


def socketcan_edge_source(channel: str = "vcan0", *, crank_edge_only: bool = True, **source_kwargs) -> CanEdgeSource:
    """A :class:`CanEdgeSource` on a SocketCAN interface (reopened through :func:`open_socketcan`)."""
    return CanEdgeSource(interface="socketcan", channel=channel,
                         bus_factory=lambda: open_socketcan(channel, crank_edge_only=crank_edge_only),
                         **source_kwargs)
