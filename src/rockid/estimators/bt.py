"""The B–T frequency-domain optimal estimator of Tan & Lan.

Steps (the paper's summary, items 1–7):

1. fit window from the first to the last refined extremum (no extrapolation);
2–4. amplitude A(t), its rate Adot and the phase theta(t), omega = thetadot,
   each from one spline through the extrema (:mod:`rockid.signal`);
5. C1 = -omega_d^2, C2 = 2 Adot/A; with these the optimality equations
   (28)–(29) are solved exactly by a = A, mu = Adot/A, f = 0 (findings §1), so
   F = C1 q + C2 q' in closed form. For any other C1, C2 (constants, arrays,
   callables) Eqs. (28)–(29) are integrated as an implicit ODE in (a, theta)
   with scipy's BDF, the algebraic pair solved for (mu, omega) at each step by
   Newton continued from the previous root; the linearised growth rate of a
   deviation in a is monitored and the solve refuses where it is unstable
   (growing records, findings §3);
6. f(t) from Eq. (31) and F = C1 q + C2 q' + f;
7. F fitted with Eq. (32) by least squares on the trial solution
   q = a cos(theta), q' = a (mu cos - omega sin): with the first-harmonic
   (describing-function) projection of each term (default, findings §2) and
   with the literal regressors (reported beside it).

After step 7 the result is checked against what the method assumes:

- standard errors: a seeded parametric bootstrap over the extrema (40 draws;
  each extremum value and time perturbed by its noise, read off the extrema
  themselves so coloured noise counts; steps 2-7 redone in closed form) gives
  the covariance of the Eq. (32) coefficients. None on a noise-free record
  (no noise to propagate) or on the DAE path;
- identifiability: that covariance goes through the one rule of
  :mod:`rockid.identifiability` at ftr's limit; an envelope without growth or
  decay (a limit cycle only) holds one amplitude, where chidot and
  chidot*|chi| act alike, and only their combination is reported;
- a self-check by simulation: the identified model, run from the first
  extremum by the compiled kernel, must reproduce the measured extrema in
  amplitude and timing to what the noise explains; where first-order
  averaging (the trial solution q = a cos(theta) of Eqs. 26-27) is not
  accurate enough for the structure (cubic stiffness, terms whose first
  harmonics coincide, strong decay) it does not, and the result is untrusted.

omega_d is read as the frequency for which the closed-form phase rate equals
the measured one: omega_d^2 = omega^2 + mu^2 (the paper leaves it implicit;
taking omega_d = omega instead biases D1 by mu^2).

Beyond first order (``order="exact"``, issue 15): the exact half-cycle map of
:mod:`rockid.estimators.btmap`, started from the first-order estimate above,
fits the model's own free run from extremum to zero crossing to extremum to
the record's by Gauss–Newton; its standard errors come from the Gauss–Newton
information, its self-check from its own residuals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..drift import drift_message, drift_test
from ..errors import ConvergenceError, IdentifiabilityError, InputError, RecordError, RockidError
from ..identifiability import CONDITION_LIMIT, SEPARABLE_LIMIT, assess, condition_number
from ..prepare import PreparedRecord, prepare
from ..records import RollRecord
from ..signal import Envelope, Extrema, envelope
from ..terms import Term, design_matrix, harmonic_matrix, parse_terms
from .base import Estimator, Identification, Regression

__all__ = ["BTEstimator", "bt_equations", "BSE_KIND", "BSE_KIND_EXACT"]

#: draws of the parametric bootstrap over the extrema (the standard errors of
#: 40 draws are known to about 1 / sqrt(2 * 39) = 11 %)
N_DRAWS = 40
#: fit-window samples each bootstrap regression uses: F(t) and the regressors
#: are smooth functions of the envelope splines, so a few hundred samples give
#: the same least-squares solution as the full grid to well below its spread
DRAW_SAMPLES = 400
#: self-check allowances (calibrated, see _self_check): relative amplitude rms
#: floor and per relative value noise; phase rms floor (rad) and per noise
AMP_FLOOR = 0.01
AMP_NOISE = 6.0
PHASE_FLOOR = 0.25
PHASE_NOISE = 6.0
BSE_KIND = ("parametric bootstrap over the extrema: 40 draws of the refined extremum "
            "values (noise of one value) and times (the envelope's timing noise), "
            "envelope and Eq. (32) refitted each time")


BSE_KIND_EXACT = ("Gauss–Newton information of the exact map: extrema and zero crossings "
                  "weighted by their noise covariances, scaled by the residuals' own scatter "
                  "where larger and by 1 / (1 - lambda) for the feedback of the features' "
                  "re-reading (lambda, the measured contraction of its passes)")


def bt_equations(mu: np.ndarray, omega: np.ndarray, a: np.ndarray, A: np.ndarray,
                 Adot: np.ndarray, C1: np.ndarray, C2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of Eqs. (28) and (29) (left side minus right side)."""
    h1 = 2 * mu * omega - C2 * omega
    h2 = omega**2 - mu**2 + C1 + C2 * mu
    d11 = omega**2 - mu**2 + C1 - C2 * mu
    d12 = 2 * mu * omega + C2 * omega
    e = 1 - A / a
    g = mu - Adot / a
    r28 = d11 * h1 + d12 * h2 - (-mu * omega * e - omega * g)
    r29 = -d12 * h1 + d11 * h2 - (-(1 + omega**2) * e + mu * g)
    return r28, r29


class BTEstimator(Estimator):
    """Frequency-domain optimal (B–T) estimator, Eqs. (28)–(32).

    Parameters
    ----------
    terms : the model terms of Eq. (32) (odd terms only: even ones have no
        first harmonic and the method cannot see them).
    regressors : ``"harmonic"`` (default; findings §2) or ``"literal"``.
    solver : ``"auto"`` (closed form with the step-5 C's, BDF otherwise),
        ``"closed"`` or ``"dae"``.
    C1, C2 : ``"step5"`` (C1 = -omega_d^2, C2 = 2 Adot/A), a number, an array
        on the record's samples, or a callable of t.
    omega_source : ``"peaks"`` (periods between extrema) or ``"spectrum"``
        (the paper's DFT option: one constant frequency).
    trim : ``"auto"`` (estimated from the envelopes, removed only where it
        is significant), ``"mean"`` (the paper's step 7), or a number (rad).
    extrema : ``"both"`` maxima and minima (twice the envelope samples) or
        ``"peaks"`` (maxima only, as the paper).
    envelope_correction : map extremum magnitudes to the envelope of
        a cos(theta) (an extremum of a growing wave lies below its envelope).
    rtol, atol : tolerances of the BDF solve (the paper used 1e-6).
    order : ``"auto"`` (default), ``1`` or ``"exact"``. ``1``: the paper's
        first-order averaging, Eqs. 26-32. ``"exact"``: the exact half-cycle
        map, the model's own free run from extremum to zero crossing to
        extremum fitted to the measured sequence by Gauss–Newton
        (:mod:`rockid.estimators.btmap`; started from the first-order estimate;
        its standard errors from the Gauss–Newton information). The settings
        regressors, solver, C1, C2, omega_source and extrema are the
        first-order method's; the exact map needs their defaults. ``"auto"``:
        the exact map, which beats first order on every record of ``rockid
        bench --study bt`` (growth, decay, cubic stiffness, every odd-term zoo
        case; noise-free to 0.01 rad), unless one of those first-order
        settings is given, which selects the paper's method (so
        ``regressors="literal"`` alone still means Eq. 32 as printed). The
        order used is ``diagnostics["order"]``.
    """

    name = "bt"
    bias_check = True  # first-order averaging is biased at large amplitude: checked
    needs_uniform = False  # extrema and splines work on the samples as they are

    def __init__(self, terms: str | tuple[Term, ...] = "chi,chidot,chidot*|chi|",
                 regressors: str = "harmonic", solver: str = "auto",
                 C1: str | float | np.ndarray | Callable = "step5",
                 C2: str | float | np.ndarray | Callable = "step5",
                 omega_source: str = "peaks", trim: str | float = "auto",
                 extrema: str = "both", envelope_correction: bool = True,
                 rtol: float = 1e-6, atol: float = 1e-9, order: int | str = "auto") -> None:
        self.terms = terms
        self.regressors = regressors
        self.solver = solver
        self.C1 = C1
        self.C2 = C2
        self.omega_source = omega_source
        self.trim = trim
        self.extrema = extrema
        self.envelope_correction = envelope_correction
        self.rtol = rtol
        self.atol = atol
        self.order = order

    def _preload(self) -> None:
        import scipy.interpolate  # noqa: F401

        if self.resolved_order() == "exact":
            from .. import dynamics

            dynamics.warm_up()  # the map's kernel: its compiled cache loaded outside the timing

        if self.solver == "dae" or not (_is_step5(self.C1) and _is_step5(self.C2)):
            import scipy.integrate  # noqa: F401

    # ------------------------------------------------------------------------------
    def check_settings(self, terms: tuple[Term, ...]) -> None:
        super().check_settings(terms)
        for key, allowed in (("regressors", ("harmonic", "literal")),
                             ("solver", ("auto", "closed", "dae")),
                             ("omega_source", ("peaks", "spectrum")),
                             ("extrema", ("both", "peaks"))):
            if getattr(self, key) not in allowed:
                raise InputError(f"bt: {key}={getattr(self, key)!r} is not one of "
                                 f"{', '.join(allowed)}")
        if not (self.order in ("exact", "auto")
                or (self.order == 1 and not isinstance(self.order, bool))):
            raise InputError(f"bt: order={self.order!r} is not one of 'auto' (the default), 1 "
                             "(first-order averaging, the paper's) or 'exact' (the exact "
                             "half-cycle map)")
        if self.order == "exact":
            first_order = self._first_order_settings()
            if first_order:
                raise InputError(f"bt: {', '.join(first_order)} "
                                 f"{'is a setting' if len(first_order) == 1 else 'are settings'}"
                                 " of the first-order method (order=1); the exact map starts "
                                 "from the closed-form harmonic fit on both extrema")
        bad = [t.name for t in terms if t.is_input]
        if bad:
            raise IdentifiabilityError(f"bt: terms {', '.join(bad)} need an input; the B–T "
                                       "method is for free oscillations: use ee, oe or sindy")

    def _first_order_settings(self) -> list[str]:
        """The settings given away from their defaults that only first order has."""
        return [k for k, v in (("regressors", self.regressors != "harmonic"),
                               ("solver", self.solver == "dae"),
                               ("C1", not _is_step5(self.C1)),
                               ("C2", not _is_step5(self.C2)),
                               ("omega_source", self.omega_source != "peaks"),
                               ("extrema", self.extrema != "both")) if v]

    def resolved_order(self) -> int | str:
        """The order ``fit`` uses: ``order``, with ``"auto"`` resolved (class docstring)."""
        if self.order != "auto":
            return self.order
        return 1 if self._first_order_settings() else "exact"

    def trial(self, record: RollRecord | PreparedRecord, *,
              samples: int | None = None) -> dict[str, Any]:
        """Steps 1–6: the trial solution and the forcing function on the fit window.

        Returns a dict with t, q, qdot, a, mu, omega, theta, A, Adot, C1, C2,
        f, F, trim and the solver's diagnostics. omega0, the noise level, the
        extrema and the trim are the prepared record's (a raw record is
        prepared without the free-oscillation checks). ``samples``: evaluate
        the trial on every k-th sample of the fit window only, k the largest that
        keeps at least that many (None: every sample); the exact map's start
        needs no more than the bootstrap's :data:`DRAW_SAMPLES`.
        """
        if not isinstance(record, PreparedRecord):
            self.check_settings(parse_terms(self.terms))
            record = prepare(record, needs_uniform=False, free=False)
        t_all = record.t
        sigma = record.noise
        omega0, share = record.omega0, record.share
        if not record.oscillates:
            raise _no_oscillation(share)
        # refined extrema do not depend on the crossing level, so the prepared
        # record's one search serves both the trim estimate and the envelope
        ext = record.extrema()
        trim, trim_se = record.trim(self.trim)
        ext = replace(ext, x=ext.x - trim)  # a copy: the prepared extrema stay as found
        expected = int(record.duration * omega0 / math.pi)
        if ext.n < 6 <= expected // 2:
            raise RecordError(f"the record does not oscillate: {ext.n} extrema stand above the "
                              f"noise where an oscillation at {omega0:.3g} rad/s would give "
                              f"about {expected}")
        if self.extrema == "peaks":
            keep = ext.sign > 0
            ext.t, ext.x, ext.sign = ext.t[keep], ext.x[keep], ext.sign[keep]
        env = envelope(ext, correct_phase=self.envelope_correction)
        inside = (t_all >= env.t0) & (t_all <= env.t1)
        t = t_all[inside]
        if samples is not None and t.size > samples:
            t = t[::t.size // samples]
        A = env.A(t)
        if np.any(A <= 0):
            raise ConvergenceError("bt: the amplitude envelope crosses zero; the record is "
                                   "not an oscillation the method can follow")
        closed = _closed_form_trial(env, t, self.omega_source, omega0, A=A)
        Adot, theta, omega_obs = closed["Adot"], closed["theta"], closed["omega"]
        step5 = _is_step5(self.C1) and _is_step5(self.C2)
        C1 = closed["C1"] if _is_step5(self.C1) else _coef_on(self.C1, t, t_all)
        C2 = closed["C2"] if _is_step5(self.C2) else _coef_on(self.C2, t, t_all)
        solver = self.solver if self.solver != "auto" else ("closed" if step5 else "dae")
        if solver == "closed" and not step5:
            raise InputError("bt: the closed-form solution holds only for the step-5 C1, C2; "
                             "use solver='dae' for other values")
        diag: dict[str, Any] = {"solver": solver, "noise_std_est": sigma,
                                "n_extrema": int(ext.n), "omega_spectrum": omega0,
                                "trim_se": trim_se, "value_std": float(ext.value_std)}
        if solver == "closed":  # the step-5 C's: the closed form is the solution
            sol = closed
        else:
            a, theta, mu, omega, dae_diag = _solve_dae(t, env, C1, C2, theta[0], omega_obs,
                                                       self.rtol, self.atol)
            diag.update(dae_diag)
            sol = {"a": a, "theta": theta, "mu": mu, "omega": omega,
                   **_forcing(a, theta, mu, omega, C1, C2)}
        return {"t": t, **{k: sol[k] for k in ("q", "qdot", "a", "mu", "omega", "theta")},
                "A": A, "Adot": Adot, "C1": C1, "C2": C2, "f": sol["f"], "F": sol["F"],
                "trim": trim, "envelope": env, "diagnostics": diag}

    def build_regression(self, prepared: PreparedRecord, terms: tuple[Term, ...]) -> Regression:
        """Step 7's regression F = X D on the trial solution (``info``: the trial).

        The residuals follow the envelope splines through a few dozen extrema,
        so selection judges terms with coloured-residual variances.
        """
        tr = self.trial(prepared)
        X = _regressors(terms, tr, self.regressors)
        return Regression(X, tr["F"], tuple(t.name for t in terms), residuals="coloured",
                          trim=tr["trim"], info=tr)

    def _fit(self, prepared: PreparedRecord, terms: tuple[Term, ...]) -> Identification:
        # steps 1-6 (and the record's checks) serve both orders; the exact map only
        # starts from the first-order fit, which a subsample of the smooth trial
        # solution gives to well below its spread (as for the bootstrap's draws)
        if self.resolved_order() != "exact":
            return self._fit_first_order(terms, self.trial(prepared))
        tr = self.trial(prepared, samples=DRAW_SAMPLES)
        try:
            return self._fit_exact(prepared, terms, tr)
        except (ConvergenceError, RecordError) as exc:
            if self.order != "auto":
                raise
            return self._fall_back(terms, self.trial(prepared), exc)

    def _fall_back(self, terms: tuple[Term, ...], tr: dict[str, Any],
                   exc: RockidError) -> Identification:
        """``order="auto"`` where the exact map cannot be used: first order, saying why.

        Too few extrema for the map (a RecordError) leaves first order's own checks to
        judge the result; a map that does not converge makes it untrusted: the model's
        free run cannot follow the record, which first order's averaging would hide.
        """
        res = self._fit_first_order(terms, tr)
        why = str(exc)
        converged = isinstance(exc, RecordError)
        return res.replace(
            diagnostics={**res.diagnostics, "order": 1, "exact_map_failure": why},
            warnings=[*res.warnings, f"{why}; this is the first-order estimate (order=1)"],
            trusted=res.trusted and converged)

    def _fit_first_order(self, terms: tuple[Term, ...], tr: dict[str, Any]) -> Identification:
        """``order=1``: step 7, Eq. (32) fitted to F(t) of the averaged trial solution."""
        F = tr["F"]
        X_h = _regressors(terms, tr, "harmonic")
        X_l = _regressors(terms, tr, "literal")
        diag = {**tr["diagnostics"], "order": 1}
        warnings: list[str] = []
        trusted = True
        if self.regressors == "harmonic":
            _refuse_dead(terms, X_h)
        fits = {}
        for kind, X in (("harmonic", X_h), ("literal", X_l)):
            coef, *_ = np.linalg.lstsq(X, F, rcond=None)
            resid = F - X @ coef
            fits[kind] = {"coefficients": {t.name: float(c) for t, c in zip(terms, coef)},
                          "lse": float(np.mean(resid**2)), "_coef": coef,
                          "condition": condition_number(X)}
        chosen = fits[self.regressors]
        cond = chosen["condition"]
        if cond > CONDITION_LIMIT:
            trusted = False
            warnings.append(f"bt: the {self.regressors} regressors are nearly collinear "
                            f"(condition number {cond:.2g}); some terms are confounded")
        if diag["n_extrema"] < 8:
            warnings.append(f"bt: only {diag['n_extrema']} extrema; the envelope is poorly "
                            "resolved")
        om = tr["omega"]
        spread = float(np.ptp(om) / np.mean(om))
        diag.update({
            "n_samples": int(tr["t"].size),
            "fit_window": [float(tr["t"][0]), float(tr["t"][-1])],
            "regressors": self.regressors,
            "lse": chosen["lse"],
            "omega_mean": float(np.mean(om)),
            "omega_spread": spread,
            "mu_range": [float(np.min(tr["mu"])), float(np.max(tr["mu"]))],
            "amplitude_range": [float(np.min(tr["a"])), float(np.max(tr["a"]))],
            "harmonic": {k: v for k, v in fits["harmonic"].items() if not k.startswith("_")},
            "literal": {k: v for k, v in fits["literal"].items() if not k.startswith("_")},
        })
        # standard errors only where the closed form holds: the DAE path's
        # solution is not a smooth map of the extrema (findings §3)
        cov = se = None
        if diag["solver"] != "closed":
            diag["std_errors"] = "none: the DAE path is not a smooth map of the extrema"
        elif diag["value_std"] == 0:
            diag["std_errors"] = ("none: the record has no measurable noise, so the extrema "
                                  "carry none to propagate")
        else:
            draws = _bootstrap(terms, tr, self.regressors, self.omega_source,
                               self.envelope_correction)
            cov = _robust_cov(draws)
            se = np.sqrt(np.diag(cov))
            why = _separability(terms, cov, chosen["_coef"], diag)
            if why:
                trusted = False
                warnings.append(why)
        check = _self_check(terms, chosen["_coef"], tr)
        diag["self_check"] = check
        if not check["passed"]:
            trusted = False
            warnings.append(f"bt: the identified model, simulated from the first extremum, "
                            f"misses the measured extrema ({check['reason']}); the noise "
                            "explains less: the first-order averaging of the B–T method does "
                            "not hold for this structure or record")
        misfit, allowed = _envelope_misfit(terms, chosen["_coef"], tr)
        diag["envelope_misfit"] = misfit
        if misfit > allowed:
            trusted = False
            warnings.append(f"bt: the identified model's averaged amplitude law misses the "
                            f"measured envelope by {misfit:.3g} rad rms (allowed {allowed:.2g}): "
                            "the envelope is not that of one mode with amplitude-dependent "
                            "damping (beating, a second mode, unsteady forcing)")
        if spread > 0.3:
            warnings.append(f"bt: the frequency varies by {100 * spread:.0f}% over the record; "
                            "the averaging assumes a near-constant frequency")
        fitted = (X_h if self.regressors == "harmonic" else X_l) @ chosen["_coef"]
        return Identification(self.name, terms, chosen["_coef"], trim=tr["trim"],
                              std_errors=se, cov=cov,
                              bse_kind=None if se is None else BSE_KIND,
                              diagnostics=diag, warnings=warnings, trusted=trusted,
                              nobs=int(F.size), resid=F - fitted, fittedvalues=fitted,
                              resid_index=tr["t"],
                              resid_kind="F(t) = C1 q + C2 q' + f on the fit window (rad/s^2)")

    def _fit_exact(self, prepared: PreparedRecord, terms: tuple[Term, ...],
                   tr: dict[str, Any]) -> Identification:
        """``order="exact"``: the exact half-cycle map (:mod:`rockid.estimators.btmap`),
        started from the first-order harmonic fit on the trial ``tr``."""
        from . import btmap

        X_h = _regressors(terms, tr, "harmonic")
        _refuse_dead(terms, X_h)
        start_coef, *_ = np.linalg.lstsq(X_h, tr["F"], rcond=None)
        diag = {k: v for k, v in tr["diagnostics"].items() if k != "solver"}
        ext = tr["envelope"].extrema
        y = prepared.chi - tr["trim"]
        clean = ext.value_std == 0
        sigma = float(prepared.noise)
        run = btmap.regular_run(ext, sigma)
        if run.size < 6:
            raise RecordError(f"bt: only {run.size} successive extrema stand clear of the noise "
                              f"(|x| > {btmap.CLEAR_OF_NOISE:g} noise sd, at regular spacing); "
                              "the exact map needs at least 6: give a longer or cleaner record, "
                              "or set order=1 (first-order averaging)")
        nt = len(terms)
        try:
            # the first reading, then the second way in (btmap.read_features: robust)
            for robust in (True, False):
                feats = btmap.read_features(prepared.t, y, ext.t[run], clean, robust)
                start = np.r_[start_coef, feats.e_x[0], feats.e_t[0]]
                try:
                    with np.errstate(all="ignore"):
                        fit = btmap.fit_map(terms, feats, start, sigma, prepared.t, y)
                    break
                except ConvergenceError:
                    if clean or not robust:  # (a clean record reads both alike)
                        raise
        except (np.linalg.LinAlgError, ValueError, FloatingPointError, ZeroDivisionError,
                IndexError) as exc:
            # a degenerate window or information matrix: a refusal, never a traceback
            raise ConvergenceError(f"bt: the exact map could not be fitted to this record "
                                   f"({type(exc).__name__}: "
                                   f"{(str(exc).splitlines() or [''])[0]})") from None
        coef = fit.theta[:nt]
        warnings: list[str] = []
        trusted = True
        rms = float(np.sqrt(np.mean(fit.resid**2)))
        scatter = btmap.scatter_ratio(fit.resid, fit.kinds)
        # the residuals' own scale replaces the white-noise level only where it stands
        # out of its sampling error (a MAD scale of n values: sd ~ 1.17 / sqrt(n))
        kappa = 1.0
        if not clean and math.isfinite(scatter) and (
                scatter > 1.0 + 2 * 1.17 / math.sqrt(fit.resid.size)):
            kappa = scatter
        d = fit.meas - fit.pred
        ext_rows = np.r_[0, np.arange(2, d.shape[0], 2)]
        half = float(np.median(np.diff(feats.e_t)))
        amp_rms = float(np.sqrt(np.mean((d[ext_rows, 1] / fit.pred[ext_rows, 1]) ** 2)))
        phase_rms = float(np.sqrt(np.mean((math.pi / half * d[:, 0]) ** 2)))
        allowed = kappa * btmap.misfit_allowance(fit.resid.size)
        check = {"whitened_rms": rms, "scatter": scatter, "allowed": allowed,
                 "amplitude": amp_rms, "phase": phase_rms, "passed": rms <= allowed,
                 "reason": ""}
        if not check["passed"]:
            check["reason"] = (f"whitened rms {rms:.3g}, allowed {allowed:.3g}: amplitude "
                               f"{100 * amp_rms:.3g} % rms, phase {phase_rms:.3g} rad rms")
            trusted = False
            warnings.append("bt: the identified model, simulated from the first extremum, "
                            f"misses the measured extrema and zero crossings ({check['reason']})"
                            "; the noise explains less: the terms do not describe this record "
                            "(another structure, a second mode, unsteady forcing)")
        if not clean and fit.jac is not None:
            # the residuals' drift (process noise, a slowly varying condition)
            # values and slopes alternate in sign along the record: an amplitude drift
            # is smooth in their magnitudes
            signs = np.where(np.isin(fit.kinds, (1, 3)), np.repeat(np.sign(fit.pred[:, 1]), 2),
                             1.0)
            test = drift_test(fit.resid, fit.jac, fit.kinds, _FEATURE_KINDS, signs)
            if test is not None:
                check["drift"] = test.as_dict()
                if test.drifts:
                    trusted = False
                    warnings.append(drift_message("bt", test))
        diag.update({
            "order": "exact", "n_features": int(d.shape[0]), "iterations": fit.iterations,
            "rereadings": fit.corrections, "rereading_contraction": fit.contraction,
            "window_half_width": feats.hw,
            "start_first_order": {t.name: float(c) for t, c in zip(terms, start_coef)},
            "x0_first_extremum": float(fit.theta[nt]), "t_first_extremum": float(fit.theta[nt + 1]),
            "fit_window": [float(feats.e_t[0]), float(feats.e_t[-1])], "self_check": check})
        cov = se = None
        if clean:
            diag["std_errors"] = ("none: the record has no measurable noise, so the extrema "
                                  "carry none to propagate")
        else:
            try:
                full = np.linalg.inv(fit.info) * (kappa / (1.0 - fit.contraction)) ** 2
            except np.linalg.LinAlgError:
                full = np.full((fit.theta.size,) * 2, np.nan)
            cov = full[:nt, :nt]
            se = np.sqrt(np.clip(np.diag(cov), 0, None))
            why = _separability(terms, cov, coef, diag)
            if why:
                trusted = False
                warnings.append(why)
        if feats.m < 8:
            warnings.append(f"bt: only {feats.m} extrema; the map is fitted to few events")
        return Identification(self.name, terms, coef, trim=tr["trim"], std_errors=se, cov=cov,
                              bse_kind=None if se is None else BSE_KIND_EXACT,
                              diagnostics=diag, warnings=warnings, trusted=trusted,
                              nobs=int(fit.resid.size), resid=fit.resid,
                              fittedvalues=fit.fitted,
                              resid_kind="whitened residuals of the extremum (time, value) and "
                              "zero-crossing (time, slope) features, in event order")


# -- helpers -------------------------------------------------------------------------
#: the exact map's feature kinds (``MapFit.kinds``), named for the drift test's reason
_FEATURE_KINDS = {0: "extremum time", 1: "extremum amplitude", 2: "crossing time",
                  3: "crossing slope"}


def _regressors(terms: tuple[Term, ...], tr: dict[str, Any], kind: str) -> np.ndarray:
    """Eq. (32)'s regressors on the trial solution: first harmonics or literal terms."""
    if kind == "harmonic":
        return harmonic_matrix(terms, tr["q"], tr["qdot"], tr["a"], tr["omega"], tr["mu"])
    return design_matrix(terms, tr["q"], tr["qdot"])


def _refuse_dead(terms: tuple[Term, ...], X_h: np.ndarray) -> None:
    """Refuse terms without a first harmonic (even terms): the harmonic fit cannot see them."""
    dead = [terms[j].name for j in range(len(terms)) if not np.any(np.abs(X_h[:, j]) > 0)]
    if dead:
        raise IdentifiabilityError(
            f"bt: {', '.join(dead)} ha{'s' if len(dead) == 1 else 've'} no first harmonic, "
            f"so the harmonic B–T fit cannot see {'it' if len(dead) == 1 else 'them'}; "
            "drop them or use ftr, ee or oe")


def _separability(terms: tuple[Term, ...], cov: np.ndarray, coef: np.ndarray,
                  diag: dict[str, Any]) -> str | None:
    """The warning when two terms are not separable over the noise (None when they are);
    the identified combination and the largest correlation go into ``diag``."""
    if len(terms) < 2:
        return None
    verdict = assess([t.name for t in terms], cov=cov, coef=coef,
                     correlation_limit=SEPARABLE_LIMIT)
    diag["max_correlation"] = verdict.max_correlation()
    if not (verdict.confounded and verdict.combination is not None):
        return None
    a_name, b_name = verdict.pair_names
    combo = verdict.combination
    diag["identifiable_combination"] = combo
    return (f"bt: {a_name} and {b_name} are not separable on this record "
            f"(correlation {verdict.correlation:+.4f} over the extrema's noise); "
            f"only {combo['expression']} = {combo['value']:.5g} ± "
            f"{combo['std_error']:.2g} is identified (an envelope without growth "
            "or decay holds one amplitude)")


def _no_oscillation(share: float) -> InputError:
    from ..errors import RecordError
    from ..prepare import no_oscillation_message

    return RecordError(no_oscillation_message(share, "the B–T method needs a wing-rock "
                                              "oscillation"))


def _is_step5(c: Any) -> bool:
    return isinstance(c, str) and c == "step5"


def _coef_on(c: Any, t: np.ndarray, t_all: np.ndarray) -> np.ndarray:
    if isinstance(c, str):
        raise InputError(f"bt: C1/C2={c!r}; use 'step5', a number, an array or a callable")
    if callable(c):
        return np.asarray(c(t), dtype=float) * np.ones(t.size)
    arr = np.asarray(c, dtype=float)
    if arr.ndim == 0:
        return np.full(t.size, float(arr))
    if arr.shape != t_all.shape:
        raise InputError(f"bt: a C1/C2 array needs one value per sample ({t_all.size})")
    return np.interp(t, t_all, arr)


def _robust_cov(draws: np.ndarray) -> np.ndarray:
    """Covariance of the bootstrap draws without the draws far out in any coefficient.

    A perturbed envelope can, now and then, cross a spline knot arrangement
    that the smoothing spline resolves differently, and one such draw would
    set the whole covariance at high noise; draws beyond 5 robust standard
    deviations (1.4826 MAD) from the median in any coefficient are left out.
    """
    med = np.median(draws, axis=0)
    mad = 1.4826 * np.median(np.abs(draws - med), axis=0)
    keep = np.all(np.abs(draws - med) <= 5 * np.maximum(mad, 1e-300), axis=1)
    if keep.sum() < max(10, draws.shape[0] // 2):
        keep[:] = True
    k = draws.shape[1]
    return np.cov(draws[keep], rowvar=False).reshape(k, k)


def _extremum_noise(ext: Extrema) -> tuple[float, float]:
    """(value sd, timing sd x amplitude) of one refined extremum, as the extrema scatter.

    The value noise is the larger of ``value_std`` (from the white-noise level
    of the samples) and the scatter of the magnitudes about a smooth envelope
    (third differences: a quadratic trend drops out; robust MAD). The second
    matters for coloured noise: an AR(1) disturbance with a correlation time
    near the half-period moves each extremum by its full standard deviation,
    while the sample-to-sample noise estimate sees only its white part.
    The timing noise scales as 1 / amplitude (a flatter peak); its product
    with the amplitude is read off the second differences of the extremum
    times (a steady frequency has none), as :func:`rockid.signal.envelope` does.
    """
    mag = np.abs(ext.x)
    sd_x = float(ext.value_std)
    sd_scaled = 0.0
    if ext.n >= 5:
        d3 = np.diff(mag, 3)
        # var(third difference) = 20 var(one value) for independent values
        sd_x = max(sd_x, float(np.median(np.abs(d3 - np.median(d3)))) / 0.6745 / math.sqrt(20))
    if ext.n >= 3:
        scaled = np.diff(ext.t, 2) * mag[1:-1]
        sd_scaled = float(np.median(np.abs(scaled - np.median(scaled)))) / 0.6745 / math.sqrt(6)
    return sd_x, sd_scaled


def _bootstrap(terms: tuple[Term, ...], tr: dict[str, Any], regressors: str, omega_source: str,
               correct_phase: bool, n_draws: int | None = None, seed: int = 0) -> np.ndarray:
    """(n_draws, k) coefficients of Eq. (32) refitted on perturbed extrema (steps 2–7).

    Each draw adds to every refined extremum value Gaussian noise of its
    standard error (``value_std``) and to its time the timing noise the
    envelope reads off the second differences of the extremum times (it
    scales as 1 / amplitude: a flatter peak), then rebuilds the envelope and
    the closed-form trial solution (a = A, mu = Adot/A, C1 = -(omega^2 + mu^2),
    C2 = 2 mu, f from Eq. (31)) and solves the least squares of Eq. (32) on
    ``DRAW_SAMPLES`` points of the fit window. The RNG is seeded: the same
    record gives the same standard errors.
    """
    n_draws = N_DRAWS if n_draws is None else n_draws
    ext = tr["envelope"].extrema
    rng = np.random.default_rng(seed)
    mag = np.abs(ext.x)
    sd_x, sd_scaled = _extremum_noise(ext)
    sd_t = sd_scaled / mag
    gap = float(np.min(np.diff(ext.t)))
    t_all = tr["t"]
    env0 = tr["envelope"]
    if correct_phase:
        # the phase correction of the magnitudes (signal.envelope) taken from the
        # fit's own envelope: it is a 0.1-1 % factor whose change with the noise is
        # of second order, and one smoothing spline fewer per draw halves the cost
        mu0 = env0.Adot(ext.t) / env0.A(ext.t)
        factor = np.sqrt(1.0 + (mu0 / env0.omega(ext.t)) ** 2)
    else:
        factor = np.ones(ext.n)
    draws = np.empty((n_draws, len(terms)))
    omega_const = float(np.mean(tr["omega"]))
    for k in range(n_draws):
        dx = rng.normal(0.0, sd_x, ext.n)
        dtk = np.clip(rng.normal(0.0, 1.0, ext.n) * sd_t, -0.25 * gap, 0.25 * gap)
        pert = replace(ext, t=ext.t + dtk, x=(ext.x + dx) * factor)
        env = envelope(pert, correct_phase=False)
        lo, hi = max(env.t0, t_all[0]), min(env.t1, t_all[-1])
        trial = _closed_form_trial(env, np.linspace(lo, hi, DRAW_SAMPLES), omega_source,
                                   omega_const)
        X = _regressors(terms, trial, regressors)
        draws[k], *_ = np.linalg.lstsq(X, trial["F"], rcond=None)
    return draws


def _closed_form_trial(env: Envelope, t: np.ndarray, omega_source: str, omega0: float, *,
                       A: np.ndarray | None = None) -> dict[str, Any]:
    """Steps 2-6 in closed form on the times ``t``: the step-5 C's and the exact solution
    of Eqs. (28)-(29) they give (findings §1), the trial solution and its forcing.

    A(t), Adot, theta and omega from the envelope's splines (omega the constant
    ``omega0`` unless ``omega_source`` is ``"peaks"``); a = A, mu = Adot / A,
    C1 = -(omega^2 + mu^2), C2 = 2 mu, then :func:`_forcing`. ``A``: the envelope
    already read on ``t`` (the caller's check of it). The one home of the arithmetic
    that :meth:`BTEstimator.trial` and the bootstrap's draws share.
    """
    A = env.A(t) if A is None else A
    Adot = env.Adot(t)
    theta = env.theta(t)
    omega = env.omega(t) if omega_source == "peaks" else np.full(t.size, omega0)
    mu = Adot / A
    C1 = -(omega**2 + mu**2)
    C2 = 2 * mu
    return {"A": A, "Adot": Adot, "a": A, "theta": theta, "omega": omega, "mu": mu,
            "C1": C1, "C2": C2, **_forcing(A, theta, mu, omega, C1, C2)}


def _forcing(a: np.ndarray, theta: np.ndarray, mu: np.ndarray, omega: np.ndarray,
             C1: np.ndarray, C2: np.ndarray) -> dict[str, np.ndarray]:
    """The trial solution q = a cos(theta), q' = a (mu cos - omega sin) (Eqs. 26, 27) and
    the forcing function: f from Eq. (31), F = C1 q + C2 q' + f."""
    cos, sin = np.cos(theta), np.sin(theta)
    q = a * cos
    qdot = a * (mu * cos - omega * sin)
    h1 = 2 * mu * omega - C2 * omega
    h2 = omega**2 - mu**2 + C1 + C2 * mu
    f = -a * (h1 * sin + h2 * cos)  # Eq. (31)
    return {"q": q, "qdot": qdot, "f": f, "F": C1 * q + C2 * qdot + f}


def _self_check(terms: tuple[Term, ...], coef: np.ndarray, tr: dict[str, Any]) -> dict[str, Any]:
    """Simulate the identified model from the first extremum; compare its extrema.

    The free run of x'' = sum D_i term_i from (x, x') = (first extremum, 0)
    (the compiled kernel, :func:`rockid.dynamics.extrema`, ~1 ms) gives the
    extrema the model predicts; each is paired with the measured one of the
    same order. ``amplitude``: rms of (|predicted| - |measured|) / |measured|;
    ``phase``: rms of omega (t_predicted - t_measured) in rad. The noise
    explains an amplitude misfit of a few relative value errors and a phase
    misfit of a few tenths of a radian (the coefficient errors accumulate
    over the record); beyond the allowances below the model does not
    reproduce the record (calibrated on correct models: delta80 growth, white
    and AR(1) noise 0.001-0.05, and the zoo's growth records).
    """
    from .. import dynamics

    ext = tr["envelope"].extrema
    mags = np.abs(ext.x)
    sd_x, sd_scaled = _extremum_noise(ext)
    rel_noise = sd_x / float(np.mean(mags))
    half = float(np.mean(np.diff(ext.t)))
    phase_noise = math.pi / half * sd_scaled / float(np.mean(mags))
    amp_allow = max(AMP_FLOOR, AMP_NOISE * rel_noise)
    phase_allow = PHASE_FLOOR + PHASE_NOISE * max(rel_noise, phase_noise)
    out: dict[str, Any] = {"amplitude_allowed": amp_allow, "phase_allowed": phase_allow}
    run = dynamics.extrema(terms, coef, float(ext.x[0]), 0.0,
                           (float(ext.t[0]), float(ext.t[-1]) + 0.75 * half),
                           stop_abs=50.0 * float(mags.max()),
                           # a model that resolves the record takes ~21 steps a half-cycle
                           # (THETA / rho); one 50x stiffer is no match, and would take hours
                           max_steps=1000 * (ext.n + 1))
    keep = run.t > ext.t[0] + 0.25 * half  # the start itself is an extremum
    pt, px = run.t[keep], run.x[keep]
    m = min(pt.size, ext.n - 1)
    if run.status == 3:
        out.update(amplitude=math.inf, phase=math.inf, passed=False,
                   reason="it is far stiffer than the record's oscillation (its free run "
                   "stopped at the step budget)")
        return out
    if run.status == 1 or m < ext.n - 1:
        out.update(amplitude=math.inf, phase=math.inf, passed=False,
                   reason=f"it gives {m} of the {ext.n - 1} later extrema"
                   + (" and diverges" if run.status == 1 else ""))
        return out
    meas = mags[1:m + 1]
    amp = float(np.sqrt(np.mean(((np.abs(px[:m]) - meas) / meas) ** 2)))
    phase = float(np.sqrt(np.mean((math.pi / half * (pt[:m] - ext.t[1:m + 1])) ** 2)))
    reasons = []
    if amp > amp_allow:
        reasons.append(f"amplitude {100 * amp:.3g} % rms, allowed {100 * amp_allow:.2g} %")
    if phase > phase_allow:
        reasons.append(f"phase {phase:.3g} rad rms, allowed {phase_allow:.2g}")
    out.update(amplitude=amp, phase=phase, passed=not reasons, reason="; ".join(reasons))
    return out


def _envelope_misfit(terms: tuple[Term, ...], coef: np.ndarray,
                     tr: dict[str, Any]) -> tuple[float, float]:
    """(rms misfit, allowance): the averaged law adot = a c(a) / 2 against the extrema.

    c(a) is the identified model's equivalent damping (first harmonic at the
    mean frequency); the law is integrated by RK4 from extremum to extremum,
    starting at the first one. The allowance is 3 noise standard deviations
    of an extremum value, or 2 % of the amplitude range, whichever is larger.
    """
    ext = tr["envelope"].extrema
    mags = np.abs(ext.x)
    omega = float(np.mean(tr["omega"]))
    lo, hi = 0.5 * float(mags.min()), 1.5 * float(mags.max())
    grid = np.linspace(lo, hi, 96)
    damp = np.zeros_like(grid)
    for term, c in zip(terms, coef):
        damp += c * term.harmonic(grid, omega)[1]

    def rate(a: float) -> float:
        return 0.5 * a * float(np.interp(a, grid, damp))

    pred = np.empty(ext.n)
    a = float(tr["envelope"].A(ext.t[0]))
    pred[0] = a
    for i in range(1, ext.n):
        h = float(ext.t[i] - ext.t[i - 1])
        k1 = rate(a)
        k2 = rate(a + 0.5 * h * k1)
        k3 = rate(a + 0.5 * h * k2)
        k4 = rate(a + h * k3)
        a = min(max(a + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), lo), hi)
        pred[i] = a
    misfit = float(np.sqrt(np.mean((pred - mags) ** 2)))
    return misfit, max(3 * ext.value_std, 0.02 * float(np.ptp(mags)), 1e-9)


class _Roots:
    """Newton on Eqs. (28)–(29) for (mu, omega) at given (t, a), continued from the last root."""

    def __init__(self, env: Envelope, C1: Callable, C2: Callable, omega_ref: Callable) -> None:
        self.env, self.C1, self.C2, self.omega_ref = env, C1, C2, omega_ref
        self.last: tuple[float, float] | None = None

    def __call__(self, t: float, a: float) -> tuple[float, float]:
        A = float(self.env.A(t))
        Adot = float(self.env.Adot(t))
        c1, c2 = float(self.C1(t)), float(self.C2(t))
        seeds = ([self.last] if self.last else []) + [(Adot / a, float(self.omega_ref(t)))]
        for seed in seeds:
            z = _newton(np.array(seed, dtype=float), a, A, Adot, c1, c2)
            if z is not None:
                self.last = (float(z[0]), float(z[1]))
                return self.last
        if abs(Adot / A) < 0.02 * float(self.omega_ref(t)):
            raise ConvergenceError(
                f"bt: Eqs. (28)-(29) are singular at t={t:.4g} s, where the oscillation neither "
                f"grows nor decays (mu = {Adot / A:.2g}/s; their Jacobian vanishes like mu^2): "
                "the DAE path follows only a transient; cut the record before the limit cycle "
                "or use the step-5 closed form")
        raise ConvergenceError(f"bt: no root of Eqs. (28)-(29) near the previous solution at "
                               f"t={t:.4g} s; the optimality equations lost their solution")


def _newton(z: np.ndarray, a: float, A: float, Adot: float, c1: float, c2: float,
            tol: float = 1e-12) -> np.ndarray | None:
    def g(v: np.ndarray) -> np.ndarray:
        r1, r2 = bt_equations(v[0], v[1], a, A, Adot, c1, c2)
        return np.array([r1, r2])

    for _ in range(40):
        r = g(z)
        jac = np.empty((2, 2))
        for j in range(2):
            dz = np.zeros(2)
            dz[j] = 1e-7 * max(1.0, abs(z[j]))
            jac[:, j] = (g(z + dz) - g(z - dz)) / (2 * dz[j])
        try:
            step = np.linalg.solve(jac, r)
        except np.linalg.LinAlgError:
            return None
        z = z - step
        if not np.all(np.isfinite(z)) or z[1] <= 0:
            return None
        if np.max(np.abs(step)) < tol * max(1.0, float(np.max(np.abs(z)))):
            return z
    return None


def _solve_dae(t: np.ndarray, env: Envelope, C1: np.ndarray, C2: np.ndarray, theta0: float,
               omega_obs: np.ndarray, rtol: float, atol: float):
    """Integrate Eqs. (28)–(29) as G(y', y, t) = 0 for y = (a, theta) with scipy's BDF."""
    from scipy.integrate import solve_ivp

    def interp(vals: np.ndarray) -> Callable[[float], float]:
        return lambda tt: float(np.interp(tt, t, vals))

    roots = _Roots(env, interp(C1), interp(C2), interp(omega_obs))

    def rhs(tt: float, y: np.ndarray) -> list[float]:
        mu, om = roots(tt, float(y[0]))
        return [mu * y[0], om]

    a0 = float(env.A(t[0]))
    roots(t[0], a0)  # the consistent initial (mu0, omega0) of step 6
    try:
        sol = solve_ivp(rhs, (t[0], t[-1]), [a0, theta0], method="BDF", t_eval=t,
                        rtol=rtol, atol=atol)
    except ConvergenceError:
        raise
    if not sol.success or sol.y.shape[1] != t.size:
        raise ConvergenceError(f"bt: the BDF solve of Eqs. (28)-(29) failed: {sol.message}")
    a, theta = sol.y
    if np.any(a <= 0):
        raise ConvergenceError("bt: the DAE amplitude a(t) reached zero; the solution is spurious")
    mu = np.empty(t.size)
    om = np.empty(t.size)
    rate = np.empty(t.size)
    roots.last = None
    for i, (ti, ai) in enumerate(zip(t, a)):
        mu[i], om[i] = roots(ti, ai)
        saved = roots.last
        da = 1e-6 * ai
        up = roots(ti, ai + da)[0] * (ai + da)
        roots.last = saved
        dn = roots(ti, ai - da)[0] * (ai - da)
        roots.last = saved
        rate[i] = (up - dn) / (2 * da)  # d(adot)/da: growth rate of a deviation in a
    gain = float(np.trapezoid(np.maximum(rate, 0.0), t))
    r28, r29 = bt_equations(mu, om, a, env.A(t), env.Adot(t), C1, C2)
    drift = float(np.max(np.abs(a / env.A(t) - 1)))
    diag = {"dae_max_residual": float(max(np.max(np.abs(r28)), np.max(np.abs(r29)))),
            "dae_log_amplification": gain, "dae_max_rate": float(np.max(rate)),
            "dae_drift_a_over_A": drift}
    if gain > math.log(100.0):
        raise ConvergenceError(
            f"bt: Eqs. (28)-(29) are unstable along this record (a deviation in a grows by "
            f"e^{gain:.3g}, peak rate {np.max(rate):.3g}/s; growing records have rate ~ 1/(8 mu)); "
            "the DAE solution is not reliable: use the step-5 C's (closed form)")
    return a, theta, mu, om, diag
