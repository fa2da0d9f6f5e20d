"""Print the drift test's power on process noise and its false alarms on sensor noise.

The drift test (:mod:`rockid.drift`) refuses a single-free-run fit (``bt`` exact, ``oe``)
whose residuals wander at low frequency. Each record is fitted once with the test's
level at 0 (never refusing), which gives the result without the test ("before") and the
test's p-value; "after" is "before" and p >= :data:`rockid.drift.DRIFT_LEVEL` (the test
is the estimator's last check and only ever untrusts).

Power: delta80 (Eq. 33) under the process study's forcing (``rockid.bench.studies.process``:
levels 0.03 and 0.1, white and low-pass 0.1 s, 0.005 rad sensor noise), with level 0
as a null. Per cell: records trusted before and after, and SE/spread of each coefficient
over the results still trusted (SE the mean reported standard error, spread the sample sd).
False alarms: delta80 growth from 0.1 rad and decay from 1.0 rad at 0.001, 0.01 and 0.05
rad white noise, AR(1) phi 0.9, 1 % outliers of 0.2 rad and a trim of 0.1 rad (each
+ 0.01 rad white), and odd-term zoo cases at 0.01 rad; counts of records the test
refuses, with the 95 % Wilson interval, among those trusted before.

    PYTHONPATH=src python benchmarks/drift.py [--seeds 20] [--methods bt oe]
                                              [--only power|null]
"""

from __future__ import annotations

import argparse
import math
import warnings

import numpy as np

from rockid import drift
from rockid.bench.grid import Variant, builtin_case, make_record, process
from rockid.bench.scores import wilson
from rockid.bench.studies.process import PROCESS_SENSOR, PROCESS_TAU
from rockid.cases import get_case
from rockid.estimators import get_estimator

LEVEL = drift.DRIFT_LEVEL
ZOO = (("nem25", "growth"), ("vanderpol", "growth"), ("rayleigh", "decay"),
       ("duffing", "decay"), ("elzebda25_abs", "growth"))


def _fit(method: str, terms: str, rec):
    """(result, drift p or nan) with the drift test's refusal off."""
    est = get_estimator(method, terms=terms)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            est.fit(rec)
        except Exception as exc:  # an error is a failure, counted as untrusted
            return None, math.nan, type(exc).__name__
    res = est.result_
    d = (res.diagnostics.get("self_check") or {}).get("drift") or res.diagnostics.get("drift")
    return res, (d["p"] if d else math.nan), ""


def _cell(method: str, terms: str, records, truth=None) -> dict:
    before = after = 0
    coefs, ses, ps = [], [], []
    for rec in records:
        res, p, _ = _fit(method, terms, rec)
        ps.append(p)
        if res is None or not res.trusted:
            continue
        before += 1
        if not (p < LEVEL):
            after += 1
            coefs.append(res.coefficients)
            ses.append(res.std_errors)
    return {"before": before, "after": after, "coefs": np.array(coefs), "ses": np.array(ses),
            "p": np.array(ps)}


def power(methods, seeds: int) -> None:
    case = builtin_case("delta80")
    terms = ",".join(case.terms)
    print("## power: delta80 under process noise (+ 0.005 rad sensor noise)")
    print("| method | cell | trusted before | trusted after | SE/spread after (D1, D2, D3) "
          "| median p | largest p |")
    print("|---|---|---|---|---|---|---|")
    for level in (0.0, 0.03, 0.1):
        for tau in ((0.0,) if level == 0 else (0.0, PROCESS_TAU)):
            var = process(level, PROCESS_SENSOR, tau)
            recs = [make_record(case, var, s)[0] for s in range(seeds)]
            for m in methods:
                c = _cell(m, terms, recs)
                ratio = "—"
                if c["after"] >= 3:
                    sp = np.std(c["coefs"], axis=0, ddof=1)
                    ratio = ", ".join(f"{v:.2f}" for v in np.mean(c["ses"], axis=0) / sp)
                print(f"| {m} | {var.name} | {c['before']}/{seeds} | {c['after']}/{seeds} | "
                      f"{ratio} | {np.nanmedian(c['p']):.2g} | {np.nanmax(c['p']):.2g} |",
                      flush=True)


def _null_cells(seeds: int):
    case = builtin_case("delta80")
    terms = ",".join(case.terms)
    for s in (0.001, 0.01, 0.05):
        for x0, kind in ((None, "growth"), (1.0, "decay")):
            var = Variant(f"{kind} white {s:g}", "white" if x0 is None else "above", s, x0=x0)
            yield f"delta80 {var.name}", terms, [make_record(case, var, k)[0]
                                                for k in range(seeds)]
    for var in (Variant("ar1 0.01 phi 0.9", "ar1", 0.01, phi=0.9),
                Variant("outliers 1% 0.2 rad + white 0.01", "outliers", 0.01,
                        outlier_fraction=0.01, outlier_size=0.2),
                Variant("trim 0.1 rad + white 0.01", "trim", 0.01, trim=0.1)):
        yield f"delta80 {var.name}", terms, [make_record(case, var, k)[0] for k in range(seeds)]
    for name, kind in ZOO:
        c = get_case(name)
        yield (f"{name} {kind} white 0.01", ",".join(c.model.names),
               [c.record(kind, noise=0.01, seed=k) for k in range(seeds)])


def null(methods, seeds: int) -> None:
    print("## false alarms: sensor noise only")
    print("| method | record | trusted before | refused by drift [95 %] | p < 0.05 | "
          "min p |")
    print("|---|---|---|---|---|---|")
    tot = {m: [0, 0] for m in methods}
    for label, terms, recs in _null_cells(seeds):
        for m in methods:
            c = _cell(m, terms, recs)
            k = c["before"] - c["after"]
            lo, hi = wilson(k, c["before"])
            tot[m][0] += k
            tot[m][1] += c["before"]
            p = c["p"][np.isfinite(c["p"])]
            print(f"| {m} | {label} | {c['before']}/{seeds} | {k}/{c['before']} "
                  f"[{100 * lo:.0f}–{100 * hi:.0f} %] | {int(np.sum(p < 0.05))}/{p.size} | "
                  f"{(np.min(p) if p.size else math.nan):.2g} |", flush=True)
    for m, (k, n) in tot.items():
        lo, hi = wilson(k, n)
        print(f"{m}: refused {k}/{n} trusted null records [{100 * lo:.1f}–{100 * hi:.1f} %]")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--methods", nargs="+", default=["bt", "oe"])
    ap.add_argument("--only", choices=["power", "null"])
    a = ap.parse_args()
    drift.DRIFT_LEVEL = 0.0  # the estimators never refuse; LEVEL judges here
    if a.only != "null":
        power(a.methods, a.seeds)
    if a.only != "power":
        null(a.methods, a.seeds)


if __name__ == "__main__":
    main()
