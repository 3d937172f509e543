"""The ``CrankEdge`` CAN frame (recording profile ``crank-monitor/1``): encode, decode, batch.

Layout (standard ID ``0x0C0``, 8 data bytes, little endian), shipped as ``crank_edge.dbc``:

====== ========= ====================================================
bytes  field     meaning
====== ========= ====================================================
0-3    ticks     uint32 value of the free-running edge timer
4-5    counter   uint16 edge counter (+1 per edge, wraps at 65536)
6      flags     bit 0: cam level; bits 1-7 reserved (0)
7      reserved  0
====== ========= ====================================================

Two decoders: the reference one goes through cantools and the DBC file
(:func:`decode_frame_cantools`); the fast ones are ``struct`` (one frame, :func:`decode_frame`)
and ``np.frombuffer`` with a structured dtype (many frames, :func:`decode_frames`). A test
checks that they agree. :class:`EdgeAssembler` turns a stream of decoded edges into
:class:`~monitor.signal.types.EdgeBatch` es of consecutive counters; a duplicated, late or
missing edge just starts a new batch, so nothing is dropped and gaps stay visible.
"""
from __future__ import annotations

import functools
import struct
from importlib import resources
from typing import NamedTuple

import numpy as np

from monitor.errors import import_extra
from monitor.acquisition.events import AcquisitionError
from monitor.signal.types import EdgeBatch

CRANK_EDGE_ID = 0x0C0
CRANK_EDGE_DLC = 8
CRANK_EDGE_NAME = "CrankEdge"
DBC_FILE = "crank_edge.dbc"
TICKS_MODULUS = 1 << 32
COUNTER_MODULUS = 1 << 16

#: one frame as numpy sees it (byte-aligned little-endian fields)
FRAME_DTYPE = np.dtype([("ticks", "<u4"), ("counter", "<u2"), ("flags", "u1"), ("reserved", "u1")])
_STRUCT = struct.Struct("<IHBB")


class FrameError(AcquisitionError):
    """A frame that is not a valid ``CrankEdge`` frame, or values that do not fit in one."""


class CrankEdgeFrame(NamedTuple):
    ticks: int
    counter: int
    cam: int
    #: True when reserved bits (flags bits 1-7, byte 7) are not all 0
    reserved_set: bool


@functools.lru_cache(maxsize=1)
def load_dbc():
    """The shipped DBC database (cantools ``Database``) holding the ``CrankEdge`` message."""
    cantools = import_extra("cantools", "live", "the CAN frame codec")

    text = resources.files("monitor.acquisition").joinpath(DBC_FILE).read_text("utf-8")
    return cantools.database.load_string(text, database_format="dbc")


def crank_edge_message():
    """The cantools ``Message`` of the ``CrankEdge`` frame."""
    return load_dbc().get_message_by_name(CRANK_EDGE_NAME)


def is_crank_edge(arbitration_id: int, is_extended_id: bool) -> bool:
    """True for the CrankEdge identifier (standard 11-bit ID 0x0C0 only)."""
    return arbitration_id == CRANK_EDGE_ID and not is_extended_id


def _check_values(ticks: int, counter: int, cam: int) -> None:
    if not 0 <= ticks < TICKS_MODULUS:
        raise FrameError(f"CrankEdge ticks must be a uint32 (0..{TICKS_MODULUS - 1}), got {ticks}")
    if not 0 <= counter < COUNTER_MODULUS:
        raise FrameError(f"CrankEdge counter must be a uint16 (0..65535), got {counter}")
    if cam not in (0, 1):
        raise FrameError(f"CrankEdge cam level must be 0 or 1, got {cam}")


def encode_frame(ticks: int, counter: int, cam: int = 0) -> bytes:
    """The 8 data bytes of one CrankEdge frame (struct fast path)."""
    ticks, counter, cam = int(ticks), int(counter), int(cam)
    _check_values(ticks, counter, cam)
    return _STRUCT.pack(ticks, counter, cam, 0)


def encode_frame_cantools(ticks: int, counter: int, cam: int = 0) -> bytes:
    """The same 8 bytes as :func:`encode_frame`, through cantools and the DBC (reference path)."""
    ticks, counter, cam = int(ticks), int(counter), int(cam)
    _check_values(ticks, counter, cam)
    return bytes(crank_edge_message().encode(
        {"ticks": ticks, "counter": counter, "cam": cam, "flags_reserved": 0, "reserved": 0}))


def _check_length(data: bytes | bytearray | memoryview) -> None:
    if len(data) != CRANK_EDGE_DLC:
        raise FrameError(f"CrankEdge frame must have {CRANK_EDGE_DLC} data bytes, got {len(data)}")


def decode_frame(data: bytes | bytearray | memoryview) -> CrankEdgeFrame:
    """Decode one CrankEdge frame's data bytes (struct fast path)."""
    _check_length(data)
    ticks, counter, flags, reserved = _STRUCT.unpack(data)
    return CrankEdgeFrame(ticks, counter, flags & 1, bool((flags & 0xFE) or reserved))


def decode_frame_cantools(data: bytes | bytearray | memoryview) -> dict[str, int]:
    """Decode one CrankEdge frame through cantools and the DBC (reference path)."""
    _check_length(data)
    return dict(crank_edge_message().decode(bytes(data), decode_choices=False, scaling=False))


def encode_edges(ticks: np.ndarray, counter: int, cam: np.ndarray | None = None) -> bytes:
    """Data bytes of ``len(ticks)`` successive CrankEdge frames, concatenated (numpy fast path).

    Edge ``i`` gets counter ``(counter + i) % 65536``; ``cam`` None sends level 0.
    """
    t = np.asarray(ticks)
    if t.ndim != 1:
        raise FrameError(f"ticks must be 1-D, got shape {t.shape}")
    if t.size and (t.dtype.kind not in "iu"):
        raise FrameError(f"ticks must be integers, got dtype {t.dtype}")
    if t.size and (int(t.min()) < 0 or int(t.max()) >= TICKS_MODULUS):
        raise FrameError(f"ticks must fit a uint32 (0..{TICKS_MODULUS - 1}); got range "
                         f"{int(t.min())}..{int(t.max())} (a wider timer cannot travel as CrankEdge)")
    if not 0 <= int(counter) < COUNTER_MODULUS:
        raise FrameError(f"counter must be in 0..65535, got {counter}")
    out = np.zeros(t.size, dtype=FRAME_DTYPE)
    out["ticks"] = t
    out["counter"] = (int(counter) + np.arange(t.size, dtype=np.int64)) % COUNTER_MODULUS
    if cam is not None:
        c = np.asarray(cam)
        if c.shape != t.shape:
            raise FrameError(f"cam has {c.size} values for {t.size} edges")
        if c.size and (c.min() < 0 or c.max() > 1):
            raise FrameError("cam values must be 0 or 1")
        out["flags"] = c
    return out.tobytes()


def encode_batch(batch: EdgeBatch) -> list[bytes]:
    """The CrankEdge frames (8 data bytes each) carrying one :class:`EdgeBatch`."""
    buf = encode_edges(batch.ticks, batch.counter, batch.cam)
    return [buf[i:i + CRANK_EDGE_DLC] for i in range(0, len(buf), CRANK_EDGE_DLC)]


class DecodedFrames(NamedTuple):
    ticks: np.ndarray  # int64
    counter: np.ndarray  # int64
    cam: np.ndarray  # int8
    reserved_set: np.ndarray  # bool


def decode_frames(buf: bytes | bytearray | memoryview) -> DecodedFrames:
    """Decode concatenated 8-byte CrankEdge frames in one go (``np.frombuffer`` fast path)."""
    if len(buf) % CRANK_EDGE_DLC:
        raise FrameError(f"buffer of {len(buf)} bytes is not a whole number of {CRANK_EDGE_DLC}-byte frames")
    rec = np.frombuffer(buf, dtype=FRAME_DTYPE)
    flags = rec["flags"]
    return DecodedFrames(rec["ticks"].astype(np.int64), rec["counter"].astype(np.int64),
                         (flags & 1).astype(np.int8), ((flags & 0xFE) != 0) | (rec["reserved"] != 0))


def contiguous_runs(counter: np.ndarray) -> list[tuple[int, int]]:
    """Split edge counters into ``[start, stop)`` runs that step by exactly +1 (mod 65536)."""
    c = np.asarray(counter, dtype=np.int64)
    if c.size == 0:
        return []
    breaks = np.flatnonzero((np.diff(c) % COUNTER_MODULUS) != 1) + 1
    bounds = np.concatenate(([0], breaks, [c.size]))
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]


class EdgeAssembler:
    """Collect decoded edges into :class:`EdgeBatch` es of consecutive counters.

    A batch ends when the next edge does not continue its counter (a gap, a duplicate or an
    out-of-order frame: the edge is kept and starts the next batch), when it holds
    ``max_edges`` edges, or when the next edge is more than ``max_span_ns`` later than its first
    edge. ``keep_cam=False`` produces batches without cam levels (engine without cam sensor).
    """

    def __init__(self, max_edges: int = 256, max_span_ns: int | None = None, keep_cam: bool = True):
        if int(max_edges) < 1:
            raise AcquisitionError(f"max_edges must be >= 1, got {max_edges}")
        if max_span_ns is not None and max_span_ns < 0:
            raise AcquisitionError(f"max_span_ns must be >= 0, got {max_span_ns}")
        self.max_edges = int(max_edges)
        self.max_span_ns = None if max_span_ns is None else int(max_span_ns)
        self.keep_cam = keep_cam
        self._ticks: list[int] = []
        self._cam: list[int] = []
        self._first_counter = 0
        self._next_counter = -1
        self._t0 = 0

    @property
    def pending(self) -> int:
        """Edges collected but not yet handed out."""
        return len(self._ticks)


    def flush(self) -> EdgeBatch | None:
        """Hand out the edges collected so far as one batch (None when there are none)."""
        if not self._ticks:
            return None
        batch = EdgeBatch(counter=self._first_counter, ticks=np.array(self._ticks, dtype=np.int64),
                          cam=np.array(self._cam, dtype=np.int8) if self.keep_cam else None,
                          log_time_ns=self._t0)
        self._ticks = []
        self._cam = []
        self._next_counter = -1
        return batch

    def _starts_new(self, counter: int, log_time_ns: int) -> bool:
        return (counter != self._next_counter or len(self._ticks) >= self.max_edges
                or (self.max_span_ns is not None and log_time_ns - self._t0 > self.max_span_ns))

    def add(self, ticks: int, counter: int, cam: int, log_time_ns: int) -> EdgeBatch | None:
        """Add one edge; returns the batch it closed, if any (the edge itself stays pending)."""
        out = None
        if self._ticks and self._starts_new(counter, log_time_ns):
            out = self.flush()
        if not self._ticks:
            self._first_counter = counter
            self._t0 = log_time_ns
        self._ticks.append(ticks)
        self._cam.append(cam)
        self._next_counter = (counter + 1) & 0xFFFF
        return out

    def add_many(self, ticks: np.ndarray, counter: np.ndarray, cam: np.ndarray | None,
                 log_time_ns: int | np.ndarray) -> list[EdgeBatch]:
        """Add many edges at once (``log_time_ns``: one value for all, or one per edge).

        Returns the batches closed by these edges. Unlike :meth:`add`, a batch that reaches
        ``max_edges`` is handed out at once.
        """
        cnt = np.asarray(counter, dtype=np.int64)
        n = cnt.size
        t_arr = np.asarray(ticks, dtype=np.int64)
        c_arr = np.zeros(n, dtype=np.int64) if cam is None else np.asarray(cam, dtype=np.int64)
        lt = np.broadcast_to(np.asarray(log_time_ns, dtype=np.int64), (n,))
        if t_arr.shape != (n,) or c_arr.shape != (n,):
            raise AcquisitionError(f"add_many needs one ticks/cam value per counter ({n}), got "
                                   f"{t_arr.shape} and {c_arr.shape}")
        ticks_l, cam_l, cnt_l, lt_l = t_arr.tolist(), c_arr.tolist(), cnt.tolist(), lt.tolist()
        out: list[EdgeBatch] = []
        for a, b in contiguous_runs(cnt):
            i = a
            while i < b:
                if self._ticks and self._starts_new(cnt_l[i], lt_l[i]):
                    out.append(self.flush())
                if not self._ticks:
                    self._first_counter = cnt_l[i]
                    self._t0 = lt_l[i]
                take = min(b - i, self.max_edges - len(self._ticks))
                if self.max_span_ns is not None:
                    within = int(np.searchsorted(lt[i:i + take], self._t0 + self.max_span_ns, side="right"))
                    take = max(1, within) if not self._ticks else within
                    if take == 0:
                        out.append(self.flush())
                        continue
                self._ticks.extend(ticks_l[i:i + take])
                self._cam.extend(cam_l[i:i + take])
                i += take
                self._next_counter = (cnt_l[i - 1] + 1) & 0xFFFF
                if len(self._ticks) >= self.max_edges:
                    out.append(self.flush())
        return out
