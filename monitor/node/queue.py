"""The bounded queue to the worker (merge/skip on overflow) and the order the results
come back in.

Acquisition never waits on the worker (``overflow="merge"``, the live default): the queue
holds ``queue_blocks`` items; when a block arrives at a full queue it is merged into the
newest queued item of the same operating point (cycle-weighted average, see
:meth:`~monitor.worker.WorkItem.merged_with`), or else the oldest adjacent pair of
mergeable items is merged, or else the oldest item is skipped. Every chain block ends up
in exactly one result: ``ok``/``failed`` (fitted, possibly holding merged blocks),
``merged`` (folded into the result of an earlier block, named in its warnings) or
``skipped`` (overflow, operating-point transition, speed ramp, shutdown), and each is counted.
Memory is bounded: the chain's own buffers, ``queue_blocks`` items of three 720-sample
curves, the identifier's reference point, running summary statistics and the raw speed
trace batch. A replay that is not paced may use ``overflow="wait"`` instead (the player
waits for the worker, so every block is fitted on its own and the result does not depend
on timing); that is the default of ``monitor replay`` without ``--realtime``. Either way
the results reach the sinks in block order (:class:`BlockOrder`; with ``"merge"`` up to
``reorder_blocks`` of them).
"""
from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable

from ..results import BlockResult
from ..worker import WorkItem
from .options import OVERFLOW_POLICIES, NodeError


def _wait_while(cond: threading.Condition, busy: Callable[[], bool], poll: Callable[[], object] | None = None,
                timeout_s: float | None = None) -> tuple[bool, int]:
    """Wait on ``cond`` (held by the caller) while ``busy()``, waking every 50 ms to call
    ``poll`` with ``cond`` released (the worker's supervisor: a dead worker is reported while
    the caller waits for it). Returns (not busy any more, rounds waited); False on timeout."""
    t_end = None if timeout_s is None else time.monotonic() + timeout_s
    rounds = 0
    while busy():
        left = None if t_end is None else t_end - time.monotonic()
        if left is not None and left <= 0:
            return False, rounds
        rounds += 1
        cond.wait(0.05 if left is None else min(0.05, left))
        if poll is not None:
            cond.release()
            try:
                poll()
            finally:
                cond.acquire()
    return True, rounds


class BlockQueue:
    """Bounded queue between acquisition and the worker, with merge/skip on overflow."""

    def __init__(self, capacity: int, policy: str = "merge", max_merge_blocks: int = 64, speed_jump_rel: float = 0.03):
        if capacity < 1:
            raise NodeError(f"queue capacity must be >= 1, got {capacity}")
        if policy not in OVERFLOW_POLICIES:
            raise NodeError(f"overflow policy must be one of {OVERFLOW_POLICIES}, got {policy!r}")
        self.capacity = int(capacity)
        self.policy = policy
        self.max_merge_blocks = int(max_merge_blocks)
        self.speed_jump_rel = float(speed_jump_rel)
        self._items: collections.deque[WorkItem] = collections.deque()
        self._cond = threading.Condition()
        self._closed = False
        self.merges = 0          # merge operations = chain blocks that end up reported as merged
        self.skipped = 0         # items dropped because nothing could be merged
        self.peak = 0
        self.waits = 0

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)

    def put(self, item: WorkItem, on_wait: Callable[[], object] | None = None) -> list[WorkItem]:
        """Queue ``item``; returns the items skipped to make room (to be reported)."""
        with self._cond:
            if self._closed:
                raise NodeError("the block queue is closed")
            if self.policy == "wait":
                self.waits += _wait_while(self._cond, lambda: len(self._items) >= self.capacity and not self._closed,
                                          on_wait)[1]
                self._append(item)
                return []
            skipped: list[WorkItem] = []
            if len(self._items) >= self.capacity:
                tail = self._items[-1]
                if tail.can_merge(item, self.speed_jump_rel, self.max_merge_blocks):
                    self._items[-1] = tail.merged_with(item)
                    self.merges += 1  # one more block reported as merged (the later item's first)
                    self._cond.notify()
                    return skipped
                for i in range(len(self._items) - 1):
                    a, b = self._items[i], self._items[i + 1]
                    if a.can_merge(b, self.speed_jump_rel, self.max_merge_blocks):
                        self._items[i] = a.merged_with(b)
                        del self._items[i + 1]
                        self.merges += 1
                        break
                else:
                    skipped.append(self._items.popleft())
                    self.skipped += 1
            self._append(item)
            return skipped

    def _append(self, item: WorkItem) -> None:
        self._items.append(item)
        self.peak = max(self.peak, len(self._items))
        self._cond.notify_all()

    def get(self) -> WorkItem | None:
        """Next item (blocks); None once the queue is closed and empty."""
        with self._cond:
            while not self._items:
                if self._closed:
                    return None
                self._cond.wait()
            item = self._items.popleft()
            self._cond.notify_all()
            return item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def drain(self) -> list[WorkItem]:
        """Remove and return everything still queued."""
        with self._cond:
            items = list(self._items)
            self._items.clear()
            self._cond.notify_all()
            return items

    def wait_empty(self, timeout_s: float | None, poll: Callable[[], object] | None = None) -> bool:
        with self._cond:
            return _wait_while(self._cond, lambda: bool(self._items), poll, timeout_s)[0]


class BlockOrder:
    """Hands block results to ``emit`` in chain-block order, whichever thread completes them.

    Skips are published by the acquisition thread at once, fits by the worker when done: in
    completion order a skipped block would overtake the fit of an earlier one. ``expect``
    (acquisition thread, every chain block) reserves a slot, ``put`` fills it; results leave
    from the oldest slot on as soon as it is filled. At most ``capacity`` slots: when full,
    ``wait=True`` (``overflow="wait"``) makes the acquisition wait for the worker (``poll``:
    its supervisor); otherwise the oldest unfilled slot is given up and its result, when it
    comes, is emitted at once (``out_of_order``). :meth:`flush` emits what is held (end).
    """

    def __init__(self, capacity: int, wait: bool, emit: Callable[[BlockResult], object]):
        self.capacity, self.wait, self._emit = int(capacity), bool(wait), emit
        self._slots: collections.deque[list] = collections.deque()  # [block_index, result | None], oldest first
        self._cond = threading.Condition()
        self._emitting = threading.Lock()  # one thread emits at a time, so the order holds
        self.out_of_order = 0

    def expect(self, index: int, poll: Callable[[], object] | None = None) -> None:
        with self._cond:
            _wait_while(self._cond, lambda: self.wait and len(self._slots) >= self.capacity, poll)
            self._slots.append([int(index), None])
        self._release(keep=None if self.wait else self.capacity)

    def put(self, res: BlockResult) -> None:
        with self._cond:
            slot = next((s for s in self._slots if s[0] == res.block_index and s[1] is None), None)
            if slot is not None:
                slot[1] = res
            else:
                self.out_of_order += 1
        if slot is None:
            with self._emitting:
                self._emit(res)
        self._release()

    def flush(self) -> None:
        self._release(keep=0)

    def _release(self, keep: int | None = None) -> None:
        """Emit the filled slots from the oldest on; give up unfilled ones beyond ``keep`` left."""
        with self._emitting:
            while True:
                with self._cond:
                    if not self._slots or (self._slots[0][1] is None
                                           and (keep is None or len(self._slots) <= keep)):
                        return
                    res = self._slots.popleft()[1]
                    self._cond.notify_all()
                if res is not None:
                    self._emit(res)

