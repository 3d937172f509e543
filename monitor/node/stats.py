"""Running statistics of a session: the per-cylinder summary table, latencies."""
from __future__ import annotations

import collections
import math
import statistics
import threading

import numpy as np

from ..results import BlockResult


class RunningSummary:
    """The per-cylinder summary table of :func:`monitor.sinks.summary.summarize_rows`,
    accumulated block by block (constant memory: Welford mean/variance per cylinder and
    parameter over ``ok`` blocks)."""

    PARAMS = ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc")
    STATUSES = ("ok", "failed", "skipped", "merged")

    def __init__(self) -> None:
        self._cyl: dict[int, dict] = {}
        self._eng = {s: 0 for s in self.STATUSES}
        self._eng_acc = {"compression_ratio": [0, 0.0], "residual_rms_rad_s": [0, 0.0]}
        self._lock = threading.Lock()

    @staticmethod
    def _finite(v) -> bool:
        return v is not None and not isinstance(v, bool) and isinstance(v, (int, float, np.floating)) \
            and math.isfinite(float(v))

    def add(self, r: BlockResult) -> None:
        with self._lock:
            self._eng[r.status] = self._eng.get(r.status, 0) + 1
            if r.status == "ok":
                for key in self._eng_acc:
                    v = getattr(r, key)
                    if self._finite(v):
                        acc = self._eng_acc[key]
                        acc[0] += 1
                        acc[1] += float(v)
            for c in r.cylinders:
                rec = self._cyl.setdefault(c.cylinder, {"counts": {s: 0 for s in self.STATUSES},
                                                        "acc": {p: [0, 0.0, 0.0] for p in self.PARAMS}})
                rec["counts"][r.status] = rec["counts"].get(r.status, 0) + 1
                if r.status != "ok":
                    continue
                for p in self.PARAMS:
                    v = getattr(c, p)
                    if self._finite(v):
                        a = rec["acc"][p]
                        a[0] += 1
                        d = float(v) - a[1]
                        a[1] += d / a[0]
                        a[2] += d * (float(v) - a[1])

    def table(self) -> list[dict]:
        with self._lock:
            out = []
            for cyl in sorted(self._cyl):
                rec = self._cyl[cyl]
                row: dict = {"cylinder": cyl}
                for s in self.STATUSES:
                    row[f"blocks_{s}"] = rec["counts"].get(s, 0)
                row["blocks_total"] = sum(rec["counts"].values())
                for p in self.PARAMS:
                    n, mean, m2 = rec["acc"][p]
                    row[f"n_{p}"] = n
                    row[f"{p}_mean"] = mean if n else math.nan
                    row[f"{p}_std"] = math.sqrt(m2 / (n - 1)) if n > 1 else math.nan
                out.append(row)
            eng: dict = {"cylinder": 0}
            for s in self.STATUSES:
                eng[f"blocks_{s}"] = self._eng.get(s, 0)
            eng["blocks_total"] = sum(self._eng.values())
            for p in self.PARAMS:
                eng[f"n_{p}"] = 0
                eng[f"{p}_mean"] = math.nan
                eng[f"{p}_std"] = math.nan
            for key, (n, s) in self._eng_acc.items():
                eng[f"{key}_mean"] = s / n if n else math.nan
            out.append(eng)
            return out


class Latency:
    """Bounded record of latencies: count, max, and the last 4096 for median / p95."""

    def __init__(self) -> None:
        self.recent: collections.deque[float] = collections.deque(maxlen=4096)
        self.count = 0
        self.max = 0.0

    def add(self, v: float) -> None:
        self.recent.append(v)
        self.count += 1
        self.max = max(self.max, v)

    def to_json(self) -> dict:
        r = sorted(self.recent)
        if not r:
            return {"count": 0}
        return {"count": self.count, "median_s": statistics.median(r), "p95_s": r[min(len(r) - 1, int(0.95 * len(r)))],
                "max_s": self.max}


def format_table(table: list[dict]) -> str:
    from ..sinks.summary import format_summary

    return format_summary(table)

