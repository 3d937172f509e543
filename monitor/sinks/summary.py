"""Run summary from the flat per-block rows: statistics per cylinder and block counts.

Computed block by block from the rows that ``BlockResult.to_rows()`` produces (one row per block and
cylinder; cylinder 0 when a block has no fit result), so the same summary can be made
from a live run or from a log read back after a crash.
"""
from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Iterable, Sequence

from monitor.sinks.base import finite_or_none

#: Parameters summarised per cylinder (row keys, NOMENCLATURE names).
SUMMARY_PARAMETERS = ("form_factor", "duration_deg", "cf_heat", "imep_pa", "mfb50_deg_atdc")

#: Block states counted in the summary.
SUMMARY_STATUSES = ("ok", "failed", "skipped", "merged")

#: Statistics use the blocks in these states.
STATS_STATUSES = ("ok",)


def _number(v: object) -> float | None:
    """``v`` as a finite float, else None (missing, bool, text, NaN)."""
    return None if isinstance(v, bool) else finite_or_none(v)


class SummaryTable:
    """The summary table, accumulated block by block in constant memory (Welford mean and
    variance per cylinder and parameter): the node's running table and the log's at close.

    Per cylinder: ``blocks_<status>`` counts the blocks with a row for that cylinder in each
    state, ``n_<param>`` the finite values of ``<param>`` among ``ok`` blocks, and
    ``<param>_mean`` / ``<param>_std`` (sample standard deviation, ddof=1; NaN below two
    values). The engine row (cylinder 0, last) counts blocks by state (failed blocks usually
    carry only a cylinder-0 row) and holds NaN statistics, plus the mean of the block-level
    ``compression_ratio`` and ``residual_rms_rad_s`` over ``ok`` blocks.
    """

    def __init__(self) -> None:
        self._cyl: dict[int, dict] = {}
        self._eng = {s: 0 for s in SUMMARY_STATUSES}
        self._eng_acc = {"compression_ratio": [0, 0.0], "residual_rms_rad_s": [0, 0.0]}
        self._lock = threading.Lock()

    def add(self, block) -> None:
        """One :class:`~monitor.results.BlockResult`."""
        self.add_rows(block.to_rows())

    def add_rows(self, rows: Sequence[dict]) -> None:
        """The rows of one block (``BlockResult.to_rows()``; their status is the first's)."""
        if not rows:
            return
        status = str(rows[0].get("status"))
        ok = status in STATS_STATUSES
        with self._lock:
            self._eng[status] = self._eng.get(status, 0) + 1
            for key, acc in self._eng_acc.items():
                v = _number(rows[0].get(key)) if ok else None
                if v is not None:
                    acc[0] += 1
                    acc[1] += v
            for r in rows:
                try:
                    cyl = int(r.get("cylinder", 0))
                except (TypeError, ValueError):
                    cyl = 0
                if cyl == 0:
                    continue
                rec = self._cyl.setdefault(cyl, {"counts": {s: 0 for s in SUMMARY_STATUSES},
                                                 "acc": {p: [0, 0.0, 0.0] for p in SUMMARY_PARAMETERS}})
                rec["counts"][status] = rec["counts"].get(status, 0) + 1
                for p in SUMMARY_PARAMETERS if ok else ():
                    v = _number(r.get(p))
                    if v is not None:
                        a = rec["acc"][p]
                        a[0] += 1
                        d = v - a[1]
                        a[1] += d / a[0]
                        a[2] += d * (v - a[1])

    def table(self) -> list[dict]:
        """One dict per cylinder (sorted), then one for the engine (cylinder 0)."""
        with self._lock:
            out = []
            for cyl in sorted(self._cyl):
                rec = self._cyl[cyl]
                row: dict = {"cylinder": cyl}
                for s in SUMMARY_STATUSES:
                    row[f"blocks_{s}"] = rec["counts"].get(s, 0)
                row["blocks_total"] = sum(rec["counts"].values())
                for p in SUMMARY_PARAMETERS:
                    n, mean, m2 = rec["acc"][p]
                    row[f"n_{p}"] = n
                    row[f"{p}_mean"] = mean if n else math.nan
                    row[f"{p}_std"] = math.sqrt(m2 / (n - 1)) if n > 1 else math.nan
                out.append(row)
            eng: dict = {"cylinder": 0}
            for s in SUMMARY_STATUSES:
                eng[f"blocks_{s}"] = self._eng.get(s, 0)
            eng["blocks_total"] = sum(self._eng.values())
            for p in SUMMARY_PARAMETERS:
                eng[f"n_{p}"], eng[f"{p}_mean"], eng[f"{p}_std"] = 0, math.nan, math.nan
            for key, (n, total) in self._eng_acc.items():
                eng[f"{key}_mean"] = total / n if n else math.nan
            out.append(eng)
            return out


def summarize_rows(rows: Iterable[dict]) -> list[dict]:
    """:class:`SummaryTable` of flat rows (consecutive rows of one ``block_index`` are a block)."""
    table = SummaryTable()
    for _, block in itertools.groupby(rows, key=lambda r: r.get("block_index")):
        table.add_rows(list(block))
    return table.table()


def _fmt(x: float, scale: float = 1.0, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x / scale:.{digits}g}"


def format_summary(table: Sequence[dict]) -> str:
    """Plain-text table of :func:`summarize_rows` output (IMEP shown in bar)."""
    head = (f"{'cyl':>4} {'ok':>5} {'fail':>5} {'skip':>5} {'merg':>5} | "
            f"{'m mean':>8} {'m std':>8} | {'dur deg':>8} {'std':>7} | {'CF':>7} {'std':>7} | "
            f"{'IMEP bar':>8} {'std':>7} | {'MFB50':>7} {'std':>6}")
    lines = ["crank-monitor run summary (statistics over ok blocks)", head, "-" * len(head)]
    for r in table:
        name = "all" if r["cylinder"] == 0 else str(r["cylinder"])
        line = (f"{name:>4} {r['blocks_ok']:>5} {r['blocks_failed']:>5} {r['blocks_skipped']:>5} "
                f"{r['blocks_merged']:>5} | ")
        if r["cylinder"] == 0:
            extra = []
            if math.isfinite(r.get("compression_ratio_mean", float("nan"))):
                extra.append(f"compression ratio {r['compression_ratio_mean']:.3g}")
            if math.isfinite(r.get("residual_rms_rad_s_mean", float("nan"))):
                extra.append(f"residual rms {r['residual_rms_rad_s_mean']:.3g} rad/s")
            line += ", ".join(extra) if extra else "-"
        else:
            line += (f"{_fmt(r['form_factor_mean']):>8} {_fmt(r['form_factor_std']):>8} | "
                     f"{_fmt(r['duration_deg_mean']):>8} {_fmt(r['duration_deg_std']):>7} | "
                     f"{_fmt(r['cf_heat_mean']):>7} {_fmt(r['cf_heat_std']):>7} | "
                     f"{_fmt(r['imep_pa_mean'], 1e5):>8} {_fmt(r['imep_pa_std'], 1e5):>7} | "
                     f"{_fmt(r['mfb50_deg_atdc_mean']):>7} {_fmt(r['mfb50_deg_atdc_std']):>6}")
        lines.append(line)
    return "\n".join(lines) + "\n"
