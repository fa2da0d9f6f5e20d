"""``bt``: the B–T estimator's first order against its exact half-cycle map.

The paper's averaging against ``order="exact"`` (issue 15), 20 seeds per noisy
cell, on Eq. 33 growing and decaying, the cubic-stiffness model and the zoo
cases whose terms are all odd: noise-free % error, bias and spread in CRLB
units with their intervals, failures, time per fit, and issue 15's targets.
"""

from __future__ import annotations

import gc
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import white
from .base import Study, Task, as_bool, fmt, header, md_cell, parse_details, write_summary

#: the bt study: noise levels (rad), the two estimators (label -> settings), the seeds
BT_LEVELS = (0.0, 0.001, 0.01)
BT_METHODS = {"bt order 1": (("order", 1),), "bt exact": (("order", "exact"),)}
BT_SEEDS = 20
#: Eq. 33 with a cubic stiffness (hardening): first-order averaging is 2-3 % off on it
BT_CUBIC = ("chi,chi^3,chidot,chidot*|chi|", (-26.6667, -20.0, 0.76485, -2.92173))
#: the study's records: label -> (model source, x0 or record kind); the issue's own
#: (Eq. 33 growing from 0.1 rad and decaying from 1.0 rad, dt 0.01 s, 30 s; the cubic
#: model from the same starts), then each zoo case whose terms are all odd (bt
#: refuses even terms), on its standard growth and decay records
BT_RECORDS = {"delta80 growth": ("delta80", 0.1), "delta80 decay": ("delta80", 1.0),
              "cubic growth": ("cubic", 0.1), "cubic decay": ("cubic", 1.0)}
#: issue 15's done-when targets: noise-free % error per record; (bias/CRLB of D1 at
#: 0.001; spread/CRLB, bias/CRLB and failures at 0.01) on Eq. 33 growth
BT_TARGETS = {"noise_free_pct": {"delta80 growth": 0.01, "delta80 decay": 0.05,
                                 "cubic growth": 0.05, "cubic decay": 0.05},
              "bias_d1_0.001": 1.0, "spread_0.01": 1.5, "bias_0.01": 0.5}
#: timed fits per record of the bt study's speed task, after BT_SPEED_WARMUP untimed ones
BT_SPEED_FITS = 31
BT_SPEED_WARMUP = 5


def bt_records() -> dict[str, tuple[str, Any]]:
    """The bt study's records: its own four, then the odd-term zoo cases' growth and decay."""
    from ...cases import CASES

    out = dict(BT_RECORDS)
    for name, case in CASES.items():
        if name == "delta80" or not all(t.is_odd for t in case.model.terms):
            continue
        for kind in ("growth", "decay"):
            if kind in case.kinds:
                out[f"{name} {kind}"] = (name, kind)
    return out


def _bt_record(label: str):
    """(clean record, model, x0, v0) of one of the bt study's records."""
    from ...cases import get_case
    from ...model import RollModel

    source, arg = bt_records()[label]
    if source in ("delta80", "cubic"):
        model = (get_case("delta80").model if source == "delta80"
                 else RollModel(BT_CUBIC[0], list(BT_CUBIC[1])))
        return model.simulate(t_end=30.0, dt=0.01, x0=float(arg)), model, float(arg), 0.0
    case = get_case(source)
    spec = case.record_spec(arg)
    return case.record(arg), case.model, spec.x0, spec.v0


_BT_CRLB: dict[str, list[float]] = {}


def _bt_unit_crlb(label: str) -> list[float]:
    """The CRLB of each coefficient at unit white noise on one of the bt study's records."""
    if label not in _BT_CRLB:
        from ...uncertainty import crlb

        rec, model, x0, v0 = _bt_record(label)
        try:
            _BT_CRLB[label] = [float(v) for v in crlb(model, rec.t - rec.t[0], 1.0, x0=x0,
                                                      v0=v0).values]
        except Exception:  # a singular information matrix: no bound to quote
            _BT_CRLB[label] = [math.nan] * len(model.names)
    return _BT_CRLB[label]


def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Task], list[str]]:
    """Each record x noise level x method x seed (quick: the study's own four records),
    then the warm timing of each method (a timed kind: run alone, after the rest)."""
    n = seeds if seeds is not None else (2 if quick else BT_SEEDS)
    labels = list(BT_RECORDS) if quick else list(bt_records())
    tasks = [Task("bt", "bt", rec, f"white {level:g}", method, k)
             for rec in labels for level in BT_LEVELS for method in BT_METHODS
             for k in range(n if level else 1)]
    # warm timing of each method on the 3001-sample record, apart from the Monte Carlo
    tasks += [Task("bt", "bt_speed", "delta80 growth", "white 0 and 0.01", method, 0)
              for method in BT_METHODS]
    cols = ["key", "kind", "case", "variant", "sigma", "method", "seed", "status", "failed",
            "failure", "runtime_s", "detail"]
    return tasks, cols


def _row(task: Task) -> dict[str, Any]:
    """A fit's row, or the warm timing's."""
    return _bt_speed_row(task) if task.kind == "bt_speed" else _bt_row(task)


def _bt_row(task: Task) -> dict[str, Any]:
    """One B–T fit (first order or the exact map) on one record of the bt study."""
    from ... import identify
    from ..grid import add_noise, record_rng
    from ..scores import identify_failure

    clean, model, _, _ = _bt_record(task.case)
    sigma = float(task.variant.split()[1])
    rec = clean
    if sigma > 0:  # the one RNG policy: noise seeded by (record, variant, seed)
        rng = record_rng(task.case, task.variant, task.seed)
        rec = clean.copy(chi=add_noise(clean.chi, white(sigma), rng))
    truth = np.asarray(model.coefficients, float)
    row: dict[str, Any] = {"key": task.key, "kind": "bt", "case": task.case,
                           "variant": task.variant, "sigma": sigma, "method": task.label,
                           "seed": task.seed}
    settings = dict(BT_METHODS[task.label])
    t0 = time.perf_counter()
    res, why = identify_failure(identify, rec, "bt", terms=",".join(model.names), **settings)
    wall = time.perf_counter() - t0
    detail: dict[str, Any] = {"terms": list(model.names), "truth": truth.tolist(),
                              "crlb_unit": _bt_unit_crlb(task.case)}
    if res is None:
        row.update(status="error", failed=True, failure=why, runtime_s=wall,
                   detail=json.dumps(detail))
        return row
    se = (np.asarray(res.std_errors, float) if res.std_errors is not None
          else np.full(truth.size, np.nan))
    detail.update(estimate=np.asarray(res.coefficients, float).tolist(), std_errors=se.tolist())
    row.update(status="trusted" if res.trusted else "untrusted", failed=not res.trusted,
               failure="" if res.trusted else "; ".join(res.warnings)[:300],
               runtime_s=float(res.runtime_s), detail=json.dumps(detail, default=float))
    return row


def _bt_speed_row(task: Task) -> dict[str, Any]:
    """Warm fit times (the fit's own runtime) of one method on the 3001-sample record,
    noise-free and at 0.01 rad: min and median of :data:`BT_SPEED_FITS` fits."""
    from ...estimators import get_estimator
    from ..grid import add_noise, record_rng

    clean, model, _, _ = _bt_record(task.case)
    noisy = clean.copy(chi=add_noise(clean.chi, white(0.01),
                                     record_rng(task.case, "white 0.01", 0)))
    est = get_estimator("bt", terms=",".join(model.names), **dict(BT_METHODS[task.label]))
    detail: dict[str, Any] = {}
    for name, rec in (("clean", clean), ("noisy", noisy)):
        for _ in range(BT_SPEED_WARMUP):  # imports, the compiled kernel's cache, allocator
            est.fit(rec)
        times = []
        # as timeit does, the cyclic garbage collector is off while timing: a collection
        # of the whole process's objects (pandas, numba, ...) lands in whichever fit
        # happens to trigger it and measures the process, not the method
        gc_was_on = gc.isenabled()
        gc.disable()
        try:
            for _ in range(BT_SPEED_FITS):
                est.fit(rec)
                times.append(est.result_.runtime_s)
        finally:
            if gc_was_on:
                gc.enable()
        detail[name] = {"min_ms": 1e3 * min(times), "median_ms": 1e3 * float(np.median(times))}
    return {"key": task.key, "kind": "bt_speed", "case": task.case, "variant": task.variant,
            "sigma": math.nan, "method": task.label, "seed": 0, "status": "timed",
            "failed": False, "failure": "", "runtime_s": detail["clean"]["min_ms"] / 1e3,
            "detail": json.dumps(detail)}


# ---------------------------------------------------------------- report


def _bt_cells(g, unit: np.ndarray, sigma: float) -> dict[str, Any]:
    """Bias and spread of the trusted fits in CRLB units, with 95 % intervals."""
    from ..scores import spread_interval

    est = np.array([d["estimate"] for d in g["detail_d"]])
    truth = np.asarray(g["detail_d"].iloc[0]["truth"], float)
    bound = unit * sigma
    n = est.shape[0]
    if n < 2:
        return {"n": n}
    err = est - truth
    bias = err.mean(axis=0) / bound
    sd = err.std(axis=0, ddof=1)
    half = 1.96 * sd / math.sqrt(n) / bound
    spread = sd / bound
    ci = [spread_interval(float(x), n) for x in spread]
    se = np.array([d["std_errors"] for d in g["detail_d"]], float)
    return {"n": n, "bias_crlb": bias.tolist(), "bias_ci": half.tolist(),
            "spread_crlb": spread.tolist(), "spread_ci": [list(c) for c in ci],
            "se_over_spread": (np.nanmean(se, axis=0) / sd).tolist()}


def _report_bt(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The bt study's report: first order against the exact map, and the exact map's targets."""
    import pandas as pd

    df = df.copy()
    df["failed"] = as_bool(df["failed"])
    df["detail_d"] = parse_details(df["detail"])
    speed = df[df["kind"] == "bt_speed"]
    df = df[df["kind"] == "bt"]
    methods = [m for m in BT_METHODS if m in set(df["method"])]
    records = [r for r in bt_records() if r in set(df["case"])]
    data: dict[str, Any] = {"noise_free": [], "noisy": [], "targets": []}
    md = header("The B–T estimator: first-order averaging against the exact map", meta) + [
        "Records: Eq. (33) growing from 0.1 rad and decaying from 1.0 rad, and Eq. (33) with a "
        f"cubic stiffness ({BT_CUBIC[0]} = {', '.join(f'{c:g}' for c in BT_CUBIC[1])}) from the "
        "same starts (dt 0.01 s, 30 s, 3001 samples); then every zoo case whose terms are all "
        "odd, on its standard growth and decay records. White noise in rad. *bt order 1*: the "
        "paper's first-order averaging (rockid's default B–T); *bt exact*: the exact half-cycle "
        "map (`order=\"exact\"`). A failure is an error or an untrusted result; bias and "
        "spread are over the trusted fits, in units of the Cramér–Rao bound of that record "
        "(CRLB; D's and initial state estimated), with 95 % intervals (bias: ± 1.96 spread / "
        "sqrt n; spread: chi-square). SE/spread: the mean reported standard error over the "
        "spread (1: the reported errors are right, below 1: over-confident). Time: the fit's "
        "own runtime (median; the bias check's refits and the adequacy check are not in "
        "it). **status**: the method's verdict on the noise-free record (trusted, untrusted "
        "or error).", ""]
    md += _noise_free_section(df[df["sigma"] == 0], records, methods, data)
    for sigma in sorted(s for s in df["sigma"].unique() if s > 0):
        md += _noisy_section(df[df["sigma"] == sigma], sigma, records, methods, data)
    md += _targets_section(speed, methods, data)
    md += _failures_section(df)
    files = write_summary(out, "bt", md, data)
    cols = [c for c in df.columns if c not in ("detail", "detail_d")]
    pd.DataFrame(df[cols]).to_csv(out / "bt.csv", index=False)
    return files + [out / "bt.csv"]


def _noise_free_section(clean, records: list[str], methods: list[str],
                        data: dict[str, Any]) -> list[str]:
    """The % error of each coefficient per record and method on the noise-free records."""
    md = ["## Noise-free: % error per coefficient", "",
          "| record | method | status | term | % error | ms |", "|---|---|---|---|---|---|"]
    for rec in records:
        for m in methods:
            g = clean[(clean["case"] == rec) & (clean["method"] == m)]
            if g.empty:
                continue
            r = g.iloc[0]
            d = r["detail_d"]
            if "estimate" not in d:
                md.append(f"| {rec} | {m} | error: {str(r['failure'])[:80]} | — | — | — |")
                data["noise_free"].append({"record": rec, "method": m, "status": "error"})
                continue
            pct = 100 * (np.asarray(d["estimate"]) / np.asarray(d["truth"]) - 1)
            names = d["terms"]
            for n, p in zip(names, pct):
                md.append(f"| {rec} | {m} | {r['status']} | {md_cell(n)} | {p:+.4f} | "
                          f"{1e3 * float(r['runtime_s']):.1f} |")
            data["noise_free"].append({"record": rec, "method": m, "status": r["status"],
                                       "err_pct": pct.tolist(), "terms": names,
                                       "runtime_ms": 1e3 * float(r["runtime_s"])})
    return md


def _noisy_section(noisy, sigma: float, records: list[str], methods: list[str],
                   data: dict[str, Any]) -> list[str]:
    """Bias and spread in CRLB units per record, method and coefficient at one noise level."""
    from ...report.bench_report import rate_cell

    md = ["", f"## White noise {sigma:g} rad", "",
          "| record | method | failures | coefficient | bias/CRLB [± 95 %] | "
          "spread/CRLB [95 %] | SE/spread | median ms |",
          "|---|---|---|---|---|---|---|---|"]
    for rec in records:
        for m in methods:
            g = noisy[(noisy["case"] == rec) & (noisy["method"] == m)]
            if g.empty:
                continue
            ok = g[~g["failed"]]
            unit = np.asarray(g["detail_d"].iloc[0]["crlb_unit"], float)
            cells = _bt_cells(ok, unit, sigma) if len(ok) else {"n": 0}
            fails = int(g["failed"].sum())
            entry = {"record": rec, "method": m, "sigma": sigma, "failures": fails,
                     "trials": int(len(g)), **cells,
                     "median_ms": 1e3 * float(g["runtime_s"].median())}
            data["noisy"].append(entry)
            if cells["n"] < 2:
                md.append(f"| {rec} | {m} | {rate_cell(fails, len(g))} | — | — | — | — | "
                          f"{entry['median_ms']:.1f} |")
                continue
            terms_d = g["detail_d"].iloc[0].get("terms") or [
                f"D{i + 1}" for i in range(len(cells["bias_crlb"]))]
            for n, b, h, x, c, se in zip(terms_d, cells["bias_crlb"], cells["bias_ci"],
                                         cells["spread_crlb"], cells["spread_ci"],
                                         cells["se_over_spread"]):
                md.append(f"| {rec} | {m} | {rate_cell(fails, len(g))} | {md_cell(n)} | "
                          f"{b:+.2f} [±{h:.2f}] | {x:.2f} [{c[0]:.2f}, {c[1]:.2f}] | "
                          f"{fmt(se, '.2f')} | {entry['median_ms']:.1f} |")
    return md


def _verdict(ok: bool | None, text: str) -> str:
    """A target's cell: *met* or *NOT met* with the figure it was judged on (— untested)."""
    return "—" if ok is None else f"{'met' if ok else 'NOT met'} ({text})"


def _targets_section(speed, methods: list[str], data: dict[str, Any]) -> list[str]:
    """The targets set for the exact map before it was built, judged for each method."""
    md = ["", "## Targets set for the exact map", "",
          "The accuracy, reliability and speed the exact half-cycle map was asked to reach "
          "before it was built, each judged for both methods: *met* or *NOT met*, with the "
          "figure it was judged on (D1, D2, D3 = chi, chidot, chidot*|chi|).", "",
          "| target | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    rows = (_noise_free_targets(methods, data) + _noisy_targets(methods, data)
            + [_speed_target(speed, methods, data)])
    for label, cells in rows:
        md.append(f"| {md_cell(label)} | " + " | ".join(cells) + " |")
    md += ["", f"Warm timing: {BT_SPEED_FITS} fits of the 3001-sample Eq. 33 growth record "
           f"after {BT_SPEED_WARMUP} untimed ones, in one process after the study's other "
           "tasks have finished, with the garbage collector off while timing (as timeit "
           "does); the fit's own runtime (preparation and fit; no bias-check refits). It "
           "depends on the machine. Bias/CRLB targets use the 20-seed bias, whose 95 % "
           "interval is given above.", ""]
    return md


def _noise_free_targets(methods: list[str],
                        data: dict[str, Any]) -> list[tuple[str, list[str]]]:
    """Each record's noise-free target: every coefficient within its % of the truth."""
    rows: list[tuple[str, list[str]]] = []
    for rec, tgt in BT_TARGETS["noise_free_pct"].items():
        cells = []
        for m in methods:
            e = next((x for x in data["noise_free"] if x["record"] == rec
                      and x["method"] == m), None)
            if e is None or "err_pct" not in e:
                cells.append(_verdict(None if e is None else False, "error"))
                continue
            worst = float(np.max(np.abs(e["err_pct"])))
            ok = worst <= tgt and e["status"] == "trusted"
            cells.append(_verdict(ok, f"worst {worst:.2g} %, {e['status']}"))
            data["targets"].append({"target": f"noise-free {rec} within {tgt:g} %",
                                    "method": m, "met": ok, "value": worst})
        rows.append((f"noise-free {rec}: every coefficient within {tgt:g} %", cells))
    return rows


#: the noisy targets on Eq. 33 growth: (label, noise level, test of the level's entry ->
#: (met, the figure it was judged on))
_NOISY_TARGETS = (
    ("0.001 rad: |bias| of D1 under 1 CRLB", 0.001,
     lambda e: (abs(e["bias_crlb"][0]) < BT_TARGETS["bias_d1_0.001"],
                f"{e['bias_crlb'][0]:+.2f}")),
    ("0.01 rad: spread within 1.5 CRLB on D1, D2, D3", 0.01,
     lambda e: (max(e["spread_crlb"]) <= BT_TARGETS["spread_0.01"],
                ", ".join(f"D{i + 1} {x:.2f}" for i, x in enumerate(e["spread_crlb"])))),
    ("0.01 rad: 0 failures", 0.01,
     lambda e: (e["failures"] == 0, f"{e['failures']} of {e['trials']}")),
    ("0.01 rad: |bias| under 0.5 CRLB", 0.01,
     lambda e: (max(abs(b) for b in e["bias_crlb"]) < BT_TARGETS["bias_0.01"],
                ", ".join(f"D{i + 1} {b:+.2f}" for i, b in enumerate(e["bias_crlb"])))))


def _noisy_targets(methods: list[str], data: dict[str, Any]) -> list[tuple[str, list[str]]]:
    """The bias, spread and failure targets on Eq. 33 growth at 0.001 and 0.01 rad."""
    rows: list[tuple[str, list[str]]] = []
    for label, sigma, test in _NOISY_TARGETS:
        cells = []
        for m in methods:
            e = next((x for x in data["noisy"] if x["record"] == "delta80 growth"
                      and x["method"] == m and x["sigma"] == sigma), None)
            if e is None or "bias_crlb" not in e:
                cells.append("—")
                continue
            ok, text = test(e)
            cells.append(_verdict(ok, text))
            data["targets"].append({"target": f"delta80 growth {label}", "method": m,
                                    "met": bool(ok), "value": text})
        rows.append((f"delta80 growth, {label}", cells))
    return rows


def _speed_target(speed, methods: list[str], data: dict[str, Any]) -> tuple[str, list[str]]:
    """The speed target: a warm fit of the 3001-sample record under 10 ms (medians)."""
    data["speed"] = {}
    cells = []
    for m in methods:
        g = speed[speed["method"] == m]
        if g.empty:
            cells.append("—")
            continue
        d = g["detail_d"].iloc[0]
        data["speed"][m] = d
        # judged on the medians, noise-free and noisy: a minimum is the best of 15
        # tries, not what a user's fit takes
        cells.append(_verdict(max(d["clean"]["median_ms"], d["noisy"]["median_ms"]) < 10,
                              f"median noise-free {d['clean']['median_ms']:.1f} ms, at 0.01 "
                              f"rad {d['noisy']['median_ms']:.1f} ms; min "
                              f"{d['clean']['min_ms']:.1f}, {d['noisy']['min_ms']:.1f} ms"))
    return "bt fit of the 3001-sample record under 10 ms warm", cells


def _failures_section(df) -> list[str]:
    """Why fits failed: the first reason per record, method and noise level."""
    bad = df[df["failed"]]
    if bad.empty:
        return []
    md = ["## Why fits failed (first reason per record and method)", "",
          "| record | method | sigma | failed fits | first reason |", "|---|---|---|---|---|"]
    for (rec, m, sg), g in bad.groupby(["case", "method", "sigma"], sort=True):
        why = md_cell(str(g["failure"].iloc[0]))[:160]
        md.append(f"| {rec} | {m} | {sg:g} | {len(g)} | {why} |")
    md.append("")
    return md


STUDY = Study("bt", _tasks, _row, _report_bt, timed=("bt_speed",))
