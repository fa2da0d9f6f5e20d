"""Output error: coefficients and initial state that make the simulated chi match the record.

The model is simulated on the sample grid with its parameter sensitivities by
the one compiled kernel (:mod:`rockid.dynamics`); scipy's ``least_squares`` (Levenberg–
Marquardt, or trust-region reflective when bounds are set) fits theta =
(coefficients, x0, v0). A whole-record fit from a rough start is trapped by
phase drift (findings §5). From a good start (``ftr``, near the Cramér–Rao
bound) the whole record is fitted at once; where that leaves a residual well
above the noise level (a trapped fit), or when asked (``start_window`` a
number), the fit window grows instead: the first ``start_window`` seconds, then
x ``growth`` per stage, each stage warm-started from the last. The fit with the
lower whole-record cost is kept.

Standard errors are Cramér–Rao, s^2 (S'S)^-1 from the sensitivities S at the
solution; ``covariance="coloured"`` applies the coloured-residual correction
(S'S)^-1 S' R_vv S (S'S)^-1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..checks import count
from ..drift import demodulated_drift, drift_message
from ..errors import ConvergenceError, InputError, RecordError
from ..identifiability import assess
from ..prepare import PreparedRecord
from ..signal import initial_rate
from ..terms import Term
from ..uncertainty import coloured_covariance
from .base import Estimator, Identification, JointPart

__all__ = ["OutputError"]


class OutputError(Estimator):
    """Output-error (simulation) fit with a growing window.

    Parameters
    ----------
    terms : model terms (``u`` allowed for forced records; ``1`` allowed).
    start : estimator that gives the starting coefficients; ``auto`` is ``ftr``
        (weighted Fourier-transform regression, the closest to the optimum)
        unless the terms include the constant ``1``, then ``ee``.
    start_window : ``auto`` (whole record first, growing window as fallback)
        or the first window of a growing-window fit, s; ``growth`` the
        factor per stage.
    sign_bounds : keep each damping-like coefficient (odd in chidot) on the
        sign of its starting value.
    covariance : ``white`` (Cramér–Rao), ``coloured`` (Morelli & Klein
        correction), or ``auto``: coloured when the residuals' lag-1
        autocorrelation is beyond 3 / sqrt(N), white otherwise.
    nsub : refine the kernel's sub-steps this many times (1: its own choice, from
        the model's fastest frequency, ~1e-10 rad; more only to check that).
    trim : ``auto``, ``mean``, ``none`` or a number (rad); the model is fitted
        to chi - trim. Ignored (0) when the constant term ``1`` is a term.
    input_hold : how a forced record's input is reconstructed between its
        samples in the simulation: ``linear`` (first-order hold) or
        ``bandlimited`` (band-limited interpolation, then first-order hold on a
        finer grid; for a measured input with content up to a good part of the
        Nyquist frequency, where the straight line is a low-pass of gain
        sinc^2(f / fs): see :mod:`rockid.dynamics`). Simulate the fitted model
        with the same hold (``model.simulate(..., input_hold=...)``).
    """

    name = "oe"

    def __init__(self, terms: str | tuple[Term, ...] = "chi,chidot,chidot*|chi|",
                 start: str = "auto", start_window: float | str = "auto",
                 growth: float = 1.35,
                 sign_bounds: bool = False, covariance: str = "auto", nsub: int = 1,
                 max_nfev: int = 100, trim: str | float = "auto",
                 input_hold: str = "linear") -> None:
        self.terms = terms
        self.start = start
        self.start_window = start_window
        self.growth = growth
        self.sign_bounds = sign_bounds
        self.covariance = covariance
        self.nsub = nsub
        self.max_nfev = max_nfev
        self.trim = trim
        self.input_hold = input_hold

    def _preload(self) -> None:
        import scipy.optimize  # noqa: F401

        from .. import dynamics

        dynamics.warm_up()  # compile (or load the cached build) outside the timed fit

    def check_settings(self, terms: tuple[Term, ...]) -> None:
        super().check_settings(terms)
        if self.covariance not in ("white", "coloured", "auto"):
            raise InputError("oe: covariance must be 'white', 'coloured' or 'auto'")
        if self.growth <= 1.0:
            raise InputError("oe: growth must be larger than 1")
        from ..dynamics import INPUT_HOLDS

        if self.input_hold not in INPUT_HOLDS:
            raise InputError(f"oe: input_hold must be one of {', '.join(INPUT_HOLDS)}")
        count("oe: max_nfev", self.max_nfev, low=1)
        count("oe: nsub", self.nsub, low=1)

    def _fit(self, record: PreparedRecord, terms: tuple[Term, ...]) -> Identification:
        from scipy.optimize import least_squares

        from .. import dynamics
        from . import get_estimator

        if not record.is_uniform:
            raise RecordError("oe integrates on the sample grid and needs uniform sampling; "
                              "resample the record first")
        if any(t.is_input for t in terms) and record.u is None:
            raise InputError("terms include u but the record has no input column")
        has_const = any(t.is_constant for t in terms)
        # trim "auto" is a parameter of the fit (chi = x + trim), not fixed before it:
        # an envelope mid-line is offset by even terms (bodyrock34: 28 % off when fixed)
        fit_trim = not has_const and self.trim == "auto"
        trim, trim_se = record.trim(self.trim, terms)
        chi = np.asarray(record.chi, dtype=float)
        n = record.n
        dt = record.dt
        u = np.zeros(n) if record.u is None else np.asarray(record.u, dtype=float)
        hold = self.input_hold if record.u is not None else "linear"
        E = dynamics.exponents(terms)
        theta_step = dynamics.THETA / max(int(self.nsub), 1)
        substep_budget = SUBSTEPS_PER_SAMPLE * max(int(self.nsub), 1)
        nt = len(terms)
        npar = nt + 2 + int(fit_trim)
        if n <= npar:
            # least squares needs more residuals than unknowns (scipy's 'lm' refuses)
            raise RecordError(f"record too short for oe: {n} samples for {npar} parameters "
                              f"({nt} coefficients, the initial state"
                              f"{' and the trim' if fit_trim else ''}); give a longer record "
                              "or fewer terms")
        sigma = record.noise  # of chi: 8th differences do not see the trim

        start = self.start
        if start == "auto":
            start = "ee" if has_const else "ftr"

        def start_theta(method: str) -> tuple[np.ndarray, Identification]:
            starter = get_estimator(method, terms=terms)
            if "trim" in starter.get_params() and not has_const:
                starter.set_params(trim=trim)
            # the same prepared record; only the coefficients are used, so no adequacy check
            res = starter.estimate(record)
            y0 = chi - trim
            th = [*res.coefficients, y0[0], initial_rate(record.t, y0)]
            return np.asarray(th + ([trim] if fit_trim else []), dtype=float), res

        lower = np.full(npar, -np.inf)
        upper = np.full(npar, np.inf)
        cache: dict[str, Any] = {"key": None, "runs": 0}
        # simulations for the whole fit (every start and stage): past it the growing
        # window jumps to the whole record and no further start is tried, so a record
        # no start fits (noise, a sweep) costs ~10 fits, not 4 starts x 18 stages x 100
        run_budget = RUNS_PER_NFEV * max(int(self.max_nfev), 1)

        def simulate(th: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
            key = (th.tobytes(), m)
            if cache["key"] != key:
                # a trial model far stiffer than the sampling is a wild step, not a
                # fit: its run stops at the budget (diverged) instead of taking minutes
                traj = dynamics.simulate(E, th[:nt], record.t[:m], float(th[nt]),
                                         float(th[nt + 1]), u[:m], sensitivities=True,
                                         theta=theta_step,
                                         max_substeps=substep_budget * max(m - 1, 1),
                                         input_hold=hold)
                S = traj.S
                if fit_trim:  # d(x + trim)/d trim = 1
                    S = np.column_stack((S, np.ones(m)))
                off = float(th[nt + 2]) if fit_trim else trim
                # xs is chi: trim included; vs its rate (the drift test's demodulation)
                cache.update(key=key, xs=traj.x + off, vs=traj.v, S=S)
                cache["runs"] += 1
            return cache["xs"], cache["S"]

        def fun(th: np.ndarray, m: int) -> np.ndarray:
            xs, _ = simulate(th, m)
            r = xs - chi[:m]
            return np.where(np.isfinite(r), r, 1e3 * float(np.ptp(chi)))

        def jac(th: np.ndarray, m: int) -> np.ndarray:
            _, S = simulate(th, m)
            return np.where(np.isfinite(S), S, 0.0)

        def solve(th0: np.ndarray, m: int, bounded: bool):
            if bounded:
                th0 = np.clip(th0, lower + 1e-12 * (lower != -np.inf), upper)
            # x_scale="jac" and relative tolerances make the fit scale-free: a model in
            # nondimensional time (coefficients ~0.01) converges as tightly as delta80
            return least_squares(fun, th0, jac=jac, args=(m,),
                                 method="trf" if bounded else "lm",
                                 bounds=(lower, upper) if bounded else (-np.inf, np.inf),
                                 x_scale="jac", max_nfev=self.max_nfev, xtol=1e-12, ftol=1e-12,
                                 gtol=1e-12)

        def stage(sol: Any, m: int) -> dict[str, Any]:
            return {"window_s": (m - 1) * dt, "nfev": int(sol.nfev),
                    "rms": float(np.sqrt(np.mean(sol.fun**2))), "status": int(sol.status)}

        def growing(th: np.ndarray, win: float, bounded: bool):
            stages = []
            while True:
                # at least one sample more than unknowns (a window of 2 s is a handful of
                # samples on a record in ms read as s, none in ns)
                m = min(n, max(int(round(win / dt)) + 1, npar + 1))
                if cache["runs"] >= run_budget:
                    m = n
                sol = solve(th, m, bounded)
                th = sol.x
                stages.append(stage(sol, m))
                if m == n:
                    return sol, stages
                win *= self.growth

        # a fit well above the noise is trapped (phase drift) or mis-started
        trapped_rms = 1.5 * sigma + 1e-4 * float(np.ptp(chi))

        def attempts(th0: np.ndarray, method: str) -> list:
            bounded = False
            if self.sign_bounds:
                lower[:] = -np.inf
                upper[:] = np.inf
                for k, term in enumerate(terms):
                    if term.q % 2 == 1 or term.s % 2 == 1:  # odd in chidot: damping-like
                        if th0[k] > 0:
                            lower[k] = 0.0
                        elif th0[k] < 0:
                            upper[k] = 0.0
                bounded = bool(np.isfinite(lower).any() or np.isfinite(upper).any())
            out = []
            if self.start_window == "auto":
                sol = solve(th0, n, bounded)
                out.append((sol, [stage(sol, n)], bounded, method))
                if out[0][1][0]["rms"] > trapped_rms:
                    out.append((*growing(th0, min(2.0, record.duration), bounded), bounded,
                                method))
            else:
                if not isinstance(self.start_window, (int, float)) or self.start_window <= 0:
                    raise InputError("oe: start_window must be 'auto' or a positive number of s")
                out.append((*growing(th0, min(float(self.start_window), record.duration),
                                     bounded), bounded, method))
            return out

        def score(tr: tuple) -> float:
            sol = tr[0]
            return (float(sol.cost) if sol.status > 0 and np.all(np.isfinite(sol.x))
                    else np.inf)

        # several starts, kept only if they lower the cost; the extra starts run only
        # when the first start fails or leaves a fit well above the noise (cheap otherwise)
        tries: list = []
        starts: list[dict[str, Any]] = []
        for method in dict.fromkeys([start, "ftr", "ee", "bt"]):
            if method == "ftr" and has_const:
                continue  # ftr has no constant term
            if tries and score(min(tries, key=score)) < np.inf:
                best = min(tries, key=score)[0]
                if np.sqrt(2 * best.cost / n) <= trapped_rms:
                    break
            if cache["runs"] >= run_budget:
                break
            try:
                th0, res0 = start_theta(method)
                new = attempts(th0, method)
            except (ConvergenceError, RecordError, InputError, np.linalg.LinAlgError,
                    ValueError, FloatingPointError) as exc:
                starts.append({"method": method, "error": str(exc)})
                continue
            before = score(min(tries, key=score)) if tries else np.inf
            tries.extend(new)
            starts.append({"method": method, "cost": min(score(tr) for tr in new),
                           "improved": min(score(tr) for tr in new) < before,
                           "coefficients": dict(zip(res0.names, map(float, res0.coefficients)))})
        if not tries:
            raise ConvergenceError("oe: no start could be computed ("
                                   + "; ".join(f"{s['method']}: {s['error']}" for s in starts)
                                   + ")")
        won = min(range(len(tries)), key=lambda i: score(tries[i]))
        sol, stages, bounded, won_start = tries[won]
        theta = sol.x
        nfev = sum(st["nfev"] for _, sts, _, _ in tries for st in sts)
        if sol.status <= 0 or not np.all(np.isfinite(theta)):
            raise ConvergenceError(f"oe: least squares did not converge ({sol.message})")
        xs, S = simulate(theta, n)
        vs = cache["vs"]
        resid = chi - xs
        if not np.all(np.isfinite(resid)):
            raise ConvergenceError("oe: the fitted model diverges on the record")
        if fit_trim:
            trim = float(theta[nt + 2])
        dof = max(n - theta.size, 1)
        s2 = float(resid @ resid) / dof
        info = S.T @ S
        try:
            cov_white = s2 * np.linalg.inv(info)
        except np.linalg.LinAlgError:
            raise ConvergenceError("oe: the sensitivity matrix is singular; the terms are not "
                                   "identifiable from this record") from None
        r1 = float(resid[:-1] @ resid[1:] / max(resid @ resid, 1e-300))
        covariance = self.covariance
        if covariance == "auto":
            covariance = "coloured" if abs(r1) > 3 / math.sqrt(n) else "white"
        with np.errstate(all="ignore"):
            cov = coloured_covariance(S, resid) if covariance == "coloured" else cov_white
        with np.errstate(all="ignore"):
            se = np.sqrt(np.clip(np.diag(cov), 0, None))
        warnings, trusted = self._judge(terms, cov, se, cov_white, sol.status, joint=False)
        if fit_trim:
            trim_se = float(se[nt + 2])
        if bounded and np.any(np.isclose(theta, lower) | np.isclose(theta, upper)):
            warnings.append("oe: a coefficient sits on its sign bound")
            trusted = False
        rms = float(np.sqrt(np.mean(resid**2)))
        if cache["runs"] >= run_budget and rms > trapped_rms:
            warnings.append(f"oe: the search stopped at its budget of {run_budget} simulations "
                            f"({RUNS_PER_NFEV} x max_nfev) with the residual {rms:.3g} still "
                            f"above the noise level {sigma:.3g}: no start fits this record; "
                            "check that it is a free oscillation, or try fewer terms")
            trusted = False
        hold_loss = None
        if record.u is not None and any(t.is_input for t in terms):
            from ..signal import linear_hold_loss

            hold_loss = linear_hold_loss(u)
            if hold == "linear" and hold_loss > HOLD_LOSS_WARN:
                # a warning, not distrust: an input that really is linear between its
                # samples (a simulated record, a first-order-hold actuator) is exact here
                warnings.append(f"oe: the input has content near the Nyquist frequency: the "
                                f"straight line between its samples misses {100 * hold_loss:.0f}"
                                " % of it (rms), which biases the input gain; if the input is "
                                "band-limited (a measured signal), fit with "
                                "input_hold='bandlimited'")
        for why in misfit_reasons(terms, theta[:nt], record, rms, sigma):
            warnings.append(why)
            trusted = False
        drift = None
        if sigma > INTEGRATOR_FLOOR * float(np.ptp(chi)) and record.omega0 > 0:
            # one free run fitted to the whole record: does its residual drift (process
            # noise), which the sensor-noise standard errors do not know?
            test = demodulated_drift(resid, S, xs - trim, vs,
                                     int(round(math.pi / record.omega0 / dt)))
            if test is not None:
                drift = test.as_dict()
                if test.drifts:
                    trusted = False
                    warnings.append(drift_message("oe", test))
        diag = {"stages": stages, "nfev": nfev, "n_samples": n, "attempts": len(tries),
                "rms": rms, "sigma_est": math.sqrt(s2),
                "x0": float(theta[nt]), "v0": float(theta[nt + 1]),
                "x0_se": float(se[nt]), "v0_se": float(se[nt + 1]),
                "trim_estimated": fit_trim, "trim_se": float(trim_se),
                "residual_lag1_autocorrelation": r1,
                "start": {"method": won_start,
                          "coefficients": next(s["coefficients"] for s in starts
                                               if s["method"] == won_start)},
                "starts": starts,
                "std_errors_white": {t.name: float(s) for t, s in
                                     zip(terms, np.sqrt(np.diag(cov_white)[:nt]))},
                "covariance": covariance, "input_hold": hold,
                "linear_hold_loss": hold_loss, "drift": drift}
        return Identification(self.name, terms, theta[:nt], std_errors=se[:nt],
                              cov=cov[:nt, :nt], trim=trim, diagnostics=diag, warnings=warnings,
                              trusted=trusted, nobs=n, resid=resid, fittedvalues=xs,
                              resid_index=record.t,
                              resid_kind="chi (rad): the record minus the simulated output",
                              bse_kind="Cramér–Rao from the output sensitivities"
                              + (", coloured-residual corrected" if covariance == "coloured"
                                 else ""))


    def _fit_records(self, prepared: list[PreparedRecord], terms: tuple[Term, ...],
                     labels: list[str]) -> tuple[Identification, list[JointPart]]:
        """One least-squares fit over every record: the coefficients shared, each record's
        initial state (and trim, ``trim="auto"``) its own, its residuals weighted by its
        own noise estimate.

        The start is the median, term by term, of each record's own oe fit (so one
        record of another model is outvoted, and the single-record fit's escapes
        from phase-drift traps serve here too); where the joint fit from there
        leaves a record well above its noise, each record's own coefficients are
        tried as starts too, and the lowest cost kept. Standard errors come from
        the stacked weighted sensitivities, s^2 (J'J)^-1, or coloured-residual
        corrected with each record's own middle J_k' R_k J_k summed.
        """
        from scipy.optimize import least_squares

        from .. import dynamics
        from ..uncertainty import coloured_middle

        for label, rec in zip(labels, prepared):
            if not rec.is_uniform:
                raise RecordError(f"{label}: oe needs uniform sampling; resample the record")
            if any(t.is_input for t in terms) and rec.u is None:
                raise InputError(f"{label}: terms include u but the record has no input column")
        nt = len(terms)
        fit_trim = self.trim == "auto"  # the constant term is refused for several records
        per = 2 + int(fit_trim)
        E = dynamics.exponents(terms)
        theta_step = dynamics.THETA / max(int(self.nsub), 1)
        budget = SUBSTEPS_PER_SAMPLE * max(int(self.nsub), 1)
        # each record's own fit: the start, and what the joint fit is compared with
        own = [self._own_fit(rec, terms) for rec in prepared]
        if all(o is None for o in own):
            raise ConvergenceError("oe: no record could be fitted alone to start the joint "
                                   "fit; fit each record alone to see why")
        coefs = np.array([o.coefficients for o in own if o is not None])
        fixed_trims = [rec.trim(self.trim, terms)[0] for rec in prepared]
        nuis = []
        for rec, o, tr in zip(prepared, own, fixed_trims):
            if o is not None:
                nuis.append([o.diagnostics["x0"], o.diagnostics["v0"]]
                            + ([o.trim] if fit_trim else []))
            else:
                y0 = rec.chi - tr
                nuis.append([y0[0], initial_rate(rec.t, y0)] + ([tr] if fit_trim else []))
        scale = [max(float(rec.noise), 1e-6 * float(np.ptp(rec.chi))) for rec in prepared]
        holds = [self.input_hold if rec.u is not None else "linear" for rec in prepared]
        cache: dict[str, Any] = {"key": None}

        def simulate(th: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
            key = th.tobytes()
            if cache["key"] != key:
                xs, vs, rows = [], [], []
                for k, rec in enumerate(prepared):
                    a = nt + k * per
                    u = None if rec.u is None else np.asarray(rec.u, dtype=float)
                    traj = dynamics.simulate(E, th[:nt], rec.t, float(th[a]), float(th[a + 1]),
                                             u, sensitivities=True, theta=theta_step,
                                             max_substeps=budget * max(rec.n - 1, 1),
                                             input_hold=holds[k])
                    off = float(th[a + 2]) if fit_trim else fixed_trims[k]
                    xs.append(traj.x + off)
                    vs.append(traj.v)
                    J = np.zeros((rec.n, th.size))
                    J[:, :nt] = traj.S[:, :nt]
                    J[:, a:a + 2] = traj.S[:, nt:nt + 2]
                    if fit_trim:
                        J[:, a + 2] = 1.0
                    rows.append(J / scale[k])
                cache.update(key=key, xs=xs, vs=vs, J=np.vstack(rows))
            return cache["xs"], cache["J"]

        def fun(th: np.ndarray) -> np.ndarray:
            xs, _ = simulate(th)
            r = np.concatenate([(x - rec.chi) / sc for x, rec, sc in zip(xs, prepared, scale)])
            return np.where(np.isfinite(r), r, 1e3 * max(float(np.ptp(rec.chi)) / sc
                                                         for rec, sc in zip(prepared, scale)))

        def jac(th: np.ndarray) -> np.ndarray:
            _, J = simulate(th)
            return np.where(np.isfinite(J), J, 0.0)

        def solve(c0: np.ndarray) -> Any:
            th0 = np.concatenate([c0, np.ravel(nuis)])
            return least_squares(fun, th0, jac=jac, method="lm", x_scale="jac",
                                 max_nfev=self.max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12)

        def record_rms(sol: Any) -> list[float]:
            r = sol.fun
            out, at = [], 0
            for rec, sc in zip(prepared, scale):
                out.append(float(np.sqrt(np.mean(r[at:at + rec.n] ** 2))) * sc)
                at += rec.n
            return out

        def trapped(sol: Any) -> bool:
            return any(rms > 1.5 * sc + 1e-4 * float(np.ptp(rec.chi))
                       for rms, rec, sc in zip(record_rms(sol), prepared, scale))

        sols = [solve(np.median(coefs, axis=0))]
        if trapped(sols[0]) or sols[0].status <= 0:
            sols.extend(solve(c) for c in coefs)
        # a solve stopped at max_nfev is kept (untrusted, below): records of different
        # models make a long walk, and the records' judge must still see where it ended
        ok = [sl for sl in sols if sl.status >= 0 and np.all(np.isfinite(sl.x))]
        if not ok:
            raise ConvergenceError(f"oe: the joint least squares did not converge "
                                   f"({sols[0].message})")
        sol = min(ok, key=lambda sl: (sl.status == 0, float(sl.cost)))
        theta = sol.x
        xs, J = simulate(theta)
        vs = cache["vs"]
        rw = -fun(theta)  # weighted: (record - model) / its noise
        if not np.all(np.isfinite(rw)):
            raise ConvergenceError("oe: the jointly fitted model diverges on a record")
        ntot = rw.size
        dof = max(ntot - theta.size, 1)
        s2 = float(rw @ rw) / dof
        try:
            inv = np.linalg.inv(J.T @ J)
        except np.linalg.LinAlgError:
            raise ConvergenceError("oe: the sensitivity matrix is singular; the terms are not "
                                   "identifiable from these records") from None
        cov_white = s2 * inv
        rows, at = [], 0
        for rec in prepared:
            rows.append(slice(at, at + rec.n))
            at += rec.n
        lag1 = [float(rw[b][:-1] @ rw[b][1:] / max(rw[b] @ rw[b], 1e-300)) for b in rows]
        covariance = self.covariance
        if covariance == "auto":
            covariance = ("coloured" if any(abs(r1) > 3 / math.sqrt(rec.n)
                                            for r1, rec in zip(lag1, prepared)) else "white")
        with np.errstate(all="ignore"):
            cov = (inv @ sum(coloured_middle(J[b], rw[b]) for b in rows) @ inv
                   if covariance == "coloured" else cov_white)
            se = np.sqrt(np.clip(np.diag(cov), 0, None))
        warnings, trusted = self._judge(terms, cov, se, cov_white, sol.status, joint=True)
        parts, per_record = [], []
        for k, (label, rec) in enumerate(zip(labels, prepared)):
            a = nt + k * per
            resid = rec.chi - xs[k]
            trim = float(theta[a + 2]) if fit_trim else fixed_trims[k]
            rms = float(np.sqrt(np.mean(resid**2)))
            for why in misfit_reasons(terms, theta[:nt], rec, rms, float(rec.noise)):
                warnings.append(f"{label}: {why}")
                trusted = False
            parts.append(JointPart(trim=trim, x0=float(theta[a]), v0=float(theta[a + 1]),
                                   resid_chi=resid))
            per_record.append({"label": label, "x0": float(theta[a]), "v0": float(theta[a + 1]),
                               "x0_se": float(se[a]), "v0_se": float(se[a + 1]),
                               "trim": trim, "trim_se": float(se[a + 2]) if fit_trim else 0.0,
                               "rms": rms, "residual_lag1_autocorrelation": lag1[k],
                               "own_fit": None if own[k] is None else
                               dict(zip(own[k].names, map(float, own[k].coefficients)))})
        drift = None
        if all(rec.noise > INTEGRATOR_FLOOR * float(np.ptp(rec.chi)) and rec.omega0 > 0
               for rec in prepared):
            # the single-record test on every record's weighted residual at once, G the
            # joint Jacobian's rows (the shared coefficients absorb from all records)
            test = demodulated_drift([rw[b] for b in rows], [J[b] for b in rows],
                                     [x - p.trim for x, p in zip(xs, parts)], vs,
                                     [int(round(math.pi / rec.omega0 / rec.dt))
                                      for rec in prepared], labels=list(labels))
            if test is not None:
                drift = test.as_dict()
                if test.drifts:
                    trusted = False
                    warnings.append(drift_message("oe", test))
        resid_all = np.concatenate([p.resid_chi for p in parts])
        diag = {"nfev": int(sum(sl.nfev for sl in sols)), "attempts": len(sols),
                "n_samples": int(ntot), "records": per_record, "trim_estimated": fit_trim,
                "sigma_est_over_noise": math.sqrt(s2), "covariance": covariance,
                "input_hold": holds[0], "start": "median of the records' own oe fits",
                "drift": drift,
                "std_errors_white": {t.name: float(v) for t, v in
                                     zip(terms, np.sqrt(np.diag(cov_white)[:nt]))}}
        res = Identification(self.name, terms, theta[:nt], std_errors=se[:nt],
                             cov=cov[:nt, :nt], trim=parts[0].trim, diagnostics=diag,
                             warnings=warnings, trusted=trusted, nobs=int(ntot),
                             resid=resid_all, fittedvalues=np.concatenate(xs),
                             resid_index=np.concatenate([rec.t for rec in prepared]),
                             resid_kind="chi (rad): each record minus its simulated output, "
                             "the records in turn",
                             bse_kind=f"Cramér–Rao from the output sensitivities of "
                             f"{len(prepared)} records, each weighted by its noise"
                             + (", coloured-residual corrected" if covariance == "coloured"
                                else ""))
        return res, parts

    def _judge(self, terms: tuple[Term, ...], cov: np.ndarray, se: np.ndarray,
               cov_white: np.ndarray, status: int, *, joint: bool) -> tuple[list[str], bool]:
        """The verdict shared by one record's fit and several records' (``joint``):
        (warnings, trusted) from the solve's status and the coefficients' covariance.

        A covariance that is not finite (sensitivities overflowing on a wildly wrong
        model) is refused: coefficients without a usable covariance are no answer. A
        solve stopped at max_nfev, or two terms confounded by the one identifiability
        rule (on the white covariance, whatever ``covariance`` reports), is untrusted.
        """
        nt = len(terms)
        fit, where = ("the joint fit's", "these records") if joint else ("the fit's",
                                                                        "this record")
        if not (np.all(np.isfinite(cov)) and np.all(np.isfinite(se))):
            raise ConvergenceError(f"oe: {fit} covariance is not finite (the output "
                                   "sensitivities overflow); the model does not describe "
                                   f"{where}")
        warnings: list[str] = []
        trusted = True
        if status == 0:
            trusted = False
            warnings.append(f"oe: the joint fit stopped at max_nfev={self.max_nfev} "
                            "evaluations without converging")
        why = assess([t.name for t in terms], cov=cov_white[:nt, :nt]).warning("oe", where)
        if why:
            trusted = False
            warnings.append(why)
        return warnings, trusted


#: simulations a whole fit may run, in units of max_nfev (one least-squares solve's cap):
#: a fit that converges takes one or two solves, a trapped one that the growing window
#: frees about ten stages of a few dozen runs each
RUNS_PER_NFEV = 10

#: most kernel sub-steps per sample (times ``nsub``) a trial model may take. A model that
#: the record resolves moves less than pi rad of its fastest frequency rho per sample
#: (rho dt < pi: ceil(pi / THETA) = 21 sub-steps); one needing more than 50 on average
#: is a trial step gone wild (a stiff cubic damping, say), stopped as diverged
SUBSTEPS_PER_SAMPLE = 50

#: the rms share of the input the linear hold may miss (rockid.signal.linear_hold_loss)
#: before oe warns. A multisine to 0.025 fs loses 0.4 %; one to 0.32 fs loses 14 % and
#: its input gain comes out 8.5 % low (28 standard errors at 0.005 rad of noise)
HOLD_LOSS_WARN = 0.02

#: the simulation's own accuracy, as a share of the record's range: a noise level below
#: it is a noise-free record, whose residual is the integrator's (smooth: no drift test)
INTEGRATOR_FLOOR = 1e-6

#: residual rms beyond this many times the record's (white, 8th-difference) noise level
#: is a misfit. Measured on delta80 growth records, noise 1 % of the amplitude, correct
#: terms: white 0.93-0.98, AR(1) phi 0.9 3.4-4.1, phi 0.97 5.5-8.1 (phi 0.99: 8.7-13.9,
#: beyond this rule); a missing cubic term (D4 = -60) gives 13.7 at 0.01 rad, 27 at 0.005
MISFIT_FACTOR = 12.0


def misfit_reasons(terms: tuple[Term, ...], coefs: np.ndarray, record: PreparedRecord,
                   rms: float, sigma: float) -> list[str]:
    """Why an oe result must not be trusted, whatever its cost says (empty: no reason)."""
    why = []
    names = [t.name for t in terms]
    if "chi" in names and record.oscillates and coefs[names.index("chi")] >= 0:
        # an oscillation about the trim needs a restoring moment: D1 >= 0 is a fit that
        # has run off (the trap: chi^3 = -163978 with positive stiffness)
        why.append(f"oe: the stiffness chi = {coefs[names.index('chi')]:+.4g} is not "
                   "restoring, yet the record oscillates: the fit has run off; try another "
                   "start or fewer terms")
    floor = INTEGRATOR_FLOOR * float(np.ptp(record.chi))  # noise-free records
    if rms > MISFIT_FACTOR * max(sigma, floor):
        why.append(f"oe: the residual rms {rms:.3g} is {rms / max(sigma, floor):.0f}x the "
                   f"noise level {sigma:.3g}: the model misses the record (a missing term, "
                   "or a fit trapped by phase drift); try --terms auto")
    return why
