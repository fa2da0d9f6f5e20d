"""Stepwise regression of y on the columns of X: the search alone (no estimator).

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
share of the fitted output. After stepping, the candidate sets that fit as
well as the chosen one are named with the reason (``Selection.alternatives``).

Before stepping, only candidate columns that are identically zero (even
terms in the B–T's first-harmonic regression) or numerically one column with
an earlier candidate (cosine above
:data:`~rockid.identifiability.DEGENERATE_CORRELATION`) are set aside and
reported. Every other candidate, however collinear, goes to the F-tests: a
term is never dropped before it is tested (a fixed 0.999 screen set the true
chidot*|chi| of Eq. 33 aside as "confounded with chidot" on records of 40-55 s,
whose growth transient separates the two).

This module works on X, y and the column names only: which regression is
searched, and what is done with the choice, is ``orchestrate``'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import InputError
from ..identifiability import CORRELATION_LIMIT, DEGENERATE_CORRELATION, screen_columns
from ..terms import Term, parse_terms

__all__ = ["Step", "Selection", "screen", "fit_columns", "stepwise", "effective_samples",
           "selected_terms"]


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
    "why"}``); ``validation``: the simulation check
    (:func:`~rockid.selection.validate`); ``trusted``: validated and no
    alternatives, else False with ``warnings`` saying why; ``selector``: which
    method's regression was searched and why (``{"method", "why", "tried"}``).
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


def selected_terms(sel: Selection) -> tuple[Term, ...]:
    return parse_terms(sel.selected_terms)


def screen(X: np.ndarray, names: list[str], collinear: float = DEGENERATE_CORRELATION
           ) -> tuple[list[int], list[dict[str, Any]]]:
    """Indices of usable columns, and the ones set aside with the reason
    (:func:`rockid.identifiability.screen_columns`)."""
    return screen_columns(X, names, collinear)


def fit_columns(X: np.ndarray, y: np.ndarray, cols: list[int],
                coloured: bool = False) -> dict[str, Any]:
    """Least squares of y on the columns ``cols`` of X: coefficients, RSS, PRESS, each
    coefficient's t^2 (``coloured``: from the coloured-residual parameter variance),
    the residual variance and the covariance."""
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
        from ..uncertainty import coloured_covariance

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
    forced = _forced_columns(force, names, usable)
    if sigma2_max is None:
        base = fit_columns(X, y, forced)
        sigma2_max = base["rss"] / n if forced else float(np.mean((y - y.mean()) ** 2))
    if n_effective == "auto":
        n_pen = effective_samples(X, y, usable)
    elif n_effective is None:
        n_pen = float(n)
    else:
        n_pen = float(n_effective)
    search = _Search(X, y, names, X if share_X is None else np.asarray(share_X, dtype=float),
                     usable, forced, coloured, sigma2_max, n_pen,
                     float(y @ y))  # no intercept unless the constant term is a candidate
    steps = search.walk(f_in, f_out, min_share, max_steps)
    final = steps[-1]
    chosen = [names.index(t) for t in final.terms]
    fit = fit_columns(X, y, chosen)
    sel = Selection(method, list(names), final.terms,
                    {names[j]: float(c) for j, c in zip(chosen, fit["coef"])}, steps, aside,
                    final.pse)
    sel.n_effective = n_pen
    sel.alternatives = _alternatives(X, y, search.S, names, chosen, usable, forced, coloured,
                                     f_in, min_share, search.pse_of, n_pen)
    return sel


def _forced_columns(force: list[str] | str, names: list[str], usable: list[int]) -> list[int]:
    """The usable columns always in the model: chi and chidot for ``"linear"``, else the
    named ones (each must be a candidate)."""
    if isinstance(force, str) and force == "linear":
        return [j for j in usable if names[j] in ("chi", "chidot")]
    unknown = [f for f in force if f not in names]
    if unknown:
        raise InputError(f"stepwise: forced term(s) {', '.join(unknown)} are not candidates")
    return [names.index(f) for f in force if names.index(f) in usable]


@dataclass
class _Search:
    """One stepwise search: the regression, its usable and forced columns, the share
    columns ``S``, the PSE's penalty (``sigma2_max`` over ``n_pen`` per term) and the
    total sum of squares ``tss`` of R^2."""

    X: np.ndarray
    y: np.ndarray
    names: list[str]
    S: np.ndarray
    usable: list[int]
    forced: list[int]
    coloured: bool
    sigma2_max: float
    n_pen: float
    tss: float

    def shares(self, cols: list[int], coef: np.ndarray) -> np.ndarray:
        """Each term's share of the fitted output on the share columns."""
        if not cols:
            return np.empty(0)
        parts = self.S[:, cols] * coef
        total = math.sqrt(float(np.mean(parts.sum(axis=1) ** 2))) or 1.0
        return np.sqrt(np.mean(parts**2, axis=0)) / total

    def pse_of(self, cols: list[int]) -> float:
        """The PSE of the model of ``cols``."""
        return (fit_columns(self.X, self.y, cols)["rss"] / self.y.size
                + self.sigma2_max * len(cols) / self.n_pen)

    def step(self, action: str, term: str | None, cols: list[int],
             fval: float | None) -> Step:
        """The step to the model of ``cols``: its fit, and the partial F of every
        candidate outside (to enter) and every term inside (to remove)."""
        X, y, names, n = self.X, self.y, self.names, self.y.size
        fit = fit_columns(X, y, cols, self.coloured)
        mse = fit["rss"] / n
        enter = {}
        for j in self.usable:
            if j in cols:
                continue
            # partial F of a candidate = t^2 of its coefficient in the enlarged model
            enter[names[j]] = float(fit_columns(X, y, cols + [j], self.coloured)["t2"][-1])
        remove = {names[j]: float(t) for j, t in zip(cols, fit["t2"])}
        step = Step(action, term, [names[j] for j in cols], fval,
                    1 - fit["rss"] / self.tss if self.tss > 0 else 0.0, mse,
                    mse + self.sigma2_max * len(cols) / self.n_pen, fit["press"], enter, remove)
        step.share = dict(zip(step.terms, self.shares(cols, fit["coef"]).tolist()))  # type: ignore[attr-defined]
        return step

    def walk(self, f_in: float, f_out: float, min_share: float, max_steps: int) -> list[Step]:
        """The path from the forced terms: an entry (or else a swap) at a time, each
        followed by the removals it calls for, until neither is possible."""
        names = self.names
        cols = list(self.forced)
        steps = [self.step("start", None, cols, None)]
        visited = {tuple(sorted(cols))}
        for _ in range(max_steps):
            last = steps[-1]
            entered = self._entry(last, cols, visited, f_in, min_share)
            if entered is not None:
                cols = cols + [names.index(entered)]
                visited.add(tuple(sorted(cols)))
                steps.append(self.step("enter", entered, cols, last.f_to_enter[entered]))
            else:
                # no entry: try exchanging a free term for an outside candidate of the same
                # model size (the PSE then falls with the RSS). Without it the survivor of
                # two near-collinear candidates is whichever entered first: chi*chidot^2
                # before chi^3 on a Nayfeh-type record, 4.5x the residual of the true model
                swap = _best_swap(self.X, self.y, cols, self.usable, self.forced,
                                  last.mse * self.y.size, visited, min_share, self.shares)
                if swap is None:
                    break
                out_j, in_k = swap
                cols = [m for m in cols if m != out_j] + [in_k]
                visited.add(tuple(sorted(cols)))
                steps.append(self.step("swap", f"{names[out_j]} -> {names[in_k]}", cols, None))
            # backward removal after each entry
            while (worst := self._weakest(steps[-1], f_out, min_share)) is not None:
                last = steps[-1]
                cols = [j for j in cols if names[j] != worst]
                visited.add(tuple(sorted(cols)))
                steps.append(self.step("remove", worst, cols, last.f_to_remove[worst]))
        return steps

    def _entry(self, last: Step, cols: list[int], visited: set[tuple[int, ...]], f_in: float,
               min_share: float) -> str | None:
        """The candidate to enter: the largest partial F above ``f_in`` whose model is new,
        lowers the PSE and gives the term at least ``min_share``; None if there is none."""
        for name in sorted(last.f_to_enter, key=last.f_to_enter.get, reverse=True):
            if last.f_to_enter[name] <= f_in:
                break
            trial = cols + [self.names.index(name)]
            if tuple(sorted(trial)) in visited:
                continue
            fit = fit_columns(self.X, self.y, trial)
            pse = fit["rss"] / self.y.size + self.sigma2_max * len(trial) / self.n_pen
            if pse >= last.pse or self.shares(trial, fit["coef"])[-1] < min_share:
                continue
            return name
        return None

    def _weakest(self, last: Step, f_out: float, min_share: float) -> str | None:
        """The free term to remove: below ``f_out`` or ``min_share`` (a negligible share
        first, then the least partial F); None if every free term holds."""
        share = last.share  # type: ignore[attr-defined]
        free = [t for t in last.terms if self.names.index(t) not in self.forced]
        weak = [t for t in free if last.f_to_remove[t] < f_out or share[t] < min_share]
        if not weak:
            return None
        return min(weak, key=lambda t: (share[t] >= min_share, last.f_to_remove[t]))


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
            fit = fit_columns(X, y, rest + [k])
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
        fit = fit_columns(X, y, cols, coloured)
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


def effective_samples(X: np.ndarray, y: np.ndarray, usable: list[int]) -> float:
    """N / (1 + 2 sum of the leading positive residual autocorrelations)."""
    fit = fit_columns(X, y, usable)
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

