"""Issue 19, the table of bad inputs tried (``docs/bad-input.md``, section "More bad inputs").

Each case builds its input in a scratch folder ``W`` and runs one command in process
(``monitor.cli.main``), or in a subprocess for the peak-memory cases; the outcome is the
exit status, the last line of stderr, and for a result a one-line summary of it.

``python tests/test_bad_input_table.py [OUT.md]`` runs every case and writes the table
(about 5 minutes on an idle core); pytest runs the fast cases (argument and reader errors)
and checks their documented exit status and that none ends in a traceback.
"""
from __future__ import annotations

import contextlib
import gzip
import io
import json
import pathlib
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
PART = ROOT / "recordings" / "m202_2000rpm_part.mcap"
WOT = ROOT / "recordings" / "m202_3000rpm_wot.mcap"
PRESSURE = ROOT / "recordings" / "m202_3000rpm_pressure.mcap"
M202 = ROOT / "monitor" / "engine" / "data" / "m202.toml"


@dataclass(frozen=True)
class Case:
    group: str
    label: str
    build: Callable[[pathlib.Path], list[str]]  # W -> argv (after "monitor")
    expect: int                                  # documented exit status
    fast: bool = False                           # run by pytest
    memory: bool = False                         # subprocess, peak RSS reported


# ------------------------------------------------------------------ inputs

def _copy(w, src=PART, name="r.mcap"):
    p = w / name
    shutil.copy(src, p)
    return p


def _truncate(frac, src=PART):
    def build(w):
        p = _copy(w, src)
        data = p.read_bytes()
        p.write_bytes(data[:int(len(data) * frac)])
        return p
    return build


def _zero(offset, n=4096, src=PART):
    def build(w):
        p = _copy(w, src)
        with open(p, "r+b") as f:
            f.seek(offset if offset >= 0 else p.stat().st_size + offset)
            f.write(b"\0" * n)
        return p
    return build


def _flip(n, seed=1, src=PART):
    def build(w):
        p = _copy(w, src)
        b = bytearray(p.read_bytes())
        rng = np.random.default_rng(seed)
        for i in rng.integers(8, len(b) - 8, n):
            b[i] ^= 0xFF
        p.write_bytes(bytes(b))
        return p
    return build


def _bytes(data: bytes, name="r.mcap"):
    def build(w):
        p = w / name
        p.write_bytes(data)
        return p
    return build


def _events(src=PART):
    from replay.reader import read_recording

    return read_recording(src).events


def _rewrite(fn, src=PART, can=False):
    """A recording written from the (modified) events of ``src``: fn(events) -> events."""
    def build(w):
        from monitor.bench.output import write_recording
        from monitor.signal.types import DataLoss

        p = w / "r.mcap"
        evs = [e for e in fn(list(_events(src))) if not isinstance(e, DataLoss)]
        write_recording(p, evs, can_frames=can)
        return p
    return build


def _batches(evs):
    from monitor.signal.types import EdgeBatch

    return [i for i, e in enumerate(evs) if isinstance(e, EdgeBatch)]


def _map_batches(f):
    def fn(evs):
        out = []
        k = 0
        from monitor.signal.types import EdgeBatch

        for e in evs:
            if isinstance(e, EdgeBatch):
                e = f(k, e)
                k += 1
                if e is None:
                    continue
            out.append(e)
        return out
    return fn


def _late(i, places):
    """Batch i arrives ``places`` batches late (each message keeps its slot's log time: the
    writer needs monotonic log times, as a transport that reorders would give)."""
    def fn(evs):
        idx = _batches(evs)
        slots = idx[i:i + places + 1]
        content = [evs[j] for j in slots]
        content = content[1:] + content[:1]
        for j, c in zip(slots, content):
            evs[j] = replace(c, log_time_ns=evs[j].log_time_ns)
        return evs
    return fn


def _drop_ops(modes):
    from monitor.signal.types import OperatingPoint

    return lambda evs: [e for e in evs if not (isinstance(e, OperatingPoint) and e.mode in modes)]


def _raw(messages_fn):
    def build(w):
        from test_replay_io import write_raw

        p = w / "r.mcap"
        write_raw(p, messages_fn())
        return p
    return build


def _cfg_dict(**sections):
    from monitor.engine.config import default_engine

    d = default_engine().to_dict()
    for sec, kv in sections.items():
        if kv is None:
            d.pop(sec, None)
        else:
            d.setdefault(sec, {}).update(kv)
    return d


def _edges_json(n_rev=40, rpm=2000.0, ticks_fn=None, counter_fn=None):
    from monitor.acquisition.testsignal import constant_speed_batches

    out = []
    for k, b in enumerate(constant_speed_batches(58 * n_rev, 58, speed_rpm=rpm, log_time0_ns=1_000_000)):
        t = [int(x) for x in b.ticks]
        if ticks_fn:
            t = ticks_fn(k, t)
        c = int(b.counter) if counter_fn is None else counter_fn(k, int(b.counter))
        out.append(("/crank/edges", {"counter": c, "ticks": t}, int(b.log_time_ns)))
    return out


def _daq(text: str | bytes, name="d.txt", gz=False):
    def build(w):
        p = w / (name + (".gz" if gz else ""))
        data = text.encode() if isinstance(text, str) else text
        p.write_bytes(gzip.compress(data) if gz else data)
        return p
    return build


def _synth_rows(n=20000, **kw):
    from test_daq_synth import FS, Synth, pressure_signal, wheel_signal

    s = Synth(rpm=1500.0, dip=0.06, comp_parity=1, tdc_deg=90.0)
    x, _, _ = wheel_signal(s, n, weak_amp=0.6, **kw)
    v, _ = pressure_signal(s, n)
    return np.stack([np.arange(n) / FS, x, v], axis=1)


def _table_text(rows, sep="\t", fmt="{:.9g}"):
    return "\n".join(sep.join(fmt.format(v) for v in r) for r in rows) + "\n"


def _toml(text):
    def build(w):
        p = w / "e.toml"
        p.write_text(text)
        return p
    return build


# ------------------------------------------------------------------ the cases

def _identify(build, *extra):
    return lambda w: ["identify", str(build(w)), "--json", *extra]


def _replay(build, *extra):
    return lambda w: ["replay", str(build(w)), "--headless", "--log", str(w / "log"), "--no-progress",
                      "--diagnose-every", "0", *extra]


def _diagnose(build, *extra):
    return lambda w: ["diagnose", str(build(w)), "--json", *extra]


def _cases() -> list[Case]:
    C: list[Case] = []

    def add(group, label, build, expect, **kw):
        C.append(Case(group, label, build, expect, **kw))

    # --- damaged recording files (copies of recordings/m202_2000rpm_part.mcap, 1.07 MB)
    g = "damaged recording file (identify)"
    for frac in (0.001, 0.1, 0.5, 0.9, 0.99, 0.9999):
        add(g, f"truncated at {frac:.2%} of its bytes", _identify(_truncate(frac)), 1 if frac < 0.05 else 0)
    for off, what, e in ((0, "the magic and header", 2), (200_000, "a chunk at 200 kB", 0),
                         (600_000, "a chunk at 600 kB", 0), (-4096, "the summary and footer", 0),
                         (-200_000, "a chunk 200 kB before the end", 0)):
        add(g, f"4 KB zeroed over {what}", _identify(_zero(off)), e, fast=e == 2)
    add(g, "4 KB zeroed at 600000 of m202_3000rpm_wot.mcap (destroys the fired operating point)",
        _identify(_zero(600_000, src=WOT)), 0)
    add(g, "64 KB zeroed at 300000", _identify(_zero(300_000, 65536)), 0)
    add(g, "1 random byte flipped", _identify(_flip(1)), 0)
    add(g, "100 random bytes flipped", _identify(_flip(100)), 0)
    add(g, "10000 random bytes flipped", _identify(_flip(10000)), 1)
    add(g, "empty file (0 bytes)", _identify(_bytes(b"")), 1, fast=True)
    add(g, "only the MCAP magic", _identify(_bytes(b"\x89MCAP0\r\n")), 1, fast=True)
    add(g, "random bytes", _identify(_bytes(np.random.default_rng(0).bytes(100_000))), 2, fast=True)
    add(g, "a text file named .mcap", _identify(_bytes(b"hello\n" * 100)), 2, fast=True)
    add(g, "gzip-compressed recording", _identify(lambda w: _bytes(gzip.compress(PART.read_bytes()))(w)), 2,
        fast=True)
    add(g, "garbage appended after the footer", _identify(lambda w: _bytes(PART.read_bytes() + b"x" * 5000)(w)), 0)
    add(g, "the recording twice, concatenated", _identify(lambda w: _bytes(PART.read_bytes() * 2)(w)), 0)
    add(g, "a directory instead of a file", lambda w: ["identify", str(w), "--json"], 2, fast=True)
    add(g, "no such file", lambda w: ["identify", str(w / "none.mcap"), "--json"], 2, fast=True)

    g = "damaged recording file (replay --headless --log)"
    for label, b, e in (("truncated at 50 %", _truncate(0.5), 0), ("4 KB zeroed at 600 kB", _zero(600_000), 0),
                        ("100 random bytes flipped", _flip(100), 0), ("empty file", _bytes(b""), 1),
                        ("summary and footer zeroed", _zero(-4096), 0)):
        add(g, label, _replay(b), e, fast=label == "empty file")

    g = "damaged recording file (diagnose)"
    add(g, "4 KB zeroed at 600000 of m202_3000rpm_wot.mcap", _diagnose(_zero(600_000, src=WOT)), 0)
    add(g, "truncated at 50 % (no fired phase left)", _diagnose(_truncate(0.5)), 1)
    add(g, "empty file", _diagnose(_bytes(b"")), 1, fast=True)

    # --- recording content (written with our writer from the shipped recording's events)
    g = "recording content (identify)"
    add(g, "two edge batches swapped (issue item 9)", _identify(_rewrite(_late(300, 1))), 0)
    add(g, "a batch 3 places late", _identify(_rewrite(_late(200, 3))), 0)
    add(g, "a batch 8 places late (beyond the 4-batch hold)", _identify(_rewrite(_late(200, 8))), 0)
    add(g, "one edge batch dropped", _identify(_rewrite(_map_batches(lambda k, b: None if k == 300 else b))), 0)
    add(g, "every 10th edge batch dropped", _identify(_rewrite(_map_batches(lambda k, b: None if k % 10 == 5 else b))),
        0)
    add(g, "one edge batch duplicated", _identify(_rewrite(lambda evs: (lambda i: evs[:i + 1] + [evs[i]] + evs[i + 1:])(
        _batches(evs)[300]))), 0)
    add(g, "a 30000-edge counter jump", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, counter=(b.counter + 30000) % 65536) if k >= 250 else b))), 0)
    add(g, "a 2^31 tick jump (half the 32-bit timer)", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, ticks=(b.ticks + (1 << 31)) & 0xFFFFFFFF) if k >= 250 else b))), 0)
    add(g, "counter restarts at 0 mid-recording", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, counter=((k - 250) * 58) % 65536) if k >= 250 else b))), 0)
    add(g, "stuck timer (every tick the same)", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, ticks=np.full(len(b), 12345))))), 1)
    add(g, "all-zero ticks", _identify(_rewrite(_map_batches(lambda k, b: replace(b, ticks=np.zeros(len(b), int))))), 1)
    add(g, "ticks reversed within each batch", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, ticks=b.ticks[::-1].copy())))), 1)
    add(g, "random ticks", _identify(_rewrite(_map_batches(lambda k, b: replace(
        b, ticks=np.random.default_rng(k).integers(0, 2**32, len(b)))))), 1)
    add(g, "10 ns jitter added (clean otherwise)", _identify(_rewrite(_map_batches(lambda k, b: replace(
        b, ticks=(b.ticks + np.random.default_rng(k).integers(-1, 2, len(b))) & 0xFFFFFFFF)))), 0)
    add(g, "the last edge of every other batch dropped", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, ticks=b.ticks[:-1], cam=None if b.cam is None else b.cam[:-1]) if k % 2 else b))), 1)
    add(g, "cam levels all 0", _identify(_rewrite(_map_batches(
        lambda k, b: replace(b, cam=np.zeros(len(b), np.int8)) if b.cam is not None else b))), 1)
    add(g, "no /crank/edges (dead sensor)", _identify(_rewrite(_map_batches(lambda k, b: None))), 1)
    add(g, "no operating-point messages", _identify(_rewrite(_drop_ops(("cranking", "motored", "fired")))), 0)
    add(g, "the fired operating point missing", _identify(_rewrite(_drop_ops(("fired",)))), 0)
    add(g, "the motored operating point missing", _identify(_rewrite(_drop_ops(("motored",)))), 0)
    add(g, "edges as CAN frames (/can/frames) instead of /crank/edges", _identify(_rewrite(lambda e: e, can=True)), 0)
    add(g, "only the cranking phase (first 40 batches)", _identify(_rewrite(
        lambda evs: evs[:_batches(evs)[40]])), 0)
    add(g, "only the last 5 batches (under the cranking operating point)", _identify(_rewrite(
        lambda evs: [e for e in evs[:_batches(evs)[0]]] + evs[_batches(evs)[-5]:])), 0)
    add(g, "--source pressure on a recording without pressure", _identify(lambda w: PART, "--source", "pressure"), 1,
        fast=False)

    g = "recording messages (identify; files written with the plain mcap writer)"
    edges = _edges_json
    add(g, "/engine/config {} and 40 revolutions of edges", _identify(_raw(lambda: [("/engine/config", {}, 0)]
                                                                             + edges())), 0)
    add(g, "/engine/config wheel.teeth = 1e8", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(wheel={"teeth": 100_000_000}), 0)] + edges())), 0)
    add(g, "/engine/config sensor.timer_hz = 1e300", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(sensor={"timer_hz": 1e300}), 0)] + edges())), 0)
    add(g, "/engine/config engine.cylinders = 0", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(engine={"cylinders": 0}), 0)] + edges())), 0)
    add(g, "/engine/config without its [wheel] section", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(wheel=None), 0)] + edges())), 0)
    add(g, "/engine/config wheel.missing = 0 (no gap)", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(wheel={"missing": 0}), 0)] + edges())), 2)
    add(g, "/engine/config sensor.timer_bits = 64", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(sensor={"timer_bits": 64}), 0)] + edges())), 0)
    add(g, "/engine/config a JSON list", _identify(_raw(lambda: [("/engine/config", [1, 2], 0)] + edges())), 0)
    add(g, "/engine/config not JSON", _identify(_raw(lambda: [("/engine/config", b"{not json", 0)] + edges())), 0)
    add(g, "/engine/config after the first edges", _identify(_raw(lambda: edges()[:5] + [
        ("/engine/config", _cfg_dict(), 2_000_000)] + edges()[5:])), 0)
    add(g, "two different /engine/config messages", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0)] + edges()[:300] + [
        ("/engine/config", _cfg_dict(engine={"compression_ratio": 10.5}), 10**10)] + edges()[300:])), 0)
    add(g, "/bench/operating_point mode 'warp'", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0), ("/bench/operating_point", {"mode": "warp"}, 0)] + edges())), 0)
    add(g, "/bench/operating_point speed_rpm 'fast'", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0), ("/bench/operating_point", {"mode": "fired", "speed_rpm": "fast"}, 0)]
        + edges())), 0)
    add(g, "/bench/operating_point a JSON number", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0), ("/bench/operating_point", 5, 0)] + edges())), 0)
    add(g, "/crank/edges ticks as strings", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)] + [
        (t, {"counter": d["counter"], "ticks": [str(x) for x in d["ticks"]]}, lt) for t, d, lt in edges()])), 1)
    add(g, "/crank/edges ticks negative", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)]
                                                         + edges(ticks_fn=lambda k, t: [-x for x in t]))), 1)
    add(g, "/crank/edges ticks above 2^32", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)]
                                                           + edges(ticks_fn=lambda k, t: [x + 2**40 for x in t]))), 1)
    add(g, "/crank/edges counter 70000", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)]
                                                        + edges(counter_fn=lambda k, c: 70000))), 1)
    add(g, "/crank/edges one message of 200 000 equally spaced edges (no gap)", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0),
        ("/crank/edges", {"counter": 0, "ticks": [(k * 22222) & 0xFFFFFFFF for k in range(200_000)]}, 1)])), 1)
    add(g, "/crank/edges a JSON string", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)] + [
        ("/crank/edges", "edges", 1)])), 1)
    add(g, "log time going backwards", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)] + [
        (t, d, 10**12 - lt) for t, d, lt in edges()])), 0)
    add(g, "unknown topic /foo with junk", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0),
                                                                   ("/foo", b"\x00\x01", 0)] + edges())), 0)
    add(g, "profile 'other/9'", lambda w: ["identify", str(_other_profile(w)), "--json"], 0)
    add(g, "/cylinder/1/pressure with 3 values", _identify(_raw(lambda: [("/engine/config", _cfg_dict(), 0)] + edges()
                                                                + [("/cylinder/1/pressure", {
                                                                    "cycle": 0, "angle_start_deg": -360.0,
                                                                    "step_deg": 0.5, "pressure_pa": [1.0, 2.0, 3.0]},
                                                                    10**12)])), 0)

    # --- command-line arguments of identify / diagnose / experiment / sensitivity / replay
    g = "arguments (identify, diagnose, experiment, sensitivity)"
    for argv, e in ((["identify", str(PART), "--source", "sound"], 2),
                    (["identify", str(PART), "--cycles-per-block", "0"], 2),
                    (["identify", str(PART), "--cycles-per-block", "-5"], 2),
                    (["identify", str(PART), "--cycles-per-block", "nan"], 2),
                    (["identify", str(PART), "--cycles-per-block", "1e9"], 2),
                    (["identify"], 2),
                    (["identify", str(PART), "--bogus"], 2),
                    (["diagnose", str(PART), "--cycles-per-block", "0"], 2),
                    (["diagnose", str(PART), "--wheel-mode", "magic"], 2),
                    (["diagnose", "W/none.mcap"], 2),
                    (["diagnose", str(PART), "--plots", "/proc/x"], 2),
                    (["experiment", "--engine", "W/none.toml"], 2),
                    (["sensitivity", "--speed-rpm", "nan"], 2),
                    (["sensitivity", "--speed-rpm", "0"], 2),
                    (["sensitivity", "--plots", "/proc/x"], 2),
                    (["simulate", "--speed-rpm", "3000", "--engine", "W/e.toml"], 2),
                    (["nonsense-command"], 2),
                    ([], 2)):
        label = " ".join(a.replace(str(ROOT) + "/", "") for a in argv) or "(no arguments)"
        add(g, label, (lambda args: lambda w: [x.replace("W/", f"{w}/") for x in args])(argv), e, fast=True)

    # --- engine files
    g = "engine file (simulate --engine F)"
    # the geometry of the engine table, so that a case about another key is refused for that key
    geo = "[engine]\ncylinders = 4\nbore_mm = 80.5\nstroke_mm = 67.4\nconrod_mm = 125.0\ncompression_ratio = 9.2\n"
    for text, label, e in (("", "empty file", 2), ("[engine]\n", "only [engine]", 0),
                           ("[engine]\nbore_mm = -80\n", "bore_mm = -80", 2),
                           ("[engine]\ncompression_ratio = 1.0\n", "compression_ratio = 1", 2),
                           ("[engine]\ncompression_ratio = 'high'\n", "compression_ratio a string", 2),
                           ("[engine]\nstroke_mm = 1e300\n", "stroke_mm = 1e300", 2),
                           ("[engine]\nfiring_order = [1, 1, 1, 1]\n", "firing_order [1, 1, 1, 1]", 2),
                           ("[engine]\nfiring_order = [1, 2]\n", "firing_order of 2 for 4 cylinders", 2),
                           (geo + "[wheel]\nteeth = 60\nteeth = 36\n", "a duplicated key", 2),
                           (geo + "[nonsense]\nx = 1\n", "an unknown section", 2),
                           ("[engine]\nnonsense = 1\n", "an unknown key", 2),
                           ("[wheel]\nteeth = 60\n", "no [engine] table", 2),
                           (geo + "[inertia]\nflywheel = 0\n", "inertia.flywheel = 0", 0),
                           (geo + "[inertia]\nflywheel = -1\n", "inertia.flywheel = -1", 2),
                           (geo + "[walls]\npiston_c = -300\n", "walls.piston_c = -300", 2),
                           ("\x00\x01\x02", "binary bytes", 2)):
        # only [engine]: the reference engine's geometry with a warning naming the keys; a zero
        # flywheel is accepted on purpose (an engine without one exists)
        add(g, label, (lambda t: lambda w: ["simulate", "--speed-rpm", "3000", "--engine", str(_toml(t)(w))])(text),
            e, fast=e == 2)
    add(g, "a directory", lambda w: ["simulate", "--speed-rpm", "3000", "--engine", str(w)], 2, fast=True)

    # --- DAQ files
    g = "DAQ text (import-daq)"
    base = ["--sample-rate-hz", "100000", "--wheel-column", "2", "--pressure-column", "3", "--engine", str(M202)]

    def daq(build, *extra, out="o.mcap"):
        return lambda w: ["import-daq", str(build(w)), "--out", str(w / out), *base, *extra]

    good = lambda: _table_text(_synth_rows())  # noqa: E731
    add(g, "clean synthetic table (0.2 s, 1500 rpm)", daq(_daq_lazy(good)), 0)
    add(g, "the same, gzipped", daq(_daq_lazy(good, gz=True)), 0)
    add(g, "decimal commas, tab separated", daq(_daq_lazy(lambda: good().replace(".", ",")),), 0)
    add(g, "decimal commas, semicolon separated", daq(_daq_lazy(lambda: good().replace(".", ",").replace("\t", ";"))),
        0)
    add(g, "last line cut short", daq(_daq_lazy(lambda: good()[:-7])), 0)
    add(g, "a non-numeric cell", daq(_daq_lazy(lambda: good().replace("\n", "\nx\t1\t2\n", 1))), 2)
    add(g, "a nan cell", daq(_daq_lazy(lambda: "\n".join([good().splitlines()[0], "0.1\tnan\t1"]
                                                              + good().splitlines()[1:]) + "\n")), 2)
    add(g, "a line with 2 of 3 fields in the middle", daq(_daq_lazy(lambda: good().replace("\n", "\n1\t2\n", 5))), 2)
    add(g, "time column going backwards", daq(_daq_lazy(lambda: _table_text(_synth_rows()[::-1]))), 2)
    add(g, "time column at 50 kHz, --sample-rate-hz 100000", daq(_daq_lazy(lambda: _table_text(
        _synth_rows() * np.array([2.0, 1.0, 1.0])))), 2)
    add(g, "flat wheel signal", daq(_daq_lazy(lambda: _table_text(_synth_rows() * np.array([1.0, 0.0, 1.0])))), 2)
    add(g, "only 100 samples", daq(_daq_lazy(lambda: _table_text(_synth_rows()[:100]))), 2)
    add(g, "one column", daq(_daq_lazy(lambda: "1\n2\n3\n")), 2, fast=True)
    add(g, "empty file", daq(_daq("")), 2, fast=True)
    add(g, "binary bytes", daq(_daq(b"\x00\x01" * 100)), 2, fast=True)
    add(g, "Latin-1 text", daq(_daq("t\xe9st 1 2\n".encode("latin-1"))), 2, fast=True)
    add(g, "damaged gzip", daq(lambda w: _bytes(gzip.compress(b"1\t2\t3\n" * 1000)[:-20], "d.txt.gz")(w)), 2,
        fast=True)
    add(g, "wheel noise 0.5 V", daq(_daq_lazy(lambda: _table_text(_synth_rows(noise=0.5)))), 2)
    add(g, "--sample-rate-hz 1 (issue item 10)", lambda w: ["import-daq", str(_daq_lazy(good)(w)), "--out",
                                                             str(w / "o.mcap"), "--sample-rate-hz", "1",
                                                             "--wheel-column", "2", "--pressure-column", "3",
                                                             "--time-column", "0", "--engine", str(M202)], 2)
    add(g, "--sample-rate-hz 1e12 (issue item 10)", lambda w: ["import-daq", str(_daq_lazy(good)(w)), "--out",
                                                                str(w / "o.mcap"), "--sample-rate-hz", "1e12",
                                                                "--wheel-column", "2", "--pressure-column", "3",
                                                                "--time-column", "0", "--engine", str(M202)], 2)
    add(g, "--wheel-column 9 of 3", lambda w: ["import-daq", str(_daq_lazy(good)(w)), "--out", str(w / "o.mcap"),
                                               "--sample-rate-hz", "100000", "--wheel-column", "9",
                                               "--pressure-column", "3", "--engine", str(M202)], 2)
    add(g, "--pressure-gain-bar-per-v 1e300", daq(_daq_lazy(good), "--pressure-gain-bar-per-v", "1e300"), 2)

    # --- batch
    g = "batch"
    seq = ["--scheduler", "sequential", "--no-diagnose", "--no-plots", "--no-progress"]
    add(g, "an empty directory", lambda w: ["batch", str(_mkdir(w / "empty")), "--out", str(w / "o"), *seq], 2,
        fast=True)
    add(g, "a glob matching nothing", lambda w: ["batch", str(w / "*.mcap"), "--out", str(w / "o"), *seq], 2, fast=True)
    add(g, "a corrupt recording among good ones", lambda w: ["batch", str(PART), str(_bytes(b"junk" * 100, "c.mcap")(w)),
                                                              "--out", str(w / "o"), *seq], 1)
    add(g, "--scheduler nonsense", lambda w: ["batch", str(PART), "--out", str(w / "o"), "--scheduler", "nonsense"], 2,
        fast=True)
    add(g, "--scheduler tcp://127.0.0.1:9 (nothing listening), --timeout 2", lambda w: [
        "batch", str(PART), "--out", str(w / "o"), "--scheduler", "tcp://127.0.0.1:9", "--timeout", "2",
        "--no-progress"], 2)
    add(g, "--out an existing file", lambda w: ["batch", str(PART), "--out", str(_bytes(b"x", "file")(w)), *seq], 2,
        fast=True)
    add(g, "--out /proc/x", lambda w: ["batch", str(PART), "--out", "/proc/x", *seq], 2, fast=True)
    add(g, "a damaged records/ entry from an earlier run", lambda w: _damaged_record(w, seq), 0)

    # --- live
    g = "live"
    add(g, "--interface nonsense", lambda w: ["live", "--interface", "nonsense", "--duration", "1"], 2, fast=True)
    add(g, "--interface socketcan --channel nosuch0 (no kernel CAN here)", lambda w: [
        "live", "--interface", "socketcan", "--channel", "nosuch0", "--duration", "1"], 2, fast=True)
    add(g, "--engine a missing file", lambda w: ["live", "--interface", "virtual", "--engine", str(w / "no.toml"),
                                                 "--duration", "1"], 2, fast=True)
    add(g, "--interface virtual, no frames, --idle-timeout 0.5", lambda w: [
        "live", "--interface", "virtual", "--channel", "h1-table", "--idle-timeout", "0.5", "--no-progress",
        "--headless", "--log", str(w / "log")], 1)

    # --- memory (subprocess; peak RSS of the command)
    g = "memory (peak RSS of the command, subprocess)"
    add(g, "identify, /engine/config wheel.teeth = 1e8 with 40 revolutions", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(wheel={"teeth": 100_000_000}), 0)] + edges())), 0, memory=True)
    add(g, "replay, the same", _replay(_raw(lambda: [
        ("/engine/config", _cfg_dict(wheel={"teeth": 100_000_000}), 0)] + edges())), 1, memory=True)
    add(g, "identify, one /crank/edges message of 2 000 000 equally spaced edges", _identify(_raw(lambda: [
        ("/engine/config", _cfg_dict(), 0),
        ("/crank/edges", {"counter": 0, "ticks": [(k * 22222) & 0xFFFFFFFF for k in range(2_000_000)]}, 1)])), 1,
        memory=True)
    add(g, "bench --seconds 3601 refused before any work", lambda w: [
        "bench", "--seconds", "3601", "--out", str(w / "b.mcap")], 2, memory=True)
    add(g, "identify of the shipped 3000 rpm WOT recording (reference)", lambda w: [
        "identify", str(WOT), "--json"], 0, memory=True)
    return C


def _daq_lazy(text_fn, gz=False):
    return lambda w: _daq(text_fn(), gz=gz)(w)


def _mkdir(p):
    p.mkdir(exist_ok=True)
    return p


def _other_profile(w):
    from test_replay_io import write_raw

    p = w / "r.mcap"
    write_raw(p, [("/engine/config", _cfg_dict(), 0)] + _edges_json(), profile="other/9")
    return p


def _damaged_record(w, seq):
    from monitor.cli import main

    out = w / "o"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        main(["batch", str(PART), "--out", str(out), *seq])
    for r in (out / "records").glob("*.json"):
        r.write_text("{ damaged")
    return ["batch", str(PART), "--out", str(out), *seq]


# ------------------------------------------------------------------ running

def _short(s: str, w: pathlib.Path, n: int = 230) -> str:
    s = s.replace(str(w) + "/", "W/").replace(str(w), "W").replace(str(ROOT) + "/", "")
    s = s.replace("|", "\\|").replace("\n", " ")
    return s if len(s) <= n else s[:n - 3] + "..."


def _summary(argv, rc, out, err, w=None) -> str:
    """A one-line account of a result."""
    if rc == 0 and argv and argv[0] == "replay" and w is not None and (w / "log" / "summary.json").exists():
        run = json.loads((w / "log" / "summary.json").read_text())["run"]
        lines = [ln for ln in err.splitlines() if ln.strip() and "%]" not in ln]
        return (f"{run['blocks']} blocks, {run['results']['ok']} results; "
                + (f"stderr: {lines[-1]}" if lines else "nothing on stderr"))
    if rc == 0 and argv and argv[0] == "import-daq":
        keep = [ln.strip() for ln in out.splitlines() if ln.startswith(("recording", "  "))][:2]
        return "; ".join(keep) or "(nothing printed)"
    if rc == 0 and argv and argv[0] == "identify":
        try:
            d = json.loads(out)
        except ValueError:
            return "(no JSON)"
        segs = "/".join(f"{s['mode']}:{s['cycles']}" for s in d.get("segments", []))
        probs = d.get("problems") or []
        op = [q for q in probs if q.startswith("operating_point_")]  # shown first: they change the meaning
        return (f"segments {segs} (mode:cycles); {len(d.get('segments_fired') or [])} fired fit(s); "
                f"{len(probs)} finding(s)" + (f", e.g. {(op or probs)[0]}" if probs else ""))
    if rc == 0 and argv and argv[0] == "diagnose":
        try:
            d = json.loads(out)
        except ValueError:
            return "(no JSON)"
        dq = (d.get("data_quality") or {}).get("findings") or []
        op = [q for q in dq if "operating_point_" in q]
        return f"verdict {d.get('verdict')}; {len(dq)} data finding(s)" + (f", e.g. {(op or dq)[0]}" if dq else "")
    lines = [ln for ln in err.splitlines() if ln.strip() and "%]" not in ln]
    if lines:
        return lines[-1]
    lines = [ln.strip() for ln in out.splitlines() if ln.strip()]
    return ("stdout: " + " / ".join(lines[:3])) if lines else "(nothing printed)"


def run_case(case: Case, w: pathlib.Path) -> dict:
    from monitor.cli import main

    w.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        argv = case.build(w)
    except Exception as exc:  # noqa: BLE001 - a case that cannot be built is reported as such
        return {"rc": None, "text": f"(case not built: {type(exc).__name__}: {exc})", "traceback": False}
    if case.memory:
        rc, out, err, peak = _run_measured(argv, w)
        text = f"peak RSS {peak:.0f} MB; " + _summary(argv, rc, out, err, w)
        return {"rc": rc, "text": text, "traceback": "Traceback" in err, "s": time.perf_counter() - t0}
    out, err = io.StringIO(), io.StringIO()
    tb = False
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    except Exception as exc:  # noqa: BLE001 - an escaped exception is a traceback: reported
        rc, tb = None, True
        err.write(f"\nTRACEBACK {type(exc).__name__}: {exc}")
    return {"rc": rc, "text": _summary(argv, rc, out.getvalue(), err.getvalue(), w),
            "traceback": tb or "Traceback" in err.getvalue(), "s": time.perf_counter() - t0}


#: a small launcher between this (large) process and the measured command: a child's peak
#: RSS from os.wait4 includes what it inherited at fork, so the command must be forked from
#: a small process to be measured alone
_LAUNCHER = ("import os, subprocess, sys; p = subprocess.Popen(sys.argv[2:]); _, st, ru = os.wait4(p.pid, 0); "
             "open(sys.argv[1], 'w').write(f'{os.waitstatus_to_exitcode(st)} {ru.ru_maxrss}')")


def _run_measured(argv, w: pathlib.Path) -> tuple[int, str, str, float]:
    """The command in a fresh process: exit status, stdout, stderr and its peak RSS (MB)."""
    cli = "import sys; from monitor.cli import main; sys.exit(main())"
    fo, fe, fr = w / "_stdout", w / "_stderr", w / "_rusage"
    with open(fo, "wb") as o, open(fe, "wb") as e:
        subprocess.run([sys.executable, "-c", _LAUNCHER, str(fr), sys.executable, "-c", cli, *argv], cwd=ROOT,
                       stdout=o, stderr=e, check=False)
    rc, kb = (int(x) for x in fr.read_text().split())
    return rc, fo.read_text(errors="replace"), fe.read_text(errors="replace"), kb / 1024.0


def write_table(path: pathlib.Path | None, scratch: pathlib.Path) -> list[dict]:
    rows = []
    by_group: dict[str, list] = {}
    for i, case in enumerate(_cases()):
        w = scratch / f"c{i:03d}"
        res = run_case(case, w)
        res.update(group=case.group, label=case.label, expect=case.expect)
        res["text"] = _short(res["text"], w)
        rows.append(res)
        by_group.setdefault(case.group, []).append(res)
        print(f"{i:3d} {res['rc']!s:>4} (expect {case.expect}) {res.get('s', 0):6.1f} s  {case.group}: {case.label}",
              file=sys.stderr)
        shutil.rmtree(w, ignore_errors=True)
    md = []
    for g, rs in by_group.items():
        md += [f"### {g}", "", "| input | exit | outcome (stderr last line, or the result) |", "|---|---|---|"]
        for r in rs:
            rc = "TRACEBACK" if r["traceback"] else r["rc"]
            md.append(f"| {r['label']} | {rc} | {r['text']} |")
        md.append("")
    if path is not None:
        path.write_text("\n".join(md))
    return rows


# ------------------------------------------------------------------ pytest: the fast cases

_FAST = [c for c in _cases() if c.fast]


@pytest.mark.parametrize("case", _FAST, ids=[f"{c.group}: {c.label}" for c in _FAST])
def test_documented_outcome(case, tmp_path):
    res = run_case(case, tmp_path / "w")
    assert not res["traceback"], res
    assert res["rc"] == case.expect, res


def test_the_table_is_in_the_docs():
    doc = (ROOT / "docs" / "bad-input.md").read_text()
    missing = [c.label for c in _cases() if f"| {c.label} |" not in doc]
    assert not missing, missing


if __name__ == "__main__":
    import tempfile

    target = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else None
    with tempfile.TemporaryDirectory(prefix="badinput-") as d:
        rows = write_table(target, pathlib.Path(d))
    bad = [r for r in rows if r["traceback"] or r["rc"] != r["expect"]]
    print(f"{len(rows)} cases, {sum(r['traceback'] for r in rows)} tracebacks, "
          f"{len(bad)} not as expected", file=sys.stderr)
    for r in bad:
        print(f"  {r['group']}: {r['label']}: exit {r['rc']} (expected {r['expect']}): {r['text']}", file=sys.stderr)
