"""Uncertainty: the Cramér–Rao lower bound and the coloured-residual covariance.

``crlb`` integrates the model with its output sensitivities (scipy's DOP853 at
tight tolerances, so the |chi| kinks do not make the bound ripple) and inverts
the Fisher information for white noise of standard deviation sigma on chi.

``coloured_covariance`` is the correction used in aircraft system
identification (Morelli & Klein) when residuals are not white:
Cov = (X'X)^-1 X' R_vv X (X'X)^-1, R_vv the Toeplitz matrix of the residual
autocorrelation, applied with FFT convolutions.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .errors import InputError
from .model import RollModel, _input_function

__all__ = ["crlb", "sensitivities", "coloured_covariance", "white_covariance"]


def sensitivities(model: RollModel, t: np.ndarray, x0: float, v0: float,
                  u: np.ndarray | None = None, rtol: float = 1e-10,
                  atol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """(chi, S): the model's chi on ``t`` (trim included) and d chi / d theta.

    theta = (coefficients..., x0, v0); S has one column per parameter.
    """
    from scipy.integrate import solve_ivp

    terms = model.terms
    coef = model.coefficients
    nt = len(terms)
    npar = nt + 2
    u_fn, _ = _input_function(u, np.asarray(t, dtype=float))

    expo = [(t.p, t.q, t.r, t.s, t.m) for t in terms]
    cl = [float(c) for c in coef]

    def rhs(tt: float, z: np.ndarray) -> np.ndarray:
        x, v = float(z[0]), float(z[1])
        uu = 1.0 if u_fn is None else float(u_fn(tt))
        g, f, fx, fv = _terms_scalar(expo, cl, x, v, uu)
        sx = z[2 : 2 + npar]
        sv = z[2 + npar :]
        dsv = fx * sx + fv * sv
        dsv[:nt] += g
        return np.concatenate(([v, f], sv, dsv))

    z0 = np.zeros(2 + 2 * npar)
    z0[0], z0[1] = x0, v0
    z0[2 + nt] = 1.0  # d x / d x0
    z0[2 + npar + nt + 1] = 1.0  # d v / d v0
    t = np.asarray(t, dtype=float)
    sol = solve_ivp(rhs, (t[0], t[-1]), z0, method="DOP853", t_eval=t, rtol=rtol, atol=atol)
    if not sol.success:
        raise InputError(f"sensitivity integration failed: {sol.message}")
    return sol.y[0] + model.trim, sol.y[2 : 2 + npar].T


def _terms_scalar(expo: list, coef: list, x: float, v: float,
                  u: float) -> tuple[np.ndarray, float, float, float]:
    """Term values, F, dF/dx, dF/dv at one state, in plain floats (solver hot loop)."""
    ax, av = abs(x), abs(v)
    sx = (x > 0) - (x < 0)
    sv = (v > 0) - (v < 0)
    g = np.empty(len(expo))
    f = fx = fv = 0.0
    for k, (p, q, r, s, m) in enumerate(expo):
        um = u if m else 1.0
        val = x**p * v**q * ax**r * av**s * um
        g[k] = val
        dx = dv = 0.0
        if p:
            dx += p * x ** (p - 1) * v**q * ax**r * av**s * um
        if r:
            dx += r * sx * x**p * v**q * ax ** (r - 1) * av**s * um
        if q:
            dv += q * x**p * v ** (q - 1) * ax**r * av**s * um
        if s:
            dv += s * sv * x**p * v**q * ax**r * av ** (s - 1) * um
        f += coef[k] * val
        fx += coef[k] * dx
        fv += coef[k] * dv
    return g, f, fx, fv


def crlb(model: RollModel, t: np.ndarray, sigma: float, x0: float = 0.1, v0: float = 0.0,
         u: np.ndarray | None = None, include_initial_state: bool = True,
         relative: bool = False, return_cov: bool = False) -> Any:
    """Cramér–Rao lower bound on the coefficients for white noise ``sigma`` (rad) on chi.

    The initial state (x0, v0) is estimated alongside (``include_initial_state``),
    as output error does. Returns a pandas Series of standard deviations
    indexed by term name (``relative=True``: as a fraction of each
    coefficient); with ``return_cov`` also the full covariance over
    (coefficients, x0, v0).
    """
    import pandas as pd

    if not sigma > 0:
        raise InputError("sigma must be positive")
    _, S = sensitivities(model, t, x0, v0, u)
    nt = len(model.terms)
    if not include_initial_state:
        S = S[:, :nt]
    info = S.T @ S / sigma**2
    cov = np.linalg.inv(info)
    bound = np.sqrt(np.diag(cov)[:nt])
    if relative:
        bound = bound / np.abs(model.coefficients)
    out = pd.Series(bound, index=model.names, name="crlb")
    return (out, cov) if return_cov else out


def white_covariance(X: np.ndarray, resid: np.ndarray, n_params: int | None = None) -> np.ndarray:
    """s^2 (X'X)^-1 with s^2 = RSS / (N - p)."""
    n, p = X.shape
    dof = max(n - (n_params or p), 1)
    s2 = float(resid @ resid) / dof
    return s2 * np.linalg.inv(X.T @ X)


def coloured_covariance(X: np.ndarray, resid: np.ndarray,
                        max_lag: int | None = None) -> np.ndarray:
    """(X'X)^-1 X' R_vv X (X'X)^-1 with R_vv from the residual autocorrelation.

    r(k) = (1/N) sum_i v_i v_{i+k} for |k| <= max_lag (default: all lags, as
    in Morelli & Klein).
    """
    from scipy.fft import next_fast_len, rfft

    n, p = X.shape
    v = np.asarray(resid, dtype=float)
    inv = np.linalg.inv(X.T @ X)
    if max_lag is None:
        # every lag: X' R_vv X = sum_f conj(FX_a) FX_b |Fv|^2 / (n nfft) with the
        # transforms zero-padded past 2n, i.e. the periodogram of the residuals
        nfft = next_fast_len(2 * n, real=True)
        fv = rfft(v, nfft)
        fx = rfft(X, nfft, axis=0)
        pw = np.abs(fv) ** 2
        wts = np.full(pw.size, 2.0)
        wts[0] = 1.0
        if nfft % 2 == 0:
            wts[-1] = 1.0
        middle = np.real((np.conj(fx) * (wts * pw)[:, None]).T @ fx) / (n * nfft)
        middle = 0.5 * (middle + middle.T)
        return inv @ middle @ inv
    L = int(min(max_lag, n - 1))
    nfft = 1 << int(math.ceil(math.log2(2 * n)))
    fv = np.fft.rfft(v, nfft)
    r = np.fft.irfft(fv * np.conj(fv), nfft)[: L + 1] / n
    kernel = np.concatenate((r[:0:-1], r))  # r(-L) .. r(L)
    nfft2 = 1 << int(math.ceil(math.log2(n + 2 * L + 1)))
    fk = np.fft.rfft(kernel, nfft2)
    fx = np.fft.rfft(X, nfft2, axis=0)
    conv = np.fft.irfft(fx * fk[:, None], nfft2, axis=0)[L : L + n]  # (R X)
    middle = X.T @ conv
    middle = 0.5 * (middle + middle.T)
    return inv @ middle @ inv
