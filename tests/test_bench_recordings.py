"""Shipped recordings (recordings/*.mcap) conform and replay; the bench's outputs (MCAP, CAN, CLI)."""
import math
import pathlib

import numpy as np
import pytest

from test_bench_dynamics import nominal_edges

from monitor.signal.sync import cam_level
from monitor.signal.types import EdgeBatch, OperatingPoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDINGS = ["m202_3000rpm_wot.mcap", "m202_2000rpm_part.mcap", "m202_3000rpm_pressure.mcap"]


def _read(name):
    from replay.reader import read_recording

    path = ROOT / "recordings" / name
    if not path.exists():
        pytest.fail(f"{path} is missing: rebuild with python -m monitor.bench.make_recordings")
    return read_recording(path)


_CACHE = {}


def rec(name):
    if name not in _CACHE:
        _CACHE[name] = _read(name)
    return _CACHE[name]


def _truth(r, sub):
    return [t.data for t in r.truth if t.subtopic == sub]


def _unwrap(ticks, bits):
    return ticks[0] + np.concatenate([[0], np.cumsum(np.mod(np.diff(ticks), 1 << bits))])


@pytest.mark.parametrize("name", RECORDINGS)
def test_recording_conforms(name):
    from monitor.bench.make_recordings import RECORDINGS as SPECS

    r = rec(name)
    spec, effects = SPECS[name]
    assert r.complete and not r.truncated
    assert r.profile == "crank-monitor/1"
    assert r.engine_from_recording and r.engine.engine.name == "DMB M202PB13"
    assert not r.errors and not r.warnings, r.problems
    assert r.crank_sources == ["/crank/edges"]
    assert (ROOT / "recordings" / name).stat().st_size < 5e6
    # one operating point per phase, in order, with the set point and a measured dyno torque
    assert [op.mode for op in r.operating_points] == [p.mode for p in spec.phases]
    for op, ph in zip(r.operating_points, spec.phases):
        assert op.speed_rpm == ph.speed_rpm and op.intake_pressure_pa == ph.intake_pressure_pa
        assert op.load_torque_nm is not None and math.isfinite(op.load_torque_nm)
        assert (op.ignition_deg_btdc is not None) == (ph.mode == "fired")
    # truth: session, wheel, phase per phase, cycle and omega per cycle
    sess = _truth(r, "session")[0]
    assert sess["effects"] == effects and sess["seed"] == 202
    assert len(_truth(r, "wheel")) == 1 and len(_truth(r, "phase")) == len(spec.phases)
    cycles = _truth(r, "cycle")
    assert len(cycles) == spec.total_cycles == len(_truth(r, "omega"))
    assert r.edge_count == sum(c["edges"] - c["edges_lost"] for c in cycles)
    steady_fired = [c for c in cycles if c["mode"] == "fired" and not c["ramp"]]
    assert len(steady_fired) >= 40  # two or more blocks of 20 cycles
    # log times monotonic over all messages is checked by the writer; edges: 58 teeth per revolution
    bits = r.engine.sensor.timer_bits
    t = _unwrap(r.ticks(), bits).astype(float)
    dt = np.diff(t)
    gaps = np.flatnonzero(dt[1:] > 2.0 * dt[:-1]) + 1
    assert len(gaps) >= 2 * len(cycles) - 2
    assert np.all(np.diff(gaps) == 58)
    assert np.all(np.diff(r.counters()) % 65536 == 1)  # no lost edges in the shipped recordings
    # cam level of every edge follows the cam convention at its nominal angle
    cam = np.concatenate([b.cam for b in r.edge_batches])
    nom, _ = nominal_edges(cycles[0]["first_edge_nominal_crank_angle_deg"], cam.size)
    assert np.array_equal(cam, cam_level(nom))


def test_pressure_recording_has_every_cylinder_cycle():
    r = rec("m202_3000rpm_pressure.mcap")
    by_cyl = {}
    for p in r.pressure:
        by_cyl.setdefault(p.cylinder, []).append(p.cycle)
        assert p.angle_start_deg == -360.0 and p.step_deg == 1.0 and p.pressure_pa.size == 720
    assert sorted(by_cyl) == [1, 2, 3, 4]
    for cyc in by_cyl.values():
        assert cyc == sorted(cyc) and np.all(np.diff(cyc) == 1) and len(cyc) >= 45
    # the sensor offset (20 kPa) shows at the gas-exchange TDC, where the true pressure is ~1 bar
    gx = np.array([p.pressure_pa[0] for p in r.pressure])
    assert 1.0e5 < np.median(gx) < 1.5e5


@pytest.mark.parametrize("name", ["m202_3000rpm_wot.mcap", "m202_2000rpm_part.mcap"])
def test_signal_chain_keeps_sync_through_the_session(name):
    from monitor.signal.chain import SignalChain

    r = rec(name)
    chain = SignalChain(r.engine)
    blocks = []
    for ev in r.events:
        if isinstance(ev, OperatingPoint):
            chain.set_operating_point(ev)
        elif isinstance(ev, EdgeBatch):
            blocks += chain.feed(ev)
    blocks += chain.finish()
    st = chain.stats
    assert st.sync_acquisitions == 1 and st.sync_losses == 0 and st.cam_phase_errors == 0
    assert len(blocks) >= 2
    fired = [c for c in _truth(r, "cycle") if c["mode"] == "fired" and not c["ramp"]]
    assert blocks[-1].mean_speed_rpm == pytest.approx(fired[-1]["set_speed_rpm"], rel=2e-3)


def test_shipped_edges_agree_with_their_truth():
    """Edges of m202_3000rpm_wot.mcap vs its own truth (independent of the current model code): in the
    steady fired cycles, t(edge) = t_start + integral of 1/omega (truth omega, 1 deg samples, trapezoid)
    up to the edge's true angle (nominal + truth tooth error); the ticks agree within the 20 ns rms
    jitter (6 sigma + 2 ticks)."""
    r = rec("m202_3000rpm_wot.mcap")
    f = r.engine.sensor.timer_hz
    cycles, omegas = _truth(r, "cycle"), _truth(r, "omega")
    err = np.array(_truth(r, "wheel")[0]["total_tooth_error_deg"])
    tick0 = _truth(r, "session")[0]["timer_start_ticks"]
    ticks = _unwrap(r.ticks(), r.engine.sensor.timer_bits) - tick0
    checked = 0
    pos = 0
    for c, om in zip(cycles, omegas):
        n = c["edges"]
        if c["mode"] == "fired" and not c["ramp"] and c["cycle"] + 1 < len(cycles):
            w = np.append(om["omega_rad_s"], omegas[c["cycle"] + 1]["omega_rad_s"][0])
            t_nodes = c["t_start_s"] + np.concatenate([[0.0], np.cumsum(0.5 * math.radians(1.0) * (1 / w[1:] + 1 / w[:-1]))])
            nom, tooth = nominal_edges(c["first_edge_nominal_crank_angle_deg"], n)
            true = nom + err[tooth] - 720.0 * c["cycle"]
            k = np.floor(true).astype(int)
            x = true - k
            t = t_nodes[k] + math.radians(1.0) * (x / w[k] + 0.5 * x * x * (1 / w[k + 1] - 1 / w[k]))
            assert np.max(np.abs(ticks[pos:pos + n] - t * f)) < 6 * 20e-9 * f + 2
            checked += n
        pos += n
    assert checked > 40 * 116


@pytest.mark.slow
def test_shipped_recording_is_reproduced_by_its_generator():
    """The first cycles of m202_3000rpm_wot.mcap regenerated from make_recordings' spec give the same
    ticks. Fails whenever the cycle model, friction or the bench change: then rebuild the recordings
    (python -m monitor.bench.make_recordings) - hence not in the default run."""
    from monitor.bench.make_recordings import RECORDINGS as SPECS
    from monitor.bench.make_recordings import SEED
    from monitor.bench.runner import run_session
    from monitor.engine.config import load_engine

    spec, effects = SPECS["m202_3000rpm_wot.mcap"]
    ticks = []
    for ev in run_session(load_engine(), spec, effects, SEED):
        if isinstance(ev, EdgeBatch):
            ticks.append(ev.ticks)
        if getattr(ev, "subtopic", None) == "cycle" and ev.data["cycle"] == 4:
            break
    ticks = np.concatenate(ticks)
    shipped = rec("m202_3000rpm_wot.mcap").ticks()[:ticks.size]
    assert np.array_equal(ticks, shipped), "recordings/ are stale: python -m monitor.bench.make_recordings"


# ---- outputs --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_events():
    from monitor.bench.runner import run_session
    from monitor.bench.session import Phase, SessionSpec
    from monitor.engine.config import load_engine

    spec = SessionSpec((Phase("fired", 3000.0, 2, ignition_deg_btdc=25.0),), pressure=True)
    return list(run_session(load_engine(), spec, {"jitter_ns": 20.0, "timer_wrap_s": 0.02}, 3))


def test_can_frames_recording_replays_to_the_same_edges(tmp_path, short_events):
    from monitor.bench.output import write_recording
    from replay.reader import read_recording

    a, b = tmp_path / "edges.mcap", tmp_path / "can.mcap"
    ca = write_recording(a, short_events)
    cb = write_recording(b, short_events, can_frames=True, compression="lz4")
    assert ca["edges"] == cb["edges"] == cb["can_frames"] > 0
    ra, rb = read_recording(a), read_recording(b)
    assert rb.crank_sources == ["/can/frames"] and not rb.errors
    assert np.array_equal(ra.ticks(), rb.ticks()) and np.array_equal(ra.counters(), rb.counters())
    cam_a = np.concatenate([x.cam for x in ra.edge_batches])
    cam_b = np.concatenate([x.cam for x in rb.edge_batches])
    assert np.array_equal(cam_a, cam_b)
    assert len(ra.pressure) == len(rb.pressure) > 0
    assert np.count_nonzero(np.diff(ra.ticks()) < 0) == 1  # the timer wrapped


def test_publish_on_a_virtual_can_bus(short_events):
    import can

    from monitor.acquisition.frames import decode_frames
    from monitor.bench.output import publish_can

    channel = "bench-test-publish"
    rx = can.Bus(interface="virtual", channel=channel)
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    seen = []
    try:
        frames = publish_can(tx, short_events, time_scale=None, on_event=seen.append)
        got = []
        while True:
            m = rx.recv(timeout=0.2)
            if m is None:
                break
            got.append(bytes(m.data))
    finally:
        tx.shutdown()
        rx.shutdown()
    batches = [e for e in short_events if isinstance(e, EdgeBatch)]
    assert frames == len(got) == sum(len(x) for x in batches)
    dec = decode_frames(b"".join(got))
    assert np.array_equal(np.asarray(dec.ticks, dtype=np.int64), np.concatenate([x.ticks for x in batches]))
    assert len(seen) == len(short_events)


def test_publish_paces_by_bench_time(short_events):
    """With a fake clock: each batch waits until its bench time (time_scale 2: half the wall time)."""
    from monitor.bench.output import publish_can

    class Bus:
        def __init__(self):
            self.n = 0

        def send(self, msg, timeout=None):
            self.n += 1

    now = [100.0]
    waits = []

    def sleep(s):
        waits.append(s)
        now[0] += s

    batches = [e for e in short_events if isinstance(e, EdgeBatch)]
    publish_can(Bus(), short_events, time_scale=2.0, clock=lambda: now[0], sleep=sleep)
    span = (batches[-1].log_time_ns - batches[0].log_time_ns) / 1e9
    assert sum(waits) == pytest.approx(span / 2.0, rel=1e-9)
    with pytest.raises(ValueError, match="time_scale"):
        publish_can(Bus(), short_events, time_scale=0.0)


def test_cli_bench_writes_a_recording(tmp_path, capsys):
    from monitor.cli import main
    from replay.reader import read_recording

    out = tmp_path / "cli.mcap"
    rc = main(["bench", "--out", str(out), "--seconds", "0.12", "--cranking-rpm", "0", "--speed-rpm", "3000",
               "--load", "0.8", "--effect", "jitter_ns=10", "--effect", "runout=1e-4", "--seed", "4", "--pressure",
               "--ideal"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "wrote" in cap.out and "bench: cycle" in cap.err
    r = read_recording(out)
    assert not r.errors and r.operating_points[0].intake_pressure_pa == pytest.approx(0.8e5)
    assert _truth(r, "session")[0]["effects"] == {"jitter_ns": 10.0, "runout": 1e-4}
    assert len(r.pressure) > 0


@pytest.mark.parametrize("argv, fragment", [
    (["--effect", "warp_drive=1"], "unknown effect 'warp_drive'; valid effects: jitter_ns"),
    (["--effect", "lost_edges=0.9"], "probability"),
    (["--speed-rpm", "2000", "3000", "--load", "0.5", "0.6", "0.7"], "--load takes one value"),
    (["--load", "10"], "intake pressure in bar"),
    (["--speed-rpm", "300", "--cranking-rpm", "0"], "cycle model failed at 300 rpm"),
])
def test_cli_bench_errors(tmp_path, capsys, argv, fragment):
    from monitor.cli import main

    rc = main(["bench", "--out", str(tmp_path / "x.mcap"), "--seconds", "0.05", *argv])
    assert rc == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()


def test_cli_bench_needs_an_output(capsys):
    from monitor.cli import main

    assert main(["bench"]) == 2
    assert "--out" in capsys.readouterr().err


def test_cli_help_documents_every_effect(capsys):
    from monitor.bench.effects import SPECS
    from monitor.cli import main

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    out = capsys.readouterr().out
    for name in SPECS:
        assert name in out
