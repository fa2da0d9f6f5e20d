"""``baselines``: every estimator on delta80 against the Cramér–Rao bound.

50 seeds per white-noise level, AR(1) noise, the noise-free accuracy of each
setting, and which combinations a short or limit-cycle-only record identifies.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import Trial, builtin_case, white
from .base import (
    AR1,
    BASELINE_METHODS,
    Study,
    Task,
    fit_row,
    fmt,
    header,
    md_cell,
    noise_variant,
    write_summary,
)

#: findings §5's CRLB table, % of truth of (D1, D2, D3) per sigma, for comparison
REFERENCE_CRLB = {0.001: (0.0003, 0.040, 0.043), 0.005: (0.0014, 0.20, 0.22),
                  0.01: (0.0027, 0.41, 0.43), 0.02: (0.0054, 0.81, 0.87),
                  0.05: (0.014, 2.0, 2.2)}
#: noise-free settings of the baselines' accuracy table (estimator, non-default settings)
BASELINE_SETTINGS = [("bt", ()), ("ftr", ()), ("oe", ()), ("ee", (("differentiation", "cd4"),)),
                     ("ee", ()), ("sindy", ()), ("sindy", (("fd_order", 4),))]


def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Any], list[str]]:
    """The grid trials (noise-free settings, white noise, AR(1)) and the two records of the
    identifiability check."""
    from ..runner import GridTask, crlb_table, store_columns, truth_cycles

    n = seeds if seeds is not None else (4 if quick else 50)
    case = builtin_case("delta80")
    levels = [0.01] if quick else list(REFERENCE_CRLB)
    variants = [white(0.0)] + [white(s) for s in levels] + [AR1]
    lc = truth_cycles([case], cache)[case.name]
    bounds = crlb_table([case], variants, cache)
    trials = [Trial(case, white(0.0), m, 0, opts) for m, opts in BASELINE_SETTINGS]
    trials += [Trial(case, white(s), m, k) for s in levels for m in BASELINE_METHODS
               for k in range(n)]
    trials += [Trial(case, AR1, m, k) for m in ("ftr", "oe", "bt", "ee") for k in range(n)]
    tasks: list[Any] = [GridTask(t, lc, bounds.get((case.name, t.variant.name)))
                        for t in trials]
    tasks += [Task("baselines", "ident", "delta80", "white 0.01", label, 0)
              for label in ("limit cycle only", "10 s")]
    return tasks, store_columns([case]) + ["kind", "detail"]


def _row(task: Any) -> dict[str, Any]:
    """A grid trial's row, or the identifiability check's."""
    return _ident_row(task) if isinstance(task, Task) else fit_row(task)


def _ident_row(task: Task) -> dict[str, Any]:
    """Which combinations ftr identifies on a limit-cycle-only or a 10-s noisy record."""
    from ... import identify
    from ..grid import add_noise, record_rng
    from ..scores import identify_failure

    case = builtin_case("delta80")
    model = case.model
    if task.label == "limit cycle only":
        x0, t_end = model.limit_cycle().amplitude, 30.0
    else:
        x0, t_end = case.x0, 10.0
    clean = model.simulate(t_end=t_end, dt=case.dt, x0=x0)
    var = noise_variant(task.variant)
    chi = add_noise(clean.chi, var, record_rng(f"delta80 {task.label}", var.name, task.seed))
    res, why = identify_failure(identify, clean.copy(chi=chi), "ftr")
    row: dict[str, Any] = {"key": task.key, "kind": "ident", "case": task.case,
                           "variant": task.variant, "method": f"ftr on {task.label}",
                           "seed": task.seed, "sigma": var.sigma, "failed": res is None,
                           "failure": why}
    if res is not None:
        row["runtime_s"] = res.runtime_s
        row["detail"] = json.dumps({
            "x0": float(x0), "t_end": t_end, "coefficients": res.coefficients.tolist(),
            "std_errors": res.std_errors.tolist(),
            "max_correlation": res.diagnostics["max_correlation"],
            "combination": res.diagnostics.get("identifiable_combination"),
            "trusted": bool(res.trusted)}, default=float)
    return row


# ---------------------------------------------------------------- report


def _report_baselines(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The noise-free accuracy, the bound, white and AR(1) noise in CRLB units, and
    what the two short records identify."""
    from ...report.bench_report import failures_table
    from ..runner import crlb_table
    from ..scores import aggregate

    case = builtin_case("delta80")
    names = case.model.names
    truth = dict(zip(names, case.coefficients))
    fits = df[df["kind"] == "fit"]
    variants = [white(0.0)] + [white(s) for s in sorted(fits["sigma"].unique()) if s] + [AR1]
    bounds = crlb_table([case], variants, cache)
    agg = aggregate(fits, bounds, {case.name: names}, {case.name: truth})
    agg.to_csv(out / "aggregates.csv", index=False)
    data: dict[str, Any] = {"case": "delta80, dt 0.01 s, 30 s, x0 0.1 rad",
                            "aggregates": json.loads(agg.to_json(orient="records"))}
    n_seeds = int(fits[fits["variant"] != "white 0"]["seed"].max() + 1) if len(fits) else 0
    md = header("Estimators on delta80 against the Cramér–Rao bound", meta) + [
        "Record: Eq. (33), dt = 0.01 s, 30 s, x0 = 0.1 rad, v0 = 0 (3001 samples). "
        f"{n_seeds} seeds per noisy cell. A failure is an error, a failed convergence, an "
        "untrusted result or a damping term of the wrong sign (the one definition every "
        "study uses); failed fits are left out of bias and spread.", ""]
    md += _noise_free_section(fits, names, data)
    md += _crlb_section(case, variants, bounds, names, truth, data)
    md += _white_section(agg, names)
    md += _ar1_section(agg, names, data)
    md += _identifiability_section(df, case, cache, data)
    md += ["", "Time per fit: the median ms columns above are the fits' own runtimes in this "
           "study; timing on its own (warm, repeated) is `python benchmarks/speed.py`.", ""]
    md += failures_table(fits)
    return write_summary(out, "baselines", md, data) + [out / "aggregates.csv"]


def _noise_free_section(fits, names: list[str], data: dict[str, Any]) -> list[str]:
    """The % error of each coefficient, per method and setting, on the noise-free record."""
    md = ["## Noise-free accuracy (% error)", "",
          "The error of each coefficient in % of its true value (estimate / truth - 1), for "
          "each method and setting on the noise-free record.", "",
          "| method | setting | " + " | ".join(md_cell(n) for n in names) + " |",
          "|---|---|" + "---|" * len(names)]
    clean = fits[fits["variant"] == "white 0"]
    data["noise_free"] = {}
    for label in dict.fromkeys(clean["method"]):
        r = clean[clean["method"] == label].iloc[0]
        method, _, setting = label.partition(" ")
        if r["failed"]:
            md.append(f"| {method} | {setting or 'default'} | failed: {r['failure'][:80]} |")
            continue
        errs = [float(r[f"err% {n}"]) for n in names]
        data["noise_free"][label] = errs
        md.append(f"| {method} | {setting or 'default'} | "
                  + " | ".join(f"{e:+.4f}" for e in errs) + " |")
    return md


def _crlb_section(case, variants, bounds, names: list[str], truth: dict[str, float],
                  data: dict[str, Any]) -> list[str]:
    """The bound per noise level in % of truth, beside the reference computed apart."""
    md = ["", "## Cramér–Rao bound (% of the true value; D's and initial state estimated)", "",
          "The bound rockid computes for each noise level (sigma, rad), beside the same bound "
          "computed separately, before rockid's code was written (the reference columns, "
          "with the digits they were given to): the two must agree to those digits.", "",
          "| sigma | " + " | ".join(md_cell(n) for n in names)
          + "".join(f" | reference {md_cell(n)}" for n in names) + " |",
          "|---|" + "---|" * (2 * len(names))]
    data["crlb_pct"] = {}
    for v in variants[1:-1]:
        b = bounds[(case.name, v.name)]
        rel = [100 * b[n] / abs(truth[n]) for n in names]
        data["crlb_pct"][f"{v.sigma:g}"] = rel
        ref = REFERENCE_CRLB.get(v.sigma)
        refs = [str(x) for x in ref] if ref else ["—"] * len(names)
        md.append(f"| {v.sigma:g} | " + " | ".join([f"{x:.4f}" for x in rel] + refs) + " |")
    return md


def _efficiency(g, n: str) -> str:
    """Spread / CRLB of term ``n`` with its 95 % interval (``g``: aggregates by term)."""
    return (f"{fmt(g.loc[n, 'efficiency'], '.2f')} "
            f"[{fmt(g.loc[n, 'efficiency_ci_lo'], '.2f')}, "
            f"{fmt(g.loc[n, 'efficiency_ci_hi'], '.2f')}]")


def _white_section(agg, names: list[str]) -> list[str]:
    """Bias and spread in CRLB units per white-noise level, method and coefficient."""
    from ...report.bench_report import rate_cell

    md = ["", "## White noise: bias and spread in CRLB units", "",
          "One row per noise level (sigma, rad), method and coefficient. **failures**: failed "
          "fits out of fits, with the 95 % Wilson interval; **bias / CRLB**: the mean error "
          "over the Cramér–Rao bound; **spread / CRLB**: the standard deviation of the "
          "estimates over the bound (1 is the bound), with its 95 % interval; **SE / "
          "spread**: the mean standard error the method reported over the spread (1: the "
          "reported errors are right, below 1: over-confident); **median ms**: the median "
          "time of one fit.",
          "", "| sigma | method | failures | term | bias / CRLB | spread / CRLB [95 %] | "
          "SE / spread | median ms |", "|---|---|---|---|---|---|---|---|"]
    noisy = agg[(agg["sigma"] > 0) & agg["variant"].str.startswith("white")]
    for (sigma, method), g in noisy.groupby(["sigma", "method"], sort=True):
        g = g.set_index("term")
        first = g.iloc[0]
        for n in names:
            md.append(f"| {sigma:g} | {method} | "
                      f"{rate_cell(int(first['failures']), int(first['trials']))} | "
                      f"{md_cell(n)} | {fmt(g.loc[n, 'bias_crlb'], '.2f')} | "
                      f"{_efficiency(g, n)} | {fmt(g.loc[n, 'se_over_spread'], '.2f')} | "
                      f"{first['median_runtime_ms']:.1f} |")
    return md


def _ar1_section(agg, names: list[str], data: dict[str, Any]) -> list[str]:
    """The spread under AR(1) noise, against the white-noise bound; ftr's over oe's."""
    from ...report.bench_report import rate_cell

    md = ["", "## AR(1) noise (phi 0.9, sd 0.01 rad): spread, % of truth", "",
          "Coloured noise: each sample's noise is 0.9 times the last one's plus a fresh "
          "draw, 0.01 rad standard deviation. **spread %**: the standard deviation of the "
          "estimates in % of the true value; **spread / white CRLB**: over the bound for "
          "white noise of the same standard deviation (coloured noise holds less "
          "information, so the true bound is higher).", "",
          "| method | failures | term | spread % | spread / white CRLB [95 %] | SE / spread |",
          "|---|---|---|---|---|---|"]
    ar = agg[agg["variant"] == AR1.name]
    spreads = {}
    for method, g in ar.groupby("method", sort=True):
        g = g.set_index("term")
        first = g.iloc[0]
        spreads[method] = [float(g.loc[n, "spread_pct"]) for n in names]
        for n in names:
            md.append(f"| {method} | {rate_cell(int(first['failures']), int(first['trials']))} "
                      f"| {md_cell(n)} | {fmt(g.loc[n, 'spread_pct'], '.3f')} | "
                      f"{_efficiency(g, n)} | {fmt(g.loc[n, 'se_over_spread'], '.2f')} |")
    if "ftr" in spreads and "oe" in spreads:
        ratio = [a / b for a, b in zip(spreads["ftr"], spreads["oe"])]
        data["ar1_ftr_over_oe_spread"] = ratio
        md.append("\nftr spread / oe spread (same records): " + ", ".join(
            f"{n} {x:.2f}" for n, x in zip(names, ratio)))
    return md


def _identifiability_section(df, case, cache: Any, data: dict[str, Any]) -> list[str]:
    """What ftr identifies on the limit-cycle-only and the 10-s record."""
    from ..runner import truth_cycles

    md = ["", "## Which combinations a record identifies (ftr, noise 0.01 rad, seed 0)", ""]
    lc = truth_cycles([case], cache)[case.name]
    data["identifiability"] = {}
    for _, r in df[df["kind"] == "ident"].iterrows():
        label = r["method"].removeprefix("ftr on ")
        if r["failed"]:
            md.append(f"- **{label}**: failed: {r['failure']}")
            continue
        d = json.loads(r["detail"])
        data["identifiability"][label] = d
        corr, combo = d["max_correlation"], d["combination"]
        tr = list(case.coefficients)
        if combo:
            amp = d["x0"] if lc is None else lc["amplitude"]
            text = (f"D2 and D3 not separable (correlation {corr['value']:+.5f}); identified: "
                    f"{combo['expression']} = {combo['value']:.4g} ± {combo['std_error']:.2g}, "
                    f"equivalent amplitude {combo['equivalent_amplitude']:.4f} rad (the limit "
                    f"cycle's is {amp:.4f}); truth of D2 + (4/3pi) A D3 there: "
                    f"{tr[1] + 4 / (3 * np.pi) * amp * tr[2]:.2g}")
        else:
            pct = 100 * np.array(d["std_errors"]) / np.abs(tr)
            text = (f"all three identified (max correlation {corr['value']:+.4f}); "
                    f"standard errors {', '.join(f'{x:.3f}' for x in pct)} % of truth")
        md.append(f"- **{label} (x0 = {d['x0']:.4f} rad, {d['t_end']:g} s)**: {text}")
    return md


STUDY = Study("baselines", _tasks, _row, _report_baselines)
