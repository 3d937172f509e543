"""Result records that flow from the identification worker (and the node's periodic diagnosis)
to the sinks (rerun, headless log).

Plain dataclasses with SI names from NOMENCLATURE.md; ``to_row`` gives the flat record
the headless log writes (one row per block and cylinder), ``to_json`` the nested form.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


def public_json(o):
    """JSON-able copy: numpy arrays and scalars to Python, non-finite floats to None, and
    private keys (starting with '_', e.g. arrays kept for plots) dropped."""
    if isinstance(o, dict):
        return {k: public_json(v) for k, v in o.items() if not str(k).startswith("_")}
    if isinstance(o, (list, tuple)):
        return [public_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return public_json(o.tolist())
    if isinstance(o, (np.floating, np.integer)):
        o = o.item()
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


@dataclass
class CylinderResult:
    cylinder: int
    form_factor: float
    duration_deg: float
    cf_heat: float
    imep_pa: float
    mfb50_deg_atdc: float
    form_factor_stderr: float = float("nan")
    duration_deg_stderr: float = float("nan")
    cf_heat_stderr: float = float("nan")
    compression_ratio: float | None = None


@dataclass
class BlockResult:
    """One averaged block of cycles and what the worker made of it."""

    block_index: int
    t_start_ns: int
    t_end_ns: int
    cycles_used: int
    mode: str  # "fired" | "motored" | "cranking"
    mean_speed_rpm: float
    crank_angle_deg: np.ndarray
    omega_meas_rad_s: np.ndarray
    omega_sim_rad_s: np.ndarray | None = None
    residual_rad_s: np.ndarray | None = None
    residual_rms_rad_s: float = float("nan")
    cylinders: list[CylinderResult] = field(default_factory=list)
    compression_ratio: float | None = None
    iterations: int = 0
    model_evaluations: int = 0
    fit_wall_time_s: float = 0.0
    latency_s: float = 0.0  # end of block (arrival) -> result
    warm_start: bool = False
    status: str = "ok"  # "ok" | "failed" | "skipped" | "merged"
    error: str | None = None
    diagnostics: list[dict] = field(default_factory=list)  # findings of the diagnosis, if it ran
    warnings: list[str] = field(default_factory=list)
    pressure_meas_pa: dict[int, np.ndarray] = field(default_factory=dict)  # cylinder -> 720 (angle_atdc_deg)
    pressure_model_pa: dict[int, np.ndarray] = field(default_factory=dict)
    #: the load torque the fired fit held the model to: "measured" (the operating point's mean,
    #: the paper's equation of motion) or "balanced" (the model's periodic steady state)
    load_torque_model: str | None = None

    def to_rows(self) -> list[dict]:
        """Flat rows, one per cylinder (one row with cylinder 0 when no fit result exists)."""
        base = {"block_index": self.block_index, "t_start_ns": self.t_start_ns, "t_end_ns": self.t_end_ns,
                "cycles_used": self.cycles_used, "mode": self.mode, "mean_speed_rpm": self.mean_speed_rpm,
                "residual_rms_rad_s": self.residual_rms_rad_s, "compression_ratio": self.compression_ratio,
                "iterations": self.iterations, "model_evaluations": self.model_evaluations,
                "fit_wall_time_s": self.fit_wall_time_s, "latency_s": self.latency_s,
                "warm_start": self.warm_start, "status": self.status, "error": self.error,
                "verdict": self.diagnostics[0]["cause"] if self.diagnostics else None}
        if not self.cylinders:
            return [dict(base, cylinder=0)]
        return [dict(base, **asdict(c)) for c in self.cylinders]

    def to_json(self) -> dict:
        d = {k: v for k, v in self.__dict__.items()}
        for k, v in list(d.items()):
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
        d["cylinders"] = [asdict(c) for c in self.cylinders]
        d["pressure_meas_pa"] = {str(k): np.asarray(v).tolist() for k, v in self.pressure_meas_pa.items()}
        d["pressure_model_pa"] = {str(k): np.asarray(v).tolist() for k, v in self.pressure_model_pa.items()}
        return d


#: Statuses of a :class:`DiagnosisResult`.
DIAGNOSIS_STATUSES = ("ok", "failed")

#: Keys of each entry of ``DiagnosisResult.findings`` (a subset of ``Finding.to_json()``).
FINDING_KEYS = ("cause", "score", "accepted", "evidence", "extension", "residual_rms_before_rad_s",
                "residual_rms_after_rad_s", "parameters_before", "parameters_after")


@dataclass
class DiagnosisResult:
    """One periodic diagnosis of the node on the latest steady fired blocks of an operating point.

    ``diagnosis_index``: 0, 1, ... in the order the diagnoses were started. ``t_ns``: bench
    time of the end of the newest block used; ``t_start_ns`` that of the start of the
    oldest. ``op_id`` / ``operating_point``: the node's operating point (``OperatingPoint.to_json()``,
    None without one). ``block_indices``: the chain blocks of the fired phase used (oldest
    first; halves A/B are the even/odd ones); ``cranking_blocks`` / ``motored_blocks``: blocks
    of the session's latest cranking / motored phase passed along. ``verdict``: the cause
    named (one of ``monitor.diagnose.diagnoser.CAUSES``), None when it failed. ``findings``:
    one dict per candidate cause, best score first (keys :data:`FINDING_KEYS`).
    ``wall_time_s``: the diagnosis itself; ``latency_s``: due (block arrival) -> delivered.
    ``status`` ``"failed"`` carries ``error`` (exception and where) and no findings.
    """

    diagnosis_index: int
    t_start_ns: int
    t_ns: int
    op_id: int
    operating_point: dict | None
    mean_speed_rpm: float
    block_indices: list[int]
    cycles_used: int
    cranking_blocks: int = 0
    motored_blocks: int = 0
    wheel_learned: bool = True
    status: str = "ok"
    verdict: str | None = None
    findings: list[dict] = field(default_factory=list)
    noise_rad_s: float = float("nan")
    residual_rms_base_rad_s: float = float("nan")
    model_evaluations: int = 0
    wall_time_s: float = 0.0
    latency_s: float = 0.0
    error: str | None = None

    @property
    def blocks_used(self) -> int:
        return len(self.block_indices)

    def to_json(self) -> dict:
        """The JSON record of the headless log (``diagnoses.jsonl``), with ``"type": "diagnosis"``."""
        d = {"type": "diagnosis"}
        d.update(public_json({k: v for k, v in self.__dict__.items()}))
        d["blocks_used"] = self.blocks_used
        return d

    def to_rows(self) -> list[dict]:
        """Flat rows, one per finding (rank 1 = best score; one row with rank 0 and no finding
        when there are none), for the Parquet table ``diagnoses.parquet``."""
        base = {"diagnosis_index": self.diagnosis_index, "t_start_ns": self.t_start_ns, "t_ns": self.t_ns,
                "op_id": self.op_id, "mean_speed_rpm": self.mean_speed_rpm, "blocks_used": self.blocks_used,
                "first_block_index": self.block_indices[0] if self.block_indices else None,
                "last_block_index": self.block_indices[-1] if self.block_indices else None,
                "cycles_used": self.cycles_used, "cranking_blocks": self.cranking_blocks,
                "motored_blocks": self.motored_blocks, "wheel_learned": self.wheel_learned, "status": self.status,
                "verdict": self.verdict, "noise_rad_s": self.noise_rad_s,
                "residual_rms_base_rad_s": self.residual_rms_base_rad_s, "model_evaluations": self.model_evaluations,
                "wall_time_s": self.wall_time_s, "latency_s": self.latency_s, "error": self.error}
        if not self.findings:
            return [dict(base, finding_rank=0, cause=None, score=None, accepted=None, residual_rms_before_rad_s=None,
                         residual_rms_after_rad_s=None, evidence=None)]
        return [dict(base, finding_rank=i + 1, cause=f.get("cause"), score=f.get("score"),
                     accepted=f.get("accepted"), residual_rms_before_rad_s=f.get("residual_rms_before_rad_s"),
                     residual_rms_after_rad_s=f.get("residual_rms_after_rad_s"), evidence=f.get("evidence"))
                for i, f in enumerate(self.findings)]


def summary_json(res) -> dict:
    """The documented JSON shape of ``monitor identify --json`` (and of a batch record's
    summary) for an ``analysis.AnalysisResult``: engine-level figures plus per-cylinder
    parameters of the steady fired segment with the most identified cycles
    (``steady_segment`` is its index in ``segments_fired``, which lists all of them)."""
    d = public_json(res.to_json())
    out = {"recording": d["path"], "engine": d["engine"], "compression_ratio": d["compression_ratio"],
           "compression_ratio_from_cranking": d["cranking"] is not None, "wheel": d["wheel"],
           "segments": d["segments"], "segments_fired": d["fired"], "problems": d["problems"],
           "wall_time_s": d["wall_time_s"]}
    if d["fired"]:
        i0 = max(range(len(d["fired"])), key=lambda i: (d["fired"][i].get("cycles_identified", d["fired"][i]["cycles"]), -i))
        f0 = d["fired"][i0]
        out["steady_segment"] = i0
        sp = f0.get("speed") or {}
        out["cylinders"] = sp.get("cylinders", [])
        out["residual_rms_rad_s"] = sp.get("residual_rms_rad_s")
        out["iterations"] = sp.get("iterations")
        if "pressure" in f0:
            out["pressure"] = f0["pressure"]
        if "misfires" in f0:
            out["misfires"] = f0["misfires"]
    return out
