"""``zoo``: every estimator on every built-in case and each of its standard records.

Noise-free and at white noise 0.01 and 0.05 of the cycle amplitude, with the
true terms: how often a result says ``trusted`` and still misses a coefficient
by more than max(5 %, 4 standard errors) (issue 12's count, which must be 0),
the noise-free accuracy against each method's target, and the error in
Cramér–Rao units.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import white
from .base import (
    BASELINE_METHODS,
    Study,
    Task,
    as_bool,
    fmt,
    header,
    parse_details,
    write_summary,
)

#: white-noise levels of the zoo study, as shares of the case's cycle amplitude
ZOO_LEVELS = (0.0, 0.01, 0.05)
#: seeds per noisy zoo cell
ZOO_SEEDS = 3
#: noise-free accuracy targets of issue 12 per method: (% of the value, CRLB units at
#: noise 1 % of the amplitude); a coefficient passes within the larger of the two
ZOO_TARGETS = {"ftr": (0.1, 0.2), "oe": (0.1, 0.2), "ee": (1.0, 1.0), "bt": (0.5, 1.0),
               "sindy": (5.0, math.inf)}


def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Task], list[str]]:
    """Each case x standard record x noise level x method x seed (quick: each case's
    first record, one seed)."""
    from ...cases import CASES

    n = seeds if seeds is not None else (1 if quick else ZOO_SEEDS)
    tasks = []
    for name, case in CASES.items():
        kinds = [k for k in case.kinds if k != "default"]
        if quick:
            kinds = kinds[:1]
        for kind in kinds:
            for level in ZOO_LEVELS:
                for method in BASELINE_METHODS:
                    for k in range(n if level else 1):
                        tasks.append(Task("zoo", "zoo", name, f"noise {level:g} of amplitude",
                                          f"{method} {kind}", k, (("level", level),)))
    cols = ["key", "kind", "case", "record", "variant", "level", "sigma", "method", "seed",
            "status", "failed", "failure", "wrong", "worst_err_pct", "worst_err_se",
            "runtime_s", "detail"]
    return tasks, cols


_ZOO_CRLB: dict[tuple[str, str], list[float]] = {}


def zoo_amplitude(case: Any) -> float:
    """The scale of a case's noise levels: its cycle amplitude (or |x0| with no cycle)."""
    lc = case.limit_cycle()
    return float(lc.amplitude) if lc is not None else abs(float(case.x0))


def _zoo_unit_crlb(case: Any, kind: str) -> list[float]:
    """The CRLB of each coefficient at unit white noise on a case's standard record."""
    key = (case.name, kind)
    if key not in _ZOO_CRLB:
        from ...uncertainty import crlb

        spec = case.record_spec(kind)
        t = np.arange(int(round(spec.t_end / spec.dt)) + 1) * spec.dt
        try:
            _ZOO_CRLB[key] = [float(v) for v in crlb(case.model, t, 1.0, x0=spec.x0,
                                                      v0=spec.v0).values]
        except Exception:  # a singular information matrix: no bound to quote
            _ZOO_CRLB[key] = [math.nan] * len(case.model.names)
    return _ZOO_CRLB[key]


def _zoo_row(task: Task) -> dict[str, Any]:
    """One estimator on one standard record of one zoo case (true terms)."""
    from ... import identify
    from ...cases import get_case
    from ..grid import add_noise, record_rng
    from ..scores import identify_failure

    case = get_case(task.case)
    method, kind = task.label.split()
    level = float(dict(task.options)["level"])
    sigma = level * zoo_amplitude(case)
    clean = case.record(kind)
    rec = clean
    if sigma > 0:  # the one RNG policy: noise seeded by (case and record, variant, seed)
        rng = record_rng(f"{task.case} {kind}", task.variant, task.seed)
        rec = clean.copy(chi=add_noise(clean.chi, white(sigma), rng))
    truth = np.asarray(case.model.coefficients, float)
    names = list(case.model.names)
    row: dict[str, Any] = {"key": task.key, "kind": "zoo", "case": task.case, "record": kind,
                           "variant": task.variant, "level": level, "sigma": sigma,
                           "method": method, "seed": task.seed}
    t0 = time.perf_counter()
    res, why = identify_failure(identify, rec, method, terms=",".join(names))
    row["runtime_s"] = time.perf_counter() - t0
    unit = _zoo_unit_crlb(case, kind)
    detail: dict[str, Any] = {"terms": names, "truth": truth.tolist(), "crlb_unit": unit}
    if res is None:
        row.update(status="error", failed=True, failure=why, wrong=False,
                   detail=json.dumps(detail))
        return row
    est = np.asarray(res.coefficients, float)
    se = (np.asarray(res.std_errors, float) if res.std_errors is not None
          else np.full(est.size, np.nan))
    err = np.abs(est - truth)
    tol = np.maximum(0.05 * np.abs(truth), 4 * np.nan_to_num(se, nan=0.0))
    wrong = bool(res.trusted and np.any(~np.isfinite(est) | (err > tol)))
    pct = 100 * err / np.abs(truth)
    k = int(np.nanargmax(pct)) if np.any(np.isfinite(pct)) else 0
    detail.update(estimate=est.tolist(), std_errors=se.tolist())
    row.update(status="trusted" if res.trusted else "untrusted", failed=not res.trusted,
               failure="" if res.trusted else "; ".join(res.warnings)[:300], wrong=wrong,
               worst_err_pct=float(pct[k]),
               worst_err_se=float(err[k] / se[k]) if se[k] > 0 else math.nan,
               detail=json.dumps(detail, default=float))
    return row


# ---------------------------------------------------------------- report


def _report_zoo(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The zoo report: the count of confidently wrong results, per case and method."""
    import pandas as pd

    df = df.copy()
    for col in ("wrong", "failed"):
        df[col] = as_bool(df[col])
    df["detail_d"] = parse_details(df["detail"])
    n_wrong = int(df["wrong"].sum())
    trusted = df["status"] == "trusted"
    data: dict[str, Any] = {"confidently_wrong": n_wrong, "results": int(len(df)),
                            "trusted": int(trusted.sum()), "per_method": {}, "wrong": [],
                            "noise_free": [], "crlb_units": []}
    methods = [m for m in BASELINE_METHODS if m in set(df["method"])]
    md = header("Every estimator on the zoo of published models", meta) + [
        "Each built-in case (`rockid simulate --list`) and each of its standard records "
        "(growth into the cycle, decay from above it, cycle only, short = 10 cycles, long = "
        "150 cycles; 40 samples a period), noise-free and with white noise of 0.01 and 0.05 "
        "of the cycle amplitude, identified by every method with the case's true terms and "
        "its default settings. A result is **confidently wrong** when it exits 0 as "
        "`trusted` and misses a coefficient by more than max(5 %, 4 of its own standard "
        "errors). *untrusted* is an exit-1 result that says why; *error* an exit-2 refusal "
        "(e.g. bt on even terms, which have no first harmonic).", ""]
    md += _wrong_section(df, methods, data)
    clean = df[df["level"] == 0]
    kinds = [k for k in ("growth", "decay", "cycle", "short", "long")
             if k in set(clean["record"])]
    md += _noise_free_section(clean, methods, kinds, data)
    md += _crlb_units_section(df[(df["level"] == 0.01) & trusted], methods, kinds, data)
    md += _untrusted_section(df)
    files = write_summary(out, "zoo", md, data)
    cols = [c for c in df.columns if c not in ("detail", "detail_d")]
    pd.DataFrame(df[cols]).to_csv(out / "zoo.csv", index=False)
    return files + [out / "zoo.csv"]


def _wrong_section(df, methods: list[str], data: dict[str, Any]) -> list[str]:
    """The count of confidently wrong results per method, and each of them."""
    from ...report.bench_report import rate_cell

    n_wrong = data["confidently_wrong"]
    md = [f"## Confidently wrong: {n_wrong} of {len(df)} results "
          f"({data['trusted']} trusted)", "",
          "| method | results | trusted | untrusted | errors | confidently wrong |",
          "|---|---|---|---|---|---|"]
    for m in methods:
        g = df[df["method"] == m]
        counts = {s: int((g["status"] == s).sum()) for s in ("trusted", "untrusted", "error")}
        w = int(g["wrong"].sum())
        data["per_method"][m] = {**counts, "wrong": w, "results": int(len(g))}
        md.append(f"| {m} | {len(g)} | {counts['trusted']} | {counts['untrusted']} | "
                  f"{counts['error']} | {rate_cell(w, len(g))} |")
    if n_wrong:
        md += ["", "### The confidently wrong results", "",
               "| case | record | noise | method | seed | worst error % | in SE |",
               "|---|---|---|---|---|---|---|"]
        for _, r in df[df["wrong"]].sort_values("key").iterrows():
            data["wrong"].append({k: r[k] for k in ("case", "record", "level", "method",
                                                    "seed", "worst_err_pct", "worst_err_se")})
            md.append(f"| {r['case']} | {r['record']} | {r['level']:g} | {r['method']} | "
                      f"{int(r['seed'])} | {r['worst_err_pct']:.3g} | "
                      f"{fmt(r['worst_err_se'], '.3g')} |")
    return md


def _noise_free_section(clean, methods: list[str], kinds: list[str],
                        data: dict[str, Any]) -> list[str]:
    """Noise-free accuracy against the targets of issue 12: one table per method."""
    from ...cases import CASES

    md = ["", "## Noise-free accuracy against each method's target", "",
          "Per coefficient, the error against the larger of a share of its value and a "
          "multiple of its CRLB at noise 1 % of the cycle amplitude (targets: ftr and oe "
          "0.1 % or 0.2 CRLB, ee 1 % or 1 CRLB, bt 0.5 % or 1 CRLB, sindy 5 %). A cell "
          "reads *pass* (every coefficient within the target), *miss* with the worst "
          "error in % (the result was trusted), or *untrusted*/*error* (exit 1/2, the "
          "method said why). One row per case, one column per record.",
          ""]
    for m in methods:
        md += [f"### {m}", "", "| case | " + " | ".join(kinds) + " |",
               "|---|" + "---|" * len(kinds)]
        for name in CASES:
            cells = []
            for kind in kinds:
                g = clean[(clean["case"] == name) & (clean["record"] == kind)
                          & (clean["method"] == m)]
                if g.empty:
                    cells.append("—")
                    continue
                verdict = _noise_free_verdict(g.iloc[0], m, CASES[name])
                cells.append(verdict)
                data["noise_free"].append({"case": name, "record": kind, "method": m,
                                           "verdict": verdict})
            md.append(f"| {name} | " + " | ".join(cells) + " |")
        md.append("")
    return md


def _noise_free_verdict(r, method: str, case: Any) -> str:
    """*pass* or *miss N %* of a trusted noise-free result against the method's target;
    its status where it is not trusted."""
    if r["status"] != "trusted":
        return r["status"]
    tgt_pct, tgt_crlb = ZOO_TARGETS[method]
    d = r["detail_d"]
    truth = np.asarray(d["truth"])
    est = np.asarray(d["estimate"])
    bound = 0.01 * zoo_amplitude(case) * np.asarray(d["crlb_unit"], float)
    allow = np.maximum(tgt_pct / 100 * np.abs(truth), tgt_crlb * np.nan_to_num(bound, nan=0.0))
    ok = bool(np.all(np.abs(est - truth) <= allow))
    return "pass" if ok else f"miss {r['worst_err_pct']:.2g} %"


def _crlb_units_section(noisy, methods: list[str], kinds: list[str],
                        data: dict[str, Any]) -> list[str]:
    """At noise 0.01 of the amplitude: the worst rms error / CRLB of the trusted results."""
    from ...cases import CASES

    md = ["## At noise 0.01 of the amplitude: rms error / CRLB (trusted results)", "",
          "The root-mean-square error of each coefficient over the seeds, divided by the "
          "Cramér–Rao bound of that record (1 = the bound), worst coefficient, with the "
          "95 % chi-square interval; a few seeds per cell, so the intervals are wide: the "
          "50-seed efficiencies on delta80 are in `reports/baselines/`.", "",
          "| case | record | " + " | ".join(methods) + " |",
          "|---|---|" + "---|" * len(methods)]
    for name in CASES:
        for kind in kinds:
            cells = []
            for m in methods:
                g = noisy[(noisy["case"] == name) & (noisy["record"] == kind)
                          & (noisy["method"] == m)]
                cell = _rms_over_crlb(g) if not g.empty else None
                if cell is None:
                    cells.append("—")
                    continue
                rms, lo, hi = cell
                cells.append(f"{rms:.2g} [{lo:.2g}, {hi:.2g}] (n={len(g)})")
                data["crlb_units"].append({"case": name, "record": kind, "method": m,
                                           "worst_rms_over_crlb": rms,
                                           "ci": [lo, hi], "n": int(len(g))})
            if any(c != "—" for c in cells):
                md.append(f"| {name} | {kind} | " + " | ".join(cells) + " |")
    return md


def _rms_over_crlb(g) -> tuple[float, float, float] | None:
    """(worst rms error / CRLB over the coefficients, its 95 % interval) of one cell's
    results; None where no coefficient has a bound."""
    from ..scores import spread_interval

    errs = np.array([np.asarray(d["estimate"]) - np.asarray(d["truth"])
                     for d in g["detail_d"]])
    bound = np.asarray(g["detail_d"].iloc[0]["crlb_unit"], float) * float(g["sigma"].iloc[0])
    rms = np.sqrt(np.mean(errs**2, axis=0)) / bound
    if not np.any(np.isfinite(rms)):
        return None
    j = int(np.nanargmax(rms))
    # an rms about the truth has n degrees of freedom (a spread has n - 1)
    lo, hi = spread_interval(float(rms[j]), len(g) + 1)
    return float(rms[j]), lo, hi


def _untrusted_section(df) -> list[str]:
    """Why results were untrusted or refused: the first reason per case and method."""
    md = ["", "## Why results were untrusted or refused (first reason per case and method)",
          "", "| case | method | untrusted | errors | first reason |", "|---|---|---|---|---|"]
    bad = df[df["status"] != "trusted"]
    for (name, m), g in bad.groupby(["case", "method"], sort=True):
        why = str(g["failure"].iloc[0]).replace("|", "\\|")[:140]
        md.append(f"| {name} | {m} | {int((g['status'] == 'untrusted').sum())} | "
                  f"{int((g['status'] == 'error').sum())} | {why} |")
    md.append("")
    return md


STUDY = Study("zoo", _tasks, _zoo_row, _report_zoo)
