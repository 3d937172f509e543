"""One solver entry for every fit: box-constrained Levenberg-Marquardt least squares.

``fit(..., method="lm")`` (default) is our projected Levenberg-Marquardt: the Marquardt
step (J^T J + lambda diag(J^T J)) dx = -J^T r on the free variables, projected onto the
box; variables sitting on a bound whose gradient points outwards are held (active set);
lambda is adapted with Nielsen's gain-ratio rule (Madsen, Nielsen & Tingleff, "Methods
for non-linear least squares problems", 2004, sec. 3.2). It is what MINPACK's lmder does
when no bound is active. ``method="trf"`` / ``"dogbox"`` hand the same problem to
``scipy.optimize.least_squares`` (scipy's MINPACK ``lm`` rejects bounds). On the crank-
speed fits trf needed several times the evaluations of a true LM (see bench_identify).
Parameters are scaled to ``x_scale`` internally so that steps are relative; a user
Jacobian (for example one that exploits per-cylinder structure) can be given. The result carries everything a
test-bench user asks of a fit: parameters, which bounds are active, standard errors and
correlations from the Jacobian at the solution, residual RMS, iterations, model
evaluations, wall time and the per-iteration history (paper Figs. 7b and 8b).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import least_squares


@dataclass
class FitResult:
    names: list[str]
    x: np.ndarray
    x0: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    residual_rms: float
    objective: float
    iterations: int
    nfev: int
    njev: int
    model_evaluations: int
    wall_time_s: float
    success: bool
    message: str
    active_bounds: dict[str, str]
    history: list[dict] = field(default_factory=list)
    residual: np.ndarray | None = None
    jacobian: np.ndarray | None = None  # d residual / d x at the solution (unscaled)

    @property
    def params(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.x)}

    @property
    def stderrs(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.stderr)}

    def to_json(self) -> dict:
        return {
            "params": self.params, "stderr": self.stderrs, "start": dict(zip(self.names, map(float, self.x0))),
            "bounds": {n: [float(lo), float(hi)] for n, lo, hi in zip(self.names, self.lower, self.upper)},
            "active_bounds": self.active_bounds, "residual_rms": self.residual_rms, "objective": self.objective,
            "iterations": self.iterations, "nfev": self.nfev, "njev": self.njev,
            "model_evaluations": self.model_evaluations, "wall_time_s": self.wall_time_s,
            "success": self.success, "message": self.message,
            "correlation": self.correlation.tolist(), "history": self.history,
        }


def fit(residual: Callable[[np.ndarray], np.ndarray], x0: Sequence[float], lower: Sequence[float],
        upper: Sequence[float], names: Sequence[str], *, jac: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
        x_scale: Sequence[float] | None = None, max_nfev: int = 60, ftol: float = 1e-10, xtol: float = 1e-8,
        gtol: float = 1e-10, diff_step: float = 1e-4, count_model: Callable[[], int] | None = None,
        method: str = "lm", jac0: np.ndarray | None = None, stderr_tol: float | None = None,
        broyden_restart: bool = False) -> FitResult:
    """Minimise 0.5 * sum(residual(x)^2) subject to lower <= x <= upper.

    ``jac(x, r)`` returns the Jacobian d residual / d x (unscaled); without it scipy uses
    forward differences with relative step ``diff_step``. ``count_model`` reports the
    number of model evaluations (cylinder simulations) done so far, for the result.
    ``stderr_tol`` (lm only): also stop, before evaluating it, when the next step would
    move every free parameter by less than this fraction of its standard error (from the
    current Jacobian and residual): further iterations cannot change the result by more
    than a small fraction of its uncertainty. ``broyden_restart``: see ``projected_lm``.
    """
    t0 = time.perf_counter()
    x0 = np.asarray(x0, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    names = list(names)
    if not (x0.shape == lo.shape == hi.shape == (len(names),)):
        raise ValueError("x0, bounds and names must have the same length")
    if np.any(lo >= hi):
        bad = [n for n, a, b in zip(names, lo, hi) if a >= b]
        raise ValueError(f"empty bounds for {bad}")
    # a start on a bound that came back from the scaled solver (z * scale) may sit a rounding
    # error outside it (a previous fit's result on its bound, as speed._fit_warm restarts from)
    eps = 1e-12 * np.maximum(np.abs(lo), np.abs(hi))
    x0 = np.where((x0 < lo) & (x0 >= lo - eps), lo, np.where((x0 > hi) & (x0 <= hi + eps), hi, x0))
    if np.any((x0 < lo) | (x0 > hi)):
        bad = [n for n, v, a, b in zip(names, x0, lo, hi) if not a <= v <= b]
        raise ValueError(f"start values outside their bounds: {bad}")
    scale = np.asarray(x_scale, dtype=float) if x_scale is not None else np.where(x0 != 0, np.abs(x0), 1.0)
    n0 = count_model() if count_model else 0
    history: list[dict] = []
    cache: dict[bytes, np.ndarray] = {}

    def fun(z: np.ndarray) -> np.ndarray:
        x = z * scale
        key = x.tobytes()
        r = cache.get(key)
        if r is None:
            r = np.asarray(residual(x), dtype=float)
            if not np.all(np.isfinite(r)):
                raise FloatingPointError(f"non-finite residual at {dict(zip(names, x))}")
            cache.clear()
            cache[key] = r
        return r

    jac_fn = None
    if jac is not None:
        def jac_fn(z: np.ndarray) -> np.ndarray:
            x = z * scale
            return np.asarray(jac(x, fun(z)), dtype=float) * scale[None, :]

    def callback(intermediate_result) -> None:
        z = intermediate_result.x
        history.append({"iteration": len(history) + 1, "objective": float(intermediate_result.cost * 2),
                        "params": dict(zip(names, map(float, z * scale)))})

    z0 = x0 / scale
    zlo, zhi = lo / scale, hi / scale
    if method == "lm":
        if jac_fn is None:
            def jac_fn(z: np.ndarray) -> np.ndarray:
                r0 = fun(z)
                jj = np.empty((r0.size, z.size))
                for j in range(z.size):
                    h = diff_step * max(abs(z[j]), 1.0)
                    if z[j] + h > zhi[j]:
                        h = -h
                    zz = z.copy()
                    zz[j] += h
                    jj[:, j] = (fun(zz) - r0) / h
                fun(z)  # keep the cache on the base point
                return jj
        j0 = None if jac0 is None else np.asarray(jac0, dtype=float) * scale[None, :]
        res = projected_lm(fun, jac_fn, z0, zlo, zhi, max_nfev=max_nfev, ftol=ftol, xtol=xtol, gtol=gtol,
                           callback=callback, jac0=j0, stderr_tol=stderr_tol, broyden_restart=broyden_restart)
    elif method in ("trf", "dogbox"):
        res = least_squares(fun, z0, jac=jac_fn if jac_fn else "2-point", bounds=(zlo, zhi), method=method,
                            x_scale=1.0, max_nfev=max_nfev, ftol=ftol, xtol=xtol, gtol=gtol,
                            diff_step=None if jac_fn else diff_step, callback=callback)
    else:
        raise ValueError(f"method must be 'lm', 'trf' or 'dogbox', got {method!r}")
    x = res.x * scale
    jx = res.jac / scale[None, :]
    r = res.fun
    dof = max(r.size - x.size, 1)
    s2 = float(r @ r) / dof
    try:
        cov = np.linalg.pinv(jx.T @ jx) * s2
        stderr = np.sqrt(np.clip(np.diag(cov), 0, None))
        d = np.where(stderr > 0, stderr, 1.0)
        corr = cov / np.outer(d, d)
    except np.linalg.LinAlgError:  # pragma: no cover - pinv rarely fails
        stderr = np.full(x.size, np.nan)
        corr = np.full((x.size, x.size), np.nan)
    active = {}
    for n, m in zip(names, res.active_mask):
        if m < 0:
            active[n] = "lower"
        elif m > 0:
            active[n] = "upper"
    return FitResult(names=names, x=x, x0=x0, lower=lo, upper=hi, stderr=stderr, correlation=corr,
                     residual_rms=float(np.sqrt(np.mean(r**2))), objective=float(r @ r),
                     iterations=len(history), nfev=int(res.nfev), njev=int(res.njev or 0),
                     model_evaluations=(count_model() - n0) if count_model else int(res.nfev),
                     wall_time_s=time.perf_counter() - t0, success=bool(res.success), message=str(res.message),
                     active_bounds=active, history=history, residual=r, jacobian=jx)


class _LMResult:
    def __init__(self, x, fun, jac, nfev, njev, success, message, active_mask):
        self.x, self.fun, self.jac, self.nfev, self.njev = x, fun, jac, nfev, njev
        self.success, self.message, self.active_mask = success, message, active_mask


class _Intermediate:
    def __init__(self, x, cost):
        self.x, self.cost = x, cost


def projected_lm(fun, jac, x0, lo, hi, *, max_nfev=60, ftol=1e-10, xtol=1e-8, gtol=1e-10, callback=None,
                 jac0=None, stderr_tol=None, broyden_restart=False):
    """Box-constrained Levenberg-Marquardt (see module docstring). Returns a result with
    scipy-like fields: x, fun, jac, nfev, njev, success, message, active_mask.
    ``jac0``: start Jacobian (warm start); then Broyden updates replace recomputation
    until a step fails (``broyden_restart``: the true Jacobian then becomes the start of
    new Broyden updates instead of being recomputed at every step). ``stderr_tol``: stop when the proposed step is below this fraction
    of every free parameter's standard error (see ``fit``)."""
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    r = fun(x)
    nfev = 1
    broyden = jac0 is not None
    fresh = not broyden  # J is a true Jacobian at x
    if broyden:
        J, njev = np.array(jac0, dtype=float), 0
    else:
        J, njev = jac(x), 1
    cost = float(r @ r)
    nu = 2.0
    A = J.T @ J
    # dimensionless: the damping is mu * diag(J^T J) (Marquardt scaling); a warm start with a
    # previous Jacobian begins almost undamped (Gauss-Newton), the gain ratio raises mu if needed
    mu = 1e-7 if jac0 is not None else 1e-3
    message, success = "maximum number of function evaluations reached", False
    tiny = 1e-14
    while nfev < max_nfev:
        g = J.T @ r
        # active set: on a bound with the descent direction pointing out of the box
        at_lo = (x <= lo + tiny * np.maximum(1, abs(lo))) & (g > 0)
        at_hi = (x >= hi - tiny * np.maximum(1, abs(hi))) & (g < 0)
        free = ~(at_lo | at_hi)
        gp = np.where(free, g, 0.0)
        if np.max(np.abs(gp)) <= gtol * max(cost, tiny):
            message, success = "projected gradient below gtol", True
            break
        Af = A[np.ix_(free, free)]
        d = np.diag(Af).copy()
        d[d <= 0] = 1.0
        try:
            step_f = np.linalg.solve(Af + mu * np.diag(d), -g[free])
        except np.linalg.LinAlgError:
            mu *= nu
            nu *= 2
            continue
        step = np.zeros_like(x)
        step[free] = step_f
        x_new = np.clip(x + step, lo, hi)
        dx = x_new - x
        if np.linalg.norm(dx) <= xtol * (np.linalg.norm(x) + xtol):
            message, success = "step below xtol", True
            break
        if stderr_tol is not None and r.size > x.size:
            # standard errors of the free parameters from the current J and residual:
            # sigma_i^2 = s^2 [(J^T J)^-1]_ii with s^2 = cost / (m - n)
            sig = np.sqrt(np.clip(np.diag(np.linalg.pinv(Af)), 0.0, None) * cost / (r.size - x.size))
            if np.all(np.abs(dx[free]) <= stderr_tol * sig):
                message, success = f"step below {stderr_tol:g} standard errors", True
                break
        r_new = fun(x_new)
        nfev += 1
        cost_new = float(r_new @ r_new)
        pred = -(2.0 * g @ dx + dx @ A @ dx)
        rho = (cost - cost_new) / pred if pred > 0 else -1.0
        if rho > 0:
            rel = (cost - cost_new) / max(cost, tiny)
            r_old = r
            x, r, cost = x_new, r_new, cost_new
            if callback is not None:
                callback(_Intermediate(x, 0.5 * cost))
            mu *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
            nu = 2.0
            if broyden:
                # rank-one secant update: J_new dx = r_new - r_old
                J = J + np.outer((r - r_old) - J @ dx, dx) / float(dx @ dx)
                fresh = False
            if rel < ftol:
                message, success = "relative reduction below ftol", True
                if not broyden:
                    J = jac(x)
                    njev += 1
                break
            if not broyden:
                J = jac(x)
                njev += 1
            A = J.T @ J
        elif broyden and not fresh:
            # the approximate Jacobian failed: fall back to a true one at x (and, with
            # ``broyden_restart``, carry on with secant updates of that one)
            broyden = broyden_restart
            J = jac(x)
            njev += 1
            fresh = True
            A = J.T @ J
        else:
            mu *= nu
            nu *= 2.0
    g = J.T @ r
    active = np.zeros(x.size, dtype=int)
    active[(x <= lo + 1e-12 * np.maximum(1, abs(lo))) & (g > 0)] = -1
    active[(x >= hi - 1e-12 * np.maximum(1, abs(hi))) & (g < 0)] = 1
    return _LMResult(x, r, J, nfev, njev, success, message, active)
