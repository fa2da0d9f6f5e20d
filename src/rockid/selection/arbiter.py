"""The output-error arbiter: oe decides the terms a regression left in doubt.

With the default selector, the candidates the chosen regression left in doubt
are added one at a time and fitted by oe, at the Cramér–Rao bound; its
likelihood-ratio F decides (:func:`oe_arbiter`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import RockidError
from .search import effective_samples
from .shares import moment_rms, term_shares
from .validation import judge_cycle, verdict

if TYPE_CHECKING:
    from ..records import RollRecord
    from .search import Selection

__all__ = ["ARBITER_TERMS", "ARBITER_NFEV", "ARBITER_SCREEN", "ARBITER_RESOLUTION",
           "ARBITER_F", "ARBITER_LOW", "oe_arbiter"]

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


def oe_arbiter(sel: Selection, record: RollRecord, f_in: float, min_share: float) -> None:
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
    prepared = sel.prepared
    if prepared is None or prepared.u is not None:
        return
    arb = _Arbiter(record, prepared, f_in, min_share, list(sel.selected_terms))
    arb.add(_outside(sel))
    arb.remove()
    sel.arbiter = arb.info
    if arb.res is not None:
        # the structure's coefficients by oe (at the bound), and its validation by oe's
        # own free simulation of the whole record from its fitted initial state: oe
        # distrusts a fit whose residual is beyond the noise. The segment simulation's
        # local state estimates miss by 1.5 % of the amplitude on the Nayfeh-Elzebda-Mook
        # record even for the true model, too coarse a judge once oe has fitted it
        res = arb.res
        sel.selected_terms = arb.model
        sel.coefficients = dict(zip(res.names, map(float, res.coefficients)))
        sel.trim = float(res.trim)
        arb.info["coefficients"] = "oe"
        v = _oe_validation(prepared, arb.model, res)
        # a record no simulation can judge (noise-dominated, too short) stays so: oe's
        # residual at the noise level says nothing there
        sel.validation = sel.validation if (sel.validation or {}).get("unvalidatable") else v
    # alternatives the output-error tests decided: those holding a term shown absent, and
    # the chosen structure itself
    sel.alternatives = [a for a in sel.alternatives
                        if not set(a["terms"]) & set(arb.info["absent"])
                        and set(a["terms"]) != set(sel.selected_terms)]
    _name_undecided(sel, arb.model, arb.undecided, f_in)
    verdict(sel)


def _outside(sel: Selection) -> list[str]:
    """The candidates to test: those outside the model with a regression partial F of at
    least ARBITER_SCREEN (at most ARBITER_TERMS, largest first), then the alternatives'."""
    last = sel.steps[-1]
    outside = sorted((t for t, f in last.f_to_enter.items() if f >= ARBITER_SCREEN),
                     key=last.f_to_enter.get, reverse=True)[:ARBITER_TERMS]
    for alt in sel.alternatives:
        outside += [t for t in alt["terms"] if t not in sel.selected_terms and t not in outside]
    return outside


def _oe_fit(record: RollRecord, terms: list[str]) -> tuple[float, Any]:
    """(RSS, result) of oe's fit of ``terms``; (inf, None) where it fails or diverges."""
    from ..estimators import get_estimator

    try:
        res = get_estimator("oe", terms=",".join(terms), max_nfev=ARBITER_NFEV).fit(
            record).result_
    except RockidError:
        return math.inf, None
    r = res.resid
    if r is None or not np.all(np.isfinite(r)):
        return math.inf, None
    return float(r @ r), res


class _Arbiter:
    """The arbiter's tests on one record: the model as it stands (its oe fit's RSS and
    result), what each test found (``info``), and the terms left in doubt
    (``undecided``: term or ``-term`` -> (F, the upper share))."""

    def __init__(self, record: RollRecord, prepared: Any, f_in: float, min_share: float,
                 model: list[str]) -> None:
        self.record, self.prepared = record, prepared
        self.f_in, self.min_share = f_in, min_share
        self.model = model
        self.rss, self.res = _oe_fit(record, model)
        self.info: dict[str, Any] = {"tested": [], "F": {}, "share": {}, "added": [],
                                     "absent": [], "removed": []}
        self.undecided: dict[str, tuple[float, float]] = {}

    def add(self, outside: list[str]) -> None:
        """Each outside candidate added to the model and tested; the best that passes
        joins it, and the test is repeated once (for the terms that had a case)."""
        for round_ in range(2):
            best = None
            for k in outside:
                # the second round (after an addition) retests the terms that had a case
                if k in self.model or (round_ and self.info["F"].get(k, 0.0) < self.f_in):
                    continue
                found = self._test_addition(k)
                if found is not None and (best is None
                                          or (found[0], -found[2]) > (best[0], -best[2])):
                    best = found
            if best is None:
                break
            _, k, self.rss, self.res = best
            self.model.append(k)
            self.info["added"].append(k)
            self.undecided.pop(k, None)
            if k in self.info["absent"]:
                self.info["absent"].remove(k)

    def _test_addition(self, k: str) -> tuple[float, str, float, Any] | None:
        """The likelihood-ratio test of adding ``k``: (F, k, RSS, result) where it adds the
        term; None where ``k`` is absent (bounded below the resolution, or significant but
        negligible), in doubt, or oe cannot fit the model with it."""
        model, prepared, info = self.model, self.prepared, self.info
        rss_k, res_k = _oe_fit(self.record, model + [k])
        if res_k is None:
            return None
        n_eff = effective_samples(np.zeros((res_k.resid.size, 0)), res_k.resid, [])
        f = (self.rss - rss_k) / max(rss_k, 1e-300) * max(n_eff - len(model) - 3, 1.0)
        size = term_shares(prepared, model + [k], [0.0] * len(model) + [1.0],
                           res_k.trim, total=moment_rms(prepared, model + [k],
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
        if f >= ARBITER_F and share >= self.min_share:
            return f, k, rss_k, res_k
        if upper < ARBITER_RESOLUTION or (share < self.min_share and f >= ARBITER_F):
            # bounded below the resolution, or significant but negligible: absent
            if k not in info["absent"]:
                info["absent"].append(k)
            self.undecided.pop(k, None)
        else:
            self.undecided[k] = (f, upper)
        return None

    def remove(self) -> None:
        """Each free term of the model left out in turn: one oe does not need goes."""
        for j in [t for t in self.model if t not in ("chi", "chidot")]:
            if not math.isfinite(self.rss):
                break
            rest = [t for t in self.model if t != j]
            rss_j, res_j = _oe_fit(self.record, rest)
            n_eff = effective_samples(np.zeros((self.res.resid.size, 0)), self.res.resid, [])
            f = (rss_j - self.rss) / max(self.rss, 1e-300) * max(n_eff - len(self.model) - 2,
                                                                 1.0)
            self.info["F"][f"without {j}"] = float(f) if math.isfinite(f) else 1e300
            if res_j is not None and f < self.f_in:
                self.model, self.rss, self.res = rest, rss_j, res_j
                self.info["removed"].append(j)
            elif res_j is not None and f < ARBITER_LOW:
                self.undecided[f"-{j}"] = (f, math.nan)


def _oe_validation(prepared: Any, model: list[str], res: Any) -> dict[str, Any]:
    """The validation of oe's fit of ``model``: its own misfit rule on the whole record's
    free simulation, and whether it holds the record's limit cycle."""
    from ..estimators.oe import misfit_reasons
    from ..model import RollModel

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
    judge_cycle(v, prepared, RollModel(model, list(res.coefficients), trim=res.trim))
    return v


def _name_undecided(sel: Selection, model: list[str], undecided: dict[str, tuple[float, float]],
                    f_in: float) -> None:
    """A structure the tests left in doubt named as an alternative (in place): a test
    between f_in and ARBITER_F decides nothing, that structure stays possible."""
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
