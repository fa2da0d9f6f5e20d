"""``selection``: how often model-structure selection returns the true structure.

Stepwise regression (on ftr, ee, bt) and pysindy's STLSQ on delta80 and two
other structures; the ceiling of any rule on ee's regression; the paper's
degree table (Table 2); and the zoo part (issue 14): every built-in case over
20-150 cycles and three noise levels, for the default selector and each named one.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ...terms import parse_term
from ..grid import BenchCase, builtin_case, make_record, white
from .base import Study, Task, header, noise_variant, write_summary
from .zoo import zoo_amplitude

#: the candidates every delta80 and other-structure selection searches
CANDIDATES = "poly:3+abs"
#: structures of the selection study besides delta80: terms, coefficients, select() settings
SELECTION_CASES = {
    "nayfeh": ("chi,chidot,chi^3,chi^2*chidot", (-25.0, 0.3, -8.0, -3.0), ()),
    "offset": ("chi,chidot,chidot*|chi|,chi^2", (-26.6667, 0.76485, -2.92173, 10.0),
               (("trim", "none"),)),
}
#: the zoo part of the selection study (issue 14): record lengths in cycles, noise
#: levels as shares of the cycle amplitude, seeds per noisy cell for the default
#: selector and for each named one
SELECTION_CYCLES = (20, 50, 150)
SELECTION_LEVELS = (0.0, 0.002, 0.01)
SELECTION_SEEDS = 20
SELECTION_OTHER_SEEDS = 3
SELECTION_SELECTORS = ("auto", "ftr", "ee", "bt")
#: how the report names each structure
SELECTION_LABELS = {"delta80": "delta80 (chi, chidot, chidot*|chi|)",
                    "nayfeh": "nayfeh (chi, chidot, chi^3, chi^2*chidot)",
                    "offset": "offset cycle (chi, chidot, chidot*|chi|, chi^2)"}



def _case(name: str) -> BenchCase:
    """delta80 as the grid has it, or one of the selection study's other structures."""
    if name in SELECTION_CASES:
        terms, coef, _ = SELECTION_CASES[name]
        return BenchCase(name, tuple(terms.split(",")), coef, x0=0.1, dt=0.01, t_end=30.0)
    return builtin_case(name)



def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Task], list[str]]:
    """The selectors on delta80 per noise level, ee's rival check, the other structures,
    the degree tables, and the zoo part."""
    n = seeds if seeds is not None else (2 if quick else 20)
    n_other = seeds if seeds is not None else (2 if quick else 10)
    levels = [0.0, 0.01] if quick else [0.0, 0.001, 0.005, 0.01]
    selectors = ["stepwise ftr", "stepwise ee", "stepwise bt"] + [
        f"stlsq {thr:g}" for thr in (0.05, 0.2, 0.5)]
    tasks = [Task("selection", "select", "delta80", f"white {s:g}", sel, k)
             for sel in selectors for s in levels for k in range(n if s else 1)]
    tasks += [Task("selection", "rival", "delta80", f"white {s:g}", "ee", k)
              for s in levels if s for k in range(n)]
    tasks += [Task("selection", "select", case, "white 0.01", f"stepwise {m}", k,
                   SELECTION_CASES[case][2])
              for case in SELECTION_CASES for m in ("ftr", "ee", "bt")
              for k in range(n_other)]
    tasks += [Task("selection", "degree", "delta80", "white 0", m, 0)
              for m in ("bt", "ee", "ftr")]
    tasks += _zoo_selection_tasks(quick, seeds)
    cols = ["key", "kind", "case", "variant", "sigma", "label", "seed", "failed", "failure",
            "hit", "selected", "runtime_s", "detail", "cycles", "level", "named",
            "trusted", "selector", "wrong_sign", "truth_corr", "truth_min_share"]
    return tasks, cols



def _zoo_selection_cycles(case: Any) -> list[int]:
    """The study's lengths a case's record holds: all of them with a limit cycle; up to
    its decay record's length without one (past it the record is noise)."""
    if case.limit_cycle() is not None:
        return list(SELECTION_CYCLES)
    most = case.record_spec("decay").t_end / case.period()
    return [c for c in SELECTION_CYCLES if c <= most] or [int(most)]


def _zoo_selection_tasks(quick: bool, seeds: int | None) -> list[Task]:
    """Every zoo case x length x noise level x seed, for the default selector (auto) and
    each named one (fewer seeds)."""
    from ...cases import CASES

    tasks = []
    # quick: two cases, one length, the default selector (a smoke run of the machinery)
    for name, case in list(CASES.items())[:2] if quick else CASES.items():
        cycles = _zoo_selection_cycles(case)[:1] if quick else _zoo_selection_cycles(case)
        for c in cycles:
            for level in SELECTION_LEVELS if not quick else SELECTION_LEVELS[::2]:
                for sel in SELECTION_SELECTORS[:1] if quick else SELECTION_SELECTORS:
                    n = seeds if seeds is not None else (
                        1 if quick else SELECTION_SEEDS if sel == "auto"
                        else SELECTION_OTHER_SEEDS)
                    for k in range(n if level else 1):
                        tasks.append(Task("selection", "zooselect", name,
                                          f"noise {level:g} of amplitude", sel, k,
                                          (("cycles", c), ("level", level))))
    return tasks


def _row(task: Task) -> dict[str, Any]:
    """The row of one task, by its kind."""
    return {"select": _select_row, "rival": _rival_row, "degree": _degree_row,
            "zooselect": _zoo_select_row}[task.kind](task)


def _selection_record(task: Task):
    return make_record(_case(task.case), noise_variant(task.variant), task.seed)[0]


def _select_row(task: Task) -> dict[str, Any]:
    from ... import identify
    from ...selection import select
    from ..scores import identify_failure

    case = _case(task.case)
    rec = _selection_record(task)
    row: dict[str, Any] = {"key": task.key, "kind": "select", "case": task.case,
                           "variant": task.variant, "sigma": noise_variant(task.variant).sigma,
                           "label": task.label, "seed": task.seed, "failed": False,
                           "failure": ""}
    t0 = time.perf_counter()
    kind, arg = task.label.split()
    if kind == "stepwise":
        sel, why = identify_failure(select, rec, arg, CANDIDATES, **dict(task.options))
        chosen = None if sel is None else list(sel.selected_terms)
    else:  # pysindy's STLSQ at a threshold: the terms it keeps
        res, why = identify_failure(identify, rec, "sindy", terms=CANDIDATES,
                                    threshold=float(arg))
        chosen = None if res is None else [n for n, c in zip(res.names, res.coefficients)
                                           if c != 0.0]
    row["runtime_s"] = time.perf_counter() - t0
    if chosen is None:  # an error is a miss, and said so
        row.update(failed=True, failure=why, hit=False, selected="")
    else:
        row.update(hit=set(chosen) == set(case.terms), selected=",".join(chosen))
    return row


_TRUTH_CORR: dict[tuple[str, int], float] = {}


def _truth_correlation(case: Any, rec: Any, cycles: int) -> float:
    """The largest |correlation| between two true coefficients in the Cramér–Rao bound of
    the noise-free record (method-free: whether the record can tell the true terms apart
    at all; above CORRELATION_LIMIT the case is confounded on that record)."""
    key = (case.name, cycles)
    if key not in _TRUTH_CORR:
        from ...uncertainty import crlb

        spec = case.record_spec("growth" if "growth" in case.kinds else "decay")
        _, cov = crlb(case.model, rec.t, 1.0, x0=spec.x0, v0=spec.v0, return_cov=True)
        p = len(case.model.terms)
        c = cov[:p, :p]
        sd = np.sqrt(np.diag(c))
        corr = np.abs(c / np.outer(sd, sd))
        np.fill_diagonal(corr, 0.0)
        _TRUTH_CORR[key] = float(corr.max()) if p > 1 else 0.0
    return _TRUTH_CORR[key]


def _truth_min_share(case: Any, rec: Any) -> float:
    """The smallest share of the moment a true term carries on the noise-free record
    (selection's own measure, ``selection.shares.term_shares``)."""
    from ...prepare import prepare
    from ...selection.shares import term_shares

    shares = term_shares(prepare(rec), list(case.model.names),
                          list(case.model.coefficients), case.model.trim)
    return float(np.min(shares))


def _zoo_select_row(task: Task) -> dict[str, Any]:
    """One selector on one zoo case's growth (decay) record of a length and noise level;
    candidates poly:3+abs and the case's own terms."""
    from ...cases import get_case
    from ...selection import select
    from ...terms import poly_terms
    from ..grid import add_noise, record_rng
    from ..scores import identify_failure

    case = get_case(task.case)
    opts = dict(task.options)
    cycles, level = int(opts["cycles"]), float(opts["level"])
    kind = "growth" if "growth" in case.kinds else "decay"
    clean = case.record(kind, cycles=cycles)
    sigma = level * zoo_amplitude(case)
    rec = clean
    if sigma > 0:
        rng = record_rng(f"{task.case} {kind} {cycles}", task.variant, task.seed)
        rec = clean.copy(chi=add_noise(clean.chi, white(sigma), rng))
    base = [t.name for t in poly_terms(3, True)]
    cands = ",".join(base + [n for n in case.model.names if n not in base])
    truth = dict(zip(case.model.names, case.model.coefficients))
    row: dict[str, Any] = {"key": task.key, "kind": "zooselect", "case": task.case,
                           "variant": task.variant, "sigma": sigma, "level": level,
                           "cycles": cycles, "label": task.label, "seed": task.seed,
                           "failed": False, "failure": "",
                           "truth_corr": _truth_correlation(case, clean, cycles),
                           "truth_min_share": _truth_min_share(case, clean)}
    t0 = time.perf_counter()
    sel, why = identify_failure(select, rec, None if task.label == "auto" else task.label,
                                cands)
    row["runtime_s"] = time.perf_counter() - t0
    if sel is None:
        row.update(failed=True, failure=why, hit=False, named=False, trusted=False,
                   selected="", selector="", wrong_sign=False)
        return row
    hit = set(sel.selected_terms) == set(truth)
    named = hit or any(set(a["terms"]) == set(truth) for a in sel.alternatives)
    # a damping-like term (odd in chidot) of the truth chosen with the opposite sign
    wrong = [t for t, c in sel.coefficients.items() if t in truth and
             parse_term(t).q % 2 == 1 and np.sign(c) != np.sign(truth[t])]
    row.update(hit=hit, named=named, trusted=bool(sel.trusted),
               selected=",".join(sel.selected_terms), selector=sel.method,
               wrong_sign=bool(sel.trusted and wrong),
               failure="" if sel.trusted else "; ".join(sel.warnings)[:300],
               detail=json.dumps({"alternatives": [a["terms"] for a in sel.alternatives],
                                  "wrong_sign_terms": wrong}))
    return row


def _rival_row(task: Task) -> dict[str, Any]:
    """Whether ee's own regression leaves less residual with the truth than its confounder."""
    from ...estimators import get_estimator
    from ...selection.search import fit_columns
    from ...terms import parse_terms

    rec = _selection_record(task)
    names = [t.name for t in parse_terms(CANDIDATES)]
    true_cols = [names.index(n) for n in ("chi", "chidot", "chidot*|chi|")]
    rival = [names.index(n) for n in ("chi", "chidot", "chi^2*chidot")]
    t0 = time.perf_counter()
    X, y, _ = get_estimator("ee").regression(rec, parse_terms(CANDIDATES))
    hit = bool(fit_columns(X, y, true_cols)["rss"] < fit_columns(X, y, rival)["rss"])
    return {"key": task.key, "kind": "rival", "case": task.case, "variant": task.variant,
            "sigma": noise_variant(task.variant).sigma, "label": task.label,
            "seed": task.seed, "failed": False, "failure": "", "hit": hit,
            "runtime_s": time.perf_counter() - t0}


def _degree_row(task: Task) -> dict[str, Any]:
    from ...selection import degree_table

    rec = _selection_record(task)
    t0 = time.perf_counter()
    rows = degree_table(rec, task.label, 5)
    return {"key": task.key, "kind": "degree", "case": task.case, "variant": task.variant,
            "sigma": 0.0, "label": task.label, "seed": 0, "failed": False, "failure": "",
            "runtime_s": time.perf_counter() - t0, "detail": json.dumps(rows, default=float)}


# ---------------------------------------------------------------- report


def _report_selection(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    from ...report.bench_report import rate_cell
    from ..scores import wilson

    df = df.copy()
    df["hit"] = df["hit"].astype(str).str.lower().isin(["true", "1"])
    data: dict[str, Any] = {"rates": [], "degree_tables": {}}

    def rate(g) -> tuple[str, dict[str, Any]]:
        k, n = int(g["hit"].sum()), len(g)
        lo, hi = wilson(k, n)
        return rate_cell(k, n), {"hits": k, "n": n, "ci_lo": lo, "ci_hi": hi,
                                 "errors": int(g["failed"].sum())}

    md = header("Model-structure selection", meta) + [
        f"Candidates: {CANDIDATES} (10 terms). A hit is exactly the true structure; a "
        "selector that raises counts as a miss (errors are listed below).", "",
        "## delta80: hits (noise-free: one record)", ""]
    sel = df[(df["kind"] == "select") & (df["case"] == "delta80")]
    levels = sorted(sel["sigma"].unique())
    md += ["| selector | " + " | ".join(f"sigma {s:g}" for s in levels) + " |",
           "|---|" + "---|" * len(levels)]
    order = sorted(dict.fromkeys(sel["label"]), key=lambda s: (not s.startswith("stepwise"), s))
    for label in order:
        cells = []
        for s in levels:
            text, d = rate(sel[(sel["label"] == label) & (sel["sigma"] == s)])
            cells.append(text)
            data["rates"].append({"case": "delta80", "selector": label, "sigma": s, **d})
        md.append(f"| {label.replace('stlsq', 'pysindy STLSQ threshold')} | "
                  + " | ".join(cells) + " |")
    rival = df[df["kind"] == "rival"]
    if not rival.empty:
        md += ["", "## Equation error: does its regression even prefer the truth?", "",
               "Seeds where {chi, chidot, chidot*|chi|} leaves a smaller residual than "
               "{chi, chidot, chi^2*chidot} in the ee regression: no selection rule on that "
               "regression can do better than this rate.", ""]
        data["ee_true_beats_rival"] = {}
        for s, g in rival.groupby("sigma", sort=True):
            text, d = rate(g)
            data["ee_true_beats_rival"][f"{s:g}"] = d
            md.append(f"- sigma {s:g}: {text}")
    md += ["", "## Other wing-rock structures (stepwise; noise 0.01 rad)", ""]
    data["others"] = {}
    for case in SELECTION_CASES:
        g = df[(df["kind"] == "select") & (df["case"] == case)]
        if g.empty:
            continue
        lc = cache.get("limit_cycle_mean", case) if cache is not None else None
        if lc is None:
            cyc = _case(case).model.limit_cycle()
            lc = [float(cyc.amplitude), float(cyc.mean)]
            if cache is not None:
                cache.set("limit_cycle_mean", case, lc)
        parts, entry = [], {"lco_amplitude": lc[0], "lco_mean": lc[1]}
        for m in ("ftr", "ee", "bt"):
            text, d = rate(g[g["label"] == f"stepwise {m}"])
            parts.append(f"{m} {text}")
            entry[m] = d
        data["others"][SELECTION_LABELS[case]] = entry
        md.append(f"- {SELECTION_LABELS[case]}: limit cycle {lc[0]:.3f} rad about "
                  f"{lc[1]:+.3f} rad; hits: " + ", ".join(parts))
    md += ["", "## Degree table (the paper's Table 2) on delta80, noise-free", ""]
    for _, r in df[df["kind"] == "degree"].sort_values("label").iterrows():
        rows = json.loads(r["detail"])
        data["degree_tables"][r["label"]] = rows
        md += [f"### {r['label']}", "",
               "| degree | chidot*abs(chi) | D1 | D2 | D3 | LSE | left out |",
               "|---|---|---|---|---|---|---|"]
        for d in rows:
            d3 = "—" if d["D3"] is None else f"{d['D3']:.4f}"
            md.append(f"| {d['degree']} | {'with' if d['with_abs'] else 'without'} | "
                      f"{d['D1']:.4f} | {d['D2']:.4f} | {d3} | {d['lse']:.3g} | "
                      f"{len(d['left_out'])} |")
        md.append("")
    md.append("The bt regression cannot see even terms (no first harmonic): they are "
              "counted in 'left out'. ftr's rows keep its end terms c0 + c1 j w in the fit, "
              "as selection does. Without chidot*|chi|, D2 does not settle as the degree "
              "grows, as the paper found.")
    zoo = df[df["kind"] == "zooselect"]
    if not zoo.empty:
        md += _report_zoo_selection(zoo, data, rate)
    errors = df[df["failed"]]
    if not errors.empty:
        md += ["", "## Errors (counted as misses)", "", "| case | selector | sigma | count | "
               "first reason |", "|---|---|---|---|---|"]
        for (case, label, s), g in errors.groupby(["case", "label", "sigma"], sort=True):
            why = str(g["failure"].iloc[0])[:100]
            md.append(f"| {case} | {label} | {s:g} | {len(g)} | {why} |")
    md.append("")
    return write_summary(out, "selection", md, data)


def _report_zoo_selection(zoo, data: dict[str, Any], rate: Any) -> list[str]:
    """The zoo part of the selection report: per case, length and noise level the default
    selector's exact and exact-or-named rates; the named selectors beside it."""
    from ...identifiability import CORRELATION_LIMIT
    from ...selection import ARBITER_RESOLUTION

    zoo = zoo.copy()
    for col in ("hit", "named", "trusted", "wrong_sign"):
        zoo[col] = zoo[col].astype(str).str.lower().isin(["true", "1"])
    zoo["confounded"] = zoo["truth_corr"].astype(float) > CORRELATION_LIMIT
    zoo["small"] = zoo["truth_min_share"].astype(float) < ARBITER_RESOLUTION
    levels = sorted(zoo["level"].astype(float).unique())
    auto = zoo[zoo["label"] == "auto"]
    ident = auto[~auto["confounded"] & ~auto["small"]]
    conf = auto[auto["confounded"] | auto["small"]]
    wrong_trusted = auto[auto["trusted"] & ~auto["hit"]]
    n_conf_wrong = int((wrong_trusted["confounded"] | wrong_trusted["small"]).sum())
    n_ident_wrong = len(wrong_trusted) - n_conf_wrong
    cells = ident.groupby(["case", "cycles", "level"])["hit"].agg(["sum", "count"])
    worst = cells.assign(r=cells["sum"] / cells["count"]).sort_values("r").head(1)
    n_wrong = int(zoo["wrong_sign"].sum())
    md = ["", "## The zoo: every built-in case, 20-150 cycles, noise 0-0.01 of the amplitude",
          "",
          "Each case's growth record (decay where it has no limit cycle), its first "
          f"{', '.join(str(c) for c in SELECTION_CYCLES)} cycles (fewer where a decaying "
          "record holds fewer), white noise "
          + ", ".join(f"{x:g}" for x in levels) + " of the cycle amplitude; candidates "
          f"{CANDIDATES} and the case's own terms. The default selector (``select`` with no "
          f"method) gets {SELECTION_SEEDS} seeds per noisy cell, each named one "
          f"{SELECTION_OTHER_SEEDS}. *exact*: the true structure; *named*: exact or among "
          "the alternatives the selection names; *trusted*: the selection validated by "
          "simulation and determined (no alternatives). A cell is *confounded* when two "
          "true coefficients correlate beyond "
          f"{CORRELATION_LIMIT} in the Cramér–Rao bound of the noise-free record (no "
          "method can separate them there), *small* when a true term carries less than "
          f"{100 * ARBITER_RESOLUTION:g} % of the moment (the resolution a trusted "
          "selection promises: every left-out candidate bounded below it); the others "
          "are *identifiable*.", "",
          f"- identifiable cells: {len(cells)}; "
          + (f"the default selector's worst exact rate {int(worst['sum'].iloc[0])}/"
             f"{int(worst['count'].iloc[0])} ({worst.index[0][0]}, {int(worst.index[0][1])} "
             f"cycles, noise {worst.index[0][2]:g})" if len(worst) else "none"),
          f"- confounded or small cells: exact or named {int(conf['named'].sum())}/"
          f"{len(conf)}; trusted but not exact {n_conf_wrong} (the truth there is "
          "confounded or holds a term below the resolution)",
          f"- trusted but not the exact structure, identifiable cells: {n_ident_wrong} of "
          f"{len(ident)}",
          f"- trusted selections with the wrong sign of a true damping term: {n_wrong} of "
          f"{len(zoo)}", "",
          "### The default selector", "",
          "One row per case, length (cycles) and noise level (a share of the cycle "
          "amplitude). **exact**: selections that returned the true structure, with the 95 % "
          "Wilson interval of the rate; **named**: selections that returned it or named it "
          "among their alternatives; **trusted**: selections that said they can be trusted; "
          "**chose**: which estimator's regression the selector searched, and how often.", "",
          "| case | cycles | noise | exact | named | trusted | chose |",
          "|---|---|---|---|---|---|---|"]
    data["zoo"] = []
    from ...cases import CASES

    order = {name: i for i, name in enumerate(CASES)}
    groups = sorted(auto.groupby(["case", "cycles"]), key=lambda kv: (order.get(kv[0][0], 99),
                                                                      int(kv[0][1])))
    for (case, cyc), g in groups:
        parts = []
        for x in levels:
            h = g[g["level"].astype(float) == x]
            if h.empty:
                parts.append((x, "—", "—", "—"))
                continue
            t_exact, d = rate(h)
            k_named, k_tr, n = int(h["named"].sum()), int(h["trusted"].sum()), len(h)
            parts.append((x, t_exact, f"{k_named}/{n}", f"{k_tr}/{n}"))
            data["zoo"].append({"case": case, "cycles": int(cyc), "level": x,
                                "selector": "auto", **d, "named": k_named, "trusted": k_tr,
                                "confounded": bool(h["confounded"].iloc[0]),
                                "small": bool(h["small"].iloc[0]),
                                "wrong_sign": int(h["wrong_sign"].sum())})
        chose = ", ".join(f"{m} {k}" for m, k in g["selector"].value_counts().items() if m)
        flag = (" (confounded)" if bool(g["confounded"].iloc[0]) else
                f" (small: {100 * float(g['truth_min_share'].iloc[0]):.2g} %)"
                if bool(g["small"].iloc[0]) else "")
        for x, t_exact, named, trusted in parts:
            md.append(f"| {case}{flag} | {int(cyc)} | {x:g} | {t_exact} | {named} | {trusted} "
                      f"| {chose} |")
    md += ["", "### Each selector, exact rate over all cells", "",
           "| selector | " + " | ".join(f"noise {x:g}" for x in levels) + " |",
           "|---|" + "---|" * len(levels)]
    for label in SELECTION_SELECTORS:
        g = zoo[zoo["label"] == label]
        cells_l = []
        for x in levels:
            text, d = rate(g[g["level"].astype(float) == x])
            cells_l.append(text)
            data["zoo"].append({"selector": label, "level": x, "all_cases": True, **d})
        md.append(f"| {'default (auto)' if label == 'auto' else label} | "
                  + " | ".join(cells_l) + " |")
    return md


STUDY = Study("selection", _tasks, _row, _report_selection)
