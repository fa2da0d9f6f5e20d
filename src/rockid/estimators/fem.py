"""Filter error: maximum likelihood of Eq. (32) with process noise, by an extended Kalman filter.

The model (Maine & Iliff 1985, NASA RP-1138, and Jategaonkar 2006, *Flight
Vehicle System Identification*, ch. 5: the filter-error method), with
x = chi - trim::

    x'' = F(x, x', u) + w,   F = sum_k D_k term_k,   w white, E[w(t) w(s)] = q delta(t - s)
    y_k = x(t_k) + trim + v_k,                       v_k white, var r

Process noise w on chidot (turbulence driving the oscillation) and measurement
noise v on chi, both intensities estimated. Output error (``oe``) is this model
with q = 0: it must explain every deviation by the sensor, so under process
noise its residuals drift and its standard errors are far too small.

The likelihood (the innovations form; Jategaonkar's FEM cost function, the
prediction-error decomposition of Schweppe 1965): the continuous-discrete
extended Kalman filter of :mod:`rockid.estimators._fem_kernel` gives the
innovations nu_k = y_k - trim - x~_k and their variances S_k = P~_k[0, 0] + r,
and the negative log-likelihood is::

    L(theta) = 1/2 sum_k [ ln S_k + nu_k^2 / S_k ]   (+ N/2 ln 2 pi)

over theta = (D_1..D_n, x0, v0, [trim], q, r). The state is predicted between
samples by the one dynamics kernel (the model is never written twice), the
covariance through the kernel's state Jacobian.

Gauss–Newton (Fisher scoring; the modified Newton–Raphson of Maine & Iliff) on
the innovations and their variances, with their sensitivities
J = d nu / d theta and G = d S / d theta::

    gradient     g = sum_k [ nu_k J_k / S_k + 1/2 (1 - nu_k^2 / S_k) G_k / S_k ]
    information  M = sum_k [ J_k J_k' / S_k + 1/2 G_k G_k' / S_k^2 ]
    step         Delta = -M^-1 g, halved until L decreases

(the Fisher information of Gaussian innovations, Gupta & Mehra 1974). The
sensitivities are forward finite differences of the whole compiled filter
(gain and covariance included, so the gradient is that of L itself), steps of
1e-7 of each parameter's scale, every perturbed run on the nominal run's kernel
sub-steps (a sub-step count that changed with the perturbation would be a jump).
r is a linear parameter above the integrator's floor (Fisher scoring is exact
in one step for a variance). q enters as s = (q / q_scale)^(1/4) >= 0, q_scale
the intensity that moves chidot by the record's chidot amplitude over a
period: near q = 0 the steady-state gain grows as q^(1/4), a cusp in q (and
in log q a slide of many iterations down to a record without process noise)
that is a straight line in s. A bound is held when the gradient pushes
against it, or a step would cross it (projected Gauss–Newton); on its way
down, q = 0 itself is tried each iteration.

The start: coefficients from ``ftr`` (near the bound, ``ee`` with a constant
term), the initial state fitted to the first two cycles
(:func:`rockid.dynamics.fit_initial_state`), r from the record's noise level,
s the best of a coarse grid at those.

Standard errors: the Cramér–Rao bound M^-1 at the solution (the information
of the innovations, which are white when the model is right, so no
coloured-residual correction). When q lands on zero the record shows no
process noise: the fit is then the output-error fit and is said to be.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..checks import count
from ..errors import ConvergenceError, InputError, RecordError
from ..identifiability import assess
from ..prepare import PreparedRecord
from ..signal import initial_rate
from ..terms import Term
from .base import Estimator, Identification

__all__ = ["FilterError"]

#: the methods that may give fem its starting coefficients
STARTS = ("ftr", "ee", "oe", "bt")
#: relative finite-difference step (of each parameter's scale): the filter is a smooth
#: function of theta to rounding on fixed sub-steps, so the optimal forward step is
#: about sqrt(machine epsilon)
FD_STEP = 1e-7
#: the Newton decrement g' M^-1 g (twice the predicted fall of L, nats) below which the
#: search has converged: the parameters are then within ~1e-3 standard errors of the optimum
DECREMENT_TOL = 1e-6
#: ... and the decrement a search that can no longer lower L may stop at (rounding of L)
DECREMENT_STALL = 1e-4
#: the largest rise of s = (q / q_scale)^(1/4) in one iteration
S_STEP = 1.0
#: Newton decrement above which an accepted full step is tried doubled (far from the
#: optimum; near it the quadratic model holds and the try would be a wasted run)
EXTRAPOLATE = 1e-2
#: the measurement variance's floor, in units of (ptp chi)^2: (1e-6 ptp)^2, oe's floor
#: for a noise-free record. Without one a noise-free record has no optimum (L falls
#: without bound as r -> 0), and one much lower (1e-7 ptp) left its search sliding over
#: decades of r and q (bodyrock34, 6000 samples: 27 iterations and a failed start, 46 s)
R_FLOOR = 1e-12
#: q at or below this share of its scale is "no process noise": over one period it moves
#: chidot by 1e-3 of the record's chidot amplitude, nothing a record of it could show
Q_ZERO = 1e-6
#: information about q's parameter s = (q / q_scale)^(1/4) below which s is held at 0:
#: the likelihood no longer sees the process noise at all
Q_NO_INFORMATION = 1e-8
#: process noise beyond this share of the motion is untrusted: over one period it alone
#: moves chidot by more than the oscillation's own chidot amplitude (sqrt(q T) / A_v)
Q_DOMINANT = 1.0
#: normalised innovations (nu / sqrt(S)) with a mean square beyond this are a model the
#: filter does not describe (a missing term): 1 for a correct model
NIS_LIMIT = 2.0
#: Ljung–Box p of the normalised innovations (lags: one period) below which the model
#: is untrusted. With a term missing the filter takes the misfit for process noise (q
#: grows, the innovations stay the sensor's size) but the misfit repeats with the cycle:
#: measured on delta80 fitted with chi, chidot only, p 1e-21 to 1e-118 at process noise
#: 0 and 0.1 of the cycle (0.002 at 0.3); the true terms 0.013-0.93 (white and low-pass)
WHITENESS_P = 1e-4
#: the work a whole fit may take, in filter runs of one kernel sub-step a sample, per
#: max_iter (an iteration is p + 2 runs or so, a line search up to 30 more): past it no
#: further start is tried and the result is untrusted. Counted in sub-steps, as a stiff
#: trial model takes up to SUBSTEPS_PER_SAMPLE of them a sample: a wrong structure on a
#: coarse record (chi^3 on wing rock at dt 0.05, 3802 samples) ran 910 filters of ~50 ms
RUNS_PER_ITER = 25
#: kernel sub-steps per sample a trial model may take on average (oe's rule)
SUBSTEPS_PER_SAMPLE = 50


class FilterError(Estimator):
    """Filter-error method: maximum likelihood with process and measurement noise.

    Parameters
    ----------
    terms : model terms (any of Eq. (32), ``1`` and ``u`` for a forced record).
    start : estimator that gives the starting coefficients; ``auto`` is ``ftr``
        (or ``ee`` when the terms include the constant ``1``); the others of
        ``ftr, ee, oe, bt`` are tried in turn when a start cannot be computed or
        its search fails.
    max_iter : most Gauss–Newton iterations per start.
    nsub : refine the kernel's sub-steps this many times (1: its own choice).
    trim : ``auto`` (a parameter of the fit, as in oe), ``mean``, ``none`` or a
        number (rad). Ignored (0) when the constant term ``1`` is a term.
    """

    name = "fem"

    def __init__(self, terms: str | tuple[Term, ...] = "chi,chidot,chidot*|chi|",
                 start: str = "auto", max_iter: int = 50, nsub: int = 1,
                 trim: str | float = "auto") -> None:
        self.terms = terms
        self.start = start
        self.max_iter = max_iter
        self.nsub = nsub
        self.trim = trim

    def _preload(self) -> None:
        import scipy.optimize  # noqa: F401  (the starters' solver)

        from .. import dynamics
        from . import _fem_kernel  # noqa: F401  (compiled cache loaded outside the timing)

        dynamics.warm_up()
        _warm_filter()

    def check_settings(self, terms: tuple[Term, ...]) -> None:
        super().check_settings(terms)
        if self.start != "auto" and self.start not in STARTS:
            raise InputError(f"fem: start must be 'auto' or one of {', '.join(STARTS)}, "
                             f"got {self.start!r}")
        count("fem: max_iter", self.max_iter, low=1)
        count("fem: nsub", self.nsub, low=1)

    def _fit(self, record: PreparedRecord, terms: tuple[Term, ...]) -> Identification:
        if not record.is_uniform:
            raise RecordError("fem filters on the sample grid and needs uniform sampling; "
                              "resample the record first")
        if any(t.is_input for t in terms) and record.u is None:
            raise InputError("terms include u but the record has no input column")
        has_const = any(t.is_constant for t in terms)
        fit_trim = not has_const and self.trim == "auto"
        trim, _ = record.trim(self.trim, terms)
        nt = len(terms)
        npar = nt + 2 + int(fit_trim) + 2
        if record.n <= npar:
            raise RecordError(f"record too short for fem: {record.n} samples for {npar} "
                              f"parameters ({nt} coefficients, the initial state"
                              f"{', the trim' if fit_trim else ''} and the two noise "
                              "intensities); give a longer record or fewer terms")
        problem = _Problem(record, terms, fit_trim, trim, self.nsub)
        problem.budget_steps = RUNS_PER_ITER * int(self.max_iter) * (record.n - 1)
        start = self.start if self.start != "auto" else ("ee" if has_const else "ftr")
        starts: list[dict[str, Any]] = []
        best: _Search | None = None
        for method in dict.fromkeys([start, *STARTS]):
            if method == "ftr" and has_const:
                continue  # ftr has no constant term
            try:
                th0, scale, coefs = problem.start(method)
                search = problem.search(th0, scale, int(self.max_iter))
            except (ConvergenceError, RecordError, InputError, np.linalg.LinAlgError,
                    ValueError, FloatingPointError) as exc:
                starts.append({"method": method, "error": str(exc)})
                continue
            starts.append({"method": method, "nll": search.nll, "converged": search.converged,
                           "iterations": search.iterations, "coefficients": coefs})
            if best is None or search.nll < best.nll:
                best = search
                best.start = method
            if best.converged or problem.steps >= problem.budget_steps:
                break
        if best is None:
            raise ConvergenceError("fem: no start could be computed or searched ("
                                   + "; ".join(f"{s['method']}: {s['error']}" for s in starts)
                                   + ")")
        return problem.result(best, starts, self.name)


class _Search:
    """Where one Gauss–Newton search ended."""

    def __init__(self, theta: np.ndarray, nll: float, converged: bool, iterations: int,
                 decrement: float, history: list[dict[str, float]], why: str,
                 scale: np.ndarray, at: tuple | None) -> None:
        self.theta = theta
        self.at = at  # information() at theta when the search ended there (else None)
        self.nll = nll
        self.converged = converged
        self.iterations = iterations
        self.decrement = decrement
        self.history = history
        self.why = why
        self.scale = scale
        self.start = ""


class _Problem:
    """The likelihood of one record and term set: the filter, its sensitivities, the search.

    theta = (D_1..D_n, x0, v0, [trim], q, r).
    """

    def __init__(self, record: PreparedRecord, terms: tuple[Term, ...], fit_trim: bool,
                 trim: float, nsub: int) -> None:
        from .. import dynamics

        self.record = record
        self.terms = terms
        self.nt = len(terms)
        self.fit_trim = fit_trim
        self.trim = float(trim)
        self.t = np.ascontiguousarray(record.t, dtype=float)
        self.y = np.ascontiguousarray(record.chi, dtype=float)
        self.n = self.t.size
        self.u = (np.zeros(self.n) if record.u is None
                  else np.ascontiguousarray(record.u, dtype=float))
        self.E = dynamics.exponents(terms)
        self.xk, self.vk = dynamics._kinks(self.E)
        self.theta_step = dynamics.THETA / max(int(nsub), 1)
        self.budget = SUBSTEPS_PER_SAMPLE * max(int(nsub), 1) * (self.n - 1)
        self.iq = self.nt + 2 + int(fit_trim)  # index of s = (q / q_scale)^(1/4); r follows
        self.msub = np.zeros(max(self.n - 1, 1), dtype=np.int64)
        self.steps = 0  # kernel sub-steps of every filter run so far (the fit's budget)
        self.budget_steps = 0  # set by the estimator: 0 is no budget
        ptp = float(np.ptp(self.y)) or 1.0
        self.r_floor = R_FLOOR * ptp * ptp
        # the scale of q: the intensity that moves chidot by the record's chidot amplitude
        # over one period (the bench's unit, :func:`rockid.bench.grid.process_intensity`)
        omega = float(record.omega0) if record.omega0 > 0 else 1.0
        self.amp_v = 0.5 * ptp * omega
        self.q_scale = self.amp_v ** 2 * omega / (2 * math.pi)
        self.lower = np.full(self.iq + 2, -np.inf)
        self.lower[self.iq] = 0.0
        self.lower[self.iq + 1] = self.r_floor

    # -- the filter -------------------------------------------------------------------
    def split(self, th: np.ndarray) -> tuple[np.ndarray, float, float, float, float, float]:
        nt = self.nt
        trim = float(th[nt + 2]) if self.fit_trim else self.trim
        return (np.ascontiguousarray(th[:nt]), float(th[nt]), float(th[nt + 1]), trim,
                self.q_scale * float(th[self.iq]) ** 4, float(th[self.iq + 1]))

    def run(self, th: np.ndarray, fixed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """(nu, S, corrected states, ok) of the filter at theta."""
        from .. import dynamics
        from ._fem_kernel import ekf

        c, x0, v0, trim, q, r = self.split(th)
        nu = np.empty(self.n)
        S = np.empty(self.n)
        xf = np.empty((self.n, 2))
        ok = ekf(c, self.E, self.t, self.y, self.u, x0, v0, trim, q, r, self.theta_step,
                 dynamics.frequency_bound(self.E, c), self.xk, self.vk, self.msub,
                 bool(fixed), int(self.budget), nu, S, xf)
        self.steps += int(self.msub.sum())
        return nu, S, xf, bool(ok)

    def nll(self, th: np.ndarray, fixed: bool = False) -> tuple[float, np.ndarray, np.ndarray]:
        nu, S, _, ok = self.run(th, fixed)
        if not ok or not (np.all(np.isfinite(nu)) and np.all(S > 0)):
            return math.inf, nu, S
        return 0.5 * float(np.sum(np.log(S) + nu * nu / S)), nu, S

    def sensitivities(self, th: np.ndarray, scale: np.ndarray, nu: np.ndarray,
                      S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(d nu / d theta, d S / d theta), n x p, by forward differences of the filter
        on the nominal run's sub-steps (``self.msub`` as the last nominal run left it)."""
        p = th.size
        J = np.empty((self.n, p))
        G = np.empty((self.n, p))
        for j in range(p):
            h = FD_STEP * scale[j]
            tp = th.copy()
            tp[j] += h
            nu_j, S_j, _, ok = self.run(tp, True)
            if not ok:
                raise ConvergenceError("fem: the filter diverges next to the estimate (a "
                                       "trial model far stiffer than the record)")
            J[:, j] = (nu_j - nu) / h
            G[:, j] = (S_j - S) / h
        return J, G

    # -- the start ----------------------------------------------------------------------
    def start(self, method: str) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
        """(theta0, parameter scales, the starter's coefficients): coefficients from
        ``method``, the initial state fitted to the first two cycles, r from the record's
        noise and q the best of a coarse grid at those coefficients."""
        from . import get_estimator

        record, nt = self.record, self.nt
        starter = get_estimator(method, terms=self.terms)
        if "trim" in starter.get_params() and not any(t.is_constant for t in self.terms):
            starter.set_params(trim=self.trim)
        res = starter.estimate(record)
        coef = np.asarray(res.coefficients, dtype=float)
        if not np.all(np.isfinite(coef)):
            raise ConvergenceError(f"fem: the {method} start is not finite")
        y0 = self.y - (res.trim if self.fit_trim else self.trim)
        trim0 = float(res.trim) if self.fit_trim else self.trim
        sigma = max(float(record.noise), math.sqrt(self.r_floor))
        x0, v0 = float(y0[0]), initial_rate(self.t, y0)
        if not any(t.is_input for t in self.terms):
            # the initial state that makes the start model match the first two cycles
            # (a few ms): from the first samples alone its error shows to the filter as
            # process noise, and a record without any would take the search a long way
            # round (q down from there, 8-10 iterations instead of 3)
            x0, v0 = self._initial_state(coef, trim0, x0, v0)
        th = [*coef, x0, v0]
        if self.fit_trim:
            th.append(trim0)
        th += [0.0, sigma * sigma]
        th = np.asarray(th, dtype=float)
        # the scales: finite-difference steps and the search's units
        se = (np.asarray(res.std_errors, dtype=float) if res.std_errors is not None
              else np.full(nt, np.nan))
        dscale = np.where(np.isfinite(se) & (se > 0), np.maximum(np.abs(coef), se),
                          np.abs(coef))
        dscale = np.where(dscale > 0, dscale, 1e-3 * max(float(np.max(np.abs(coef))), 1e-12))
        xs = max(abs(th[nt]), sigma, 1e-3 * float(np.ptp(self.y)))
        omega = float(record.omega0) if record.omega0 > 0 else 1.0
        scale = [*dscale, xs, max(abs(th[nt + 1]), omega * xs)]
        if self.fit_trim:
            scale.append(max(abs(trim0), sigma))
        scale += [1.0, sigma * sigma]
        scale = np.asarray(scale, dtype=float)
        # q: the best of a coarse grid (the likelihood is one-dimensional and cheap here)
        best = (math.inf, 0.0)
        for s_q in [0.0, *(10.0 ** (k / 4) for k in range(-6, 1))]:
            th[self.iq] = s_q
            value, _, _ = self.nll(th)
            if value < best[0]:
                best = (value, s_q)
        if not math.isfinite(best[0]):
            raise ConvergenceError(f"fem: the filter diverges at the {method} start")
        th[self.iq] = best[1]
        return th, scale, {n: float(v) for n, v in zip(res.names, coef)}

    def _initial_state(self, coef: np.ndarray, trim: float, x0: float,
                       v0: float) -> tuple[float, float]:
        """(x0, v0) of the free model ``coef`` fitted to the record's first two cycles
        (:func:`rockid.dynamics.fit_initial_state`); the given ones when that fails."""
        from ..dynamics import fit_initial_state
        from ..model import RollModel

        omega = float(self.record.omega0)
        m = int(4 * math.pi / omega / self.record.dt) + 1 if omega > 0 else self.n
        m = min(max(m, 20), self.n)
        try:
            with np.errstate(all="ignore"):
                fx, fv = fit_initial_state(RollModel(self.terms, coef, trim), self.t[:m],
                                           self.y[:m])
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            return x0, v0
        return (fx, fv) if math.isfinite(fx) and math.isfinite(fv) else (x0, v0)

    def _whiteness(self, nu: np.ndarray, S: np.ndarray, period: float) -> float:
        """Ljung–Box p of the normalised innovations nu / sqrt(S) over a period of lags."""
        from ..adequacy import ljung_box

        return float(ljung_box(nu / np.sqrt(S), _lags(self.n, period, self.record.dt))[1])

    # -- the search ---------------------------------------------------------------------
    def information(self, th: np.ndarray, scale: np.ndarray
                    ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(L, gradient, information, nu, S) at theta (the nominal run fixes the sub-steps)."""
        value, nu, S = self.nll(th, fixed=False)
        if not math.isfinite(value):
            raise ConvergenceError("fem: the filter diverges at the estimate")
        J, G = self.sensitivities(th, scale, nu, S)
        w = 1.0 / S
        a = 1.0 - nu * nu * w
        grad = J.T @ (nu * w) + 0.5 * G.T @ (a * w)
        info = (J * w[:, None]).T @ J + 0.5 * (G * (w * w)[:, None]).T @ G
        return value, grad, info, nu, S

    def _free(self, th: np.ndarray, grad: np.ndarray, info: np.ndarray) -> np.ndarray:
        """Parameters free to move: not held on a bound the gradient pushes against, and
        q not where the likelihood no longer sees it (then held, and moved to its floor)."""
        bounded = np.isfinite(self.lower)
        on = bounded & (th - self.lower <= 1e-9 * np.maximum(np.abs(self.lower), 1e-300))
        held = on & (grad > 0)
        held[self.iq] |= info[self.iq, self.iq] < Q_NO_INFORMATION
        return ~held

    def step(self, th: np.ndarray, grad: np.ndarray, info: np.ndarray,
             free: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """(Gauss–Newton step, Newton decrement, free set) on the free parameters.

        A bounded parameter the step would carry past its bound is put on the bound
        and held, and the step of the others solved again (a clipped step is no
        longer a descent direction, and the line search would only halve it)."""
        free = free.copy()
        while True:
            idx = np.flatnonzero(free)
            M = info[np.ix_(idx, idx)]
            d = np.sqrt(np.clip(np.diag(M), 1e-300, None))
            Ms = M / np.outer(d, d)  # unit-diagonal: the parameters' units drop out
            gs = grad[idx] / d
            try:
                xs = np.linalg.solve(Ms, gs)
            except np.linalg.LinAlgError:
                xs = np.linalg.lstsq(Ms, gs, rcond=1e-12)[0]
            delta = np.zeros(grad.size)
            delta[idx] = -xs / d
            past = free & np.isfinite(self.lower) & (th + delta < self.lower)
            if not past.any():
                # a held parameter moves to its bound exactly
                held = ~free & np.isfinite(self.lower)
                delta[held] = self.lower[held] - th[held]
                return delta, float(gs @ xs), free
            free &= ~past

    def search(self, th0: np.ndarray, scale: np.ndarray, max_iter: int) -> _Search:
        th = th0.copy()
        history: list[dict[str, float]] = []
        why = f"the search stopped at max_iter = {max_iter} iterations"
        converged = False
        decrement = math.inf
        value = math.inf
        it = 0
        at = None
        while it < max_iter:
            if self.budget_steps and self.steps >= self.budget_steps:
                why = (f"the search stopped at its budget of {RUNS_PER_ITER} x max_iter "
                       "filter runs (counted in kernel sub-steps)")
                break
            it += 1
            at = self.information(th, scale)
            value, grad, info, _, _ = at
            free = self._free(th, grad, info)
            delta, decrement, _ = self.step(th, grad, info, free)
            # s up by at most 1 an iteration (q by (s + 1)^4 q_scale): far from the
            # optimum (a noise-free record's start, r at its floor) the quadratic model
            # can send q up by ten decades, and the search back takes tens of iterations
            delta[self.iq] = min(delta[self.iq], S_STEP)
            history.append({"nll": value, "decrement": decrement,
                            "q": self.q_scale * float(th[self.iq]) ** 4,
                            "r": float(th[self.iq + 1]), "free": int(free.sum())})
            if decrement < DECREMENT_TOL:
                converged = True
                break
            alpha = 1.0
            for _ in range(30):
                trial = np.maximum(th + alpha * delta, self.lower)
                new, _, _ = self.nll(trial)
                if new < value:
                    break
                alpha *= 0.5
            else:
                if decrement < DECREMENT_STALL:
                    converged = True  # L cannot be lowered further in rounding
                else:
                    why = (f"the likelihood could not be lowered along the Gauss–Newton step "
                           f"(Newton decrement {decrement:.3g})")
                break
            if alpha == 1.0 and decrement > EXTRAPOLATE:
                # far from the optimum the information can overstate the curvature (the
                # innovations larger than the filter says; q's effect ~ q^(1/4) near
                # zero): a longer step costs one filter run, an iteration about p + 2
                for _ in range(4):
                    alpha *= 2.0
                    longer = np.maximum(th + alpha * delta, self.lower)
                    further, _, _ = self.nll(longer)
                    if not further < new:
                        break
                    trial, new = longer, further
            if delta[self.iq] < 0 and trial[self.iq] > self.lower[self.iq]:
                # q on its way down may be on its way to nil (a record without process
                # noise: the start's misfit looked like some); q falls by a factor
                # an iteration, so try q = 0 itself (one run)
                floor = trial.copy()
                floor[self.iq] = self.lower[self.iq]
                there, _, _ = self.nll(floor)
                if there < new:
                    trial, new = floor, there
            th = trial
            at = None
            # keep the finite-difference steps in proportion as the estimate moves
            scale[self.iq + 1] = max(th[self.iq + 1], self.r_floor)
        return _Search(th, value, converged, it, decrement, history,
                       "" if converged else why, scale, at)

    # -- the result ---------------------------------------------------------------------
    def result(self, best: _Search, starts: list[dict[str, Any]], name: str) -> Identification:
        th, nt = best.theta, self.nt
        value, grad, info, nu, S = best.at or self.information(th, best.scale)
        free = self._free(th, grad, info)
        idx = np.flatnonzero(free)
        M = info[np.ix_(idx, idx)]
        d = np.sqrt(np.clip(np.diag(M), 1e-300, None))
        try:
            cov_f = np.linalg.inv(M / np.outer(d, d)) / np.outer(d, d)
        except np.linalg.LinAlgError:
            raise ConvergenceError("fem: the information matrix is singular; the terms are "
                                   "not identifiable from this record") from None
        cov = np.zeros((th.size, th.size))
        cov[np.ix_(idx, idx)] = cov_f
        with np.errstate(all="ignore"):
            se = np.sqrt(np.clip(np.diag(cov), 0, None))
        if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(se))):
            raise ConvergenceError("fem: the information matrix is not finite; the model does "
                                   "not describe this record")
        c, x0, v0, trim, q, r = self.split(th)
        warnings: list[str] = []
        trusted = True
        if not best.converged:
            trusted = False
            warnings.append(f"fem: the likelihood optimisation did not converge: {best.why}")
        why = assess([t.name for t in self.terms], cov=cov[:nt, :nt]).warning("fem")
        if why:
            trusted = False
            warnings.append(why)
        names = [t.name for t in self.terms]
        if "chi" in names and self.record.oscillates and c[names.index("chi")] >= 0:
            trusted = False
            warnings.append(f"fem: the stiffness chi = {c[names.index('chi')]:+.4g} is not "
                            "restoring, yet the record oscillates: the fit has run off; try "
                            "another start or fewer terms")
        nis = float(np.mean(nu * nu / S))
        if nis > NIS_LIMIT:
            trusted = False
            warnings.append(f"fem: the innovations are {math.sqrt(nis):.2g}x the spread the "
                            "filter predicts for them: the model misses the record (a missing "
                            "term); try --terms auto")
        period = 2 * math.pi / self.record.omega0 if self.record.omega0 > 0 else math.nan
        noise_free = r <= 1.01 * self.r_floor  # innovations below 1e-6 of the record's range
        white_p = self._whiteness(nu, S, period)
        if not noise_free and white_p < WHITENESS_P:
            trusted = False
            warnings.append(f"fem: the innovations are not white over a period of lags "
                            f"(Ljung-Box p = {white_p:.2g}): the model misses a term (the "
                            "filter takes the misfit for process noise) or the noise is "
                            "coloured; try --terms auto")
        share = math.sqrt(q * period) / self.amp_v if self.amp_v > 0 else math.nan
        q_zero = q <= Q_ZERO * self.q_scale
        if q_zero:
            warnings.append(f"fem: the estimated process noise is nil (q = {q:.2g} rad^2/s^3, "
                            "under 1e-6 of the cycle's scale): the record shows no process "
                            "noise, and oe is the estimator for it (the same likelihood with "
                            "q = 0: this result is oe's fit)")
        elif share > Q_DOMINANT:
            trusted = False
            warnings.append(f"fem: the process noise alone moves chidot by {share:.2g}x the "
                            "record's chidot amplitude over one period: the noise, not the "
                            "model, carries the motion")
        fitted = self.y - nu
        diag = {"nll": value + 0.5 * self.n * math.log(2 * math.pi),
                "iterations": best.iterations, "converged": best.converged,
                "newton_decrement": best.decrement, "history": best.history,
                "n_samples": self.n, "process_intensity": 0.0 if q_zero else q,
                "q_se": 4 * self.q_scale * float(th[self.iq]) ** 3 * float(se[self.iq]),
                "r": r, "r_se": float(se[self.iq + 1]), "sigma_measurement": math.sqrt(r),
                "process_noise": ("none (q nil): the output-error fit" if q_zero
                                  else f"q = {q:.4g} rad^2/s^3: over one period it alone moves "
                                  f"chidot by {share:.3g} of the record's chidot amplitude"),
                "q_over_scale": q / self.q_scale, "noise_free": noise_free,
                "normalised_innovation_ms": nis, "innovation_whiteness_p": white_p,
                "x0": x0, "v0": v0, "x0_se": float(se[nt]), "v0_se": float(se[nt + 1]),
                "trim_estimated": self.fit_trim,
                "trim_se": float(se[nt + 2]) if self.fit_trim else 0.0,
                "start": {"method": best.start,
                          "coefficients": next(s["coefficients"] for s in starts
                                               if s["method"] == best.start)},
                "starts": starts,
                "sensitivities": "forward finite differences of the whole filter "
                                 f"(step {FD_STEP:g} of each parameter's scale)"}
        return Identification(name, self.terms, c, std_errors=se[:nt], cov=cov[:nt, :nt],
                              trim=trim, diagnostics=diag, warnings=warnings, trusted=trusted,
                              nobs=self.n, resid=nu, fittedvalues=fitted,
                              resid_index=self.t, noise_std=math.sqrt(r),
                              resid_kind="chi (rad): the innovations, the record minus the "
                              "filter's one-step prediction",
                              bse_kind="Cramér–Rao from the innovations' information "
                              "(filter-error method: process and measurement noise)")


def _lags(n: int, period: float, dt: float) -> int:
    """Ljung–Box lags for the innovations: one period of the oscillation (a missing
    term's misfit repeats with the cycle), at least 10 and at most n / 5."""
    per = int(round(period / dt)) if math.isfinite(period) and dt > 0 else 10
    return max(10, min(per, n // 5))


def _warm_filter() -> None:
    """Compile (or load the cached build of) the filter, outside any timed fit."""
    from .. import dynamics
    from ._fem_kernel import ekf

    E = np.array([[1, 0, 0, 0, 0], [0, 1, 1, 0, 0]], dtype=np.int64)
    c = np.array([-1.0, -0.1])
    t = np.linspace(0.0, 0.1, 3)
    z = np.zeros(3)
    ekf(c, E, t, z, z, 0.1, 0.0, 0.0, 0.1, 0.01, dynamics.THETA, 1.0, True, False,
        np.zeros(2, dtype=np.int64), False, 0, np.empty(3), np.empty(3), np.empty((3, 2)))
