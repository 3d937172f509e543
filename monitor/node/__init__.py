"""The monitor node: a live or replayed session through the signal chain and the
identification worker into the sinks.

Pipeline::

    source (CAN bus / recording player)  --events-->  Node.process()      [caller's thread]
        -> SignalChain.feed()  -> averaged blocks -> WorkItem -> BlockQueue (bounded)
    BlockQueue -> Worker thread -> Identifier.identify() -> BlockResult -> BlockOrder -> sinks

The worker is a thread: the project's numba kernels (signal chain, cycle model, crank
dynamics) run with ``nogil=True``, so acquisition and identification overlap on two
cores when the acquisition side is idle enough (measured in ``benchmarks/bench_node.py``: a
saturated acquisition loop, i.e. an unpaced replay, and a fit do serialise on the Python
parts of both; paced at real time, player and chain need about 1 % of a core and the CAN
receive thread a few per cent); a thread also keeps the session memory
(warm start, compression ratio) and the numba-compiled code in one process. A failure in
a fit is reported as ``BlockResult(status="failed", error=...)`` plus a
``worker_failure`` event, and the worker continues with a fresh identifier (the session
memory survives). A worker thread that dies outright (a test hook raises
:class:`~monitor.worker.WorkerKilled`) is detected by the supervisor on the next event;
its block in flight is reported failed and a new thread is started.

Modules: :mod:`.options` (settings, hooks), :mod:`.core` (the driver: events in, lifecycle,
summary), :mod:`.queue` (to the worker and back in block order), :mod:`.oppoint`
(operating points, block gating), :mod:`.wheel` (online wheel learning), :mod:`.diagnosis`
(the periodic diagnosis), :mod:`.fanout` (to the sinks, their errors isolated; latency
statistics) and :mod:`.edges` (bench clock, raw speed trace).
"""
from ..sinks.summary import SummaryTable as RunningSummary
from ..sinks.summary import format_summary as format_table
from .core import Node
from .edges import BenchClock, RawSpeedTrace
from .options import OVERFLOW_POLICIES, NodeError, NodeHooks, NodeOptions
from .queue import BlockOrder, BlockQueue

__all__ = ["Node", "NodeOptions", "NodeHooks", "NodeError", "BlockQueue", "BlockOrder", "BenchClock", "RawSpeedTrace",
           "RunningSummary", "format_table", "OVERFLOW_POLICIES"]
