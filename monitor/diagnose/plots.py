"""Diagnosis figures: residual before/after in the angle domain and as an order spectrum."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import _plt


def plot_diagnosis(res: dict, out_dir: str | Path) -> list[str]:
    plt = _plt()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    before = np.asarray(res["_residual_base"])
    best = res["findings"][0] if res["findings"] else None
    learned = res.get("_learned_wheel")
    from_learning = best is not None and learned is not None and best["cause"] == learned["cause"] \
        and best["extension"] == learned["extension"]
    if from_learning:  # the learned wheel: before = the uncorrected trace's base residual
        before = np.asarray(learned["residual_before"])
    files = []
    fig, ax = plt.subplots(2, 1, figsize=(8, 6))
    ang = np.arange(720)
    ax[0].plot(ang, before, "k", lw=0.8, label=f"base model (rms {np.sqrt(np.mean(before**2)):.2e} rad/s)")
    after = None
    if from_learning:
        after = np.asarray(res["_residual_base"])
    elif best is not None and best["cause"] in res.get("_omega_after", {}):
        om = res["_omega_after"][best["cause"]]
        after = before + (res["_omega_base"] - om) if "_omega_base" in res else None
    if best is not None:
        ax[0].set_title(f"verdict: {res['verdict']} (best finding {best['cause']}, score {best['score']:.2f})")
    if after is not None:
        ax[0].plot(ang, after, "r", lw=0.8, label=f"after {best['cause']} (rms {np.sqrt(np.mean(after**2)):.2e})")
    ax[0].set_xlabel("crank angle [deg]")
    ax[0].set_ylabel("residual [rad/s]")
    ax[0].legend(fontsize=8)
    orders = np.arange(1, 25) / 2
    spec_b = np.abs(np.fft.rfft(before))[1:25] * 2 / 720
    ax[1].bar(orders - 0.1, spec_b, width=0.2, color="k", label="before")
    if after is not None:
        spec_a = np.abs(np.fft.rfft(after))[1:25] * 2 / 720
        ax[1].bar(orders + 0.1, spec_a, width=0.2, color="r", label="after")
    ax[1].set_xlabel("engine order [per revolution]")
    ax[1].set_ylabel("amplitude [rad/s]")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    f = out / "diagnosis_residual.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(str(f))
    return files
