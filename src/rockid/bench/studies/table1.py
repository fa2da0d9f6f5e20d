"""``table1``: the paper's Table 1, reproduced.

Noise-free delta80 at the table's four steps, B–T literal and harmonic (and
the exact map beside them), on a record growing into the cycle and on one
decaying into it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..grid import builtin_case
from .base import Study, Task, header, write_summary

#: Table 1 of Tan & Lan as printed: step -> (D1, D2, D3, least-square error)
TABLE1_PAPER = {
    0.005: (-26.664, 0.764, -2.918, 1.79e-10),
    0.010: (-26.655, 0.761, -2.906, 8.55e-9),
    0.020: (-26.619, 0.749, -2.861, 1.09e-7),
    0.025: (-26.592, 0.741, -2.826, 6.03e-6),
}
TABLE1_RECORDS = {
    "growing": (0.1, "grows from x0 = 0.1 rad (v0 = 0) into the limit cycle, 30 s"),
    "decaying": (1.0, "decays from x0 = 1.0 rad (v0 = 0) into the limit cycle, 30 s"),
}


def _tasks(quick: bool = False, seeds: int | None = None,
           cache: Any = None) -> tuple[list[Task], list[str]]:
    """Each record at each of the table's steps (noise-free: no seeds)."""
    tasks = [Task("table1", "table1", rec, f"dt {dt:g}", "bt", 0, (("dt", dt), ("x0", x0)))
             for rec, (x0, _) in TABLE1_RECORDS.items() for dt in TABLE1_PAPER]
    cols = ["key", "record", "dt", "failed", "failure", "runtime_s"] + [
        f"{kind} {c}" for kind in ("literal", "harmonic")
        for c in ("chi", "chidot", "chidot*|chi|", "lse")] + [
        f"exact {c}" for c in ("chi", "chidot", "chidot*|chi|", "runtime_s", "trusted",
                               "failure")]
    return tasks, cols


def _table1_row(task: Task) -> dict[str, Any]:
    from ... import identify
    from ...cases import simulate
    from ..scores import identify_failure

    opts = dict(task.options)
    rec = simulate("delta80", dt=opts["dt"], x0=opts["x0"], t_end=30.0)
    row: dict[str, Any] = {"key": task.key, "record": task.case, "dt": opts["dt"],
                           "failed": False, "failure": ""}
    t0 = time.perf_counter()
    res, why = identify_failure(identify, rec, "bt", terms="chi,chidot,chidot*|chi|", order=1)
    row["runtime_s"] = time.perf_counter() - t0
    if res is None:
        row.update(failed=True, failure=why)
        return row
    for kind in ("literal", "harmonic"):
        fit = res.diagnostics[kind]
        for name, value in fit["coefficients"].items():
            row[f"{kind} {name}"] = float(value)
        row[f"{kind} lse"] = float(fit["lse"])
    # the exact half-cycle map (issue 15) on the same record
    exact, why = identify_failure(identify, rec, "bt", terms="chi,chidot,chidot*|chi|",
                                  order="exact")
    if exact is None:
        row["exact failure"] = why
        return row
    for name, value in zip(exact.names, exact.coefficients):
        row[f"exact {name}"] = float(value)
    row.update({"exact runtime_s": float(exact.runtime_s), "exact trusted": bool(exact.trusted),
                "exact failure": "" if exact.trusted else "; ".join(exact.warnings)[:200]})
    return row


def _report_table1(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    terms = ["chi", "chidot", "chidot*|chi|"]
    truth = dict(zip(terms, builtin_case("delta80").coefficients))
    rows = []
    for rec in TABLE1_RECORDS:
        for dt, paper in TABLE1_PAPER.items():
            g = df[(df["record"] == rec) & np.isclose(df["dt"], dt)]
            if rec == "growing":
                rows.append({"case": rec, "dt": dt, "row": "paper", **dict(zip(terms, paper[:3])),
                             "lse": paper[3]})
            if g.empty or bool(g["failed"].iloc[0]):
                continue
            r = g.iloc[0]
            for kind in ("literal", "harmonic"):
                rows.append({"case": rec, "dt": dt, "row": f"B–T {kind}",
                             **{n: float(r[f"{kind} {n}"]) for n in terms},
                             "lse": float(r[f"{kind} lse"]), "runtime_s": float(r["runtime_s"])})
            ex = r.get("exact chi")
            if ex is not None and isinstance(ex, (int, float)) and math.isfinite(ex):
                rows.append({"case": rec, "dt": dt, "row": "B–T exact map",
                             **{n: float(r[f"exact {n}"]) for n in terms}, "lse": math.nan,
                             "runtime_s": float(r["exact runtime_s"]),
                             "trusted": str(r["exact trusted"]).lower() in ("true", "1")})
    for r in rows:
        for n in terms:
            r[f"err_{n}_pct"] = 100 * (r[n] / truth[n] - 1)
    md = header("Table 1 of Tan & Lan, reproduced", meta) + [
        "Truth, Eq. (33): chi'' = -26.6667 chi + 0.76485 chidot - 2.92173 chidot|chi|. "
        "Records are noise-free (so no sampling and no intervals), simulated by "
        "`rockid.simulate` and sampled at dt; the paper gives no initial condition or record "
        "length, the ones used are stated with each table. *paper*: Table 1 as printed. "
        "*B–T literal*: the paper's method as it writes Eq. (32), F(t) fitted on chi, chidot, "
        "chidot|chi| evaluated on the trial solution; *B–T harmonic*: rockid's first order, on "
        "the first-harmonic projection of each term (the default, `order=1`); *B–T exact "
        "map*: the higher-order estimator (`order=\"exact\"`), the model's own free "
        "run from extremum to zero crossing to extremum fitted to the record's (no LSE: it "
        "fits no F(t)). Errors are % of the true value.", ""]
    for rec, (_, label) in TABLE1_RECORDS.items():
        md += [f"## Record that {label}", "",
               "| dt (s) | row | D1 | D2 | D3 | err D1 % | err D2 % | err D3 % | LSE |",
               "|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r["case"] == rec):
            errs = " | ".join(f"{r[f'err_{n}_pct']:+.3f}" for n in terms)
            vals = " | ".join(f"{r[n]:.5g}" for n in terms)
            lse = "—" if not math.isfinite(r["lse"]) else f"{r['lse']:.3g}"
            mark = "" if r.get("trusted", True) else " (untrusted)"
            md.append(f"| {r['dt']:g} | {r['row']}{mark} | {vals} | {errs} | {lse} |")
        md.append("")
    failed = df[df["failed"]]
    for _, r in failed.iterrows():
        md.append(f"- failed: {r['record']} dt {r['dt']:g}: {r['failure']}")
    md += ["The literal regression fails because F(t) of the B–T solution is a pure first "
           "harmonic while chidot|chi| carries a third harmonic, which the fit can only shrink "
           "towards zero. The harmonic "
           "rows use the first harmonic of each term on the trial solution q = a cos(theta), "
           "q' = a (mu cos - omega sin), including the growth rate mu. On the decaying record "
           "the first-order averaging itself is the limit: its error grows with amplitude "
           "(near 1 rad the nonlinear damping is half the frequency).", "",
           "The paper's least-square error is not defined in its text; rockid's LSE column is "
           "the mean squared residual of the F(t) fit, so the two columns are not comparable.",
           ""]
    files = write_summary(out, "table1", md, rows)
    import pandas as pd

    pd.DataFrame(rows).to_csv(out / "table1.csv", index=False)
    return files + [out / "table1.csv"]


STUDY = Study("table1", _tasks, _table1_row, _report_table1)
