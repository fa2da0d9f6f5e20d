"""Model-structure selection: stepwise regression and the degree table of Eq. (32).

Stepwise regression as aircraft system identification uses it (Klein &
Batterson 1984; Morelli & Klein's SWR): terms enter one at a time by the
largest partial F, and after each entry every term in the model is tested for
removal by its partial F (t^2 from the parameter variance). The path is
followed while terms enter or leave, and a term enters only if it lowers the
predicted square error

    PSE = MSE + sigma2_max * p / N,

which penalises each term by the output's variance over N (here the variance
left after the always-present linear terms; see ``stepwise``). Each step
reports R^2, PSE, PRESS, the F-to-enter / F-to-remove values and each term's
share of the fitted output.

Selection works on any linear-in-the-parameters regression an estimator builds
through the regression protocol (``build_regression(prepared, terms)`` returning a
:class:`~rockid.estimators.base.Regression`): equation error's (chi'', terms),
the B–T's (F(t), first-harmonic terms), ftr's weighted frequency equations. The
record is prepared and the settings checked exactly as ``identify`` does; the
searchable methods are those of the registry whose estimator builds one.
Before stepping, only candidate columns that are identically zero (even
terms in the B–T's first-harmonic regression) or numerically one column with
an earlier candidate (cosine above
:data:`~rockid.identifiability.DEGENERATE_CORRELATION`) are set aside and
reported. Every other candidate, however collinear, goes to the F-tests: a
term is never dropped before it is tested (a fixed 0.999 screen set the true
chidot*|chi| of Eq. 33 aside as "confounded with chidot" on records of 40-55 s,
whose growth transient separates the two).

After stepping (:func:`select`):

- **alternatives**: candidate sets that fit as well as the chosen one, each
  with the reason. A candidate k outside the model whose estimate is
  correlated beyond :data:`~rockid.identifiability.CORRELATION_LIMIT` with a
  term j inside, in the model with k added, is confounded with j: where
  neither j nor k is significant beside the other, the model with j replaced
  by k is an alternative; where k is not significant beside j, the model with
  k added is one (the record cannot say whether k is there). A structure with
  alternatives is not determined by the record: the selection is untrusted
  and names them. The choice among them is the PSE's (the least), said so.
- **validation by simulation**: the chosen model (its regression
  coefficients) and the model of every usable candidate are simulated on the
  record in segments (:func:`rockid.adequacy.segment_simulation`, the judge
  every result's adequacy uses); the chosen one must miss the record by at
  most :data:`VALIDATION_RATIO` times the full model's miss plus the noise.
  A record that grows or decays into a limit cycle must be held by the
  chosen model: run on from the record's last extremum it must keep that
  amplitude (:func:`holds_cycle`).
- **the output-error arbiter** (with the default selector): the candidates the
  chosen regression left in doubt are added one at a time and fitted by oe, at
  the Cramér–Rao bound; its likelihood-ratio F decides (:func:`_oe_arbiter`).
- **the selector chooses itself** (``method=None``): ftr's regression first
  (closest to the Cramér–Rao bound), then ee's (time domain: it sees the even
  terms ftr's fundamental-weighted rows hardly weigh, and the frequency's
  change with amplitude that separates chi^3 from chi*chidot^2) and bt's,
  where ftr's choice fails its validation or is not determined; the output
  says which and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError, RockidError
from .identifiability import CORRELATION_LIMIT, DEGENERATE_CORRELATION, screen_columns
from .records import RollRecord
from .terms import Term, parse_terms, poly_terms

if TYPE_CHECKING:
    from .estimators.base import Estimator
    from .prepare import PreparedRecord

__all__ = ["AUTO_ORDER", "PRECISION", "Step", "Selection", "VALIDATION_RATIO", "YARDSTICK_NRMSE",
           "degree_table",
           "degree_table_text", "holds_cycle",
           "screen", "select", "stepwise", "validate"]

#: the searchable methods the selector tries, in order, when none is given
AUTO_ORDER = ("ftr", "ee", "bt")
#: the chosen model may miss the record (segment simulation rms) by at most this times
#: the miss of the model of every usable candidate, plus the noise level
VALIDATION_RATIO = 1.5
#: the output-error arbiter: at most this many outside candidates tested, oe's
#: evaluation budget for each fit (a structure it cannot fit stops early), and the
#: likelihood-ratio F that adds a term (chi-square with 1 dof at p = 0.001)
ARBITER_TERMS = 5
ARBITER_NFEV = 30
#: the least regression partial F beside the model for a candidate to be tested
ARBITER_SCREEN = 1.0
#: the resolution a trusted structure promises: every left-out candidate the arbiter
#: tested is bounded (estimate + 2 oe standard errors) below this share of the moment
#: (at 0.5 %, the share rule, Eq. 33 at noise 0.01 could never be trusted: chi^2*chidot
#: is nearly confounded with chidot*|chi| there, CRLB correlation 0.996)
ARBITER_RESOLUTION = 0.02
ARBITER_F = 10.83
#: below it (chi-square p = 0.01) an added term is shown absent; a model's own term
#: stays unless its F is below f_in, and between f_in and this it is in doubt
ARBITER_LOW = 6.63
#: a record whose noise level is this share of its rms or more is noise: nothing validates
NOISE_SHARE_LIMIT = 0.5
#: the share of the record's rms a clean record's miss may have (rounding, the
#: methods' own small errors)
PRECISION = 1e-3
#: the full model's miss (beyond the noise), as a share of the record's rms, up to which
#: it is a yardstick for the chosen one (ftr's full model on the Nayfeh-Elzebda-Mook
#: record at noise 0.002 misses by 4 % and accepted a model without chi*chidot^2)
YARDSTICK_NRMSE = 0.01
#: a model holds the record's limit cycle when, run on for CYCLE_RUN cycles from the
#: record's last extremum, its last extremum is within CYCLE_TOLERANCE of the record's
CYCLE_RUN = 10
CYCLE_TOLERANCE = 0.1


@dataclass
class Step:
    action: str  # "start", "enter", "remove" or "swap" (term: "out -> in")
    term: str | None
    terms: list[str]
    f_value: float | None  # partial F of the term that entered or left
    r2: float
    mse: float
    pse: float
    press: float
    f_to_enter: dict[str, float] = field(default_factory=dict)  # candidates outside
    f_to_remove: dict[str, float] = field(default_factory=dict)  # terms inside

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in self.__dict__.items()}


@dataclass
class Selection:
    """The chosen structure and how it was reached.

    ``alternatives``: candidate sets that fit as well (``{"terms", "pse",
    "why"}``); ``validation``: the simulation check (:func:`validate`);
    ``trusted``: validated and no alternatives, else False with ``warnings``
    saying why; ``selector``: which method's regression was searched and why
    (``{"method", "why", "tried"}``).
    """

    method: str
    candidates: list[str]
    selected_terms: list[str]
    coefficients: dict[str, float]
    steps: list[Step]
    set_aside: list[dict[str, Any]]
    pse: float
    degree_table: list[dict[str, Any]] | None = None
    n_effective: float | None = None
    alternatives: list[dict[str, Any]] = field(default_factory=list)
    validation: dict[str, Any] | None = None
    trusted: bool = True
    warnings: list[str] = field(default_factory=list)
    selector: dict[str, Any] | None = None
    trim: float = 0.0
    arbiter: dict[str, Any] | None = None
    #: the record as the searched method prepared it, and the model of every usable
    #: candidate (the validation's yardstick), for the arbiter; not reported
    prepared: Any = field(default=None, repr=False, compare=False)
    full_model: dict[str, float] | None = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "candidates": self.candidates,
                "selected_terms": self.selected_terms, "coefficients": self.coefficients,
                "pse": self.pse, "n_effective": self.n_effective, "set_aside": self.set_aside,
                "alternatives": self.alternatives, "validation": self.validation,
                "trusted": self.trusted, "warnings": self.warnings,
                "selector": self.selector, "arbiter": self.arbiter,
                "steps": [s.to_dict() for s in self.steps],
                "degree_table": self.degree_table}

    def table(self) -> str:
        """The steps as a text table, then the choice, its alternatives and its checks."""
        lines = []
        if self.selector:
            lines.append(f"selector: {self.selector['method']} ({self.selector['why']})")
        lines.append(f"{'step':>4}  {'action':<7} {'term':<16} {'F':>11} {'R2':>10} "
                     f"{'PSE':>12} {'PRESS':>12}  terms")
        for i, s in enumerate(self.steps):
            f = "" if s.f_value is None else f"{s.f_value:11.4g}"
            lines.append(f"{i:>4}  {s.action:<7} {s.term or '':<16} {f:>11} {s.r2:10.6f} "
                         f"{s.pse:12.5g} {s.press:12.5g}  {', '.join(s.terms)}")
        lines.append(f"selected: {', '.join(self.selected_terms)}  (PSE penalty over "
                     f"N_eff = {self.n_effective:.0f} independent samples)")
        for item in self.set_aside:
            lines.append(f"set aside: {item['term']} ({item['reason']})")
        for alt in self.alternatives:
            lines.append(f"alternative: {', '.join(alt['terms'])}  (PSE {alt['pse']:.5g}; "
                         f"{alt['why']})")
        if self.arbiter and self.arbiter.get("F"):
            a = self.arbiter
            lines.append("output-error arbiter: " + ", ".join(
                f"{t} F {f:.3g}" for t, f in a["F"].items()) + "; added "
                + (", ".join(a["added"]) or "none") + "; removed "
                + (", ".join(a["removed"]) or "none"))
        if self.validation:
            v = self.validation
            verdict = "passed" if v["passed"] else "FAILED"
            lines.append(f"validation: {verdict} ({v['summary']})")
        lines.append("trusted: " + ("yes" if self.trusted else "no"))
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def screen(X: np.ndarray, names: list[str], collinear: float = DEGENERATE_CORRELATION
           ) -> tuple[list[int], list[dict[str, Any]]]:
    """Indices of usable columns, and the ones set aside with the reason
    (:func:`rockid.identifiability.screen_columns`)."""
    return screen_columns(X, names, collinear)


def _fit(X: np.ndarray, y: np.ndarray, cols: list[int], coloured: bool = False) -> dict[str, Any]:
    n = y.size
    if not cols:
        r = y.copy()
        return {"coef": np.empty(0), "rss": float(r @ r), "press": float(r @ r), "t2": np.empty(0)}
    A = X[:, cols]
    q, rmat = np.linalg.qr(A)
    coef = np.linalg.solve(rmat, q.T @ y)
    r = y - A @ coef
    rss = float(r @ r)
    h = np.sum(q**2, axis=1)
    press = float(np.sum((r / np.clip(1 - h, 1e-12, None)) ** 2))
    dof = max(n - len(cols), 1)
    s2 = rss / dof
    if coloured:
        from .uncertainty import coloured_covariance

        cov = coloured_covariance(A, r) * n / dof
    else:
        rinv = np.linalg.inv(rmat)
        cov = s2 * (rinv @ rinv.T)
    var = np.diag(cov)
    t2 = coef**2 / np.clip(var, 1e-300, None)
    return {"coef": coef, "rss": rss, "press": press, "t2": t2, "s2": s2, "cov": cov}


def stepwise(X: np.ndarray, y: np.ndarray, names: list[str], *, f_in: float = 4.0,
             f_out: float = 4.0, min_share: float = 0.005, force: list[str] | str = "linear",
             sigma2_max: float | None = None, coloured: bool = True,
             n_effective: float | str | None = "auto", max_steps: int = 100,
             collinear: float = DEGENERATE_CORRELATION, method: str = "regression",
             share_X: np.ndarray | None = None) -> Selection:
    """Stepwise regression of y on the columns of X named ``names``.

    A candidate enters when its partial F exceeds ``f_in``, it lowers the PSE,
    and its share of the fitted output (rms of D_j x_j over rms of the fit)
    is at least ``min_share``; after each entry a term leaves when its partial
    F falls below ``f_out`` or its share below ``min_share``. The share rule
    keeps out terms that are statistically visible but physically negligible
    (on a noise-free record every term is "significant"). ``force``: terms
    always in the model; ``"linear"`` (default) forces chi and chidot where
    they are candidates, the linear stiffness and damping of every roll
    model (the D1, D2 of Table 2). ``sigma2_max`` of the PSE defaults to the
    variance of y about its fit on the forced terms (about its mean when none
    are forced): with the forced stiffness term in, the raw output variance
    would swamp the penalty. ``coloured``: partial F from the coloured-residual
    (Morelli & Klein) parameter variance; the residuals of both regressions
    are strongly correlated (derivative filters, envelope splines), and
    white-noise F values would call every small term significant.
    ``n_effective``: the N of the PSE penalty. ``"auto"`` counts independent
    samples from the residual autocorrelation of the model with every usable
    candidate, N / (1 + 2 sum of the positive autocorrelations): the B–T's
    F(t) is interpolated from a few dozen extrema, a filtered derivative
    spans a window, and charging a term only sigma2_max / N_samples lets
    spurious terms in. None uses the number of samples.
    ``share_X``: the columns the share rule weighs the terms on (same order as
    ``names``; default X). :func:`select` gives each term's values in time on
    the measured state: in ftr's weighted frequency rows a term whose motion
    lives at DC and 2 omega (chi^2, chidot^2 of Eq. 34) is a small share of the
    rows although it is 5-10 % of the moment.
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    n = y.size
    if X.shape != (n, len(names)):
        raise InputError("stepwise: X must have one column per name and one row per sample")
    if f_out > f_in:
        raise InputError("stepwise: f_out must not exceed f_in (the path could cycle)")
    usable, aside = screen(X, names, collinear)
    if isinstance(force, str) and force == "linear":
        forced = [j for j in usable if names[j] in ("chi", "chidot")]
    else:
        unknown = [f for f in force if f not in names]
        if unknown:
            raise InputError(f"stepwise: forced term(s) {', '.join(unknown)} are not candidates")
        forced = [names.index(f) for f in force if names.index(f) in usable]
    if sigma2_max is None:
        base = _fit(X, y, forced)
        sigma2_max = base["rss"] / n if forced else float(np.mean((y - y.mean()) ** 2))
    tss = float(y @ y)  # no intercept unless the constant term is a candidate
    if n_effective == "auto":
        n_pen = _effective_samples(X, y, usable)
    elif n_effective is None:
        n_pen = float(n)
    else:
        n_pen = float(n_effective)

    S = X if share_X is None else np.asarray(share_X, dtype=float)

    def shares(cols: list[int], coef: np.ndarray) -> np.ndarray:
        if not cols:
            return np.empty(0)
        parts = S[:, cols] * coef
        total = math.sqrt(float(np.mean(parts.sum(axis=1) ** 2))) or 1.0
        return np.sqrt(np.mean(parts**2, axis=0)) / total

    def record(action: str, term: str | None, cols: list[int], fval: float | None) -> Step:
        fit = _fit(X, y, cols, coloured)
        mse = fit["rss"] / n
        enter = {}
        for j in usable:
            if j in cols:
                continue
            # partial F of a candidate = t^2 of its coefficient in the enlarged model
            enter[names[j]] = float(_fit(X, y, cols + [j], coloured)["t2"][-1])
        remove = {names[j]: float(t) for j, t in zip(cols, fit["t2"])}
        step = Step(action, term, [names[j] for j in cols], fval,
                    1 - fit["rss"] / tss if tss > 0 else 0.0, mse,
                    mse + sigma2_max * len(cols) / n_pen, fit["press"], enter, remove)
        step.share = dict(zip(step.terms, shares(cols, fit["coef"]).tolist()))  # type: ignore[attr-defined]
        return step

    cols = list(forced)
    steps = [record("start", None, cols, None)]
    visited = {tuple(sorted(cols))}
    for _ in range(max_steps):
        last = steps[-1]
        entered = None
        for name in sorted(last.f_to_enter, key=last.f_to_enter.get, reverse=True):
            if last.f_to_enter[name] <= f_in:
                break
            j = names.index(name)
            trial = cols + [j]
            if tuple(sorted(trial)) in visited:
                continue
            fit = _fit(X, y, trial)
            pse = fit["rss"] / n + sigma2_max * len(trial) / n_pen
            if pse >= last.pse or shares(trial, fit["coef"])[-1] < min_share:
                continue
            entered = name
            cols = trial
            visited.add(tuple(sorted(cols)))
            steps.append(record("enter", name, cols, last.f_to_enter[name]))
            break
        if entered is None:
            # no entry: try exchanging a free term for an outside candidate of the same
            # model size (the PSE then falls with the RSS). Without it the survivor of two
            # near-collinear candidates is whichever entered first: chi*chidot^2 before
            # chi^3 on a Nayfeh-type record, 4.5x the residual of the true model
            swap = _best_swap(X, y, cols, usable, forced, last.mse * n, visited, min_share,
                              shares)
            if swap is None:
                break
            out_j, in_k = swap
            cols = [m for m in cols if m != out_j] + [in_k]
            visited.add(tuple(sorted(cols)))
            steps.append(record("swap", f"{names[out_j]} -> {names[in_k]}", cols, None))
        while True:  # backward removal after each entry
            last = steps[-1]
            share = last.share  # type: ignore[attr-defined]
            free = [t for t in last.terms if names.index(t) not in forced]
            weak = [t for t in free if last.f_to_remove[t] < f_out or share[t] < min_share]
            if not weak:
                break
            worst = min(weak, key=lambda t: (share[t] >= min_share, last.f_to_remove[t]))
            cols = [j for j in cols if names[j] != worst]
            visited.add(tuple(sorted(cols)))
            steps.append(record("remove", worst, cols, last.f_to_remove[worst]))
    final = steps[-1]
    chosen = [names.index(t) for t in final.terms]
    fit = _fit(X, y, chosen)
    sel = Selection(method, list(names), final.terms,
                    {names[j]: float(c) for j, c in zip(chosen, fit["coef"])}, steps, aside,
                    final.pse)
    sel.n_effective = n_pen

    def pse(cols: list[int]) -> float:
        return _fit(X, y, cols)["rss"] / n + sigma2_max * len(cols) / n_pen

    sel.alternatives = _alternatives(X, y, S, names, chosen, usable, forced, coloured, f_in,
                                     min_share, pse, n_pen)
    return sel


def _best_swap(X: np.ndarray, y: np.ndarray, cols: list[int], usable: list[int],
               forced: list[int], rss: float, visited: set[tuple[int, ...]],
               min_share: float, shares: Any) -> tuple[int, int] | None:
    """The exchange (free term out, outside candidate in) that lowers the RSS most, or
    None; models already visited, and ones whose new term is below ``min_share``, are
    not taken (the path cannot cycle)."""
    best, best_rss = None, rss * (1.0 - 1e-9)
    for j in cols:
        if j in forced:
            continue
        rest = [m for m in cols if m != j]
        for k in usable:
            if k in cols or tuple(sorted(rest + [k])) in visited:
                continue
            fit = _fit(X, y, rest + [k])
            if fit["rss"] < best_rss and shares(rest + [k], fit["coef"])[-1] >= min_share:
                best, best_rss = (j, k), fit["rss"]
    return best


def _alternatives(X: np.ndarray, y: np.ndarray, S: np.ndarray, names: list[str],
                  chosen: list[int], usable: list[int], forced: list[int], coloured: bool,
                  f_in: float, min_share: float, pse: Any, n_pen: float
                  ) -> list[dict[str, Any]]:
    """Candidate sets that fit as well as ``chosen`` (see the module docstring).

    For each usable candidate k outside the model, the model with k added is
    fitted; k is confounded with a free term j inside when their estimates
    correlate beyond CORRELATION_LIMIT there. Then: neither significant beside
    the other (partial F under ``f_in``) -> j replaced by k is an alternative,
    if its PSE is within the PSE's own uncertainty (relative sqrt(2 / N_eff))
    of the chosen one's; k not significant beside j -> the model with k added,
    and so is a k significant beside the model (partial F at least ``f_in``)
    that carries ``min_share`` of the moment, kept out by the PSE alone (the
    PSE's penalty is a share of the variance the linear terms leave, which on
    ftr's fundamental-weighted rows can exceed a term that is 6 % of the moment:
    chi*chidot^2 of the Nayfeh-Elzebda-Mook model);
    unless even k's upper value (estimate + 2 SE) would carry less than
    ``min_share`` of the moment (on the share columns ``S``): then the record
    does show k negligible.
    """
    base = pse(chosen)
    tol = abs(base) * 2.0 * math.sqrt(2.0 / max(n_pen, 1.0))
    free = [j for j in chosen if j not in forced]
    out: list[dict[str, Any]] = []
    seen: set[tuple[int, ...]] = set()
    for k in usable:
        if k in chosen:
            continue
        cols = chosen + [k]
        fit = _fit(X, y, cols, coloured)
        sd = np.sqrt(np.clip(np.diag(fit["cov"]), 1e-300, None))
        corr = fit["cov"][-1] / (sd[-1] * sd)
        t2 = fit["t2"]
        total = math.sqrt(float(np.mean((S[:, cols] @ fit["coef"]) ** 2))) or 1.0
        size = math.sqrt(float(np.mean(S[:, k] ** 2))) / total
        share = abs(float(fit["coef"][-1])) * size
        upper = (abs(float(fit["coef"][-1])) + 2 * float(sd[-1])) * size
        if t2[-1] >= f_in and share >= min_share:
            # significant and not negligible: only the PSE penalty (a share of the
            # variance the linear terms leave) kept k out
            key = tuple(sorted(cols))
            if key not in seen:
                seen.add(key)
                out.append({"terms": [names[m] for m in cols], "pse": pse(cols),
                            "kind": "pse",
                            "coefficients": {names[m]: float(c)
                                             for m, c in zip(cols, fit["coef"])},
                            "why": f"{names[k]} is significant beside the chosen terms "
                            f"(partial F {t2[-1]:.3g}) and carries {100 * share:.2g} % of the "
                            "moment; only the PSE penalty kept it out"})
            continue
        for j in free:
            i = cols.index(j)
            c = float(corr[i])
            if abs(c) <= CORRELATION_LIMIT:
                continue
            pair = (f"{names[j]} and {names[k]} are confounded on this record (estimate "
                    f"correlation {c:+.5f})")
            if t2[-1] < f_in and t2[i] < f_in:
                swap = [m for m in chosen if m != j] + [k]
                key = tuple(sorted(swap))
                p_swap = pse(swap)
                if key not in seen and p_swap <= base + tol:
                    seen.add(key)
                    out.append({"terms": [names[m] for m in swap], "pse": p_swap,
                                "kind": "swap",
                                "why": pair + f": either fits as well; {names[j]} kept for "
                                "the lower PSE"})
            if t2[-1] < f_in and upper >= min_share:
                key = tuple(sorted(cols))
                if key not in seen:
                    seen.add(key)
                    out.append({"terms": [names[m] for m in cols], "pse": pse(cols),
                                "kind": "add", "why": pair + f": {names[k]} is not "
                                "significant beside "
                                f"{names[j]} (partial F {t2[-1]:.3g}), nor can the record "
                                "show it absent"})
    return out


def _effective_samples(X: np.ndarray, y: np.ndarray, usable: list[int]) -> float:
    """N / (1 + 2 sum of the leading positive residual autocorrelations)."""
    fit = _fit(X, y, usable)
    r = y - X[:, usable] @ fit["coef"] if usable else y.copy()
    r = r - r.mean()
    n = r.size
    if n < 4 or not np.any(r):
        return float(n)
    fr = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(fr * np.conj(fr))[:n]
    ac = ac / ac[0]
    stop = np.flatnonzero(ac[1:] <= 0)
    k = int(stop[0]) + 1 if stop.size else n
    tau = 1.0 + 2.0 * float(np.sum(ac[1:k]))
    return float(n / max(tau, 1.0))


def _estimator_for(method: str, **settings: Any) -> Estimator:
    from .estimators import get_estimator, searchable

    est = get_estimator(method, **settings)
    if not est.searchable():
        raise InputError(f"selection works on a regression; method '{method}' builds none "
                         f"(use {', '.join(searchable())}, then refit the structure with it)")
    return est


def select(record: RollRecord, method: str | None = None,
           candidates: str | list[str] = "poly:3+abs", *, f_in: float = 4.0,
           f_out: float = 4.0, min_share: float = 0.005, force: list[str] | str = "linear",
           degree_table_max: int | None = None, **settings: Any) -> Selection:
    """Choose terms from ``candidates`` for ``record`` by stepwise regression.

    ``method``: the estimator whose regression is searched, any searchable one
    of the registry (``rockid.estimators.searchable()``: ``ftr``, ``ee``,
    ``bt``, ...); None (or ``"auto"``) lets the selector choose (the module
    docstring: ftr first, then bt, ee where ftr's choice fails its validation
    or is not determined). ``settings`` are that estimator's (only with a
    named method), checked as ``identify`` checks them, and the record is
    prepared (checked, resampled when uneven) the same way.
    ``degree_table_max``: also build the degree table up to that degree.
    """
    kw = dict(f_in=f_in, f_out=f_out, min_share=min_share, force=force)
    if method is not None and method != "auto":
        sel = _select_with(method, record, candidates, settings, **kw)
        sel.selector = {"method": method, "why": "asked for", "tried": []}
    else:
        if settings:
            raise InputError("estimator settings (" + ", ".join(sorted(settings)) + ") need "
                             "a method: give one (--method ftr, ee or bt)")
        sel = _select_auto(record, candidates, **kw)
    if degree_table_max:
        est = _estimator_for(sel.method, **(settings if method not in (None, "auto") else {}))
        sel.degree_table = _degree_rows(est, est.prepare(record, poly_terms(1, True)),
                                        degree_table_max)
    return sel


def _select_with(method: str, record: RollRecord, candidates: str | list[str],
                 settings: dict[str, Any], *, f_in: float, f_out: float, min_share: float,
                 force: list[str] | str) -> Selection:
    """Stepwise selection on one method's regression, its alternatives and validation."""
    terms = parse_terms(candidates)
    est = _estimator_for(method, **settings)
    prepared = est.prepare(record, terms)
    # the candidates are free-oscillation models: a record that does not oscillate has
    # no structure of theirs to select (noise, a spike, a ramp), as every estimator says
    if prepared.u is None:
        prepared.require_oscillation()
    reg = est.build_regression(prepared, terms)
    names = list(reg.names)
    extra = list(reg.nuisance)
    if force == "linear":
        force = [n for n in ("chi", "chidot") if n in names]
    sel = stepwise(reg.X, reg.y, names + extra, f_in=f_in, f_out=f_out, min_share=min_share,
                   force=list(force) + extra, method=method,
                   coloured=reg.residuals == "coloured",
                   # white residuals (ftr's frequency samples of white noise are nearly
                   # independent): every row counts. Their autocorrelation on a clean
                   # record is the full model's systematic misfit, not noise: it gave
                   # N_eff = 5 on the Nayfeh-Elzebda-Mook record and stopped the search
                   # after one term
                   n_effective="auto" if reg.residuals == "coloured" else None,
                   share_X=_time_columns(prepared, terms, reg.trim, len(extra)))
    if extra:
        sel.selected_terms = [t for t in sel.selected_terms if t not in extra]
        sel.coefficients = {k: v for k, v in sel.coefficients.items() if k not in extra}
        sel.candidates = names
        for alt in sel.alternatives:
            alt["terms"] = [t for t in alt["terms"] if t not in extra]
    sel.trim = float(reg.trim)
    sel.prepared = prepared
    # the model of every usable candidate (and the nuisance columns), the yardstick
    aside = {a["term"] for a in sel.set_aside}
    cols = [j for j, nm in enumerate(names + extra) if nm not in aside]
    full = _fit(reg.X, reg.y, cols)
    full_coef = {(names + extra)[j]: float(c) for j, c in zip(cols, full["coef"])}
    sel.full_model = {k: v for k, v in full_coef.items() if k not in extra}
    sel.validation = validate(prepared, sel.selected_terms, sel.coefficients,
                              sel.full_model, sel.trim)
    # a term kept out by the PSE alone is an alternative only where it shows in the judge
    # every model faces, the simulation: a term the method's own regression error makes
    # "significant" (chi^2*chidot beside Eq. 33's terms in ftr, F 30-190) does not
    # improve it; chi*chidot^2 of the Nayfeh-Elzebda-Mook model does
    base_miss = (sel.validation or {}).get("rms")
    kept = []
    for alt in sel.alternatives:
        coef = alt.pop("coefficients", None)
        if alt.get("kind") == "pse":
            if base_miss is None:
                continue
            terms_k = [t for t in alt["terms"] if t not in extra]
            m_k = _simulation_miss(prepared, terms_k, [coef[t] for t in terms_k], sel.trim)
            scale = float(np.sqrt(np.mean((prepared.chi - sel.trim) ** 2)))
            if not base_miss - m_k > float(prepared.noise) + PRECISION * scale:
                continue
            alt["why"] += (f"; with it the simulation misses by {m_k:.3g} rad rms instead of "
                           f"{base_miss:.3g}")
        kept.append(alt)
    sel.alternatives = kept
    _verdict(sel)
    return sel


def _verdict(sel: Selection) -> None:
    """trusted and warnings from the alternatives and the validation."""
    sel.warnings = []
    if sel.alternatives:
        sel.warnings.append(
            f"the record does not determine the structure: {len(sel.alternatives)} "
            "alternative(s) fit as well (" + "; ".join(
                f"{', '.join(a['terms'])}: {a['why']}" for a in sel.alternatives) + ")")
    if sel.validation is not None and not sel.validation["passed"]:
        sel.warnings.append(sel.validation["message"])
    sel.trusted = not sel.warnings


def _select_auto(record: RollRecord, candidates: str | list[str], **kw: Any) -> Selection:
    """The selector chooses itself: the first of :data:`AUTO_ORDER` whose choice passes
    its validation (untrusted if it has alternatives); else the first that ran,
    untrusted."""
    from .estimators import searchable

    order = [m for m in AUTO_ORDER if m in searchable()]
    tried: list[dict[str, Any]] = []
    results: list[Selection] = []
    first_error: RockidError | None = None
    for m in order:
        try:
            sel = _select_with(m, record, candidates, {}, **kw)
        except RockidError as exc:
            first_error = first_error or exc
            tried.append({"method": m, "selected_terms": None, "trusted": False,
                          "why": str(exc)})
            continue
        results.append(sel)
        ok = sel.validation is None or sel.validation["passed"]
        tried.append({"method": m, "selected_terms": sel.selected_terms,
                      "trusted": sel.trusted,
                      "why": ("validated" + ("" if sel.trusted else
                              ", not determined: " + "; ".join(sel.warnings)))
                      if ok else sel.validation["message"]})
        if ok:
            # a validated choice is the answer; alternatives make it untrusted and are
            # named, they are not a reason to prefer a method further down the list
            break
    if not results:
        raise first_error if first_error else InputError("no searchable method")
    valid = [r for r in results if r.validation is None or r.validation["passed"]]
    chosen = (valid or results)[0]
    if chosen.method == order[0]:
        why = (f"{order[0]}: the weighted Fourier-transform regression, the selector "
               "closest to the Cramér-Rao bound")
    else:
        why = (f"{chosen.method}, because " + "; ".join(
            f"{t['method']}: {t['why']}" for t in tried if t["method"] != chosen.method))
    if not valid:
        why += " (no method's choice passed its validation; the first is reported, untrusted)"
    chosen.selector = {"method": chosen.method, "why": why, "tried": tried}
    _oe_arbiter(chosen, record, kw["f_in"], kw["min_share"])
    return chosen


def _oe_arbiter(sel: Selection, record: RollRecord, f_in: float, min_share: float) -> None:
    """Output error decides the terms the regression left in doubt (in place).

    A regression's partial F is only as good as its regression: ftr's weighted rows
    and ee's derivatives carry their own small errors, which make a spurious term
    look significant (chi^2*chidot beside Eq. 33's terms, F 30-190) or hide a true
    one (chidot*|chidot| of the Elzebda model, F 7 against oe's 79). Output error
    is at the Cramér–Rao bound. The candidates outside the model whose regression
    partial F is at least :data:`ARBITER_SCREEN` (at most :data:`ARBITER_TERMS`,
    largest first, and those of the alternatives) are each added to the model and
    fitted by oe. The likelihood-ratio F of the best, (RSS - RSS_k) / RSS_k *
    (N_eff - p), with N_eff from the residual autocorrelation, above
    :data:`ARBITER_F` (chi-square p = 0.001) with a share of the moment of at
    least ``min_share`` adds it (and the test is repeated once). A term whose
    estimate + 2 oe standard errors is below :data:`ARBITER_RESOLUTION` of the
    moment, or that is significant but below ``min_share``, is absent (the
    record bounds it), and the alternatives that hold it are dropped; any other
    is in doubt. Then each
    free term of the model is left out in turn: with an F below ``f_in`` it goes,
    below :data:`ARBITER_LOW` it is in doubt. A structure in doubt is named as an
    alternative (the record cannot decide it). A model oe cannot fit (it
    diverges) counts as an infinite RSS.
    """
    from .estimators import get_estimator
    from .estimators.oe import misfit_reasons
    from .model import RollModel

    prepared = sel.prepared
    if prepared is None or prepared.u is not None:
        return
    last = sel.steps[-1]
    outside = sorted((t for t, f in last.f_to_enter.items() if f >= ARBITER_SCREEN),
                     key=last.f_to_enter.get, reverse=True)[:ARBITER_TERMS]
    for alt in sel.alternatives:
        outside += [t for t in alt["terms"] if t not in sel.selected_terms and t not in outside]

    def fit(terms: list[str]) -> tuple[float, Any]:
        try:
            res = get_estimator("oe", terms=",".join(terms), max_nfev=ARBITER_NFEV).fit(
                record).result_
        except RockidError:
            return math.inf, None
        r = res.resid
        if r is None or not np.all(np.isfinite(r)):
            return math.inf, None
        return float(r @ r), res

    model = list(sel.selected_terms)
    rss, res = fit(model)
    info: dict[str, Any] = {"tested": [], "F": {}, "share": {}, "added": [], "absent": [],
                            "removed": []}
    undecided: dict[str, tuple[float, float]] = {}
    for round_ in range(2):
        best = None
        for k in outside:
            # the second round (after an addition) retests the terms that had a case
            if k in model or (round_ and info["F"].get(k, 0.0) < f_in):
                continue
            rss_k, res_k = fit(model + [k])
            if res_k is None:
                continue
            n_eff = _effective_samples(np.zeros((res_k.resid.size, 0)), res_k.resid, [])
            f = (rss - rss_k) / max(rss_k, 1e-300) * max(n_eff - len(model) - 3, 1.0)
            size = _term_shares(prepared, model + [k], [0.0] * len(model) + [1.0],
                                res_k.trim, total=_moment_rms(prepared, model + [k],
                                                              list(res_k.coefficients),
                                                              res_k.trim))[-1]
            share = abs(float(res_k.coefficients[-1])) * size
            se = (float(res_k.std_errors[-1]) if res_k.std_errors is not None
                  else math.inf)
            upper = (abs(float(res_k.coefficients[-1])) + 2 * se) * size
            if k not in info["tested"]:
                info["tested"].append(k)
            info["F"][k] = float(f) if math.isfinite(f) else 1e300
            info["share"][k] = float(share)
            if f >= ARBITER_F and share >= min_share:
                if best is None or (f, -rss_k) > (best[0], -best[2]):
                    best = (f, k, rss_k, res_k)
            elif upper < ARBITER_RESOLUTION or (share < min_share and f >= ARBITER_F):
                # bounded below the resolution, or significant but negligible: absent
                if k not in info["absent"]:
                    info["absent"].append(k)
                undecided.pop(k, None)
            else:
                undecided[k] = (f, upper)
        if best is None:
            break
        _, k, rss, res = best
        model.append(k)
        info["added"].append(k)
        undecided.pop(k, None)
        if k in info["absent"]:
            info["absent"].remove(k)
    # and each free term of the model, left out: one oe does not need goes
    for j in [t for t in model if t not in ("chi", "chidot")]:
        if not math.isfinite(rss):
            break
        rest = [t for t in model if t != j]
        rss_j, res_j = fit(rest)
        n_eff = _effective_samples(np.zeros((res.resid.size, 0)), res.resid, [])
        f = (rss_j - rss) / max(rss, 1e-300) * max(n_eff - len(model) - 2, 1.0)
        info["F"][f"without {j}"] = float(f) if math.isfinite(f) else 1e300
        if res_j is not None and f < f_in:
            model, rss, res = rest, rss_j, res_j
            info["removed"].append(j)
        elif res_j is not None and f < ARBITER_LOW:
            undecided[f"-{j}"] = (f, math.nan)
    sel.arbiter = info
    if res is not None:
        # the structure's coefficients by oe (at the bound), and its validation by oe's
        # own free simulation of the whole record from its fitted initial state: oe
        # distrusts a fit whose residual is beyond the noise. The segment simulation's
        # local state estimates miss by 1.5 % of the amplitude on the Nayfeh-Elzebda-Mook
        # record even for the true model, too coarse a judge once oe has fitted it
        sel.selected_terms = model
        sel.coefficients = dict(zip(res.names, map(float, res.coefficients)))
        sel.trim = float(res.trim)
        info["coefficients"] = "oe"
        rms = float(np.sqrt(np.mean(res.resid**2)))
        noise = float(res.diagnostics.get("sigma_est", prepared.noise))
        # oe's own misfit rule (a residual beyond the noise, a stiffness run off), not its
        # identifiability verdict: a record may determine the structure and still hold two
        # coefficients nearly as one (chi, chidot over 150 van der Pol cycles, -0.9995)
        misfit = misfit_reasons(res.terms, np.asarray(res.coefficients), prepared, rms,
                                noise)
        v: dict[str, Any] = {"passed": not misfit, "rms": rms, "rms_full": None,
                             "noise_std": noise, "holds_cycle": None, "judge": "oe",
                             "message": "output error does not fit the selected structure: "
                             + "; ".join(misfit) if misfit else None,
                             "summary": f"oe's free simulation of the whole record misses "
                             f"it by {rms:.3g} rad rms; noise {noise:.2g}"}
        _judge_cycle(v, prepared, RollModel(model, list(res.coefficients), trim=res.trim))
        # a record no simulation can judge (noise-dominated, too short) stays so: oe's
        # residual at the noise level says nothing there
        sel.validation = sel.validation if (sel.validation or {}).get("unvalidatable") else v
    # alternatives the output-error tests decided: those holding a term shown absent, and
    # the chosen structure itself
    sel.alternatives = [a for a in sel.alternatives
                        if not set(a["terms"]) & set(info["absent"])
                        and set(a["terms"]) != set(sel.selected_terms)]
    # a test between f_in and ARBITER_F decides nothing: that structure stays possible
    for k, (f, upper) in undecided.items():
        terms = ([t for t in model if t != k[1:]] if k.startswith("-")
                 else model + [k] if k not in model else None)
        if terms is None or any(set(a["terms"]) == set(terms) for a in sel.alternatives):
            continue
        if k.startswith("-"):
            why = (f"output error cannot decide whether {k[1:]} is needed: leaving it out "
                   f"raises the residual by a likelihood-ratio F of {f:.3g}, between "
                   f"{f_in:g} and {ARBITER_LOW:g}")
        else:
            why = (f"output error cannot decide {k}: likelihood-ratio F {f:.3g} (adds at "
                   f"{ARBITER_F:g}), and its estimate + 2 standard errors could carry "
                   f"{100 * upper:.2g} % of the moment (the record bounds a term absent "
                   f"below {100 * ARBITER_RESOLUTION:g} %)")
        sel.alternatives.append({"terms": terms, "pse": math.nan, "kind": "oe", "why": why})
    _verdict(sel)


def _term_shares(prepared: PreparedRecord, names: list[str], coef: list[float],
                 trim: float, total: float | None = None) -> np.ndarray:
    """Each term's share of the moment (rms of D_j term_j over rms of the sum, or over
    ``total``) in time on the record's smoothed state."""
    S = _time_columns(prepared, parse_terms(names), trim, 0)
    parts = S * np.asarray(coef)
    if total is None:
        total = math.sqrt(float(np.mean(parts.sum(axis=1) ** 2)))
    return np.sqrt(np.mean(parts**2, axis=0)) / (total or 1.0)


def _moment_rms(prepared: PreparedRecord, names: list[str], coef: list[float],
                trim: float) -> float:
    """The rms of the model's moment sum D_j term_j in time on the record."""
    S = _time_columns(prepared, parse_terms(names), trim, 0)
    return math.sqrt(float(np.mean((S @ np.asarray(coef)) ** 2)))


def validate(prepared: PreparedRecord, terms: list[str], coefficients: dict[str, float],
             full: dict[str, float], trim: float) -> dict[str, Any]:
    """The chosen model against the record and against the model of every candidate.

    Both are simulated on the record in segments from the record's own states
    (:func:`rockid.adequacy.segment_simulation`); the chosen model passes when
    its rms miss is what the noise explains (``NOISE_RATIO_LIMIT`` times the
    noise, plus :data:`PRECISION` of the record's rms), or at most
    :data:`VALIDATION_RATIO` times the full model's plus the noise where the
    full model (which nests the truth) itself reproduces the record to within
    :data:`YARDSTICK_NRMSE` (a method's own error on a clean record: ee's
    derivatives), and when it holds the record's limit cycle
    (:func:`holds_cycle`). A model with an input term is not simulated.
    """
    from .adequacy import NOISE_RATIO_LIMIT
    from .model import RollModel

    rec = prepared.record
    noise = float(prepared.noise)
    out: dict[str, Any] = {"passed": True, "rms": None, "rms_full": None, "noise_std": noise,
                           "holds_cycle": None, "message": None, "summary": "not simulated"}
    model = RollModel(terms, [coefficients[t] for t in terms], trim=trim)
    if model.needs_input or not prepared.omega0 > 0:
        # not validated is not trusted (a forced model or a record without a frequency)
        out.update(passed=False, unvalidatable=True,
                   message="the selected model could not be validated by "
                   "simulation (a forced model, or no oscillation frequency)")
        return out

    rms = _simulation_miss(prepared, terms, [coefficients[t] for t in terms], trim)
    if math.isnan(rms):
        out.update(passed=False, unvalidatable=True,
                   summary="the record is too short to simulate a segment",
                   message="the selected model could not be validated by simulation: the "
                   "record is too short to simulate a segment of two cycles")
        return out
    rms_full = _simulation_miss(prepared, list(full), list(full.values()), trim)
    scale = float(np.sqrt(np.mean((rec.chi - trim) ** 2)))
    if not noise < NOISE_SHARE_LIMIT * scale:
        out.update(passed=False, rms=rms, rms_full=rms_full, unvalidatable=True,
                   summary=f"the record's noise ({noise:.2g} rad) is {noise / scale:.0%} of "
                   "its rms", message="the selected model could not be validated: the "
                   f"record's noise level ({noise:.2g} rad) is {noise / scale:.0%} of its "
                   "rms, no model's simulation can be told from another's")
        return out
    # what the noise explains (a correct model's segments miss by 1.1-1.4x the noise,
    # adequacy's calibration), with a floor for rounding and a method's own error on a
    # clean record
    explained = NOISE_RATIO_LIMIT * noise + PRECISION * scale
    # the full model is a yardstick only where it reproduces the record itself
    yardstick = rms_full if rms_full <= explained + YARDSTICK_NRMSE * scale else None
    allowed = max(explained, VALIDATION_RATIO * yardstick + noise if yardstick is not None
                  else 0.0)
    out.update(rms=rms, rms_full=rms_full, allowed=allowed)
    out["summary"] = (f"segment simulation misses the record by {rms:.3g} rad rms (allowed "
                      f"{allowed:.3g}); all {len(full)} candidates by {rms_full:.3g}; noise "
                      f"{noise:.2g}")
    if not rms <= allowed:
        out["passed"] = False
        out["message"] = (f"the selected model misses the record in simulation by {rms:.3g} "
                          f"rad rms, more than the noise ({noise:.2g}) explains"
                          + (f" and than the model of all {len(full)} candidates "
                             f"({rms_full:.3g})" if yardstick is not None else "")
                          + ": it lacks a term the record shows (or this method's "
                          "regression cannot see it); try another method (--method) or more "
                          "candidates")
    _judge_cycle(out, prepared, model)
    return out


def _judge_cycle(verdict: dict[str, Any], prepared: PreparedRecord, model: Any) -> None:
    """Add :func:`holds_cycle`'s test to a validation ``verdict`` (in place): its
    ``holds_cycle`` and summary, and a failure with the reason where the model does not
    keep the record's limit cycle. A record that ends in no cycle leaves it as it is."""
    cycle = holds_cycle(prepared, model)
    if cycle is not None:
        verdict["holds_cycle"] = cycle["held"]
        verdict["summary"] += "; " + cycle["summary"]
        if not cycle["held"]:
            verdict["passed"] = False
            verdict["message"] = "; ".join(m for m in (verdict["message"], cycle["summary"])
                                           if m)


def _simulation_miss(prepared: PreparedRecord, terms: list[str], coefficients: list[float],
                     trim: float) -> float:
    """The rms miss of the model's segment simulation on the record (rad; inf where it
    diverges, nan where the record holds no segment)."""
    from .adequacy import segment_simulation
    from .model import RollModel

    rec = prepared.record
    got = segment_simulation(RollModel(terms, coefficients, trim=trim), rec.t, rec.chi,
                             prepared.omega0)
    if got is None:
        return math.nan
    sim, covered = got
    e = rec.chi[covered] - sim[covered]
    return float(np.sqrt(np.mean(e**2))) if np.all(np.isfinite(e)) else math.inf


def holds_cycle(prepared: PreparedRecord, model: Any) -> dict[str, Any] | None:
    """Whether ``model`` keeps the limit cycle the record ends in; None when the record
    does not end in one (its last fifth of extrema varies by more than
    :data:`~rockid.identifiability.ONE_AMPLITUDE_SPREAD`).

    The model is run on from the record's last extremum for :data:`CYCLE_RUN`
    cycles (the compiled kernel's extremum finder); its last extremum must be
    within :data:`CYCLE_TOLERANCE` of the record's cycle amplitude. A model
    without that cycle (linear, unstable or over-damped at that amplitude)
    decays from it or grows away.
    """
    from . import dynamics
    from .identifiability import ONE_AMPLITUDE_SPREAD

    ext = prepared.extrema()
    if ext.n < 10:
        return None
    mags = np.abs(ext.x - model.trim)
    tail = mags[-max(4, ext.n // 5):]
    amp = float(np.mean(tail))
    if not amp > 0 or float(np.ptp(tail)) / amp > ONE_AMPLITUDE_SPREAD:
        return None
    period = 2 * math.pi / prepared.omega0
    run = dynamics.extrema(model.terms, model.coefficients, float(ext.x[-1] - model.trim), 0.0,
                           (0.0, CYCLE_RUN * period), stop_abs=50.0 * amp,
                           max_steps=2000 * CYCLE_RUN)
    if run.status in (1, 3) or run.t.size < 4:
        held, end = False, math.inf
    else:
        end = float(np.mean(np.abs(run.x[-2:])))
        held = abs(end - amp) <= CYCLE_TOLERANCE * amp
    if held:
        summary = f"holds the record's limit cycle (amplitude {amp:.3g} rad)"
    elif math.isfinite(end):
        summary = (f"the selected model does not hold the record's limit cycle: run on from "
                   f"the record's end (amplitude {amp:.3g} rad) it goes to {end:.3g} rad in "
                   f"{CYCLE_RUN} cycles")
    else:
        summary = (f"the selected model does not hold the record's limit cycle of amplitude "
                   f"{amp:.3g} rad: run on from the record's end it diverges")
    return {"held": held, "amplitude": amp, "end": end, "summary": summary}


def _time_columns(prepared: PreparedRecord, terms: tuple[Term, ...], trim: float,
                  n_nuisance: int) -> np.ndarray:
    """Each term's values in time on the (smoothed) measured state about the trim, and
    zero columns for the nuisance ones: what the share rule weighs terms on."""
    from .derivatives import smoothed_state

    xs, xd, _ = smoothed_state(prepared.chi, prepared.omega0, prepared.dt)
    cols = [t.evaluate(xs - trim, xd, prepared.u) for t in terms]
    cols += [np.zeros_like(xs)] * n_nuisance
    return np.column_stack(cols)


def degree_table(record: RollRecord, method: str | None = None, max_degree: int = 5,
                 **settings: Any) -> list[dict[str, Any]]:
    """The paper's Table 2: D1, D2 and the least-square error for polynomial degrees.

    For each degree 1..max_degree, every polynomial term of Eq. (32) up to that
    degree, with and without chidot*|chi|, fitted at once. Terms the
    regression cannot see (no first harmonic, or collinear with a lower one)
    are left out and listed. ``method`` as in :func:`select`.
    """
    from .estimators import DEFAULT_SEARCH

    est = _estimator_for(method or DEFAULT_SEARCH, **settings)
    return _degree_rows(est, est.prepare(record, poly_terms(1, True)), max_degree)


def _degree_rows(est: Estimator, prepared: PreparedRecord,
                 max_degree: int) -> list[dict[str, Any]]:
    from .progress import track

    rows = []
    cells = [(with_abs, deg) for with_abs in (True, False) for deg in range(1, max_degree + 1)]
    for with_abs, deg in track(cells, len(cells), "degree table", "fits"):
        terms = poly_terms(deg, with_abs)
        reg = est.build_regression(prepared, terms)
        X, y = reg.X, reg.y
        # the nuisance columns (ftr's end terms c0 + c1 j w) stay in the fit, as in
        # select(): without them the end effects leak into D2, D3
        names = list(reg.names) + list(reg.nuisance)
        usable, aside = screen(X, names)
        fit = _fit(X, y, usable)
        coef = {names[j]: float(c) for j, c in zip(usable, fit["coef"])}
        usable = [j for j in usable if names[j] not in reg.nuisance]
        rows.append({"degree": deg, "with_abs": with_abs, "D1": coef.get("chi"),
                     "D2": coef.get("chidot"), "D3": coef.get("chidot*|chi|"),
                     "lse": fit["rss"] / y.size, "n_terms": len(usable),
                     "left_out": [a["term"] for a in aside]})
    return rows


def degree_table_text(rows: list[dict[str, Any]]) -> str:
    """The degree table (the paper's Table 2) as text: one row per degree and form."""
    def num(v: Any) -> str:
        return f"{v:12.5g}" if v is not None else f"{'-':>12}"

    lines = [f"{'degree':>6} {'|chi| term':>10} {'D1':>12} {'D2':>12} {'D3':>12} "
             f"{'LSE':>12} {'terms':>5}  left out"]
    for r in rows:
        lines.append(f"{r['degree']:>6} {'with' if r['with_abs'] else 'without':>10} "
                     f"{num(r['D1'])} {num(r['D2'])} {num(r['D3'])} {num(r['lse'])} "
                     f"{r['n_terms']:>5}  {', '.join(r['left_out']) or '-'}")
    return "\n".join(lines)


def selected_terms(sel: Selection) -> tuple[Term, ...]:
    return parse_terms(sel.selected_terms)
