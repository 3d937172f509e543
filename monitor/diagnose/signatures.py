"""Residual signatures: engine-order spectrum, per-cylinder windows, cycle statistics.

Orders are per crank revolution (a 720 deg cycle has orders 0.5, 1, 1.5, ...). What the
causes leave (physics, not tuning): wheel errors repeat every revolution, so they live in
integer orders only (run-out: order 1); cylinder-to-cylinder differences of a
four-stroke I4 break the 180 deg symmetry and put energy in the half orders; the
balanced engine's own content is in orders 2, 4, 6...; misfire is a single cycle with a
collapsed expansion stroke of one cylinder; a load ripple from the dyno is a line at a
frequency that need not be a multiple of the cycle frequency.
"""
from __future__ import annotations

import math

import numpy as np

from ..engine.config import EngineConfig
from ..engine.geometry import Geometry, volume_array


def rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r ** 2)))


def order_spectrum(residual: np.ndarray, max_order: float = 12.0) -> dict[str, float]:
    """Amplitude (rad/s) of the residual at each half order up to ``max_order``."""
    spec = np.fft.rfft(np.asarray(residual) - np.mean(residual)) * 2 / residual.size
    return {f"{i / 2:g}": float(abs(spec[i])) for i in range(1, int(2 * max_order) + 1)}


def order_groups(spectrum: dict[str, float]) -> dict[str, float]:
    """RMS of the residual in the order groups that separate the causes."""
    def rms(keys):
        v = [spectrum[k] for k in keys if k in spectrum]
        return float(math.sqrt(sum(x * x for x in v) / 2)) if v else 0.0

    half = [k for k in spectrum if float(k) % 1 == 0.5]
    odd = [k for k in spectrum if float(k) % 2 == 1 and float(k) > 1]
    even = [k for k in spectrum if float(k) % 2 == 0]
    return {"half_orders": rms(half), "order_1": rms(["1"]), "odd_orders_3+": rms(odd), "even_orders": rms(even)}


def window_energy(residual: np.ndarray, cfg: EngineConfig) -> list[float]:
    """Residual RMS in each cylinder's window -30..150 deg after its firing TDC."""
    rel = [(np.arange(720.0) - tdc + 360.0) % 720.0 - 360.0 for tdc in cfg.engine.firing_tdc_deg]
    return [rms(residual[(r > -30) & (r < 150)]) for r in rel]


def signature_text(spectrum: dict[str, float], windows: list[float]) -> str:
    g = order_groups(spectrum)
    top = sorted(spectrum.items(), key=lambda kv: kv[1], reverse=True)[:4]
    return (f"residual orders: largest {', '.join(f'{k} ({v:.2e})' for k, v in top)}; "
            f"half {g['half_orders']:.2e}, order 1 {g['order_1']:.2e}, odd>=3 {g['odd_orders_3+']:.2e}, "
            f"even {g['even_orders']:.2e} rad/s; cylinder windows "
            + ", ".join(f"{i + 1}:{w:.2e}" for i, w in enumerate(windows)))


RIPPLE_SCORE_PER_FRACTION = 10.0  # score 1.0 (the acceptance level) = 10 % of held-out variance explained


#: most phase values (frequencies x samples) the load-ripple periodogram holds at once
PERIODOGRAM_CHUNK_VALUES = 2_000_000


def load_ripple_line(cycles: np.ndarray, t_start_s: np.ndarray, speed_rpm: float, j_total_kgm2: float,
                     fmin_hz: float | None = None, fmax_hz: float = 150.0) -> dict | None:
    """A sinusoidal line in the cycle-to-cycle residual (each cycle minus the mean cycle).

    The residual is sampled every 6 deg with its time from the cycle start and the mean
    speed; a periodogram over ``fmin..fmax`` Hz excluding +-2 % around multiples of the
    cycle frequency (combustion variation modulates those) finds the strongest line; a
    sinusoid fitted at that frequency on even cycles is scored on odd cycles and vice versa.
    Slow speed drift (the dyno's speed controller settling) is removed first by a cubic
    trend in time, and the search starts at 0.3 x the cycle frequency (``fmin_hz``), above
    the speed-control bandwidth. Returns None when no line stands out of the periodogram
    (peak < 25 x median). ``mean_leak_rad_s`` (720,): what the line leaves in the mean cycle
    (its per-angle mean over the cycles, fitted jointly with the mean).
    """
    c = np.asarray(cycles, float)
    t0 = np.asarray(t_start_s, float)
    if c.shape[0] < 8:
        return None
    r = c - c.mean(axis=0)
    step = 6
    ang = np.arange(0, 720, step)
    sec_per_deg = 1.0 / (6.0 * speed_rpm)
    t = (t0[:, None] + ang[None, :] * sec_per_deg)
    y = r[:, ::step]
    f_cycle = speed_rpm / 120.0
    if fmin_hz is None:
        fmin_hz = 0.3 * f_cycle
    # remove the slow drift (cubic in time) of the whole series
    tn = (t - t.mean()) / max(t.std(), 1e-9)
    V = np.vstack([tn.ravel() ** k for k in range(4)]).T
    coef_t, *_ = np.linalg.lstsq(V, y.ravel(), rcond=None)
    y = y - (V @ coef_t).reshape(y.shape)
    freqs = np.arange(fmin_hz, fmax_hz, 0.05)
    keep = np.abs(freqs / f_cycle - np.round(freqs / f_cycle)) * f_cycle > 0.02 * f_cycle
    freqs = freqs[keep]
    tt, yy = t.ravel(), y.ravel()
    # periodogram by least squares per frequency (vectorised in chunks of at most
    # PERIODOGRAM_CHUNK_VALUES phase values, so memory does not grow with the recording's length:
    # 256 frequencies at once took 1.1 GB for a 60 s recording)
    power = np.empty(freqs.size)
    chunk = max(1, min(256, PERIODOGRAM_CHUNK_VALUES // max(tt.size, 1)))
    for i0 in range(0, freqs.size, chunk):
        f = freqs[i0:i0 + chunk]
        ph = 2 * np.pi * f[:, None] * tt[None, :]
        cs, sn = np.cos(ph), np.sin(ph)
        power[i0:i0 + chunk] = ((cs @ yy) ** 2 + (sn @ yy) ** 2) / tt.size
    k = int(np.argmax(power))
    if power[k] < 25 * np.median(power):
        return None
    f_best = float(freqs[k])

    def fit_sin(mask):
        ph = 2 * np.pi * f_best * t[mask].ravel()
        A = np.vstack([np.cos(ph), np.sin(ph)]).T
        coef, *_ = np.linalg.lstsq(A, y[mask].ravel(), rcond=None)
        return coef

    even = np.arange(c.shape[0]) % 2 == 0
    odd = ~even

    def rss(mask, coef):
        ph = 2 * np.pi * f_best * t[mask].ravel()
        pred = coef[0] * np.cos(ph) + coef[1] * np.sin(ph)
        return float(np.sum((y[mask].ravel() - pred) ** 2)), float(np.sum(y[mask].ravel() ** 2))

    r_o, b_o = rss(odd, fit_sin(even))
    r_e, b_e = rss(even, fit_sin(odd))
    # the same line as seen by the averaged cycle: the residual above is each cycle minus the
    # mean cycle, so the line's own mean over cycles at each angle (what the average keeps of
    # it) was taken out with the mean; fitted jointly with a free mean cycle (regressors
    # demeaned per angle), and that per-angle mean of the line is what it leaks into the average
    ph = 2 * np.pi * f_best * t
    Xc, Xs = np.cos(ph), np.sin(ph)
    A = np.vstack([(Xc - Xc.mean(axis=0)).ravel(), (Xs - Xs.mean(axis=0)).ravel()]).T
    coef, *_ = np.linalg.lstsq(A, y.ravel(), rcond=None)
    t_full = t0[:, None] + np.arange(c.shape[1])[None, :] * sec_per_deg
    ph_full = 2 * np.pi * f_best * t_full
    leak = (coef[0] * np.cos(ph_full) + coef[1] * np.sin(ph_full)).mean(axis=0)
    amp = float(math.hypot(*coef))
    n_pts = y.size
    # per-point noise of a single cycle trace, from the cycle residual itself
    gain = (b_o + b_e) - (r_o + r_e)
    var_cycle = float(np.mean(y**2))
    score = gain / max(n_pts * var_cycle, 1e-30) * RIPPLE_SCORE_PER_FRACTION
    return {"frequency_hz": f_best, "speed_amplitude_rad_s": amp,
            # rigid crank train: a torque ripple T sin(2 pi f t) moves omega by T / (J 2 pi f)
            "torque_amplitude_nm": amp * 2 * np.pi * f_best * j_total_kgm2,
            "score": float(score), "rms_before": float(np.sqrt((b_o + b_e) / n_pts)),
            "mean_leak_rad_s": leak,
            "rms_after": float(np.sqrt((r_o + r_e) / n_pts)),
            "text": f"line at {f_best:.2f} Hz ({f_best / f_cycle:.3f} x cycle frequency) in the cycle-to-cycle "
                    f"residual, {amp:.3e} rad/s; held-out variance explained {gain / max(b_o + b_e, 1e-30) * 100:.1f} %"}


#: a cycle whose net IMEP is below this share of its cylinder's median has not burned
PRESSURE_MISFIRE_SHARE = 0.3


def pressure_imep(cfg: EngineConfig, cycles) -> dict[int, np.ndarray]:
    """Net IMEP of every cycle in the pressure channel, per cylinder (1-based): the closed
    integral of p dV over the cycle's 720 deg divided by the displacement. A sensor offset
    drops out (the integral of dV over a cycle is zero), so does the clearance volume;
    ``cycles``: ``PressureCycle`` records (1-deg windows of 720 deg)."""
    out: dict[int, list[float]] = {}
    for c, imep in _cycle_imeps(cycles, cfg):
        out.setdefault(int(c.cylinder), []).append(imep(0.0))
    return {k: np.asarray(v) for k, v in sorted(out.items())}


def _cycle_imeps(cycles, cfg: EngineConfig):
    """(cycle, imep(shift_deg)) for every complete finite 720-deg window: ``imep`` is the
    cycle's net IMEP with its angles shifted by ``shift_deg`` (0: as recorded)."""
    geom = Geometry.from_config(cfg)
    for c in cycles:
        p = np.asarray(c.pressure_pa, dtype=float)
        n = int(round(720.0 / float(c.step_deg)))
        if p.size < n or not np.all(np.isfinite(p[:n])):
            continue
        p = p[:n]
        a = float(c.angle_start_deg) + float(c.step_deg) * np.arange(n)

        def imep(shift: float, p=p, a=a) -> float:
            v = volume_array(np.radians(a + shift), geom)
            return float(np.sum(0.5 * (p + np.roll(p, -1)) * (np.roll(v, -1) - v))) / geom.displacement_m3
        yield c, imep


#: uncertainty of the crank-angle assignment of an indicating channel without a TDC probe or a
#: thermodynamic TDC calibration (the loss-angle methods reach about 0.1 deg; an encoder
#: mounted by hand is good to about half a degree), and of a calibrated piezo chain's gain
PRESSURE_TDC_SIGMA_DEG = 0.5
PRESSURE_GAIN_SIGMA_REL = 0.01


def pressure_imep_targets(cfg: EngineConfig, cycles, tdc_sigma_deg: float = PRESSURE_TDC_SIGMA_DEG,
                          gain_sigma_rel: float = PRESSURE_GAIN_SIGMA_REL) -> dict[int, dict]:
    """Per cylinder (1-based), the measured net IMEP the model must reproduce and its
    uncertainty: the mean over the cycles that burned (net IMEP at least
    ``PRESSURE_MISFIRE_SHARE`` of the median) and ``sigma_pa``, the root sum of squares of
    the mean's statistical error, the gain error and the TDC error (the IMEP's change per
    degree of angle shift, measured on these cycles, times ``tdc_sigma_deg``). A sensor
    offset drops out of the integral. ``cycles``: ``PressureCycle`` records.

    References
    ----------
    Brunt, M. F. J., Pond, C. R. (1997). Evaluation of techniques for absolute cylinder
    pressure correction. SAE 970036 (the TDC error as the dominant IMEP error).
    """
    h = 0.25
    per: dict[int, list[tuple[float, float]]] = {}
    for c, imep in _cycle_imeps(cycles, cfg):
        per.setdefault(int(c.cylinder), []).append((imep(0.0), (imep(h) - imep(-h)) / (2 * h)))
    out = {}
    for k, rows in sorted(per.items()):
        w = np.array([r[0] for r in rows])
        d = np.array([r[1] for r in rows])
        ok = _burning(w)
        if not np.any(ok):
            continue
        mean = float(np.mean(w[ok]))
        sens = float(np.mean(d[ok]))
        stat = float(np.std(w[ok]) / np.sqrt(ok.sum())) if ok.sum() > 1 else abs(mean) * 0.05
        sigma = float(np.sqrt(stat**2 + (gain_sigma_rel * mean) ** 2 + (tdc_sigma_deg * sens) ** 2))
        out[k] = {"imep_pa": mean, "sigma_pa": sigma, "cycles": int(ok.sum()),
                  "imep_per_deg_tdc_pa": sens, "tdc_sigma_deg": tdc_sigma_deg, "gain_sigma_rel": gain_sigma_rel}
    return out


def _burning(imep_pa: np.ndarray) -> np.ndarray:
    """Mask of the cycles that burned: net IMEP at least ``PRESSURE_MISFIRE_SHARE`` of the
    cylinder's median (all of them when the median is not positive)."""
    v = np.asarray(imep_pa, dtype=float)
    med = float(np.median(v))
    return v >= PRESSURE_MISFIRE_SHARE * med if med > 0 else np.ones(v.size, bool)


def pressure_channel_summary(imep_pa: dict[int, np.ndarray]) -> dict:
    """Per cylinder: mean net IMEP of the cycles that burned, their COV, the misfiring cycles
    (net IMEP below ``PRESSURE_MISFIRE_SHARE`` of the cylinder's median), and the spread of
    the cylinders' means."""
    cyl = {}
    for k, v in imep_pa.items():
        fired = v[_burning(v)]
        cyl[k] = {"imep_bar": float(np.mean(fired)) / 1e5, "cov": float(np.std(fired) / abs(np.mean(fired)))
                  if fired.size > 1 and np.mean(fired) != 0 else float("nan"),
                  "cycles": int(v.size), "misfiring_cycles": int(v.size - fired.size)}
    means = np.array([c["imep_bar"] for c in cyl.values()])
    spread = float((means.max() - means.min()) / means.mean()) if means.size > 1 and means.mean() > 0 else 0.0
    return {"cylinders": cyl, "imep_bar": float(means.mean()) if means.size else float("nan"),
            "imep_spread_rel": spread, "misfiring_cycles": int(sum(c["misfiring_cycles"] for c in cyl.values()))}
