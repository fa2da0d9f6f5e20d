"""``process``: every estimator (fem included) on delta80 driven by process noise.

Random forcing on chidot, white and low-pass, at several intensities relative
to the cycle (``grid.process``), plus 0.005 rad of sensor noise, 20 seeds:
where the methods that assume sensor noise only become biased or over-confident.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import Trial, Variant, builtin_case, process
from .base import Study, as_bool, fit_row, fmt, header, md_cell, write_summary

#: the process study: every estimator, the intensities (relative to the cycle:
#: grid.process_intensity), the low-pass time constant (s), the sensor noise (rad)
PROCESS_METHODS = ["bt", "ftr", "oe", "ee", "sindy", "fem"]
PROCESS_LEVELS = (0.03, 0.1, 0.3)
PROCESS_TAU = 0.1
PROCESS_SENSOR = 0.005
#: the done-when cell of issue 16 (process noise 0.1, white, sensor noise 0.005 rad)
PROCESS_TARGET = process(0.1, PROCESS_SENSOR)
#: fem's seeds in the acceptance cell (its other cells, and every other method, have the
#: study's 20): a 20-seed spread is known to +-30 %, the band the test sets, so 20 seeds
#: alone cannot tell an honest standard error from one 30 % off
PROCESS_TARGET_SEEDS = 200


def process_variants(quick: bool = False) -> list[Variant]:
    """The process study's variants: sensor noise alone, then each intensity white and
    low-pass (quick: the target cell only)."""
    if quick:
        return [PROCESS_TARGET]
    return [process(0.0, PROCESS_SENSOR)] + [
        process(level, PROCESS_SENSOR, tau) for level in PROCESS_LEVELS
        for tau in (0.0, PROCESS_TAU)]


def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Any], list[str]]:
    """Every method on every variant and seed, and fem's further seeds in the target cell."""
    from ..runner import GridTask, crlb_table, store_columns, truth_cycles

    n = seeds if seeds is not None else (2 if quick else 20)
    case = builtin_case("delta80")
    variants = process_variants(quick)
    lc = truth_cycles([case], cache)[case.name]
    bounds = crlb_table([case], variants, cache)  # the sensor-only bound, for reference
    trials = [Trial(case, v, m, k) for v in variants for m in PROCESS_METHODS
              for k in range(n)]
    if not quick:
        trials += [Trial(case, PROCESS_TARGET, "fem", k)
                   for k in range(n, max(n, PROCESS_TARGET_SEEDS))]
    tasks = [GridTask(t, lc, bounds.get((case.name, t.variant.name))) for t in trials]
    return tasks, store_columns([case]) + ["kind", "trusted", "noise_std",
                                           "process_intensity"]


# ---------------------------------------------------------------- report


def _report_process(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The process-noise report: bias, spread and over-confidence of every estimator."""
    from ...report.bench_report import failures_table
    from ..grid import process_intensity, process_scale
    from ..runner import crlb_table

    case = builtin_case("delta80")
    names = list(case.model.names)
    fits = df[df["kind"] == "fit"].copy()
    for col in ("failed", "trusted"):
        fits[col] = as_bool(fits[col])
    # every cell on the study's seeds (the seeds every method has); fem's further seeds
    # in the acceptance cell (PROCESS_TARGET_SEEDS) only in its precision check below
    n_common = int(fits[fits["method"] != "fem"]["seed"].max() + 1) if len(fits) else 0
    fem_target = fits[(fits["method"] == "fem") & (fits["variant"] == PROCESS_TARGET.name)]
    if n_common:
        fits = fits[fits["seed"] < n_common]
    order = [v.name for v in process_variants() if v.name in set(fits["variant"])]
    order += [v for v in dict.fromkeys(fits["variant"]) if v not in order]
    variants = {v.name: v for v in process_variants(quick=True) + process_variants()}
    bounds = crlb_table([case], [variants[v] for v in order if v in variants], cache)
    agg, agg_all = _aggregates(fits, bounds, case)
    agg.to_csv(out / "aggregates.csv", index=False)
    agg_all.to_csv(out / "aggregates_all.csv", index=False)
    amp, omega = process_scale(case)
    n_seeds = int(fits["seed"].max() + 1) if len(fits) else 0
    data: dict[str, Any] = {
        "case": "delta80, dt 0.01 s, 30 s, x0 0.1 rad", "sensor_noise": PROCESS_SENSOR,
        "chidot_amplitude": amp, "omega": omega, "low_pass_tau_s": PROCESS_TAU,
        "intensity": {f"{lv:g}": process_intensity(case, lv) for lv in PROCESS_LEVELS},
        "aggregates_trusted": json.loads(agg.to_json(orient="records")),
        "aggregates_returned": json.loads(agg_all.to_json(orient="records")),
        "counts": [], "fem_noise": []}
    md = header("Estimators under process noise", meta) + [
        "Record: Eq. (33) (delta80), dt = 0.01 s, 30 s, x0 = 0.1 rad (3001 samples), driven "
        "by random forcing w on chidot, chi'' = F(chi, chidot) + w, simulated through the "
        "dynamics kernel (w an input held first-order between samples), then "
        f"{PROCESS_SENSOR:g} rad of white sensor noise; {n_seeds} seeds per cell (the forcing "
        "drawn first, then the sensor noise, from one generator seeded by case, variant and "
        "seed). The intensity level "
        "L sets q = (L A_v)^2 / T, A_v the cycle's chidot amplitude "
        f"({amp:.3f} rad/s) and T its period ({2 * math.pi / omega:.3f} s): over one "
        "period the forcing alone moves chidot by L A_v rms (q = "
        + ", ".join(f"{process_intensity(case, lv):.4g}" for lv in PROCESS_LEVELS)
        + " rad^2/s^3 at L = " + ", ".join(f"{lv:g}" for lv in PROCESS_LEVELS) + "). "
        "*white*: independent samples of variance q / dt (band-limited at the sampling "
        f"rate); *low-pass*: first-order filtered, time constant {PROCESS_TAU:g} s, the same "
        "intensity at low frequency. Each estimator fits the true terms with its default "
        "settings. A failure is an error, an untrusted result or a damping term of the "
        "wrong sign (the one definition every study uses).", "",
        "Columns, one row per method and coefficient (D1, D2, D3 = chi, chidot, "
        "chidot*|chi|): **trusted**: results the method trusted, out of results; "
        "**failures**: failed results, with the 95 % Wilson interval of the rate; "
        f"**bias/spread**: the bias in units of the {n_seeds}-seed spread (|bias/spread| < 1: "
        "bias under one standard error); **bias/SE**: the bias in units of the mean reported "
        "standard error; **SE/spread**: the mean reported standard error over the spread (1 "
        "is honest, below 1 over-confident); **spread %**: the spread in % of the true "
        "value; **median ms**: the median time of one fit. Trusted results only (what a user "
        "would take); the same over every result that returned is in "
        "`aggregates_all.csv`.", ""]
    for variant in order:
        sub = fits[fits["variant"] == variant]
        md += _variant_section(variant, sub, agg, names, data)
        md += _fem_noise(sub, variants.get(variant), case, data)
        md.append("")
    md += _target_section(agg, names, data)
    if not agg[agg["variant"] == PROCESS_TARGET.name].empty:
        md += _precision_section(fem_target, n_seeds, bounds, case, data)
    md += failures_table(fits)
    return write_summary(out, "process", md, data) + [out / "aggregates.csv",
                                                      out / "aggregates_all.csv"]


def _aggregates(fits, bounds, case) -> tuple[Any, Any]:
    """The aggregates of the trusted results (the bench's one failure definition) and of
    every result that returned, each with the bias over the spread and over the mean
    reported standard error (the user's yardstick)."""
    from ..scores import aggregate

    names = list(case.model.names)
    truth = dict(zip(names, case.coefficients))
    agg = aggregate(fits, bounds, {case.name: names}, {case.name: truth})
    returned = fits.copy()
    returned["failed"] = ~np.isfinite(returned[f"coef {names[0]}"].astype(float))
    agg_all = aggregate(returned, bounds, {case.name: names}, {case.name: truth})
    for a, g in ((agg, fits), (agg_all, returned)):
        se_mean = {}
        for (variant, method), h in g[~g["failed"]].groupby(["variant", "method"]):
            for n in names:
                se_mean[(variant, method, n)] = float(np.nanmean(h[f"se {n}"].astype(float)))
        a["mean_se"] = [se_mean.get((r.variant, r.method, r.term), math.nan)
                        for r in a.itertuples()]
        a["bias_over_spread"] = a["bias"] / a["spread"]
        a["bias_over_se"] = a["bias"] / a["mean_se"]
    return agg, agg_all


def _variant_section(variant: str, sub, agg, names: list[str],
                     data: dict[str, Any]) -> list[str]:
    """One variant's table: per method and coefficient, trust, failures, bias, spread."""
    from ...report.bench_report import rate_cell

    md = [f"## {variant}", "",
          "| method | trusted | failures | term | bias/spread | bias/SE | SE/spread | "
          "spread % | median ms |", "|---|---|---|---|---|---|---|---|---|"]
    for method in [m for m in PROCESS_METHODS if m in set(sub["method"])]:
        g_rows = sub[sub["method"] == method]
        k_tr, n = int(g_rows["trusted"].sum()), len(g_rows)
        k_f = int(g_rows["failed"].sum())
        data["counts"].append({"variant": variant, "method": method, "results": n,
                               "trusted": k_tr, "failures": k_f})
        g = agg[(agg["variant"] == variant) & (agg["method"] == method)].set_index("term")
        if g.empty or int(g.iloc[0]["trials"]) == k_f:
            md.append(f"| {method} | {k_tr}/{n} | {rate_cell(k_f, n)} | — | — | — | — | — | "
                      f"{1e3 * float(g_rows['runtime_s'].median()):.0f} |")
            continue
        for t in names:
            md.append(f"| {method} | {k_tr}/{n} | {rate_cell(k_f, n)} | {md_cell(t)} | "
                      f"{fmt(g.loc[t, 'bias_over_spread'], '+.2f')} | "
                      f"{fmt(g.loc[t, 'bias_over_se'], '+.2f')} | "
                      f"{fmt(g.loc[t, 'se_over_spread'], '.2f')} | "
                      f"{fmt(g.loc[t, 'spread_pct'], '.2g')} | "
                      f"{float(g.iloc[0]['median_runtime_ms']):.0f} |")
    return md


def _fem_noise(sub, var: Variant | None, case, data: dict[str, Any]) -> list[str]:
    """fem's own estimates of the process and sensor noise in one variant, against the truth."""
    from ..grid import process_intensity

    fem = sub[(sub["method"] == "fem") & ~sub["failed"]]
    if fem.empty or var is None:
        return []
    q_true = process_intensity(case, var.process)
    qs = fem["process_intensity"].astype(float)
    sd = fem["noise_std"].astype(float)
    entry = {"variant": var.name, "q_true": q_true, "q_mean": float(qs.mean()),
             "q_sd": float(qs.std(ddof=1)) if len(qs) > 1 else math.nan,
             "sensor_true": var.sigma, "sensor_mean": float(sd.mean()),
             "sensor_sd": float(sd.std(ddof=1)) if len(sd) > 1 else math.nan}
    data["fem_noise"].append(entry)
    return ["", f"fem's noise estimates (mean ± standard deviation over the seeds): "
            f"process-noise intensity q = {entry['q_mean']:.4g} ± "
            f"{fmt(entry['q_sd'], '.2g')} rad^2/s^3 (truth {q_true:.4g}), sensor "
            f"sqrt(r) = {entry['sensor_mean']:.4g} ± {fmt(entry['sensor_sd'], '.2g')} "
            f"rad (truth {var.sigma:g})."]


def _target_test(bias_over_spread: float, ratio: float, spread: float, spread_lo: float,
                 spread_hi: float) -> tuple[float, float, bool]:
    """(the 95 % interval of SE/spread from the spread's, whether fem's target is met:
    |bias/spread| < 1 and SE/spread in [0.7, 1.3])."""
    lo = ratio * spread / spread_hi
    hi = ratio * spread / spread_lo
    return lo, hi, bool(abs(bias_over_spread) < 1 and 0.7 <= ratio <= 1.3)


def _target_row(method: str, seeds: str, term: str, b: float, ratio: float, lo: float,
                hi: float, met: bool) -> str:
    return (f"| {method} | {seeds}{md_cell(term)} | {fmt(b, '+.2f')} | "
            f"{fmt(ratio, '.2f')} [{fmt(lo, '.2f')}, {fmt(hi, '.2f')}] | "
            f"{'yes' if met else 'no'} |")


def _target_section(agg, names: list[str], data: dict[str, Any]) -> list[str]:
    """The acceptance cell set for fem before it was built, fem beside oe and ftr."""
    target = PROCESS_TARGET.name
    cell = agg[agg["variant"] == target]
    if cell.empty:
        return []
    md = [f"## The acceptance test of fem: {target}", "",
          "fem (the filter-error method) passes when its |bias| is under one standard "
          "error (|bias/spread| < 1) and "
          "its reported standard errors are within 30 % of the spread (SE/spread in "
          "[0.7, 1.3]), with oe's bias or over-confidence beside it. The bracket is "
          "the 95 % interval of SE/spread from the spread's chi-square interval (20 "
          "seeds pin a spread to about +-30 %).", "",
          "| method | term | bias/spread | SE/spread [95 %] | met |",
          "|---|---|---|---|---|"]
    data["target"] = []
    for method in ("fem", "oe", "ftr"):
        g = cell[cell["method"] == method].set_index("term")
        for n in names if not g.empty else []:
            b, ratio = float(g.loc[n, "bias_over_spread"]), float(g.loc[n, "se_over_spread"])
            lo, hi, met = _target_test(b, ratio, float(g.loc[n, "spread"]),
                                       float(g.loc[n, "spread_ci_lo"]),
                                       float(g.loc[n, "spread_ci_hi"]))
            data["target"].append({"method": method, "term": n, "bias_over_spread": b,
                                   "se_over_spread": ratio, "se_over_spread_ci": [lo, hi],
                                   "met": met})
            md.append(_target_row(method, "", n, b, ratio, lo, hi, met))
    md.append("")
    return md


def _precision_section(fem_target, n_seeds: int, bounds, case,
                       data: dict[str, Any]) -> list[str]:
    """The acceptance test again on every seed fem has in the target cell (the spread to
    +-10 %), where it has more than the study's."""
    from ..scores import aggregate

    k_all = int(fem_target["seed"].max() + 1) if len(fem_target) else 0
    if not k_all > n_seeds:
        return []
    names = list(case.model.names)
    big = aggregate(fem_target, bounds, {case.name: names},
                    {case.name: dict(zip(names, case.coefficients))})
    k_tr = int(fem_target["trusted"].sum())
    md = [f"Precision check: fem on {k_all} seeds of the same cell ({k_tr} trusted), "
          f"so its SE/spread is known to about +-{100 * 1.96 / math.sqrt(2 * k_all):.0f} "
          f"% instead of +-{100 * 1.96 / math.sqrt(2 * n_seeds):.0f} %.", "",
          "| method | seeds | term | bias/spread | SE/spread [95 %] | met |",
          "|---|---|---|---|---|---|"]
    data["target_precision"] = []
    for r in big.itertuples():
        ratio = float(r.se_over_spread)
        b = float(r.bias) / float(r.spread)
        lo, hi, met = _target_test(b, ratio, float(r.spread), float(r.spread_ci_lo),
                                   float(r.spread_ci_hi))
        data["target_precision"].append(
            {"method": "fem", "seeds": k_all, "term": r.term, "bias_over_spread": b,
             "se_over_spread": ratio, "se_over_spread_ci": [lo, hi], "met": met})
        md.append(_target_row("fem", f"{k_all} | ", r.term, b, ratio, lo, hi, met))
    md.append("")
    return md


STUDY = Study("process", _tasks, fit_row, _report_process)
