"""Numerical differentiation of a roll record: chidot and chiddot.

Methods (``method=``):

- ``cd2``, ``cd4``: central differences of order 2 and 4 (uniform sampling);
  the first and last one or two samples are dropped.
- ``savgol``: Savitzky–Golay (scipy), polynomial ``order`` over ``window`` samples.
- ``spline``: a cubic smoothing spline with the smoothing chosen by generalised
  cross-validation (scipy's ``make_smoothing_spline``); works on uneven samples.
- ``auto``: central differences of order 4 on clean data; on noisy data a
  quintic Savitzky–Golay filter, the widest whose derivative gain is within 5 %
  at the 1st, 3rd and 5th harmonics (the |chi| terms live in the 3rd and 5th),
  so those pass and the noise above them is cut.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .errors import InputError, RecordError
from .signal import dominant_omega, noise_std

__all__ = ["differentiate", "METHODS"]

METHODS = ("auto", "cd2", "cd4", "savgol", "spline")


def _require_uniform(t: np.ndarray, method: str) -> float:
    step = np.diff(t)
    dt = float(np.median(step))
    if np.ptp(step) > 1e-6 * dt:
        raise RecordError(f"differentiation '{method}' needs uniform sampling; resample the "
                          "record (or use method='spline')")
    return dt


@lru_cache(maxsize=256)
def _savgol_error(window: int, order: int, wdt: tuple[float, ...]) -> float:
    """Largest relative gain error of the 1st/2nd-derivative filters at the phases wdt."""
    from scipy.signal import savgol_coeffs

    k = np.arange(window) - window // 2
    worst = 0.0
    for d in (1, 2):
        c = savgol_coeffs(window, order, deriv=d, delta=1.0, use="dot")
        for w in wdt:
            gain = np.sum(c * np.exp(1j * w * k)) / (1j * w) ** d
            worst = max(worst, abs(gain - 1))
    return worst


def savgol_window(omega0: float, dt: float, order: int = 5, harmonics: tuple[int, ...] = (1, 3, 5),
                  tol: float = 0.05) -> int:
    """The widest odd window whose derivative filters pass ``harmonics`` within ``tol``.

    The |chi| terms put their signature in the 3rd and 5th harmonics; a window
    that attenuates them biases the damping terms (findings §5), a shorter one
    lets more noise through. The gain of the filters is computed exactly from
    their coefficients.
    """
    wdt = tuple(round(h * omega0 * dt, 6) for h in harmonics)
    lo = order + 2 if (order + 2) % 2 else order + 3
    if _savgol_error(lo, order, wdt) > tol:
        return lo
    hi = lo
    while _savgol_error(hi + 2, order, wdt) <= tol and hi < 2001:
        hi = hi * 2 + 1  # odd
    # bisection on odd windows between a passing lo and a failing hi
    lo_ok = lo
    while hi - lo_ok > 2:
        mid = (lo_ok + hi) // 2
        mid += 1 - mid % 2
        if _savgol_error(mid, order, wdt) <= tol:
            lo_ok = mid
        else:
            hi = mid
    return lo_ok


def differentiate(t: np.ndarray, x: np.ndarray, method: str = "auto", *, window: int | None = None,
                  order: int = 5, omega0: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """(keep, xdot, xddot, info): derivatives on the samples ``keep`` (a boolean mask).

    Smoothing methods also return the smoothed state in ``info["smoothed"]``.

    ``omega0`` (rad/s), the fundamental, sets the Savitzky–Golay window when
    none is given (found from the spectrum when not passed). ``info`` says
    what was done (method, window, noise estimate).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    n = t.size
    info: dict = {"method": method}
    if method not in METHODS:
        raise InputError(f"unknown differentiation '{method}'; use one of {', '.join(METHODS)}")
    if method == "auto":
        sigma = noise_std(x)
        info["noise_std_est"] = sigma
        if sigma <= 1e-6 * float(np.ptp(x)):
            method = "cd4"
        else:
            method = "savgol"
            if window is None:
                if omega0 is None:
                    omega0, _ = dominant_omega(t, x)
                window = savgol_window(omega0, float(np.median(np.diff(t))), order)
        info["chosen"] = method
    keep = np.ones(n, dtype=bool)
    if method == "cd2":
        dt = _require_uniform(t, method)
        if n < 3:
            raise RecordError("central differences need at least 3 samples")
        xd = np.full(n, np.nan)
        xdd = np.full(n, np.nan)
        xd[1:-1] = (x[2:] - x[:-2]) / (2 * dt)
        xdd[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
        keep[[0, -1]] = False
    elif method == "cd4":
        dt = _require_uniform(t, method)
        if n < 5:
            raise RecordError("4th-order central differences need at least 5 samples")
        xd = np.full(n, np.nan)
        xdd = np.full(n, np.nan)
        xd[2:-2] = (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)
        xdd[2:-2] = (-x[4:] + 16 * x[3:-1] - 30 * x[2:-2] + 16 * x[1:-3] - x[:-4]) / (12 * dt**2)
        keep[:2] = keep[-2:] = False
    elif method == "savgol":
        from scipy.signal import savgol_filter

        dt = _require_uniform(t, method)
        if window is None:
            if omega0 is None:
                omega0, _ = dominant_omega(t, x)
            window = savgol_window(omega0, dt, order)
        if window % 2 == 0 or window <= order:
            raise InputError(f"savgol window must be odd and larger than the order ({order})")
        if window > n:
            raise RecordError(f"the record ({n} samples) is shorter than the savgol window "
                              f"({window})")
        # the ends are dropped, so the cheap mirror extension serves there
        xd = savgol_filter(x, window, order, deriv=1, delta=dt, mode="mirror")
        xdd = savgol_filter(x, window, order, deriv=2, delta=dt, mode="mirror")
        info["smoothed"] = savgol_filter(x, window, order, mode="mirror")
        half = window // 2
        keep[:half] = keep[-half:] = False
        info["window"] = window
        info["order"] = order
    else:  # spline
        from scipy.interpolate import make_interp_spline, make_smoothing_spline

        sigma = noise_std(x)
        # GCV over-smooths a noise-free record to nothing: interpolate it instead
        if sigma <= 1e-6 * float(np.ptp(x)):
            spl = make_interp_spline(t, x, k=5)
        else:
            spl = make_smoothing_spline(t, x)
        xd = spl.derivative(1)(t)
        xdd = spl.derivative(2)(t)
        info["noise_std_est"] = sigma
        info["smoothed"] = spl(t)
    return keep, xd, xdd, info
