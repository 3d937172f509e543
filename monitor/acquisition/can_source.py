"""Live crank edges from a CAN bus (python-can): ``CrankEdge`` frames -> :class:`EdgeBatch` es.

:class:`CanEdgeSource` opens ``can.Bus(interface=..., channel=..., bitrate=...)`` (``socketcan``
on a bench with a vcan/can interface, ``virtual`` in tests) and runs one daemon thread that
does nothing but ``bus.recv()`` into an unbounded in-process queue, so a slow consumer never
blocks the bus (python-can's virtual bus blocks a *sender* when a receiver's queue is full;
see ECOSYSTEM_NOTES §1.1). The consumer side (:meth:`CanEdgeSource.poll` /
iteration) decodes the frames in bulk (``np.frombuffer``), keeps the integer timer ticks from
the payload (never ``msg.timestamp``), and assembles batches of consecutive edge counters:
a batch is handed out when it holds ``batch_edges`` edges, when its first edge is
``batch_timeout_s`` old, or when the counter jumps (gap, duplicate, reordering: the edge starts
the next batch; nothing is dropped, dedup is the signal chain's job).

Failures are events, not exceptions: error frames, malformed CrankEdge frames, bus errors
(``CanError``/``OSError`` from ``recv``) and reconnects come out as
:class:`~monitor.acquisition.events.Problem` s and are counted in :attr:`CanEdgeSource.stats`.
After a bus error the receive thread shuts the bus down and reopens it with exponential
back-off; edges decoded before the failure stay queued and are delivered.

:func:`send_edge_batches` / :class:`EdgeSender` publish edge batches as CrankEdge frames (bench
and test sender).
"""
from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

import numpy as np

from monitor.errors import import_extra
from monitor.acquisition.events import AcquisitionError, Problem, SourceBase
from monitor.acquisition.frames import (
    CRANK_EDGE_DLC,
    CRANK_EDGE_ID,
    EdgeAssembler,
    decode_frames,
    encode_batch,
)
from monitor.signal.types import EdgeBatch

#: a python-can filter that lets only CrankEdge frames through (error frames still arrive on socketcan)
CRANK_EDGE_FILTERS = [{"can_id": CRANK_EDGE_ID, "can_mask": 0x7FF, "extended": False}]


class CanSourceError(AcquisitionError):
    """Bad CAN source settings, or a bus that cannot be opened at all."""


@dataclass
class SourceStats:
    """Counters of a :class:`CanEdgeSource` (monotonic over its life)."""

    frames: int = 0  # every message received (data, error, remote)
    crank_frames: int = 0  # valid CrankEdge frames decoded into edges
    foreign_frames: int = 0  # frames with other identifiers (ignored)
    error_frames: int = 0
    malformed_frames: int = 0  # CrankEdge id but wrong length / remote frame
    reserved_bits_set: int = 0  # CrankEdge frames with reserved bits != 0 (decoded anyway)
    bus_errors: int = 0  # exceptions from recv/open
    reconnects: int = 0  # successful reopenings
    overflow_dropped: int = 0  # frames dropped because the consumer fell too far behind
    clock_steps_back: int = 0  # bus timestamps that went backwards (log_time clamped)
    edges: int = 0  # edges handed out in batches
    batches: int = 0


def open_bus(interface: str, channel: object, bitrate: int | None = None, **kwargs):
    """``can.Bus(interface=..., channel=..., bitrate=...)`` with a clear error when it fails."""
    can = import_extra("can", "live", "a CAN bus")

    kw = dict(kwargs)
    if bitrate is not None:
        kw["bitrate"] = int(bitrate)
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except (can.CanInterfaceNotImplementedError, ImportError) as exc:
        raise CanSourceError(f"CAN interface {interface!r} is not available in python-can: {exc}") from exc


class CanEdgeSource(SourceBase):
    """CrankEdge frames from a CAN bus, delivered as :class:`EdgeBatch` and :class:`Problem` events.

    ``interface``/``channel``/``bitrate``: as for ``can.Bus`` (bitrate is ignored by ``virtual``
    and by ``socketcan``, whose bitrate is set with ``ip link``). ``bus_kwargs``: more
    ``can.Bus`` arguments. ``bus_factory``: a callable returning a bus, used instead of
    ``can.Bus`` (tests, special hardware). ``batch_edges``/``batch_timeout_s``: batching (see
    the module docstring). ``reconnect``: reopen the bus after an error, waiting
    ``reconnect_delay_s`` doubling up to ``max_reconnect_delay_s``; ``max_reconnect_attempts``
    (None = forever) bounds consecutive failed attempts, after which the source ends.
    ``keep_cam=False`` gives batches without cam levels. ``max_backlog_frames``: frames
    waiting for the consumer beyond this are dropped (oldest first) and reported.
    ``frame_hook(data, arbitration_id, is_extended_id, log_time_ns)`` is called in the consumer
    thread for every data frame received (e.g. ``RecordingWriter.write_can_frame``).
    """

    def __init__(self, interface: str = "virtual", channel: object = "vcan0", bitrate: int | None = None, *,
                 batch_edges: int = 58, batch_timeout_s: float = 0.05, recv_timeout_s: float = 0.05,
                 reconnect: bool = True, reconnect_delay_s: float = 0.1, max_reconnect_delay_s: float = 5.0,
                 max_reconnect_attempts: int | None = None, keep_cam: bool = True,
                 max_backlog_frames: int = 1_000_000, bus_kwargs: dict | None = None,
                 bus_factory: Callable[[], object] | None = None,
                 frame_hook: Callable[[bytes, int, bool, int], object] | None = None):
        if int(batch_edges) < 1:
            raise CanSourceError(f"batch_edges must be >= 1, got {batch_edges}")
        for name, v in (("batch_timeout_s", batch_timeout_s), ("recv_timeout_s", recv_timeout_s),
                        ("reconnect_delay_s", reconnect_delay_s), ("max_reconnect_delay_s", max_reconnect_delay_s)):
            if not v > 0:
                raise CanSourceError(f"{name} must be > 0 s, got {v!r}")
        if int(max_backlog_frames) < 1:
            raise CanSourceError(f"max_backlog_frames must be >= 1, got {max_backlog_frames}")
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.batch_edges = int(batch_edges)
        self.batch_timeout_s = float(batch_timeout_s)
        self.recv_timeout_s = float(recv_timeout_s)
        self.reconnect = reconnect
        self.reconnect_delay_s = float(reconnect_delay_s)
        self.max_reconnect_delay_s = float(max_reconnect_delay_s)
        self.max_reconnect_attempts = max_reconnect_attempts
        self.max_backlog_frames = int(max_backlog_frames)
        self.frame_hook = frame_hook
        self._bus_kwargs = dict(bus_kwargs or {})
        self._bus_factory = bus_factory
        self._asm = EdgeAssembler(max_edges=self.batch_edges, keep_cam=keep_cam)
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._bus = None
        self._bus_lock = threading.Lock()
        self._dead = threading.Event()  # the receive thread gave up (or was stopped)
        self.stats = SourceStats()
        self._dropped_reported = 0
        self._last_log_time = -1
        self._pending_since: float | None = None
        self._last_frame_wall = time.monotonic()
        self._overflow_lock = threading.Lock()

    # ---- life cycle
    def _open(self):
        if self._bus_factory is not None:
            return self._bus_factory()
        return open_bus(self.interface, self.channel, self.bitrate, **self._bus_kwargs)

    def start(self) -> "CanEdgeSource":
        """Open the bus and start the receive thread (raises if the bus cannot be opened at all)."""
        if self._thread is not None:
            return self
        self._bus = self._open()
        self._stopping.clear()
        self._dead.clear()
        self._thread = threading.Thread(target=self._rx_loop, name=f"can-rx-{self.channel}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the receive thread and shut the bus down. Queued frames can still be polled."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=self.recv_timeout_s + self.max_reconnect_delay_s + 1.0)
            self._thread = None
        with self._bus_lock:
            bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - shutting down a broken bus must not raise
                pass
        self._dead.set()

    def __enter__(self) -> "CanEdgeSource":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread is not None and not self._dead.is_set()

    # ---- receive thread
    def _put(self, item) -> None:
        q = self._q
        q.put(item)
        if q.qsize() > self.max_backlog_frames:
            try:
                q.get_nowait()
                with self._overflow_lock:
                    self.stats.overflow_dropped += 1
            except queue.Empty:
                pass

    def _rx_loop(self) -> None:
        try:
            while not self._stopping.is_set():
                bus = self._bus
                try:
                    msg = bus.recv(self.recv_timeout_s)
                except Exception as exc:  # noqa: BLE001 - CanError, OSError, or a driver's own
                    if self._stopping.is_set():
                        return
                    self._q.put(("bus_error", exc))
                    if not self.reconnect or not self._reopen():
                        return
                    continue
                if msg is not None:
                    self._put(msg)
        finally:
            self._dead.set()

    def _reopen(self) -> bool:
        with self._bus_lock:
            old, self._bus = self._bus, None
        if old is not None:
            try:
                old.shutdown()
            except Exception:  # noqa: BLE001
                pass
        delay = self.reconnect_delay_s
        attempts = 0
        while not self._stopping.is_set():
            if self._stopping.wait(delay):
                return False
            attempts += 1
            try:
                bus = self._open()
            except Exception as exc:  # noqa: BLE001
                self._q.put(("reopen_failed", exc, attempts))
                if self.max_reconnect_attempts is not None and attempts >= self.max_reconnect_attempts:
                    self._q.put(("gave_up", attempts))
                    return False
                delay = min(2 * delay, self.max_reconnect_delay_s)
                continue
            with self._bus_lock:
                self._bus = bus
            self._q.put(("reconnected", attempts))
            return True
        return False

    # ---- consumer side
    def _log_time(self, ts: float) -> int:
        t = int(round(ts * 1e9))
        if t < self._last_log_time:
            self.stats.clock_steps_back += 1
            t = self._last_log_time
        self._last_log_time = t
        return t

    def _take(self, timeout_s: float | None) -> list:
        items = []
        try:
            if timeout_s is None:
                items.append(self._q.get())
            elif timeout_s > 0:
                items.append(self._q.get(timeout=timeout_s))
            else:
                items.append(self._q.get_nowait())
        except queue.Empty:
            return items
        while True:
            try:
                items.append(self._q.get_nowait())
            except queue.Empty:
                return items

    def _handle_frames(self, datas: list, times: list, out: list) -> None:
        if not datas:
            return
        dec = decode_frames(b"".join(datas))
        n_res = int(np.count_nonzero(dec.reserved_set))
        if n_res:
            if self.stats.reserved_bits_set == 0:
                out.append(Problem("warning", "can_reserved_bits", "CrankEdge frame with reserved bits set; "
                                   "decoded anyway", log_time_ns=times[0]))
            self.stats.reserved_bits_set += n_res
        self.stats.crank_frames += len(datas)
        for b in self._asm.add_many(dec.ticks, dec.counter, dec.cam, np.array(times, dtype=np.int64)):
            self._emit(b, out)
        datas.clear()
        times.clear()

    def _emit(self, batch: EdgeBatch, out: list) -> None:
        self.stats.edges += len(batch)
        self.stats.batches += 1
        out.append(batch)

    def poll(self, timeout_s: float | None = 0.0, *, flush: bool = False) -> list:
        """Decode what has arrived (waiting up to ``timeout_s`` for the first frame; None waits
        until something arrives, 0 does not wait) into events.

        ``flush=True`` also hands out the partial batch being collected.
        """
        out: list = []
        items = self._take(timeout_s)
        datas: list[bytes] = []
        times: list[int] = []
        errors_before = self.stats.error_frames
        for it in items:
            if isinstance(it, tuple):
                self._handle_frames(datas, times, out)
                self._control(it, out)
                continue
            self.stats.frames += 1
            if it.is_error_frame:
                self.stats.error_frames += 1
                continue
            lt = self._log_time(it.timestamp)
            data = bytes(it.data)
            if self.frame_hook is not None and not it.is_remote_frame:
                self.frame_hook(data, it.arbitration_id, bool(it.is_extended_id), lt)
            if it.arbitration_id != CRANK_EDGE_ID or it.is_extended_id:
                self.stats.foreign_frames += 1
                continue
            if it.is_remote_frame or len(data) != CRANK_EDGE_DLC:
                self.stats.malformed_frames += 1
                self._handle_frames(datas, times, out)
                out.append(Problem("error", "malformed_frame", f"CrankEdge frame with {len(data)} data bytes"
                                   f"{' (remote frame)' if it.is_remote_frame else ''}; skipped", log_time_ns=lt))
                continue
            datas.append(data)
            times.append(lt)
        self._handle_frames(datas, times, out)
        if items:
            self._last_frame_wall = time.monotonic()
        n_err = self.stats.error_frames - errors_before
        if n_err:
            out.append(Problem("warning", "error_frame", f"{n_err} CAN error frame(s) received "
                               f"({self.stats.error_frames} in total)"))
        with self._overflow_lock:
            dropped = self.stats.overflow_dropped
        if dropped > self._dropped_reported:
            out.append(Problem("error", "overflow", f"{dropped - self._dropped_reported} frames dropped: the "
                               f"consumer fell more than {self.max_backlog_frames} frames behind"))
            self._dropped_reported = dropped
        now = time.monotonic()
        if self._asm.pending:
            if self._pending_since is None:
                self._pending_since = now
            if flush or now - self._pending_since >= self.batch_timeout_s:
                self._emit(self._asm.flush(), out)
                self._pending_since = None
        else:
            self._pending_since = None
        return out

    def _control(self, item: tuple, out: list) -> None:
        kind = item[0]
        if kind == "bus_error":
            self.stats.bus_errors += 1
            exc = item[1]
            out.append(Problem("error", "bus_error", f"CAN bus {self.interface}:{self.channel} failed "
                               f"({type(exc).__name__}: {exc}); "
                               + ("reconnecting" if self.reconnect else "not reconnecting")))
        elif kind == "reopen_failed":
            self.stats.bus_errors += 1
            out.append(Problem("error", "bus_error", f"reopening CAN bus {self.interface}:{self.channel} "
                               f"failed (attempt {item[2]}: {type(item[1]).__name__}: {item[1]})"))
        elif kind == "reconnected":
            self.stats.reconnects += 1
            out.append(Problem("info", "reconnected", f"CAN bus {self.interface}:{self.channel} reopened "
                               f"after {item[1]} attempt(s); frames sent meanwhile are lost"))
        elif kind == "gave_up":
            out.append(Problem("error", "bus_lost", f"CAN bus {self.interface}:{self.channel} could not be "
                               f"reopened after {item[1]} attempts; source stopped"))

    def events(self, *, duration_s: float | None = None, idle_timeout_s: float | None = None,
               poll_s: float = 0.02) -> Iterator:
        """Yield events until :meth:`close`, ``duration_s`` elapsed, ``idle_timeout_s`` without any
        frame, or the receive thread gave up; the partial batch is handed out at the end."""
        self.start()
        t_end = None if duration_s is None else time.monotonic() + duration_s
        self._last_frame_wall = time.monotonic()
        while True:
            yield from self.poll(poll_s)
            now = time.monotonic()
            done = (self._dead.is_set() and self._q.empty()) or (t_end is not None and now >= t_end) \
                or (idle_timeout_s is not None and now - self._last_frame_wall >= idle_timeout_s)
            if done:
                yield from self.poll(0.0, flush=True)
                return

    def __iter__(self) -> Iterator:
        return self.events()


class EdgeSender:
    """Publish :class:`EdgeBatch` es as CrankEdge frames on a python-can bus.

    ``timeout_s`` is passed to ``bus.send`` (never None by default: a full receiver queue on the
    virtual bus would block forever). Frames carry ``timestamp`` = the batch's log time in s
    (kept by a virtual bus created with ``preserve_timestamps=True``).
    """

    def __init__(self, bus, *, timeout_s: float | None = 1.0):
        self.bus = bus
        self.timeout_s = timeout_s
        self.frames_sent = 0

    def send_batch(self, batch: EdgeBatch) -> int:
        import can

        ts = batch.log_time_ns / 1e9
        frames = encode_batch(batch)
        for data in frames:
            self.bus.send(can.Message(arbitration_id=CRANK_EDGE_ID, is_extended_id=False, data=data, timestamp=ts),
                          timeout=self.timeout_s)
            self.frames_sent += 1
        return len(frames)


def send_edge_batches(bus, batches: Iterable[EdgeBatch], *, pace_s: float | None = None,
                      timeout_s: float | None = 1.0, stop: threading.Event | None = None) -> int:
    """Send every batch as CrankEdge frames; ``pace_s`` sleeps between batches. Returns frames sent."""
    sender = EdgeSender(bus, timeout_s=timeout_s)
    for b in batches:
        if stop is not None and stop.is_set():
            break
        sender.send_batch(b)
        if pace_s:
            time.sleep(pace_s)
    return sender.frames_sent


def start_sender_thread(bus, batches: Iterable[EdgeBatch], **kwargs) -> threading.Thread:
    """:func:`send_edge_batches` in a daemon thread (already started); join it to wait."""
    th = threading.Thread(target=send_edge_batches, args=(bus, list(batches)), kwargs=kwargs,
                          name="can-edge-sender", daemon=True)
    th.start()
    return th
