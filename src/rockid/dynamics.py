"""The one dynamics kernel: any term set of Eq. (32), compiled once (numba).

    x'' = F(x, x', u) = sum_k D_k x^p x'^q |x|^r |x'|^s u^m,   x = chi - trim

Everything in rockid that integrates the model goes through here: the sampled
response (:meth:`rockid.model.RollModel.simulate`), the output sensitivities
d x / d theta for theta = (D_1..D_n, x0, v0) (output error's Jacobian and the
Cramér–Rao bound), and the extrema of a long run (limit cycles, amplitude
trends).

Method. The 12-stage, 8th-order Runge–Kutta of Dormand & Prince (DOP853's
propagating formula) on a fixed step, the sensitivity equations

    s_x' = s_v,   s_v' = F_x s_x + F_v s_v + dF/dtheta

integrated alongside the state by the same stages. The step is chosen from the
dynamics, not from the samples: each sample interval is cut into
``ceil(dt * rho / THETA)`` equal sub-steps, rho the spectral radius of the state
Jacobian [[0, 1], [F_x, F_v]] at the interval's start (the fastest local
frequency, read off the previous step's last stage; never below the linear
part's), so a record sampled at 0.001 s and
one at 0.05 s are the same trajectory to the kernel's accuracy. The input u is
held first-order (linear) between samples; ``input_hold="bandlimited"`` first
interpolates it band-limited onto a grid :data:`BANDLIMITED_UPSAMPLE` times
finer (:func:`rockid.signal.bandlimited_upsample`) and holds that first-order,
for a measured input with content up to a good part of the Nyquist frequency
(the straight line between samples is a low-pass: sinc^2(f / fs)).

The |chi| and |chidot| factors make F only C0 in the state (F_x, F_v jump), which
caps any fixed-order method at an O(h^4) error per crossing and makes the
sensitivity equations' right-hand side discontinuous. So a step in which x (or
x', for |x'| terms) changes sign is split at the crossing: the crossing time
from the cubic Hermite interpolant of the step, polished by Newton on re-taken
RK steps, and each piece is integrated on one side of the kink (one-sided
signs), which restores the full order. The same machinery finds x' = 0
crossings, the extrema of chi, for the limit-cycle search.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .terms import Term, moment

__all__ = ["THETA", "BANDLIMITED_UPSAMPLE", "INPUT_HOLDS", "Trajectory", "Extrema", "Events",
           "exponents", "simulate", "extrema", "events", "rhs", "fit_initial_state",
           "jacobian", "frequency_bound", "warm_up", "simulate_segments"]

# rho * h per sub-step. DOP853's local error ~ (rho h)^9: at 0.15 the 60-s delta80
# response is within ~1e-10 rad of a DOP853 rtol 1e-12 reference (measured, see
# tests/test_dynamics.py), with one sub-step per 0.01-s sample.
THETA = 0.15

#: the fine grid of ``input_hold="bandlimited"``, per sample interval. The first-order
#: hold on it is a low-pass sinc^2(f / (8 fs)): 0.6 % low at f = fs / 3, where the hold
#: on the samples themselves is 30 % low. Measured: oe's input gain b on a forced Duffing
#: record with its input to 0.32 fs, noise-free, is 8.5 % off with the linear hold, 0.5 %
#: at 4x, 0.13 % at 8x, 0.03 % at 16x (the error goes as 1 / k^2); on the Silverbox,
#: the free-run test error is 1.08 mV with the linear hold, 0.37 mV at 4x, 0.36 at 8x
BANDLIMITED_UPSAMPLE = 8
INPUT_HOLDS = ("linear", "bandlimited")


def __getattr__(name: str):
    # the tableau and the stage function live with the compiled kernel
    if name in ("_A", "_B", "_C", "_rk", "MAX_SUBSTEPS", "BLOWUP"):
        from . import _kernel

        return getattr(_kernel, name)
    raise AttributeError(f"module 'rockid.dynamics' has no attribute {name!r}")


# -- Python interface ----------------------------------------------------------------------
class Trajectory(NamedTuple):
    """The response on the sample times (x = chi - trim)."""

    x: np.ndarray
    v: np.ndarray
    S: np.ndarray | None  # d x / d theta, theta = (D_1..D_n, x0, v0); None unless asked
    diverged: bool  # |x| passed BLOWUP (or went non-finite): the rest is NaN


class Extrema(NamedTuple):
    """x' = 0 crossings of a free run and where the run stopped."""

    t: np.ndarray
    x: np.ndarray
    state: tuple[float, float]  # (x, v) at t_stop
    t_stop: float
    status: int  # 0: reached the end; 1: |x| > stop_abs (diverges); 2: extrema arrays full;
    # 3: max_steps taken (too stiff)


def exponents(terms: Sequence[Term] | np.ndarray) -> np.ndarray:
    """The (n, 5) int64 matrix of (p, q, r, s, m) the kernel reads a term set from."""
    if isinstance(terms, np.ndarray):
        return np.ascontiguousarray(terms, dtype=np.int64).reshape(-1, 5)
    return np.array([[t.p, t.q, t.r, t.s, t.m] for t in terms], dtype=np.int64).reshape(-1, 5)


def _kinks(E: np.ndarray) -> tuple[bool, bool]:
    # an odd power of |x| (|x'|) is not smooth where x (x') changes sign
    return bool(np.any(E[:, 2] % 2 == 1)), bool(np.any(E[:, 3] % 2 == 1))


def frequency_bound(E: np.ndarray, coefficients: np.ndarray) -> float:
    """The linear part's frequency |lambda|max of x'' = D1 x + D2 x' (a floor for rho).

    Keeps the step from growing where the local Jacobian happens to be small
    (e.g. a kink or the hardening term's zero at rest).
    """
    lin = (E[:, 4] == 0) & (E[:, 2] == 0) & (E[:, 3] == 0)
    d1 = float(np.sum(coefficients[lin & (E[:, 0] == 1) & (E[:, 1] == 0)]))
    d2 = float(np.sum(coefficients[lin & (E[:, 0] == 0) & (E[:, 1] == 1)]))
    return 0.5 * abs(d2) + math.sqrt(abs(0.25 * d2 * d2 + d1))


def _prepare(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    E = exponents(terms)
    c = np.ascontiguousarray(coefficients, dtype=float).reshape(-1)
    if c.size != E.shape[0]:
        raise ValueError(f"{E.shape[0]} terms but {c.size} coefficients")
    return E, c


def simulate(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray,
             t: np.ndarray, x0: float, v0: float, u: np.ndarray | None = None, *,
             sensitivities: bool = False, theta: float = THETA,
             max_substeps: int | None = None, input_hold: str = "linear",
             dense: bool = False) -> Trajectory:
    """The response x(t_i) (and d x / d theta) of x'' = F(x, x', u) from (x0, v0) at t[0].

    ``t`` is any increasing grid (uniform or not); ``u`` its input samples
    (first-order hold between them), needed when a term has u.
    ``input_hold="bandlimited"`` (uniform ``t`` only) reconstructs the input
    between samples band-limited instead (see the module docstring): the run is
    taken on a grid :data:`BANDLIMITED_UPSAMPLE` times finer and read back on
    ``t``. ``theta`` is
    rho * h per sub-step (smaller is more accurate; the default gives ~1e-10).
    ``max_substeps`` caps the sub-steps of the whole run (None: no cap): past
    it the run stops and is reported diverged, the rest NaN. A fitter trying
    wild trial models sets it, so one trial far stiffer than the sampling
    costs a bounded time rather than minutes.

    ``dense=True`` (a free run: no input, no sensitivities) steps by theta / rho
    whatever the sampling and reads the samples off each step's 7th-order dense
    output: for a record with many samples per step, a few times faster, at the
    accuracy of ``theta`` itself (~1e-8 of the amplitude at 0.35, against ~1e-10
    at the default 0.15 with at least one step per sample).
    """
    E, c = _prepare(terms, coefficients)
    t = np.ascontiguousarray(t, dtype=float).reshape(-1)
    if u is None:
        if np.any(E[:, 4] > 0):
            raise ValueError("the model has an input term u; pass u")
        u = np.zeros(t.size)
    u = np.ascontiguousarray(u, dtype=float).reshape(-1)
    if u.size != t.size:
        raise ValueError(f"u has {u.size} samples but the time grid has {t.size}")
    if input_hold not in INPUT_HOLDS:
        raise ValueError(f"input_hold must be one of {', '.join(INPUT_HOLDS)}")
    k = 1
    if input_hold == "bandlimited" and np.any(E[:, 4] > 0) and t.size > 1:
        from .signal import bandlimited_upsample

        dt = np.diff(t)
        if np.ptp(dt) > 1e-6 * np.median(dt):  # the tolerance of RollRecord.is_uniform
            raise ValueError("input_hold='bandlimited' needs uniform sampling")
        k = BANDLIMITED_UPSAMPLE
        u = bandlimited_upsample(u, k)
        t = t[0] + np.arange(u.size) * ((t[-1] - t[0]) / (u.size - 1))
    npar = c.size + 2 if sensitivities else 0
    xk, vk = _kinks(E)
    if dense:
        if sensitivities or np.any(E[:, 4] > 0):
            raise ValueError("dense=True is for a free run without sensitivities")
        from ._kernel import _simulate_dense

        xs, vs, div = _simulate_dense(c, E, t, float(x0), float(v0), float(theta),
                                      frequency_bound(E, c), xk, vk,
                                      int(max_substeps) if max_substeps else 0)
        return Trajectory(xs, vs, None, bool(div))
    from ._kernel import _simulate

    xs, vs, S, div = _simulate(c, E, t, u, float(x0), float(v0), npar, float(theta),
                               frequency_bound(E, c), xk, vk,
                               int(max_substeps) if max_substeps else 0)
    if k > 1:  # read the fine run back on the record's samples
        xs, vs, S = xs[::k].copy(), vs[::k].copy(), S[::k].copy()
    return Trajectory(xs, vs, S if sensitivities else None, bool(div))


def extrema(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray,
            x0: float, v0: float, t_span: tuple[float, float], *, stop_abs: float = 50.0,
            max_count: int = 100_000, theta: float = THETA,
            max_steps: int | None = None) -> Extrema:
    """Every extremum of x (x' = 0, located to rounding) of the free run over ``t_span``.

    The event finder of the limit-cycle search: no input (a free model).
    ``max_steps`` (None: no cap) stops the run after that many steps with status 3
    (a model far stiffer than its own oscillation: each step is theta / rho).
    """
    E, c = _prepare(terms, coefficients)
    if np.any(E[:, 4] > 0):
        raise ValueError("a forced model (input term u) has no free run")
    xk, vk = _kinks(E)
    ext_t = np.empty(max_count)
    ext_x = np.empty(max_count)
    from ._kernel import _extrema

    n, x, v, t_stop, status = _extrema(c, E, float(x0), float(v0), float(t_span[0]),
                                       float(t_span[1]), float(theta), frequency_bound(E, c),
                                       xk, vk, float(stop_abs), ext_t, ext_x,
                                       int(max_steps) if max_steps else 0)
    return Extrema(ext_t[:n].copy(), ext_x[:n].copy(), (float(x), float(v)), float(t_stop),
                   int(status))


class Events(NamedTuple):
    """x' = 0 (kind 1: extrema) and x = 0 (kind 0: zero crossings) events of a free run.

    ``Sx``, ``Sv``: (n, n_terms + 2) sensitivities d x / d theta and d x' / d theta at
    each event's (fixed) time, theta = (D_1..D_n, x0, v0); None unless asked.
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    kind: np.ndarray
    Sx: np.ndarray | None
    Sv: np.ndarray | None
    t_stop: float
    status: int  # 0: reached t_end; 1: |x| > stop_abs; 2: max_count events; 3: max_steps


def events(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray,
           x0: float, v0: float, t_span: tuple[float, float], *, max_count: int,
           sensitivities: bool = False, stop_abs: float = 50.0, theta: float = THETA,
           max_steps: int | None = None) -> Events:
    """Every extremum and zero crossing of x, in turn, of the free run over ``t_span``.

    The events of the exact half-cycle map (:mod:`rockid.estimators.bt`'s
    ``order="exact"``): the run stops after ``max_count`` events (status 2), each
    located to rounding by the kernel's crossing search; with ``sensitivities``
    the state's sensitivities to (D, x0, v0) come with each event, from which the
    event's own time and value sensitivities follow (d t_e = -d x / x' at a zero
    crossing, -d x' / x'' at an extremum).
    """
    E, c = _prepare(terms, coefficients)
    if np.any(E[:, 4] > 0):
        raise ValueError("a forced model (input term u) has no free run")
    xk, vk = _kinks(E)
    npar = c.size + 2 if sensitivities else 0
    size = 2 + 2 * npar
    ev_t = np.empty(max_count)
    ev_x = np.empty(max_count)
    kind = np.empty(max_count, dtype=np.int64)
    ev_z = np.empty((max_count, size))
    from ._kernel import _events

    n, t_stop, status = _events(c, E, float(x0), float(v0), float(t_span[0]),
                                float(t_span[1]), float(theta), frequency_bound(E, c), xk, vk,
                                float(stop_abs), npar, ev_t, ev_x, kind, ev_z,
                                int(max_steps) if max_steps else 0)
    Sx = ev_z[:n, 2:2 + npar].copy() if sensitivities else None
    Sv = ev_z[:n, 2 + npar:].copy() if sensitivities else None
    return Events(ev_t[:n].copy(), ev_x[:n].copy(), ev_z[:n, 1].copy(), kind[:n].copy(), Sx,
                  Sv, float(t_stop), int(status))


def _pointwise(terms, coefficients, x, v, u):
    E, c = _prepare(terms, coefficients)
    x, v = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(v, dtype=float))
    shape = x.shape
    uu = np.zeros(shape) if u is None else np.broadcast_to(np.asarray(u, dtype=float), shape)
    from ._kernel import _rhs_many

    out = np.empty((x.size, 3))
    _rhs_many(c, E, np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(v).reshape(-1),
              np.ascontiguousarray(uu).reshape(-1), out)
    return out.reshape(*shape, 3)


def rhs(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray,
        x: np.ndarray, v: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
    """F(x, x', u) as the kernel computes it (the same numbers the integrator uses)."""
    return _pointwise(terms, coefficients, x, v, u)[..., 0]


def jacobian(terms: Sequence[Term] | np.ndarray, coefficients: Sequence[float] | np.ndarray,
             x: np.ndarray, v: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
    """The state Jacobian [[0, 1], [F_x, F_v]] per point (shape (..., 2, 2); sign(0) = 0)."""
    out = _pointwise(terms, coefficients, x, v, u)
    jac = np.zeros((*out.shape[:-1], 2, 2))
    jac[..., 0, 1] = 1.0
    jac[..., 1, 0] = out[..., 1]
    jac[..., 1, 1] = out[..., 2]
    return jac


def warm_up() -> None:
    """Compile (or load the cached build of) every kernel entry, outside any timed fit."""
    E = np.array([[1, 0, 0, 0, 0], [0, 1, 1, 0, 0]], dtype=np.int64)
    simulate(E, [-1.0, -0.1], np.linspace(0.0, 0.1, 3), 0.1, 0.0, sensitivities=True)
    simulate(E, [-1.0, -0.1], np.linspace(0.0, 0.1, 3), 0.1, 0.0)
    simulate(E, [-1.0, -0.1], np.linspace(0.0, 0.1, 3), 0.1, 0.0, dense=True)
    extrema(E, [-1.0, -0.1], 0.1, 0.0, (0.0, 0.1))
    events(E, [-1.0, -0.1], 0.1, 0.0, (0.0, 0.1), max_count=2, sensitivities=True)
    rhs(E, [-1.0, -0.1], np.zeros(1), np.zeros(1))


def simulate_segments(terms: Sequence[Term], coefficients: Sequence[float] | np.ndarray,
                      t: np.ndarray, x0: np.ndarray, v0: np.ndarray,
                      u: np.ndarray | None = None, *, substeps: int = 1) -> np.ndarray:
    """Many short free or forced runs at once: x on the grids ``t`` (shape (k, m)).

    Row j starts from (x0[j], v0[j]) at t[j, 0]. Classical RK4 with ``substeps``
    equal steps per interval, vectorised over the k rows in numpy (the
    right-hand side is :func:`rockid.terms.moment`); ``u`` (k, m) is held
    first-order between its samples. This is the light path for judging a
    model against a record in short segments (:mod:`rockid.adequacy`): it costs
    no numba import or compiled-cache load (about 1 s a process), and the
    judge needs ~1e-4 relative accuracy, not the kernel's 1e-10, nor its
    sensitivities or kink splitting. Non-finite values mark a diverged row.
    """
    t = np.asarray(t, dtype=float)
    k, m = t.shape
    xs = np.array(x0, dtype=float).reshape(k)
    vs = np.array(v0, dtype=float).reshape(k)
    out = np.empty((k, m))
    out[:, 0] = xs
    steps = np.diff(t, axis=1)
    sub = max(1, int(substeps))

    def f(x: np.ndarray, v: np.ndarray, uu: np.ndarray | None) -> np.ndarray:
        return moment(terms, coefficients, x, v, uu)

    with np.errstate(all="ignore"):
        for j in range(m - 1):
            h = steps[:, j] / sub
            for i in range(sub):
                if u is None:
                    ua = um = ub = None
                else:  # linear in time between the samples
                    w0, w1 = i / sub, (i + 1) / sub
                    ua = u[:, j] + w0 * (u[:, j + 1] - u[:, j])
                    ub = u[:, j] + w1 * (u[:, j + 1] - u[:, j])
                    um = 0.5 * (ua + ub)
                a1 = f(xs, vs, ua)
                x2, v2 = xs + 0.5 * h * vs, vs + 0.5 * h * a1
                a2 = f(x2, v2, um)
                x3, v3 = xs + 0.5 * h * v2, vs + 0.5 * h * a2
                a3 = f(x3, v3, um)
                x4, v4 = xs + h * v3, vs + h * a3
                a4 = f(x4, v4, ub)
                xs = xs + h / 6 * (vs + 2 * v2 + 2 * v3 + v4)
                vs = vs + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            out[:, j + 1] = xs
    return out


def fit_initial_state(model, t: np.ndarray, y: np.ndarray, u: np.ndarray | None = None,
                      input_hold: str = "linear") -> tuple[float, float]:
    """The (x0, v0) (x0 from the trim) whose response of ``model`` best matches the
    record y(t): Levenberg-Marquardt on the kernel's sensitivities to the initial state,
    from y's first sample and a quadratic's slope through the first eleven. ``u`` is
    the record's input on ``t`` (needed when the model has an input term; a forced
    response started with no input is another trajectory), ``input_hold`` how it
    is reconstructed between samples (see :func:`simulate`)."""
    from scipy.optimize import least_squares

    from .signal import initial_rate

    E = exponents(model.terms)
    c = model.coefficients.astype(float)
    nt = c.size
    x0 = float(y[0] - model.trim)
    v0 = initial_rate(t, y)
    if u is None:
        if model.needs_input:
            raise ValueError("the model has an input term u; pass the record's u")
        u = np.zeros(t.size)
    u = np.asarray(u, dtype=float)

    def sim(th):
        traj = simulate(E, c, t, float(th[0]), float(th[1]), u, sensitivities=True,
                        input_hold=input_hold)
        return traj.x, traj.S

    def fun(th):
        xs, _ = sim(th)
        r = xs + model.trim - y
        return np.where(np.isfinite(r), r, 1e3)

    def jac(th):
        _, S = sim(th)
        return np.where(np.isfinite(S[:, nt:]), S[:, nt:], 0.0)

    sol = least_squares(fun, [x0, v0], jac=jac, method="lm", max_nfev=50)
    return float(sol.x[0]), float(sol.x[1])
