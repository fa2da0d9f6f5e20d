"""B–T beyond first-order averaging: the exact half-cycle map (``bt`` with ``order="exact"``).

First-order averaging reads the envelope and the phase of the record through
the trial solution q = a cos(theta) (Eqs. 26-27), which is exact only as the
nonlinearity vanishes; its error grows with the amplitude and the damping
(findings §2, §7). The exact map replaces the averaged law by the model
itself: from an extremum (x0, x' = 0) the free run of chi'' = sum D_k term_k
(the compiled kernel, :func:`rockid.dynamics.events`) gives the next zero
crossing and the next extremum, and so on along the record, with the
sensitivities of each event's time and value to (D, x0). Gauss–Newton
(Levenberg–Marquardt) fits that sequence to the measured one:

- features: every extremum (time, value) and every zero crossing between two
  extrema (time, slope), read by local least-squares polynomials (a quartic
  about each extremum, a cubic about each crossing) on windows that tile the
  record (a quarter of a half-period apart, never sharing a sample), so the
  features' errors are independent and their 2x2 covariances follow from the
  noise level exactly (the fits are linear in the samples; the root and the
  extremum are linearised about the fitted one);
- the polynomials' own shape error (a polynomial is not the local solution)
  is removed by the model itself (findings §7: "local fits shaped by the
  model"): the same local fits are applied to the identified model's
  simulated samples at the record's sample times, and their miss of the
  model's exact events is subtracted from the measured features; this is
  redone at the new estimate twice. The second-order noise bias of an
  extremum's value (the maximum of a noisy parabola lies above the true one by
  var(p') / 2|p''|) is removed in closed form;
- weights: the inverse feature covariances; the parameter covariance is the
  inverse of the Gauss–Newton information matrix, scaled up by the residuals'
  own scatter where the noise is larger than the white-noise level says
  (coloured noise);
- the fit starts from the first-order estimate and grows its window (the
  first few half-cycles, then twice as many, warm-started, but never past an
  event its model misses by a quarter half-cycle) so that a start a few
  percent off cannot trap it on a drifted phase; where that does not converge
  it tries the other ways in (:func:`fit_map`), each ending at the least
  squares of all the features;
- the model's samples for the re-reading come from one run of the kernel at
  the map's step, read off its dense output (noisy records).

The self-check is the fit's own residual: the identified model run from the
first extremum must reproduce every measured extremum and crossing to what
the noise explains; a miss beyond that (judged against the residuals' own
high-frequency scatter, so that coloured noise is not taken for misfit) makes
the result untrusted with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConvergenceError, RecordError
from ..terms import Term

__all__ = ["Features", "read_features", "fit_map", "MapFit"]

#: relative floor of the feature noise on a noise-free record (the kernel's and the
#: model-shaped local fits' accuracy is ~1e-10 of the amplitude)
NOISE_FLOOR = 1e-8
#: the self-check: the whitened rms residual may exceed its scatter by this share
#: plus what sampling explains (4 standard deviations of an rms of n values)
MISFIT_MARGIN = 0.25
#: rho * h per kernel step of the map's runs: the events' relative error ~ (rho h)^8,
#: about 1e-8 at 0.35, far below any record's noise and issue 15's 1e-4 noise-free
#: target (measured: estimates at 0.35 and 0.25 agree to 1e-4 standard errors at
#: 0.01 rad on Eq. 33, NEM 25 and van der Pol), at 43 % of the steps of the kernel's default
MAP_THETA = 0.35
#: half-cycles of the first stage of the growing window
FIRST_STAGE = 8
#: the growing window takes in only the events the last fit's model places within this
#: share of a half-cycle (a start within a tenth takes the whole record at once)
SLIP_TOL = 0.25
MAX_ITER = 30
#: re-readings of the features at the estimate (model-shaped fits on a noisy record):
#: a fixed-point iteration, stopped when a pass has moved the estimate by less than
#: :data:`PASS_TOL` standard errors (in the information's metric); it converges
#: linearly, so what is left is a fraction of that. Measured at 0.01 rad against 12
#: passes: Eq. 33 stops after 2-3 passes and NEM 25, van der Pol and Elzebda after
#: 3-5, all within 0.0001 SE; NEM 21.5 after 5, within 0.015 SE. At most PASSES.
PASSES = 8
PASS_TOL = 0.05
#: a noise-free record's polynomial shape correction is settled after one (1e-12 %)
PASSES_CLEAN = 1


@dataclass
class Features:
    """The measured features: extrema (time, value) and crossings (time, slope).

    ``e_t``, ``e_x``: the m extrema; ``c_t``, ``c_s``: the m - 1 crossings
    between them; ``e_cov``, ``c_cov``: (k, 2, 2) covariances of (time, value)
    and (time, slope) per unit noise variance; the window geometry is kept to
    read the same features off a simulated response.
    """

    e_t: np.ndarray
    e_x: np.ndarray
    c_t: np.ndarray
    c_s: np.ndarray
    e_cov: np.ndarray
    c_cov: np.ndarray
    e_bias: np.ndarray  # second-order noise bias of each extremum value (removed)
    hw: int
    clean: bool
    e_win: Any
    c_win: Any

    @property
    def m(self) -> int:
        return int(self.e_t.size)


class _Windows:
    """Local least-squares polynomials of one degree on fixed sample windows."""

    def __init__(self, t: np.ndarray, centers: np.ndarray, hw: int, degree: int) -> None:
        offs = np.arange(-hw, hw + 1)
        self.win = centers[:, None] + offs[None, :]
        self.tc = t[centers]
        tau = t[self.win] - self.tc[:, None]
        self.scale = np.maximum(np.abs(tau[:, 0]), np.abs(tau[:, -1]))
        s = tau / self.scale[:, None]
        self.powers = np.arange(degree + 1)
        self.H0 = None
        if np.max(np.abs(s - s[:1])) < 1e-9:  # uniform sampling: one hat matrix serves all
            self.H0 = np.linalg.pinv(s[0][:, None] ** self.powers)
            self.H = np.broadcast_to(self.H0, (centers.size, *self.H0.shape))
        else:
            V = s[:, :, None] ** self.powers
            gram = np.einsum("kwi,kwj->kij", V, V)
            self.H = np.linalg.solve(gram, V.transpose(0, 2, 1))

    def coef(self, y: np.ndarray) -> np.ndarray:
        if self.H0 is not None:
            return y[self.win] @ self.H0.T
        return np.einsum("kdw,kw->kd", self.H, y[self.win])

    def grad(self, r: np.ndarray) -> np.ndarray:
        """(k, w): d(sum_i r_i c_i) / d samples, per window (r: (k, d+1) weights)."""
        if self.H0 is not None:
            return r @ self.H0
        return np.einsum("kd,kdw->kw", r, self.H)

    def rows(self, z: np.ndarray, nu: int) -> np.ndarray:
        """(k, d+1) weights of the nu-th derivative (in z) at z."""
        p = self.powers
        fac = np.ones((z.size, p.size))
        for j in range(nu):
            fac = fac * (p - j)
        e = np.maximum(p - nu, 0)
        return np.where(p >= nu, fac * z[:, None] ** e, 0.0)

    def newton(self, c: np.ndarray, z: np.ndarray, nu: int) -> np.ndarray:
        """Root of the nu-th derivative of each polynomial near z (nu 0: crossing, 1: extremum)."""
        # the nu-th and (nu+1)-th derivatives' coefficients, evaluated by Horner's rule
        p = self.powers
        fac = np.ones(p.size)
        for j in range(nu):
            fac = fac * (p - j)
        a = (c * fac)[:, nu:]
        b = a[:, 1:] * np.arange(1, a.shape[1])
        for _ in range(12):  # quadratic convergence from a start inside the window
            f = a[:, -1]
            for k in range(a.shape[1] - 2, -1, -1):
                f = f * z + a[:, k]
            d = b[:, -1]
            for k in range(b.shape[1] - 2, -1, -1):
                d = d * z + b[:, k]
            step = np.where(d != 0, f / np.where(d != 0, d, 1.0), 0.0)
            z = np.clip(z - step, -1.5, 1.5)
            if np.all(np.abs(step) < 1e-12):
                break
        return z


def _read(win: _Windows, y: np.ndarray, z0: np.ndarray, kind: str, guard: bool = True):
    """(time, value or slope, covariance per unit variance, value bias per unit variance).

    ``guard``: a read the noise has bent carries no weight (below)."""
    c = win.coef(y)
    if kind == "extremum":
        z = win.newton(c, z0, 1)
        r0, r1, r2 = win.rows(z, 0), win.rows(z, 1), win.rows(z, 2)
        val = np.sum(c * r0, axis=1)
        p2 = np.sum(c * r2, axis=1)
        g_val = win.grad(r0)
        g_d1 = win.grad(r1)
        g_t = -win.scale[:, None] * g_d1 / p2[:, None]
        # E[max of p + dp] - max p = var(dp') / (2 |p''|) (outward), per unit variance
        bias = -np.sum(g_d1**2, axis=1) / (2 * p2)
        a, b = g_t, g_val
    else:
        z = win.newton(c, z0, 0)
        r0, r1, r2 = win.rows(z, 0), win.rows(z, 1), win.rows(z, 2)
        p1 = np.sum(c * r1, axis=1)
        p2 = np.sum(c * r2, axis=1)
        val = p1 / win.scale
        g_z = -win.grad(r0) / p1[:, None]
        a = win.scale[:, None] * g_z
        b = (win.grad(r1) + p2[:, None] * g_z) / win.scale[:, None]
        bias = np.zeros(z.size)
    t = win.tc + win.scale * z
    cov = np.empty((z.size, 2, 2))
    cov[:, 0, 0] = np.sum(a * a, axis=1)
    cov[:, 1, 1] = np.sum(b * b, axis=1)
    cov[:, 0, 1] = cov[:, 1, 0] = np.sum(a * b, axis=1)
    # a read whose root lies beyond the window's samples, or an extremum of the wrong
    # curvature (a maximum that curves up), is no reading: the noise bent the polynomial,
    # and its linearised covariance means nothing (a value 160 sd off on a NEM 21.5
    # record). It keeps its place in the event sequence with no weight; the re-reading's
    # model-shaped fits, linear in the samples, read it again
    if guard:
        bad = np.abs(z) > 1.0
        if kind == "extremum":
            bad |= p2 * val >= 0
        cov[bad] *= NO_INFORMATION
        bias[bad] = 0.0
    return t, val, cov, bias


#: the covariance factor of a feature read that carries no information (see _read)
NO_INFORMATION = 1e10


#: extrema nearer zero than this many noise standard deviations are left out of the map:
#: there the noise can merge or split half-cycles, and the event sequence would not pair
CLEAR_OF_NOISE = 5.0


def regular_run(ext, sigma: float) -> np.ndarray:
    """Indices of the longest run of successive extrema the map can pair one to one.

    Each stands clear of the noise (|x| > :data:`CLEAR_OF_NOISE` sigma), alternates
    in sign with the one before, and follows it after 0.6-1.6 times the median
    spacing (a merged or split half-cycle breaks the run).
    """
    x, t = np.asarray(ext.x, float), np.asarray(ext.t, float)
    n = x.size
    if n < 2:
        return np.arange(n)
    ok = np.abs(x) > CLEAR_OF_NOISE * sigma
    gap = np.diff(t)
    med = float(np.median(gap))
    link = (np.sign(x[1:]) != np.sign(x[:-1])) & (gap > 0.6 * med) & (gap < 1.6 * med)
    best, start = (0, 0), None
    for i in range(n):
        if ok[i] and (start is None or not link[i - 1] or not ok[i - 1]):
            start = i
        if not ok[i]:
            start = None
        if start is not None and i + 1 - start > best[1] - best[0]:
            best = (start, i + 1)
    return np.arange(best[0], best[1])


def read_features(t: np.ndarray, y: np.ndarray, ext_t: np.ndarray, clean: bool,
                  robust: bool = True) -> Features:
    """The extrema and crossings of y (= chi - trim) next to the refined extrema ``ext_t``.

    Windows: about each extremum and about the midpoint between two, a quarter
    of the shortest half-period apart, so no two share a sample (independent
    errors); 5 samples on a clean record (then the fits interpolate).

    ``robust`` (the first reading): a parabola on 5-sample noisy extremum windows,
    and no weight for a read the noise has bent (:func:`_read`); ``False``, the
    quartic everywhere and every read weighted, is the second way in when the
    first does not converge (each has lost records the other fits).
    """
    n = t.size
    i_e = np.clip(np.searchsorted(t, ext_t), 1, n - 1)
    i_e = np.where(np.abs(t[i_e - 1] - ext_t) < np.abs(t[i_e] - ext_t), i_e - 1, i_e)
    mid = _crossing_times(t, y, ext_t)
    i_c = np.clip(np.searchsorted(t, mid), 1, n - 1)
    i_c = np.where(np.abs(t[i_c - 1] - mid) < np.abs(t[i_c] - mid), i_c - 1, i_c)
    gap = int(np.min(np.diff(np.sort(np.r_[i_e, i_c]))))
    hw = 2 if clean else max(2, (gap - 1) // 2)
    if gap < 2 or np.min(i_e) - hw < 0 or np.max(i_e) + hw >= n:
        raise RecordError("bt: the record is sampled too coarsely (or its first or last "
                          "extremum too near its end) for the exact map's local fits")
    # a quartic through a noisy 5-sample window interpolates the noise: its extremum is
    # far from linear in the samples (timing errors of tens of sd, and the first
    # windows' fit wanders off: 2 of 20 NEM 25 growth records at 0.01 rad, 19 samples a
    # half-cycle). A parabola there is well conditioned, and its shape error only seeds
    # the first pass: the re-reading's model-shaped fits replace these features
    e_win = _Windows(t, i_e, hw, 4 if clean or hw > 2 or not robust else 2)
    c_win = _Windows(t, i_c, hw, 4 if clean else 3)
    e_t, e_x, e_cov, e_bias = _read(e_win, y, (ext_t - e_win.tc) / e_win.scale, "extremum",
                                    robust)
    c_t, c_s, c_cov, _ = _read(c_win, y, (mid - c_win.tc) / c_win.scale, "crossing", robust)
    return Features(e_t, e_x, c_t, c_s, e_cov, c_cov, e_bias, hw, clean, e_win, c_win)


def _crossing_times(t: np.ndarray, y: np.ndarray, ext_t: np.ndarray) -> np.ndarray:
    """Where y changes sign between each two extrema (linear interpolation; the median
    of the sign changes there when noise makes several; the midpoint if none).

    A strongly damped or growing oscillation crosses zero well off the midpoint
    between its extrema (by atan(mu / omega) / omega): many samples on a finely
    sampled record, outside a small window about the midpoint.
    """
    s = np.signbit(y)
    flips = np.flatnonzero(s[1:] != s[:-1])  # y[i], y[i+1] of opposite signs
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = y[flips] / (y[flips] - y[flips + 1])
    tz = t[flips] + np.nan_to_num(frac, nan=0.5) * (t[flips + 1] - t[flips])
    out = 0.5 * (ext_t[:-1] + ext_t[1:])
    lo = np.searchsorted(tz, ext_t[:-1], side="right")
    hi = np.searchsorted(tz, ext_t[1:], side="left")
    one = hi == lo + 1  # the common case: a single sign change
    out[one] = tz[lo[one]]
    for k in np.flatnonzero(hi > lo + 1):
        out[k] = float(np.median(tz[lo[k]:hi[k]]))
    return out


# -- the map ---------------------------------------------------------------------------
@dataclass
class MapFit:
    """The converged fit: parameters (D, x0, t0), information, residuals."""

    theta: np.ndarray
    info: np.ndarray  # J^T J of the whitened residuals (all parameters)
    resid: np.ndarray  # whitened residuals, feature order (t, value) per event
    kinds: np.ndarray  # per residual: 0 extremum time, 1 value, 2 crossing time, 3 slope
    iterations: int
    converged: bool
    corrections: int
    meas: np.ndarray  # (k, 2) the features in event order: (time, value or slope)
    pred: np.ndarray  # (k, 2) the identified model's
    W: np.ndarray  # (k, 2, 2) their whitening (inverse Cholesky of the covariance / sigma)
    contraction: float = 0.0  # the re-reading's feedback (:func:`contraction`)
    #: (n, p) the whitened Jacobian of ``resid`` at the solution (its hat matrix is what
    #: the fit absorbs; :func:`rockid.drift.drift_test`)
    jac: np.ndarray | None = None

    @property
    def fitted(self) -> np.ndarray:
        """The whitened predictions (``resid + fitted`` is the whitened features)."""
        return np.einsum("kij,kj->ki", self.W, self.pred).reshape(-1)


def _predict(terms, E: np.ndarray, theta: np.ndarray, n_ev: int, t_end: float,
             stop_abs: float, max_steps: int, sens: bool = True):
    """Predicted (t, value) and d/dtheta of the first n_ev events after the start extremum."""
    from .. import dynamics

    nt = E.shape[0]
    coef, x0, t0 = theta[:nt], theta[nt], theta[nt + 1]
    ev = dynamics.events(E, coef, x0, 0.0, (t0, t_end), max_count=n_ev, sensitivities=sens,
                         stop_abs=stop_abs, max_steps=max_steps, theta=MAP_THETA)
    n = ev.t.size
    if n < n_ev or ev.status not in (0, 2):
        return None
    if np.any(ev.kind[0::2] != 0) or np.any(ev.kind[1::2] != 1):
        return None  # not crossing, extremum, crossing, ... in turn
    val = ev.v.copy()
    val[1::2] = ev.x[1::2]
    if not sens:
        return ev.t, val, None, None
    from ..terms import moment

    F = moment(terms, coef, ev.x, ev.v)
    Sx, Sv = ev.Sx[:, :nt + 1], ev.Sv[:, :nt + 1]  # (D, x0); v0 is fixed at 0
    dt = np.empty((n, nt + 2))
    dval = np.zeros((n, nt + 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        # a crossing (x = 0): d t = -s_x / x', d x' = s_v + x'' d t; an extremum
        # (x' = 0): d t = -s_v / x'', d x = s_x
        dt[0::2, :-1] = -Sx[0::2] / ev.v[0::2, None]
        dval[0::2, :-1] = Sv[0::2] + F[0::2, None] * dt[0::2, :-1]
        dt[1::2, :-1] = -Sv[1::2] / F[1::2, None]
        dval[1::2, :-1] = Sx[1::2]
    dt[:, -1] = 1.0  # t0 shifts every event in time and changes no value
    if not (np.all(np.isfinite(dt)) and np.all(np.isfinite(dval))):
        return None
    return ev.t, val, dt, dval


def _whiteners(cov: np.ndarray) -> np.ndarray:
    """(k, 2, 2) W with W cov W^T = I (inverse Cholesky factors)."""
    L = np.linalg.cholesky(cov)
    return np.linalg.inv(L)


def fit_map(terms: tuple[Term, ...], feats: Features, start: np.ndarray, sigma: float,
            t_record: np.ndarray, y_record: np.ndarray) -> MapFit:
    """Gauss–Newton of the exact map on the features (module docstring).

    First on the polynomial features over a growing window; then, at the
    estimate, the features are read again by fits shaped by the model (noisy
    records) or corrected by the model's own polynomial miss (noise-free), and
    the fit is redone on the whole record (:data:`PASSES`, :data:`PASSES_CLEAN` times).
    """
    from .. import dynamics

    E = dynamics.exponents(terms)
    m = feats.m
    amp = float(np.max(np.abs(feats.e_x)))
    half = float(np.median(np.diff(feats.e_t)))
    stop_abs = 20.0 * amp
    sig = max(sigma, NOISE_FLOOR * amp)
    budget = 4000 * (m + 1)
    meas_t = np.r_[feats.e_t[0], _interleave(feats.c_t, feats.e_t[1:])]
    meas_v = np.r_[feats.e_x[0], _interleave(feats.c_s, feats.e_x[1:])]
    cov = np.empty((2 * m - 1, 2, 2))
    cov[0] = feats.e_cov[0]
    cov[1::2] = feats.c_cov
    cov[2::2] = feats.e_cov[1:]
    if not feats.clean:  # the second-order noise bias of the extremum values
        b = sigma**2 * feats.e_bias
        meas_v[0] -= b[0]
        meas_v[2::2] -= b[1:]
    poly = (meas_t, meas_v)
    theta = np.asarray(start, float).copy()
    total_it = 0
    passes = 0
    t_full = float(feats.e_t[-1]) + 2 * half

    def whiten(cov: np.ndarray) -> np.ndarray:
        # a relative ridge on each variance (time and value, or time and slope, have
        # their own units: a ridge of their sum would not scale with time)
        ridge = 1e-12 * np.einsum("kii->ki", cov)[:, :, None] * np.eye(2)
        return _whiteners(cov + ridge) / sig

    def growing(theta: np.ndarray, first: int, linear: np.ndarray | None = None,
                slip_tol: float = SLIP_TOL):
        """Pass 0 over a growing window from ``first`` extrema (the whole record at
        once when the start's phase holds over it: a tenth of a half-cycle at the
        worst event). The window doubles while the last fit's model still runs
        through the larger one; where it does not (a few noisy half-cycles can
        give a model that diverges beyond them), it grows by less, down to one
        extremum at a time."""
        P = _prediction(terms, E, theta, 2 * m - 2, t_full, stop_abs, budget)
        if P is not None and float(np.max(np.abs(P[0] - meas_t))) < 0.1 * half:
            k = m
        else:
            P, k = None, min(first, m)
        it_sum = 0
        first_window = True
        while True:
            n_feat = 2 * k - 1
            t_end = float(feats.e_t[k - 1]) + 2 * half
            # from the linear start, the first window fits only the linear part
            free = linear if (linear is not None and first_window and k < m) else None
            theta, P, info, resid, it, ok = _lm(terms, E, theta, P, meas_t[:n_feat],
                                                 meas_v[:n_feat], W[:n_feat], t_end, stop_abs,
                                                 budget, free, None if k == m else prior)
            it_sum += it
            first_window = False
            if k == m:
                if not ok:
                    raise ConvergenceError("bt: the exact map's Gauss–Newton did not converge "
                                           f"(on all {m} extrema)")
                return theta, P, info, resid, it_sum
            nxt = min(2 * k, m)
            while True:
                P = _prediction(terms, E, theta, 2 * nxt - 2,
                                float(feats.e_t[nxt - 1]) + 2 * half, stop_abs, budget)
                if P is not None:
                    break
                if nxt == k + 1:
                    raise ConvergenceError("bt: the exact map's model, fitted to the first "
                                           f"{k} extrema, does not run through the next one")
                nxt = k + max(1, (nxt - k) // 2)
            # the new window ends before the first event the model misses by more than
            # SLIP_TOL of a half-cycle: beyond it the fit could lock its events onto the
            # record's next ones (a cycle slip; a growing record's phase at the cycle
            # hangs on the whole growth); at least one extremum more
            off = np.abs(P[0] - meas_t[:2 * nxt - 1])
            slip = np.flatnonzero(off > slip_tol * half)
            if slip.size:
                held = max(k + 1, int(slip[0] + 1) // 2)
                if held < nxt:
                    nxt = held
                    P = (P[0][:2 * nxt - 1], P[1][:2 * nxt - 1], P[2][:2 * nxt - 1], P[3])
            k = nxt

    W = whiten(cov)
    # the first pass's ways in, tried in turn until one converges on the whole record:
    # the first-order start, then (it can be too far off: confounded terms, strong
    # nonlinearity) the linear model of the first half-cycles with the nonlinear terms
    # at 0, on a window of a few extrema; each with the window held to the events its
    # model places (SLIP_TOL), then without that hold (on a noisy record the few
    # extrema it keeps can give a model that runs off before the next one). Only the
    # way in differs: each ends at the least squares of all the features
    lin = np.r_[[(t.p, t.q, t.r, t.s, t.m) in ((1, 0, 0, 0, 0), (0, 1, 0, 0, 0))
                 for t in terms], True, True]
    first_order = theta.copy()
    failure: ConvergenceError | None = None
    for start, first, free, slip_tol in ((first_order, FIRST_STAGE, None, SLIP_TOL),
                                         (first_order, FIRST_STAGE, None, math.inf),
                                         (None, 4, lin, SLIP_TOL), (None, 4, lin, math.inf)):
        if start is None:
            start = _linear_start(terms, feats)
        prior = (start, _prior_scale(terms, start, feats))
        try:
            theta, P, info, resid, it = growing(start.copy(), first, free, slip_tol)
            break
        except ConvergenceError as exc:
            failure = exc
    else:
        raise failure
    total_it += it
    n_passes = PASSES_CLEAN if feats.clean else PASSES
    moves: list[np.ndarray] = []
    for pass_ in range(n_passes + 1):
        if pass_ > 0:
            before = theta
            theta, P, info, resid, it, ok = _lm(terms, E, theta, P, meas_t, meas_v, W, t_full,
                                                 stop_abs, budget)
            total_it += it
            if not ok:
                raise ConvergenceError("bt: the exact map's Gauss–Newton did not converge "
                                       "on the re-read features")
            moved = theta - before
            moves.append(moved)
            if pass_ > 1 and float(moved @ info @ moved) < PASS_TOL**2:
                break  # the re-reading has settled (the first pass changes the features'
                # kind, from polynomial to model-shaped, so it never counts)
        if pass_ == n_passes:
            break
        model_events = (P[0][0::2], P[1][0::2], P[0][1::2], P[1][1::2])
        if feats.clean:
            corr = _shape_correction(terms, E, theta, feats, t_record, y_record, model_events)
            if corr is None:
                break
            meas_t, meas_v = poly[0] - corr[:, 0], poly[1] - corr[:, 1]
        else:
            got = _shaped_features(terms, E, theta, feats, t_record, y_record, model_events)
            if got is None:
                break
            meas_t, meas_v, cov = got
            W = whiten(cov)
        passes += 1
    lam = 0.0 if feats.clean else contraction(moves, info)
    kinds = np.empty(resid.size, dtype=int)
    kinds[0::2] = 0
    kinds[1::2] = 1
    ev_kind = np.r_[1, np.arange(2 * m - 2) % 2 == 1].astype(int)  # 1 extremum, 0 crossing
    kinds = np.where(np.repeat(ev_kind, 2) == 1, kinds, kinds + 2)
    # P, the features and W are those of the last Gauss-Newton (a re-reading after it
    # either failed, leaving them, or was followed by another fit)
    jac = _rJ_plain(P, meas_t, meas_v, W)[1]
    return MapFit(theta, info, resid, kinds, total_it, True, passes,
                  np.stack([meas_t, meas_v], axis=1), np.stack([P[0], P[1]], axis=1), W, lam,
                  jac)


#: a pass's move below this many standard errors is under the Gauss–Newton's own
#: resolution (it stops at a hundredth of one) and says nothing of the contraction
MOVE_RESOLVED = 0.01


def contraction(moves: list[np.ndarray], info: np.ndarray) -> float:
    """The re-reading's measured contraction lambda (0 <= lambda <= 0.9).

    The estimate solves theta = g(y, theta): the features are read by fits shaped
    by the model at the estimate. The Gauss–Newton information holds the
    features' noise at fixed theta; the feedback through the reading makes the
    estimate's error (I - G)^-1 times that (delta theta = G_y delta y + G delta
    theta, G = dg/dtheta), which along G's dominant direction is 1 / (1 -
    lambda). lambda is measured from the passes themselves, which converge
    linearly along that direction: the ratio of two successive moves, both after
    the first (which also changes the features from polynomial to
    model-shaped) and both resolved. Measured at 0.01 rad: 0.23-0.30 on NEM 25
    and van der Pol decay, whose standard errors were 1.3-1.6x too small before
    this correction (the bt study's se/spread 0.7); 0 on Eq. 33, which settles
    at once. Negative (an alternating iteration) is taken as 0: no deflation.
    """
    lam = 0.0
    for prev, cur in zip(moves[1:-1], moves[2:]):
        n_prev = float(prev @ info @ prev)
        if cur @ info @ cur < MOVE_RESOLVED**2 or n_prev <= 0:
            continue
        lam = float(cur @ info @ prev) / n_prev
    return min(max(lam, 0.0), 0.9)


def _prior_scale(terms: tuple[Term, ...], theta: np.ndarray, feats: Features) -> np.ndarray:
    """Scales of the early windows' pull on each nonlinear coefficient (inf elsewhere):
    the coefficient at which its term, at the record's largest extremum and the
    matching rate, is as large as the linear stiffness's moment there."""
    from ..terms import moment

    amp = float(np.max(np.abs(feats.e_x)))
    half = float(np.median(np.diff(feats.e_t)))
    omega = math.pi / half
    out = np.full(theta.size, np.inf)
    for j, t in enumerate(terms):
        if (t.p, t.q, t.r, t.s, t.m) in ((1, 0, 0, 0, 0), (0, 1, 0, 0, 0)):
            continue
        # the term's size over the cycle: at the extremum (x = amp) or the crossing
        size = max(abs(float(moment([t], [1.0], amp, 0.0))),
                   abs(float(moment([t], [1.0], 0.0, omega * amp))),
                   abs(float(moment([t], [1.0], amp / math.sqrt(2), omega * amp / math.sqrt(2)))))
        if size > 0:
            out[j] = omega**2 * amp / size
    return out


def _linear_start(terms: tuple[Term, ...], feats: Features) -> np.ndarray:
    """(D, x0, t0): the linear model of the first half-cycles, the other terms at 0.

    omega from the first four extrema's spacing, the growth rate mu from their
    magnitudes; D(chi) = -(omega^2 + mu^2), D(chidot) = 2 mu (a damped linear
    oscillator with those), every other coefficient 0.
    """
    k = min(4, feats.m - 1)
    omega = math.pi * k / float(feats.e_t[k] - feats.e_t[0])
    mu = math.log(abs(float(feats.e_x[k])) / abs(float(feats.e_x[0]))) / float(
        feats.e_t[k] - feats.e_t[0])
    coef = np.zeros(len(terms))
    for j, t in enumerate(terms):
        if (t.p, t.q, t.r, t.s, t.m) == (1, 0, 0, 0, 0):
            coef[j] = -(omega**2 + mu**2)
        elif (t.p, t.q, t.r, t.s, t.m) == (0, 1, 0, 0, 0):
            coef[j] = 2 * mu
    return np.r_[coef, feats.e_x[0], feats.e_t[0]]


def _interleave(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(a.size + b.size)
    out[0::2] = a
    out[1::2] = b
    return out


def _prediction(terms, E, theta, n_ev, t_end, stop_abs, budget):
    """(t, value, d(t, value)/dtheta) of the start extremum and the n_ev events after it."""
    got = _predict(terms, E, theta, n_ev, t_end, stop_abs, budget, True)
    if got is None:
        return None
    nt = E.shape[0]
    pt, pv, dt, dv = got
    D = np.zeros((n_ev + 1, 2, theta.size))
    D[0, 0, nt + 1] = 1.0
    D[0, 1, nt] = 1.0
    D[1:, 0, :] = dt
    D[1:, 1, :] = dv
    return np.r_[theta[nt + 1], pt], np.r_[theta[nt], pv], D, theta


def _rJ_plain(P, meas_t, meas_v, W):
    """Whitened residuals and their Jacobian from a prediction."""
    pred_t, pred_v, D, _ = P
    d = np.stack([meas_t - pred_t, meas_v - pred_v], axis=1)  # (k, 2)
    r = np.einsum("kij,kj->ki", W, d).reshape(-1)
    J = -np.einsum("kij,kjp->kip", W, D).reshape(-1, D.shape[2])
    return r, J


def _lm(terms, E, theta, P, meas_t, meas_v, W, t_end, stop_abs, budget, free=None,
        prior=None):
    """Levenberg–Marquardt on the whitened residuals from the prediction P at theta.

    Returns (theta, P at theta, J^T J, r, iterations, ok). A step below a
    hundredth of a standard error ends it without another run. ``free``: a mask
    of the parameters that move (None: all). ``prior``: (centre, scale) of a
    Gaussian pull on each parameter (scale inf: none), for the first windows of a
    growing fit, which hold too little of the amplitude range to pin the
    nonlinear terms.
    """
    free = np.ones(theta.size, bool) if free is None else free

    def _rJ(P, meas_t, meas_v, W):
        r, J = _rJ_plain(P, meas_t, meas_v, W)
        if prior is None:
            return r, J
        c, sc = prior
        w = np.where(np.isfinite(sc), 1.0 / sc, 0.0)
        return np.r_[r, (P[3] - c) * w], np.vstack([J, np.diag(w)])

    n_ev = meas_t.size - 1
    if P is None:
        P = _prediction(terms, E, theta, n_ev, t_end, stop_abs, budget)
    if P is None:
        raise ConvergenceError("bt: the start model of the exact map does not oscillate like "
                               "the record (its free run from the first extremum gives another "
                               "sequence of extrema and crossings)")
    r, J = _rJ(P, meas_t, meas_v, W)
    cost = float(r @ r)
    lam = 1e-6
    ok = False
    it = 0
    for it in range(1, MAX_ITER + 1):
        Jf = J[:, free]
        A = Jf.T @ Jf
        g = Jf.T @ r
        d = np.sqrt(np.maximum(np.diag(A), 1e-300))
        As = A / np.outer(d, d)
        gs = g / d
        accepted = False
        for _ in range(12):
            try:
                step = -np.linalg.solve(As + lam * np.eye(As.shape[0]), gs) / d
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            # converged: a step of a hundredth of a standard error, or one whose
            # predicted gain is below the rounding of the cost
            if _small(step, A) or -float(step @ g) < 1e-10 * cost:
                k = r.size if prior is None else r.size - theta.size
                return theta, P, J[:k].T @ J[:k], r[:k], it, True
            new = theta.copy()
            new[free] += step
            P2 = _prediction(terms, E, new, n_ev, t_end, stop_abs, budget)
            if P2 is not None:
                r2, J2 = _rJ(P2, meas_t, meas_v, W)
                c2 = float(r2 @ r2)
                if c2 <= cost:
                    accepted = True
                    break
            lam *= 10
        if not accepted:
            break
        theta, P, r, J = new, P2, r2, J2
        drop = cost - c2
        cost = c2
        lam = max(lam / 10, 1e-12)
        if drop <= 1e-12 * max(cost, 1e-300):
            ok = True
            break
    k = r.size if prior is None else r.size - theta.size
    Jd = J[:k]
    return theta, P, Jd.T @ Jd, r[:k], it, ok


def _small(step: np.ndarray, A: np.ndarray) -> bool:
    """The step is a hundredth of a standard error (in the information's metric)."""
    return float(step @ A @ step) < 1e-4


def _model_samples(E, theta, feats: Features, t: np.ndarray):
    """(x, x') of the model run from its start extremum at the windows' sample times
    (forward, and backward over the first window by time reversal); None if it fails.

    On a noisy record the run steps at the map's own :data:`MAP_THETA` and reads the
    samples off its dense output (~1e-8 of the amplitude, a ten-thousandth of any
    measurable noise, at a third of the cost on a finely sampled record); a noise-free
    record's shape correction keeps the per-sample run (~1e-10), since there the
    features' floor is :data:`NOISE_FLOOR`.
    """
    from .. import dynamics

    run_opts = {} if feats.clean else {"dense": True, "theta": MAP_THETA}
    nt = E.shape[0]
    coef, x0, t0 = theta[:nt], float(theta[nt]), float(theta[nt + 1])
    lo = int(min(feats.e_win.win.min(), feats.c_win.win.min()))
    hi = int(max(feats.e_win.win.max(), feats.c_win.win.max()))
    xs = np.full(t.size, np.nan)
    vs = np.full(t.size, np.nan)
    idx = np.arange(lo, hi + 1)
    after = idx[t[idx] > t0]
    before = idx[t[idx] <= t0][::-1]
    run = dynamics.simulate(E, coef, np.r_[t0, t[after]], x0, 0.0, **run_opts)
    if run.diverged:
        return None
    xs[after] = run.x[1:]
    vs[after] = run.v[1:]
    if before.size:
        # time reversal: y(tau) = x(t0 - tau) obeys y'' = sum D_k (-1)^q term_k(y, y')
        rev = coef * np.where(E[:, 1] % 2 == 1, -1.0, 1.0)
        back = dynamics.simulate(E, rev, np.r_[0.0, t0 - t[before]], x0, 0.0, **run_opts)
        if back.diverged:
            return None
        xs[before] = back.x[1:]
        vs[before] = -back.v[1:]
    if not (np.all(np.isfinite(xs[lo:hi + 1])) and np.all(np.isfinite(vs[lo:hi + 1]))):
        return None
    return xs, vs


def _shape_correction(terms, E, theta, feats: Features, t: np.ndarray, y: np.ndarray,
                      evs) -> np.ndarray | None:
    """(2m - 1, 2) the local polynomials' miss of the model's own events, in event order.

    The same windows are read off the model's simulated samples; the result
    minus the model's exact events is the shape error of the polynomials at
    this estimate (a noise-free record's correction).
    """
    sim = _model_samples(E, theta, feats, t)
    if sim is None:
        return None
    ys = sim[0]
    ex_t, ex_x, cr_t, cr_s = evs
    e_t, e_x, _, _ = _read(feats.e_win, ys, (ex_t - feats.e_win.tc) / feats.e_win.scale,
                           "extremum")
    c_t, c_s, _, _ = _read(feats.c_win, ys, (cr_t - feats.c_win.tc) / feats.c_win.scale,
                           "crossing")
    out = np.empty((2 * feats.m - 1, 2))
    out[0] = (e_t[0] - ex_t[0], e_x[0] - ex_x[0])
    out[1::2, 0] = c_t - cr_t
    out[1::2, 1] = c_s - cr_s
    out[2::2, 0] = e_t[1:] - ex_t[1:]
    out[2::2, 1] = e_x[1:] - ex_x[1:]
    if not np.all(np.isfinite(out)):
        return None
    return out


def _shaped_features(terms, E, theta, feats: Features, t: np.ndarray, y: np.ndarray, evs):
    """Features read by local fits whose shape is the model's own local solution.

    In each window the record minus the model's simulated samples is fitted by
    alpha x_model + beta x'_model: a change of the local amplitude (value or
    slope times 1 + alpha) and a shift in time (-beta), the two freedoms of the
    local solution. Linear in the record, so its noise enters the features
    unbiased and with the covariance sigma^2 (B^T B)^-1 exactly; with two
    freedoms a window instead of a polynomial's four or five, the features keep
    nearly all the record's information (the spread approaches the bound).
    Returns (t, value) in event order and (2m - 1, 2, 2) covariances per unit
    variance, or None where the model cannot be run.
    """
    sim = _model_samples(E, theta, feats, t)
    if sim is None:
        return None
    xs, vs = sim
    ex_t, ex_x, cr_t, cr_s = evs
    m = feats.m
    out_t = np.empty(2 * m - 1)
    out_v = np.empty(2 * m - 1)
    cov = np.empty((2 * m - 1, 2, 2))
    for win, ev_t, ev_v, sl in ((feats.e_win.win, ex_t, ex_x, slice(0, None, 2)),
                                (feats.c_win.win, cr_t, cr_s, slice(1, None, 2))):
        bx, bv = xs[win], vs[win]
        alpha, beta, (a11, a12, a22, det) = local_solution_fit(bx, bv, y[win] - bx)
        if not np.all(det > 0):
            return None
        out_t[sl] = ev_t - beta
        out_v[sl] = ev_v * (1 + alpha)
        # (alpha, beta) covariance / sigma^2 = inv(B^T B); (t, value) = (-beta, v alpha)
        c_aa, c_bb, c_ab = a22 / det, a11 / det, -a12 / det
        cov[sl, 0, 0] = c_bb
        cov[sl, 1, 1] = ev_v**2 * c_aa
        cov[sl, 0, 1] = cov[sl, 1, 0] = -ev_v * c_ab
    return out_t, out_v, cov


def local_solution_fit(bx: np.ndarray, bv: np.ndarray, d: np.ndarray):
    """Per window, d ~ alpha x_model + beta x'_model by least squares (the local
    solution's two freedoms: a change of amplitude and a shift in time).

    ``bx``, ``bv``: (k, w) the model's samples on k windows; ``d``: (k, w) or (k, w, p)
    (p sequences at once). Returns (alpha, beta, (a11, a12, a22, det)), B^T B =
    [[a11, a12], [a12, a22]] of B = [x, x'] per window; alpha and beta have d's
    trailing shape. Where det <= 0 (a window without an oscillation) the
    coefficients are not finite; the caller checks det.
    """
    a11 = np.sum(bx * bx, axis=1)
    a12 = np.sum(bx * bv, axis=1)
    a22 = np.sum(bv * bv, axis=1)
    det = a11 * a22 - a12**2
    g1 = np.einsum("kw,kw...->k...", bx, d)
    g2 = np.einsum("kw,kw...->k...", bv, d)
    ex = (slice(None),) + (None,) * (d.ndim - 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = (a22[ex] * g1 - a12[ex] * g2) / det[ex]
        beta = (a11[ex] * g2 - a12[ex] * g1) / det[ex]
    return alpha, beta, (a11, a12, a22, det)


def misfit_allowance(n: int) -> float:
    """The whitened rms residual a right model stays under (noise at the white level):
    1 + :data:`MISFIT_MARGIN` + 4 standard deviations of the rms of n unit normals."""
    return 1.0 + MISFIT_MARGIN + 4.0 / math.sqrt(2.0 * max(n, 1))


def scatter_ratio(resid: np.ndarray, kinds: np.ndarray) -> float:
    """The residuals' own noise scale (1: the white-noise level is right).

    The scatter of each feature kind's sequence about its running mean over a
    sixth of the record (at least 5 features): a misfit of the model is smooth
    over the record and drops out, while noise, white or correlated over a few
    half-cycles (AR(1) noise near the half-period), stays in. Pooled over the
    kinds, robust (MAD), corrected for the running mean's own share (1 - 1/w);
    NaN with too few values.
    """
    parts = []
    for k in range(4):
        r = resid[kinds == k]
        if r.size < 10:
            continue
        w = max(5, (r.size // 6) | 1)
        pad = np.pad(r, w // 2, mode="reflect")
        smooth = np.convolve(pad, np.ones(w) / w, mode="valid")
        parts.append((r - smooth) * math.sqrt(w / (w - 1.0)))
    if not parts:
        return math.nan
    d = np.concatenate(parts)
    return float(np.median(np.abs(d - np.median(d)))) / 0.6745
