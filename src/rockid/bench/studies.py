"""The studies beside the grid: Table 1, baselines, selection (and the analysis report).

Each study is a list of tasks run by the grid's engine (``runner.run_tasks``:
local processes or Dask, a JSON-lines store flushed per task, resumable, reused only
by the same code), and a report built from that store alone. Every noisy
record comes from ``grid.make_record`` (the one RNG policy, ``record_rng``);
every fit is judged by ``scores.identify_failure`` and ``scores.failure`` (the
one failure definition); every rate carries a Wilson interval and every
efficiency a chi-square interval.

- ``table1``: the paper's Table 1 (noise-free delta80 at four steps, B–T
  literal and harmonic), and the same on a record decaying into the cycle.
- ``baselines``: every estimator on delta80 against the Cramér–Rao bound,
  50 seeds per white-noise level, AR(1) noise, noise-free accuracy of each
  setting, which combinations a short or limit-cycle-only record identifies.
- ``selection``: how often stepwise regression (on ftr, ee, bt) and pysindy's
  STLSQ return the true structure, on delta80 and two other structures; the
  ceiling of any rule on ee's regression; the paper's degree table (Table 2).
- ``zoo``: every estimator on every built-in case (``rockid.CASES``) and each of
  its standard records, noise-free and at white noise 0.01 and 0.05 of the cycle
  amplitude, with the true terms: how often a result says ``trusted`` and still
  misses a coefficient by more than max(5 %, 4 standard errors) (issue 12's
  count, which must be 0), the noise-free accuracy against each method's target,
  and the error in Cramér–Rao units.
- ``process``: every estimator (fem included) on delta80 driven by process noise
  (random forcing on chidot, white and low-pass, at several intensities relative
  to the cycle, ``grid.process``) plus 0.005 rad of sensor noise, 20 seeds: where
  the methods that assume sensor noise only become biased or over-confident.
- ``bt``: the B–T estimator's first order (the paper's averaging) against its
  exact half-cycle map (``order="exact"``, issue 15), 20 seeds per noisy cell,
  on Eq. 33 growing and decaying, the cubic-stiffness model and the zoo cases
  whose terms are all odd: noise-free % error, bias and spread in CRLB units
  with their intervals, failures, time per fit, and issue 15's targets.
"""

from __future__ import annotations

import gc
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..report import references_section
from ..terms import parse_term
from .grid import BenchCase, Trial, Variant, builtin_case, digest, make_record, process, white

__all__ = ["Task", "run_study", "study_tasks", "TABLE1_PAPER", "REFERENCE_CRLB"]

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
#: findings §5's CRLB table, % of truth of (D1, D2, D3) per sigma, for comparison
REFERENCE_CRLB = {0.001: (0.0003, 0.040, 0.043), 0.005: (0.0014, 0.20, 0.22),
                  0.01: (0.0027, 0.41, 0.43), 0.02: (0.0054, 0.81, 0.87),
                  0.05: (0.014, 2.0, 2.2)}
BASELINE_METHODS = ["bt", "ftr", "oe", "ee", "sindy"]
#: white-noise levels of the zoo study, as shares of the case's cycle amplitude
ZOO_LEVELS = (0.0, 0.01, 0.05)
#: seeds per noisy zoo cell
ZOO_SEEDS = 3
#: noise-free accuracy targets of issue 12 per method: (% of the value, CRLB units at
#: noise 1 % of the amplitude); a coefficient passes within the larger of the two
ZOO_TARGETS = {"ftr": (0.1, 0.2), "oe": (0.1, 0.2), "ee": (1.0, 1.0), "bt": (0.5, 1.0),
               "sindy": (5.0, math.inf)}
#: noise-free settings of the baselines' accuracy table (estimator, non-default settings)
BASELINE_SETTINGS = [("bt", ()), ("ftr", ()), ("oe", ()), ("ee", (("differentiation", "cd4"),)),
                     ("ee", ()), ("sindy", ()), ("sindy", (("fd_order", 4),))]
AR1 = Variant("ar1 0.01 phi 0.9", "ar1", 0.01, phi=0.9)  # the grid's AR(1) variant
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


SELECTION_LABELS = {"delta80": "delta80 (chi, chidot, chidot*|chi|)",
                    "nayfeh": "nayfeh (chi, chidot, chi^3, chi^2*chidot)",
                    "offset": "offset cycle (chi, chidot, chidot*|chi|, chi^2)"}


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


def bt_records() -> dict[str, tuple[str, Any]]:
    """The bt study's records: its own four, then the odd-term zoo cases' growth and decay."""
    from ..cases import CASES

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
    from ..cases import get_case
    from ..model import RollModel

    source, arg = bt_records()[label]
    if source in ("delta80", "cubic"):
        model = (get_case("delta80").model if source == "delta80"
                 else RollModel(BT_CUBIC[0], list(BT_CUBIC[1])))
        return model.simulate(t_end=30.0, dt=0.01, x0=float(arg)), model, float(arg), 0.0
    case = get_case(source)
    spec = case.record_spec(arg)
    return case.record(arg), case.model, spec.x0, spec.v0


@dataclass(frozen=True)
class Task:
    """One unit of a study other than a grid trial: ``kind`` says what the worker does."""

    study: str
    kind: str  # table1 | ident | select | rival | degree
    case: str
    variant: str
    label: str
    seed: int = 0
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> str:
        """The readable key (names only; the store matches rows by ``digest``)."""
        return f"{self.kind}|{self.case}|{self.variant}|{self.label}|{self.seed}"

    @property
    def digest(self) -> str:
        """The hash of all the task's fields (``grid.digest``)."""
        return digest(self)


def _case(name: str) -> BenchCase:
    """delta80 as the grid has it, or one of the selection study's other structures."""
    if name in SELECTION_CASES:
        terms, coef, _ = SELECTION_CASES[name]
        return BenchCase(name, tuple(terms.split(",")), coef, x0=0.1, dt=0.01, t_end=30.0)
    return builtin_case(name)


def _noise_variant(name: str) -> Variant:
    return AR1 if name == AR1.name else white(float(name.split()[1]))


# ---------------------------------------------------------------- tasks


def study_tasks(study: str, quick: bool = False, seeds: int | None = None,
                cache: Any = None) -> tuple[list[Any], list[str]]:
    """(tasks, store columns) of a study; ``seeds`` overrides the seeds per noisy cell."""
    if study == "table1":
        tasks = [Task("table1", "table1", rec, f"dt {dt:g}", "bt", 0, (("dt", dt), ("x0", x0)))
                 for rec, (x0, _) in TABLE1_RECORDS.items() for dt in TABLE1_PAPER]
        cols = ["key", "record", "dt", "failed", "failure", "runtime_s"] + [
            f"{kind} {c}" for kind in ("literal", "harmonic")
            for c in ("chi", "chidot", "chidot*|chi|", "lse")] + [
            f"exact {c}" for c in ("chi", "chidot", "chidot*|chi|", "runtime_s", "trusted",
                                   "failure")]
        return tasks, cols
    if study == "baselines":
        from .runner import _GridTask, crlb_table, store_columns, truth_cycles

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
        tasks: list[Any] = [_GridTask(t, lc, bounds.get((case.name, t.variant.name)))
                            for t in trials]
        tasks += [Task("baselines", "ident", "delta80", "white 0.01", label, 0)
                  for label in ("limit cycle only", "10 s")]
        return tasks, store_columns([case]) + ["kind", "detail"]
    if study == "selection":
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
    if study == "zoo":
        from ..cases import CASES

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
    if study == "process":
        from .runner import _GridTask, crlb_table, store_columns, truth_cycles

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
        tasks = [_GridTask(t, lc, bounds.get((case.name, t.variant.name))) for t in trials]
        return tasks, store_columns([case]) + ["kind", "trusted", "noise_std",
                                               "process_intensity"]
    if study == "bt":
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
    raise ValueError(f"no tasks for study {study!r}")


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
    from ..cases import CASES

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


# ---------------------------------------------------------------- workers


def _work(task: Any) -> dict[str, Any]:
    """The row of one task (module level, so worker processes and Dask can pickle it)."""
    from .runner import _GridTask, _score_grid_task

    if isinstance(task, _GridTask):
        row = _score_grid_task(task)
        row["kind"] = "fit"
        return row
    return {"table1": _table1_row, "ident": _ident_row, "select": _select_row,
            "rival": _rival_row, "degree": _degree_row, "zoo": _zoo_row,
            "zooselect": _zoo_select_row, "bt": _bt_row,
            "bt_speed": _bt_speed_row}[task.kind](task)


_ZOO_CRLB: dict[tuple[str, str], list[float]] = {}


def zoo_amplitude(case: Any) -> float:
    """The scale of a case's noise levels: its cycle amplitude (or |x0| with no cycle)."""
    lc = case.limit_cycle()
    return float(lc.amplitude) if lc is not None else abs(float(case.x0))


def _zoo_unit_crlb(case: Any, kind: str) -> list[float]:
    """The CRLB of each coefficient at unit white noise on a case's standard record."""
    key = (case.name, kind)
    if key not in _ZOO_CRLB:
        from ..uncertainty import crlb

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
    from .. import identify
    from ..cases import get_case
    from .grid import add_noise, record_rng
    from .scores import identify_failure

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


_BT_CRLB: dict[str, list[float]] = {}


def _bt_unit_crlb(label: str) -> list[float]:
    """The CRLB of each coefficient at unit white noise on one of the bt study's records."""
    if label not in _BT_CRLB:
        from ..uncertainty import crlb

        rec, model, x0, v0 = _bt_record(label)
        try:
            _BT_CRLB[label] = [float(v) for v in crlb(model, rec.t - rec.t[0], 1.0, x0=x0,
                                                      v0=v0).values]
        except Exception:  # a singular information matrix: no bound to quote
            _BT_CRLB[label] = [math.nan] * len(model.names)
    return _BT_CRLB[label]


def _bt_row(task: Task) -> dict[str, Any]:
    """One B–T fit (first order or the exact map) on one record of the bt study."""
    from .. import identify
    from .grid import add_noise, record_rng
    from .scores import identify_failure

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


#: task kinds that time a fit: run alone, after the study's other tasks (run_study)
TIMED_KINDS = ("bt_speed",)
#: timed fits per record of the bt study's speed task, after BT_SPEED_WARMUP untimed ones
BT_SPEED_FITS = 31
BT_SPEED_WARMUP = 5


def _bt_speed_row(task: Task) -> dict[str, Any]:
    """Warm fit times (the fit's own runtime) of one method on the 3001-sample record,
    noise-free and at 0.01 rad: min and median of :data:`BT_SPEED_FITS` fits."""
    from ..estimators import get_estimator
    from .grid import add_noise, record_rng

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


def _table1_row(task: Task) -> dict[str, Any]:
    from .. import identify
    from ..cases import simulate
    from .scores import identify_failure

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


def _ident_row(task: Task) -> dict[str, Any]:
    """Which combinations ftr identifies on a limit-cycle-only or a 10-s noisy record."""
    from .. import identify
    from .grid import add_noise, record_rng
    from .scores import identify_failure

    case = builtin_case("delta80")
    model = case.model
    if task.label == "limit cycle only":
        x0, t_end = model.limit_cycle().amplitude, 30.0
    else:
        x0, t_end = case.x0, 10.0
    clean = model.simulate(t_end=t_end, dt=case.dt, x0=x0)
    var = _noise_variant(task.variant)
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


def _selection_record(task: Task):
    return make_record(_case(task.case), _noise_variant(task.variant), task.seed)[0]


def _select_row(task: Task) -> dict[str, Any]:
    from .. import identify
    from ..selection import select
    from .scores import identify_failure

    case = _case(task.case)
    rec = _selection_record(task)
    row: dict[str, Any] = {"key": task.key, "kind": "select", "case": task.case,
                           "variant": task.variant, "sigma": _noise_variant(task.variant).sigma,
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
        from ..uncertainty import crlb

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
    (selection's own measure, ``selection._term_shares``)."""
    from ..prepare import prepare
    from ..selection import _term_shares

    shares = _term_shares(prepare(rec), list(case.model.names),
                          list(case.model.coefficients), case.model.trim)
    return float(np.min(shares))


def _zoo_select_row(task: Task) -> dict[str, Any]:
    """One selector on one zoo case's growth (decay) record of a length and noise level;
    candidates poly:3+abs and the case's own terms."""
    from ..cases import get_case
    from ..selection import select
    from ..terms import poly_terms
    from .grid import add_noise, record_rng
    from .scores import identify_failure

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
    from ..estimators import get_estimator
    from ..selection import _fit
    from ..terms import parse_terms

    rec = _selection_record(task)
    names = [t.name for t in parse_terms(CANDIDATES)]
    true_cols = [names.index(n) for n in ("chi", "chidot", "chidot*|chi|")]
    rival = [names.index(n) for n in ("chi", "chidot", "chi^2*chidot")]
    t0 = time.perf_counter()
    X, y, _ = get_estimator("ee").regression(rec, parse_terms(CANDIDATES))
    hit = bool(_fit(X, y, true_cols)["rss"] < _fit(X, y, rival)["rss"])
    return {"key": task.key, "kind": "rival", "case": task.case, "variant": task.variant,
            "sigma": _noise_variant(task.variant).sigma, "label": task.label,
            "seed": task.seed, "failed": False, "failure": "", "hit": hit,
            "runtime_s": time.perf_counter() - t0}


def _degree_row(task: Task) -> dict[str, Any]:
    from ..selection import degree_table

    rec = _selection_record(task)
    t0 = time.perf_counter()
    rows = degree_table(rec, task.label, 5)
    return {"key": task.key, "kind": "degree", "case": task.case, "variant": task.variant,
            "sigma": 0.0, "label": task.label, "seed": 0, "failed": False, "failure": "",
            "runtime_s": time.perf_counter() - t0, "detail": json.dumps(rows, default=float)}


# ---------------------------------------------------------------- engine


def run_study(study: str, *, quick: bool = False, seeds: int | None = None,
              jobs: int | None = None, scheduler: str | None = None,
              out: str | Path = "reports", quiet: bool = False, fresh: bool = False,
              command: str = "rockid bench") -> dict[str, Any]:
    """Run (or resume) one study into ``out`` (its store, summary.md, CSV/JSON)."""
    import os

    from ..errors import InputError
    from .runner import (
        DerivedCache,
        read_store,
        run_tasks,
        select_rows,
        store_path,
        store_provenance,
    )

    out = Path(out)
    if seeds is not None and seeds < 1:
        raise InputError("--seeds must be at least 1")
    t0 = time.perf_counter()
    if study == "analysis":
        # deterministic and one piece (no noise, no Monte Carlo): no trial store; the
        # fingerprint of the code that wrote the report is kept, so a rerun by the same code
        # finds it complete and recomputes nothing, and an interrupted one starts over
        from ..report import analysis_report

        cache = DerivedCache(out / "derived.json")
        names = cache.get("analysis", "files")
        n_run = 0
        if fresh or not names or not all((out / n).exists() for n in names):
            files = analysis_report.write_analysis_report(out, command)
            cache.set("analysis", "files", sorted(f.name for f in files))
            cache.save()
            n_run = 1
        files = [out / n for n in cache.get("analysis", "files")]
        wall = time.perf_counter() - t0
        return {"meta": {"command": command, "n_trials": 1, "n_run": n_run, "wall_s": wall,
                         "run_s": wall if n_run else 0.0, "trials_per_s": 0.0},
                "files": files}
    jobs = jobs if jobs is not None else (os.cpu_count() or 1)
    cache = DerivedCache(out / "derived.json")
    tasks, columns = study_tasks(study, quick, seeds, cache)
    store = store_path(out)
    # timing tasks run after the rest, one at a time in one local process: a fit timed
    # beside another worker's fits measures the two cores' contention, not the method
    timed = [t for t in tasks if getattr(t, "kind", "") in TIMED_KINDS]
    n_run, run_s = run_tasks([t for t in tasks if t not in timed], store, _work, jobs=jobs,
                             scheduler=scheduler, quiet=quiet, fresh=fresh)
    if timed:
        n_timed, timed_s = run_tasks(timed, store, _work, jobs=1, quiet=quiet)
        n_run, run_s = n_run + n_timed, run_s + timed_s
    df = select_rows(read_store(store, columns), tasks)
    meta = {"command": command, "study": study, "n_trials": len(tasks),
            **store_provenance(store)}
    report = {"table1": _report_table1, "baselines": _report_baselines,
              "selection": _report_selection, "zoo": _report_zoo,
              "process": _report_process, "bt": _report_bt}[study]
    files = report(out, df, meta, cache)
    (out / "run.json").write_text(json.dumps(meta, indent=1) + "\n")
    cache.save()
    meta.update(n_run=n_run, wall_s=time.perf_counter() - t0, run_s=run_s,
                trials_per_s=n_run / run_s if run_s > 0 and n_run else 0.0)
    return {"meta": meta, "trials": df, "files": [out / "run.json", *files]}


def _header(title: str, meta: dict[str, Any]) -> list[str]:
    return [f"# {title}", "",
            f"Generated by `{meta['command']}`. {meta['n_trials']} tasks, computed in "
            f"{meta['compute_s']:.0f} s with {meta['workers'] or 'an earlier run'}; the same "
            "command again rebuilds this report from its store (`trials.jsonl`). The noise of "
            "every record is drawn from a generator seeded by (case, variant, seed) alone, so "
            "these are the records of `rockid bench` (the grid) where the two overlap. "
            "Brackets are 95 % intervals: Wilson intervals for rates, chi-square intervals of "
            "the spread for spread / CRLB. CRLB: the Cramér–Rao lower bound, the least "
            "standard deviation any unbiased estimator can reach on the record.", ""]


def _write(out: Path, name: str, md: list[str], data: Any) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.md").write_text("\n".join(md + references_section()) + "\n")
    (out / f"{name}.json").write_text(json.dumps(data, indent=1, default=float) + "\n")
    return [out / "summary.md", out / f"{name}.json"]


def _fmt(v: Any, fmt: str) -> str:
    return "—" if v is None or not math.isfinite(float(v)) else format(float(v), fmt)


# ---------------------------------------------------------------- table 1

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
    md = _header("Table 1 of Tan & Lan, reproduced", meta) + [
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
    files = _write(out, "table1", md, rows)
    import pandas as pd

    pd.DataFrame(rows).to_csv(out / "table1.csv", index=False)
    return files + [out / "table1.csv"]


# ---------------------------------------------------------------- baselines

def _report_baselines(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    from .runner import crlb_table
    from .scores import aggregate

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
    md = _header("Estimators on delta80 against the Cramér–Rao bound", meta) + [
        "Record: Eq. (33), dt = 0.01 s, 30 s, x0 = 0.1 rad, v0 = 0 (3001 samples). "
        f"{n_seeds} seeds per noisy cell. A failure is an error, a failed convergence, an "
        "untrusted result or a damping term of the wrong sign (the one definition every "
        "study uses); failed fits are left out of bias and spread.", "",
        "## Noise-free accuracy (% error)", "",
        "The error of each coefficient in % of its true value (estimate / truth - 1), for "
        "each method and setting on the noise-free record.", "",
        "| method | setting | " + " | ".join(n.replace("|", "\\|") for n in names) + " |",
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
    md += ["", "## Cramér–Rao bound (% of the true value; D's and initial state estimated)", "",
           "The bound rockid computes for each noise level (sigma, rad), beside the same bound "
           "computed separately, before rockid's code was written (the reference columns, "
           "with the digits they were given to): the two must agree to those digits.", "",
           "| sigma | " + " | ".join(n.replace("|", "\\|") for n in names)
           + "".join(f" | reference {n.replace('|', chr(92) + '|')}" for n in names) + " |",
           "|---|" + "---|" * (2 * len(names))]
    data["crlb_pct"] = {}
    for v in variants[1:-1]:
        b = bounds[(case.name, v.name)]
        rel = [100 * b[n] / abs(truth[n]) for n in names]
        data["crlb_pct"][f"{v.sigma:g}"] = rel
        ref = REFERENCE_CRLB.get(v.sigma)
        refs = [str(x) for x in ref] if ref else ["—"] * len(names)
        md.append(f"| {v.sigma:g} | " + " | ".join([f"{x:.4f}" for x in rel] + refs) + " |")

    def eff(g, n: str) -> str:
        return (f"{_fmt(g.loc[n, 'efficiency'], '.2f')} "
                f"[{_fmt(g.loc[n, 'efficiency_ci_lo'], '.2f')}, "
                f"{_fmt(g.loc[n, 'efficiency_ci_hi'], '.2f')}]")

    def term_cell(n: str) -> str:
        return n.replace("|", "\\|")

    from ..report.bench_report import failures_table, rate_cell

    md += ["", "## White noise: bias and spread in CRLB units", "",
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
                      f"{term_cell(n)} | {_fmt(g.loc[n, 'bias_crlb'], '.2f')} | {eff(g, n)} | "
                      f"{_fmt(g.loc[n, 'se_over_spread'], '.2f')} | "
                      f"{first['median_runtime_ms']:.1f} |")
    md += ["", "## AR(1) noise (phi 0.9, sd 0.01 rad): spread, % of truth", "",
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
                      f"| {term_cell(n)} | {_fmt(g.loc[n, 'spread_pct'], '.3f')} | {eff(g, n)} | "
                      f"{_fmt(g.loc[n, 'se_over_spread'], '.2f')} |")
    if "ftr" in spreads and "oe" in spreads:
        ratio = [a / b for a, b in zip(spreads["ftr"], spreads["oe"])]
        data["ar1_ftr_over_oe_spread"] = ratio
        md.append("\nftr spread / oe spread (same records): " + ", ".join(
            f"{n} {x:.2f}" for n, x in zip(names, ratio)))
    md += ["", "## Which combinations a record identifies (ftr, noise 0.01 rad, seed 0)", ""]
    from .runner import truth_cycles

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
    md += ["", "Time per fit: the median ms columns above are the fits' own runtimes in this "
           "study; timing on its own (warm, repeated) is `python benchmarks/speed.py`.", ""]
    md += failures_table(fits)
    return _write(out, "baselines", md, data) + [out / "aggregates.csv"]


# ---------------------------------------------------------------- selection

def _report_selection(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    from ..report.bench_report import rate_cell
    from .scores import wilson

    df = df.copy()
    df["hit"] = df["hit"].astype(str).str.lower().isin(["true", "1"])
    data: dict[str, Any] = {"rates": [], "degree_tables": {}}

    def rate(g) -> tuple[str, dict[str, Any]]:
        k, n = int(g["hit"].sum()), len(g)
        lo, hi = wilson(k, n)
        return rate_cell(k, n), {"hits": k, "n": n, "ci_lo": lo, "ci_hi": hi,
                                 "errors": int(g["failed"].sum())}

    md = _header("Model-structure selection", meta) + [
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
    return _write(out, "selection", md, data)


def _report_zoo_selection(zoo, data: dict[str, Any], rate: Any) -> list[str]:
    """The zoo part of the selection report: per case, length and noise level the default
    selector's exact and exact-or-named rates; the named selectors beside it."""
    from ..identifiability import CORRELATION_LIMIT
    from ..selection import ARBITER_RESOLUTION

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
    from ..cases import CASES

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


# ---------------------------------------------------------------- zoo

def _report_zoo(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The zoo report: the count of confidently wrong results, per case and method."""
    import pandas as pd

    from ..cases import CASES
    from ..report.bench_report import rate_cell
    from .scores import spread_interval

    df = df.copy()
    for col in ("wrong", "failed"):
        df[col] = df[col].astype(str).str.lower().isin(["true", "1"])
    df["detail_d"] = [json.loads(d) if isinstance(d, str) and d else {} for d in df["detail"]]
    n_wrong = int(df["wrong"].sum())
    trusted = df["status"] == "trusted"
    data: dict[str, Any] = {"confidently_wrong": n_wrong, "results": int(len(df)),
                            "trusted": int(trusted.sum()), "per_method": {}, "wrong": [],
                            "noise_free": [], "crlb_units": []}
    methods = [m for m in BASELINE_METHODS if m in set(df["method"])]
    md = _header("Every estimator on the zoo of published models", meta) + [
        "Each built-in case (`rockid simulate --list`) and each of its standard records "
        "(growth into the cycle, decay from above it, cycle only, short = 10 cycles, long = "
        "150 cycles; 40 samples a period), noise-free and with white noise of 0.01 and 0.05 "
        "of the cycle amplitude, identified by every method with the case's true terms and "
        "its default settings. A result is **confidently wrong** when it exits 0 as "
        "`trusted` and misses a coefficient by more than max(5 %, 4 of its own standard "
        "errors). *untrusted* is an exit-1 result that says why; *error* an exit-2 refusal "
        "(e.g. bt on even terms, which have no first harmonic).", "",
        f"## Confidently wrong: {n_wrong} of {len(df)} results "
        f"({int(trusted.sum())} trusted)", "",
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
                      f"{_fmt(r['worst_err_se'], '.3g')} |")
    # noise-free accuracy against the targets of issue 12
    md += ["", "## Noise-free accuracy against each method's target", "",
           "Per coefficient, the error against the larger of a share of its value and a "
           "multiple of its CRLB at noise 1 % of the cycle amplitude (targets: ftr and oe "
           "0.1 % or 0.2 CRLB, ee 1 % or 1 CRLB, bt 0.5 % or 1 CRLB, sindy 5 %). A cell "
           "reads *pass* (every coefficient within the target), *miss* with the worst "
           "error in % (the result was trusted), or *untrusted*/*error* (exit 1/2, the "
           "method said why). One row per case, one column per record.",
           ""]
    clean = df[df["level"] == 0]
    kinds = [k for k in ("growth", "decay", "cycle", "short", "long")
             if k in set(clean["record"])]
    for m in methods:
        tgt_pct, tgt_crlb = ZOO_TARGETS[m]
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
                r = g.iloc[0]
                if r["status"] != "trusted":
                    cells.append(r["status"])
                    verdict = r["status"]
                else:
                    d = r["detail_d"]
                    truth = np.asarray(d["truth"])
                    est = np.asarray(d["estimate"])
                    bound = 0.01 * zoo_amplitude(CASES[name]) * np.asarray(
                        d["crlb_unit"], float)
                    allow = np.maximum(tgt_pct / 100 * np.abs(truth),
                                       tgt_crlb * np.nan_to_num(bound, nan=0.0))
                    ok = bool(np.all(np.abs(est - truth) <= allow))
                    verdict = "pass" if ok else f"miss {r['worst_err_pct']:.2g} %"
                    cells.append(verdict)
                data["noise_free"].append({"case": name, "record": kind, "method": m,
                                           "verdict": verdict})
            md.append(f"| {name} | " + " | ".join(cells) + " |")
        md.append("")
    # noisy: rms error over the seeds in CRLB units, trusted results only
    md += ["## At noise 0.01 of the amplitude: rms error / CRLB (trusted results)", "",
           "The root-mean-square error of each coefficient over the seeds, divided by the "
           "Cramér–Rao bound of that record (1 = the bound), worst coefficient, with the "
           "95 % chi-square interval; a few seeds per cell, so the intervals are wide: the "
           "50-seed efficiencies on delta80 are in `reports/baselines/`.", "",
           "| case | record | " + " | ".join(methods) + " |",
           "|---|---|" + "---|" * len(methods)]
    noisy = df[(df["level"] == 0.01) & trusted]
    for name in CASES:
        for kind in kinds:
            cells = []
            for m in methods:
                g = noisy[(noisy["case"] == name) & (noisy["record"] == kind)
                          & (noisy["method"] == m)]
                if g.empty:
                    cells.append("—")
                    continue
                errs = np.array([np.asarray(d["estimate"]) - np.asarray(d["truth"])
                                 for d in g["detail_d"]])
                bound = np.asarray(g["detail_d"].iloc[0]["crlb_unit"], float) * float(
                    g["sigma"].iloc[0])
                rms = np.sqrt(np.mean(errs**2, axis=0)) / bound
                if not np.any(np.isfinite(rms)):
                    cells.append("—")
                    continue
                j = int(np.nanargmax(rms))
                # an rms about the truth has n degrees of freedom (a spread has n - 1)
                lo, hi = spread_interval(float(rms[j]), len(g) + 1)
                cells.append(f"{rms[j]:.2g} [{lo:.2g}, {hi:.2g}] (n={len(g)})")
                data["crlb_units"].append({"case": name, "record": kind, "method": m,
                                           "worst_rms_over_crlb": float(rms[j]),
                                           "ci": [lo, hi], "n": int(len(g))})
            if any(c != "—" for c in cells):
                md.append(f"| {name} | {kind} | " + " | ".join(cells) + " |")
    # why results were untrusted or refused: the first reason per method and case
    md += ["", "## Why results were untrusted or refused (first reason per case and method)",
           "", "| case | method | untrusted | errors | first reason |", "|---|---|---|---|---|"]
    bad = df[df["status"] != "trusted"]
    for (name, m), g in bad.groupby(["case", "method"], sort=True):
        why = str(g["failure"].iloc[0]).replace("|", "\\|")[:140]
        md.append(f"| {name} | {m} | {int((g['status'] == 'untrusted').sum())} | "
                  f"{int((g['status'] == 'error').sum())} | {why} |")
    md.append("")
    files = _write(out, "zoo", md, data)
    cols = [c for c in df.columns if c not in ("detail", "detail_d")]
    pd.DataFrame(df[cols]).to_csv(out / "zoo.csv", index=False)
    return files + [out / "zoo.csv"]


# ---------------------------------------------------------------- process noise

def _report_process(out: Path, df, meta: dict[str, Any], cache: Any) -> list[Path]:
    """The process-noise report: bias, spread and over-confidence of every estimator."""
    from ..report.bench_report import failures_table, rate_cell
    from .grid import process_intensity, process_scale
    from .runner import crlb_table
    from .scores import aggregate

    case = builtin_case("delta80")
    names = list(case.model.names)
    truth = dict(zip(names, case.coefficients))
    fits = df[df["kind"] == "fit"].copy()
    for col in ("failed", "trusted"):
        fits[col] = fits[col].astype(str).str.lower().isin(["true", "1"])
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
    # trusted results (the bench's one failure definition), and every result that returned
    agg = aggregate(fits, bounds, {case.name: names}, {case.name: truth})
    returned = fits.copy()
    returned["failed"] = ~np.isfinite(returned[f"coef {names[0]}"].astype(float))
    agg_all = aggregate(returned, bounds, {case.name: names}, {case.name: truth})
    for a, g in ((agg, fits), (agg_all, returned)):
        # bias over the mean reported standard error (the user's yardstick)
        se_mean = {}
        for (variant, method), h in g[~g["failed"]].groupby(["variant", "method"]):
            for n in names:
                se_mean[(variant, method, n)] = float(np.nanmean(h[f"se {n}"].astype(float)))
        a["mean_se"] = [se_mean.get((r.variant, r.method, r.term), math.nan)
                        for r in a.itertuples()]
        a["bias_over_spread"] = a["bias"] / a["spread"]
        a["bias_over_se"] = a["bias"] / a["mean_se"]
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
    md = _header("Estimators under process noise", meta) + [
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

    def term_cell(n: str) -> str:
        return n.replace("|", "\\|")

    for variant in order:
        sub = fits[fits["variant"] == variant]
        md += [f"## {variant}", "",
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
                md.append(f"| {method} | {k_tr}/{n} | {rate_cell(k_f, n)} | {term_cell(t)} | "
                          f"{_fmt(g.loc[t, 'bias_over_spread'], '+.2f')} | "
                          f"{_fmt(g.loc[t, 'bias_over_se'], '+.2f')} | "
                          f"{_fmt(g.loc[t, 'se_over_spread'], '.2f')} | "
                          f"{_fmt(g.loc[t, 'spread_pct'], '.2g')} | "
                          f"{float(g.iloc[0]['median_runtime_ms']):.0f} |")
        fem = sub[(sub["method"] == "fem") & ~sub["failed"]]
        if not fem.empty and variant in variants:
            var = variants[variant]
            q_true = process_intensity(case, var.process)
            qs = fem["process_intensity"].astype(float)
            sd = fem["noise_std"].astype(float)
            entry = {"variant": variant, "q_true": q_true, "q_mean": float(qs.mean()),
                     "q_sd": float(qs.std(ddof=1)) if len(qs) > 1 else math.nan,
                     "sensor_true": var.sigma, "sensor_mean": float(sd.mean()),
                     "sensor_sd": float(sd.std(ddof=1)) if len(sd) > 1 else math.nan}
            data["fem_noise"].append(entry)
            md += ["", f"fem's noise estimates (mean ± standard deviation over the seeds): "
                   f"process-noise intensity q = {entry['q_mean']:.4g} ± "
                   f"{_fmt(entry['q_sd'], '.2g')} rad^2/s^3 (truth {q_true:.4g}), sensor "
                   f"sqrt(r) = {entry['sensor_mean']:.4g} ± {_fmt(entry['sensor_sd'], '.2g')} "
                   f"rad (truth {var.sigma:g})."]
        md.append("")
    # the acceptance cell set for fem before it was built, fem beside oe
    target = PROCESS_TARGET.name
    cell = agg[agg["variant"] == target]
    if not cell.empty:
        md += [f"## The acceptance test of fem: {target}", "",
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
                lo = ratio * float(g.loc[n, "spread"]) / float(g.loc[n, "spread_ci_hi"])
                hi = ratio * float(g.loc[n, "spread"]) / float(g.loc[n, "spread_ci_lo"])
                met = bool(abs(b) < 1 and 0.7 <= ratio <= 1.3)
                data["target"].append({"method": method, "term": n, "bias_over_spread": b,
                                       "se_over_spread": ratio, "se_over_spread_ci": [lo, hi],
                                       "met": met})
                md.append(f"| {method} | {n.replace('|', chr(92) + '|')} | {_fmt(b, '+.2f')} | "
                          f"{_fmt(ratio, '.2f')} [{_fmt(lo, '.2f')}, {_fmt(hi, '.2f')}] | "
                          f"{'yes' if met else 'no'} |")
        md.append("")
        k_all = int(fem_target["seed"].max() + 1) if len(fem_target) else 0
        if k_all > n_seeds:
            # the same test on every seed fem has in this cell: the spread to +-10 %
            big = aggregate(fem_target, bounds, {case.name: names}, {case.name: truth})
            k_tr = int(fem_target["trusted"].sum())
            md += [f"Precision check: fem on {k_all} seeds of the same cell ({k_tr} trusted), "
                   f"so its SE/spread is known to about +-{100 * 1.96 / math.sqrt(2 * k_all):.0f} "
                   f"% instead of +-{100 * 1.96 / math.sqrt(2 * n_seeds):.0f} %.", "",
                   "| method | seeds | term | bias/spread | SE/spread [95 %] | met |",
                   "|---|---|---|---|---|---|"]
            data["target_precision"] = []
            for r in big.itertuples():
                ratio = float(r.se_over_spread)
                b = float(r.bias) / float(r.spread)
                lo = ratio * float(r.spread) / float(r.spread_ci_hi)
                hi = ratio * float(r.spread) / float(r.spread_ci_lo)
                met = bool(abs(b) < 1 and 0.7 <= ratio <= 1.3)
                data["target_precision"].append(
                    {"method": "fem", "seeds": k_all, "term": r.term, "bias_over_spread": b,
                     "se_over_spread": ratio, "se_over_spread_ci": [lo, hi], "met": met})
                md.append(f"| fem | {k_all} | {r.term.replace('|', chr(92) + '|')} | "
                          f"{_fmt(b, '+.2f')} | {_fmt(ratio, '.2f')} [{_fmt(lo, '.2f')}, "
                          f"{_fmt(hi, '.2f')}] | {'yes' if met else 'no'} |")
            md.append("")
    md += failures_table(fits)
    return _write(out, "process", md, data) + [out / "aggregates.csv",
                                               out / "aggregates_all.csv"]
# ---------------------------------------------------------------- bt

def _md_cell(text: str) -> str:
    """Text for a Markdown table cell (its pipes escaped)."""
    return text.replace("|", "\\|")


def _bt_cells(g, unit: np.ndarray, sigma: float) -> dict[str, Any]:
    """Bias and spread of the trusted fits in CRLB units, with 95 % intervals."""
    from .scores import spread_interval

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

    from ..report.bench_report import rate_cell

    df = df.copy()
    df["failed"] = df["failed"].astype(str).str.lower().isin(["true", "1"])
    df["detail_d"] = [json.loads(d) if isinstance(d, str) and d else {} for d in df["detail"]]
    speed = df[df["kind"] == "bt_speed"]
    df = df[df["kind"] == "bt"]
    methods = [m for m in BT_METHODS if m in set(df["method"])]
    records = [r for r in bt_records() if r in set(df["case"])]
    data: dict[str, Any] = {"noise_free": [], "noisy": [], "targets": []}
    md = _header("The B–T estimator: first-order averaging against the exact map", meta) + [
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
        "or error).", "",
        "## Noise-free: % error per coefficient", "",
        "| record | method | status | term | % error | ms |", "|---|---|---|---|---|---|"]
    clean = df[df["sigma"] == 0]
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
                md.append(f"| {rec} | {m} | {r['status']} | {_md_cell(n)} | {p:+.4f} | "
                          f"{1e3 * float(r['runtime_s']):.1f} |")
            data["noise_free"].append({"record": rec, "method": m, "status": r["status"],
                                       "err_pct": pct.tolist(), "terms": names,
                                       "runtime_ms": 1e3 * float(r["runtime_s"])})
    for sigma in sorted(s for s in df["sigma"].unique() if s > 0):
        md += ["", f"## White noise {sigma:g} rad", "",
               "| record | method | failures | coefficient | bias/CRLB [± 95 %] | "
               "spread/CRLB [95 %] | SE/spread | median ms |",
               "|---|---|---|---|---|---|---|---|"]
        noisy = df[df["sigma"] == sigma]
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
                    md.append(f"| {rec} | {m} | {rate_cell(fails, len(g))} | {_md_cell(n)} | "
                              f"{b:+.2f} [±{h:.2f}] | {x:.2f} [{c[0]:.2f}, {c[1]:.2f}] | "
                              f"{_fmt(se, '.2f')} | {entry['median_ms']:.1f} |")
    # the targets set for the exact map before it was built, for each method
    md += ["", "## Targets set for the exact map", "",
           "The accuracy, reliability and speed the exact half-cycle map was asked to reach "
           "before it was built, each judged for both methods: *met* or *NOT met*, with the "
           "figure it was judged on (D1, D2, D3 = chi, chidot, chidot*|chi|).", "",
           "| target | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]

    def verdict(ok: bool | None, text: str) -> str:
        return "—" if ok is None else f"{'met' if ok else 'NOT met'} ({text})"

    rows: list[tuple[str, list[str]]] = []
    for rec, tgt in BT_TARGETS["noise_free_pct"].items():
        cells = []
        for m in methods:
            e = next((x for x in data["noise_free"] if x["record"] == rec
                      and x["method"] == m), None)
            if e is None or "err_pct" not in e:
                cells.append(verdict(None if e is None else False, "error"))
                continue
            worst = float(np.max(np.abs(e["err_pct"])))
            ok = worst <= tgt and e["status"] == "trusted"
            cells.append(verdict(ok, f"worst {worst:.2g} %, {e['status']}"))
            data["targets"].append({"target": f"noise-free {rec} within {tgt:g} %",
                                    "method": m, "met": ok, "value": worst})
        rows.append((f"noise-free {rec}: every coefficient within {tgt:g} %", cells))

    def noisy_entry(m: str, sigma: float) -> dict[str, Any] | None:
        return next((x for x in data["noisy"] if x["record"] == "delta80 growth"
                     and x["method"] == m and x["sigma"] == sigma), None)

    for label, sigma, test in (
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
                        ", ".join(f"D{i + 1} {b:+.2f}" for i, b in enumerate(e["bias_crlb"]))))):
        cells = []
        for m in methods:
            e = noisy_entry(m, sigma)
            if e is None or "bias_crlb" not in e:
                cells.append("—")
                continue
            ok, text = test(e)
            cells.append(verdict(ok, text))
            data["targets"].append({"target": f"delta80 growth {label}", "method": m,
                                    "met": bool(ok), "value": text})
        rows.append((f"delta80 growth, {label}", cells))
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
        cells.append(verdict(max(d["clean"]["median_ms"], d["noisy"]["median_ms"]) < 10,
                             f"median noise-free {d['clean']['median_ms']:.1f} ms, at 0.01 "
                             f"rad {d['noisy']['median_ms']:.1f} ms; min "
                             f"{d['clean']['min_ms']:.1f}, {d['noisy']['min_ms']:.1f} ms"))
    rows.append(("bt fit of the 3001-sample record under 10 ms warm", cells))
    for label, cells in rows:
        md.append(f"| {_md_cell(label)} | " + " | ".join(cells) + " |")
    md += ["", f"Warm timing: {BT_SPEED_FITS} fits of the 3001-sample Eq. 33 growth record "
           f"after {BT_SPEED_WARMUP} untimed ones, in one process after the study's other "
           "tasks have finished, with the garbage collector off while timing (as timeit "
           "does); the fit's own runtime (preparation and fit; no bias-check refits). It "
           "depends on the machine. Bias/CRLB targets use the 20-seed bias, whose 95 % "
           "interval is given above.", ""]
    bad = df[df["failed"]]
    if not bad.empty:
        md += ["## Why fits failed (first reason per record and method)", "",
               "| record | method | sigma | failed fits | first reason |", "|---|---|---|---|---|"]
        for (rec, m, sg), g in bad.groupby(["case", "method", "sigma"], sort=True):
            why = _md_cell(str(g["failure"].iloc[0]))[:160]
            md.append(f"| {rec} | {m} | {sg:g} | {len(g)} | {why} |")
        md.append("")
    files = _write(out, "bt", md, data)
    cols = [c for c in df.columns if c not in ("detail", "detail_d")]
    pd.DataFrame(df[cols]).to_csv(out / "bt.csv", index=False)
    return files + [out / "bt.csv"]
