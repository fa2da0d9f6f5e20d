"""The selection of a record's structure: which regression is searched, and the checks.

Selection works on any linear-in-the-parameters regression an estimator builds
through the regression protocol (``build_regression(prepared, terms)`` returning a
:class:`~rockid.estimators.base.Regression`): equation error's (chi'', terms),
the B–T's (F(t), first-harmonic terms), ftr's weighted frequency equations. The
record is prepared and the settings checked exactly as ``identify`` does; the
searchable methods are those of the registry whose estimator builds one.

:func:`select` steps through the regression (``search.stepwise``), names the
alternatives, validates the choice by simulation (``validation``) and, with the
default selector, lets output error decide the terms in doubt (``arbiter``).
**The selector chooses itself** (``method=None``): ftr's regression first
(closest to the Cramér–Rao bound), then ee's (time domain: it sees the even
terms ftr's fundamental-weighted rows hardly weigh, and the frequency's
change with amplitude that separates chi^3 from chi*chidot^2) and bt's,
where ftr's choice fails its validation or is not determined; the output
says which and why. :func:`degree_table` builds the paper's Table 2 on the
same regression (``degree``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import InputError, RockidError
from ..records import RollRecord
from ..terms import parse_terms, poly_terms
from .arbiter import oe_arbiter
from .degree import degree_rows
from .search import Selection, fit_columns, stepwise
from .shares import time_columns
from .validation import PRECISION, simulation_miss, validate, verdict

if TYPE_CHECKING:
    from ..estimators.base import Estimator

__all__ = ["AUTO_ORDER", "select", "degree_table"]

#: the searchable methods the selector tries, in order, when none is given
AUTO_ORDER = ("ftr", "ee", "bt")


def _estimator_for(method: str, **settings: Any) -> Estimator:
    from ..estimators import get_estimator, searchable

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
        sel.degree_table = degree_rows(est, est.prepare(record, poly_terms(1, True)),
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
                   share_X=time_columns(prepared, terms, reg.trim, len(extra)))
    if extra:
        _drop_nuisance(sel, names, extra)
    sel.trim = float(reg.trim)
    sel.prepared = prepared
    sel.full_model = _full_model(reg, names, extra, sel.set_aside)
    sel.validation = validate(prepared, sel.selected_terms, sel.coefficients,
                              sel.full_model, sel.trim)
    sel.alternatives = _shown_alternatives(sel, extra)
    verdict(sel)
    return sel


def _drop_nuisance(sel: Selection, names: list[str], extra: list[str]) -> None:
    """The nuisance columns (ftr's end terms) out of the choice and its alternatives."""
    sel.selected_terms = [t for t in sel.selected_terms if t not in extra]
    sel.coefficients = {k: v for k, v in sel.coefficients.items() if k not in extra}
    sel.candidates = names
    for alt in sel.alternatives:
        alt["terms"] = [t for t in alt["terms"] if t not in extra]


def _full_model(reg: Any, names: list[str], extra: list[str],
                set_aside: list[dict[str, Any]]) -> dict[str, float]:
    """The model of every usable candidate (fitted with the nuisance columns), the
    validation's yardstick."""
    aside = {a["term"] for a in set_aside}
    cols = [j for j, nm in enumerate(names + extra) if nm not in aside]
    full = fit_columns(reg.X, reg.y, cols)
    full_coef = {(names + extra)[j]: float(c) for j, c in zip(cols, full["coef"])}
    return {k: v for k, v in full_coef.items() if k not in extra}


def _shown_alternatives(sel: Selection, extra: list[str]) -> list[dict[str, Any]]:
    """The alternatives, less those kept out by the PSE alone that the simulation does
    not show.

    A term kept out by the PSE alone is an alternative only where it shows in the judge
    every model faces, the simulation: a term the method's own regression error makes
    "significant" (chi^2*chidot beside Eq. 33's terms in ftr, F 30-190) does not
    improve it; chi*chidot^2 of the Nayfeh-Elzebda-Mook model does.
    """
    prepared = sel.prepared
    base_miss = (sel.validation or {}).get("rms")
    kept = []
    for alt in sel.alternatives:
        coef = alt.pop("coefficients", None)
        if alt.get("kind") == "pse":
            if base_miss is None:
                continue
            terms_k = [t for t in alt["terms"] if t not in extra]
            m_k = simulation_miss(prepared, terms_k, [coef[t] for t in terms_k], sel.trim)
            scale = float(np.sqrt(np.mean((prepared.chi - sel.trim) ** 2)))
            if not base_miss - m_k > float(prepared.noise) + PRECISION * scale:
                continue
            alt["why"] += (f"; with it the simulation misses by {m_k:.3g} rad rms instead of "
                           f"{base_miss:.3g}")
        kept.append(alt)
    return kept


def _select_auto(record: RollRecord, candidates: str | list[str], **kw: Any) -> Selection:
    """The selector chooses itself: the first of :data:`AUTO_ORDER` whose choice passes
    its validation (untrusted if it has alternatives); else the first that ran,
    untrusted."""
    from ..estimators import searchable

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
    oe_arbiter(chosen, record, kw["f_in"], kw["min_share"])
    return chosen


def degree_table(record: RollRecord, method: str | None = None, max_degree: int = 5,
                 **settings: Any) -> list[dict[str, Any]]:
    """The paper's Table 2: D1, D2 and the least-square error for polynomial degrees.

    For each degree 1..max_degree, every polynomial term of Eq. (32) up to that
    degree, with and without chidot*|chi|, fitted at once. Terms the
    regression cannot see (no first harmonic, or collinear with a lower one)
    are left out and listed. ``method`` as in :func:`select`.
    """
    from ..estimators import DEFAULT_SEARCH

    est = _estimator_for(method or DEFAULT_SEARCH, **settings)
    return degree_rows(est, est.prepare(record, poly_terms(1, True)), max_degree)

