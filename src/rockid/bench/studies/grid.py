"""``grid``, the default study (the main job): every estimator on every case variant.

Each case x variant x method x seed is a trial (``grid.expand``), scored
against the Cramér–Rao bound and the true limit cycle (``scores.score_trial``);
the report is ``report.bench_report``. With ``records``, the user's own
measured records are scored for fit alone (no truth), beside the grid or
instead of it (:func:`run_records`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..grid import (
    DEFAULT_METHODS,
    BenchCase,
    builtin_case,
    default_variants,
    expand,
    load_cases,
    quick_variants,
)

if TYPE_CHECKING:
    from ...records import RollRecord

__all__ = ["run_grid", "run_records"]


def run_grid(*, quick: bool, cases: list[str] | None, methods: list[str] | None,
             noise: list[float] | None, seeds: int | None, jobs: int | None,
             scheduler: str | None, out: Path, quiet: bool,
             records: Sequence[str] | Mapping[str, RollRecord] | None,
             terms: str, fresh: bool, command: str, joint: bool = False
             ) -> dict[str, Any]:
    """The grid study of ``run_bench``: inputs checked, then all the rest under ``out_lock``."""
    from ...errors import InputError
    from ...report.bench_report import write_report
    from ..runner import (
        DerivedCache,
        crlb_table,
        out_lock,
        read_store,
        run_trials,
        select_rows,
        store_columns,
        store_path,
        store_provenance,
        truth_cycles,
    )
    from ..scores import aggregate

    methods = _check_methods(methods)
    recs = _read_records(records, terms)
    case_objs: list[BenchCase] = []
    for c in cases or ["delta80"]:
        if c.endswith(".toml"):
            case_objs.extend(load_cases(c))
        else:
            case_objs.append(builtin_case(c))
    names = [c.name for c in case_objs]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # the report and the store tell cases by name
        raise InputError(f"case(s) {', '.join(twice)} given twice in --cases; give each once")
    variants = quick_variants(noise) if quick else default_variants(noise)
    seeds = seeds if seeds is not None else (5 if quick else 20)
    if seeds < 1:
        raise InputError("--seeds must be at least 1")
    jobs = jobs if jobs is not None else (os.cpu_count() or 1)
    trials = expand(case_objs, variants, methods, seeds)
    # no more workers than trials: a process pool forks every worker up front
    jobs = max(1, min(jobs, len(trials)))
    with out_lock(out):  # one bench at a time writes a folder, report included
        t0 = time.perf_counter()
        cache = DerivedCache(out / "derived.json")
        truth_lc = truth_cycles(case_objs, cache)
        bounds = crlb_table(case_objs, variants, cache)
        store = store_path(out)
        n_run, run_s = run_trials(trials, store, truth_lc, bounds, jobs=jobs, scheduler=scheduler,
                                  quiet=quiet, fresh=fresh)
        df = select_rows(read_store(store, store_columns(case_objs)), trials)
        agg = aggregate(df, bounds, {c.name: c.model.names for c in case_objs},
                        {c.name: dict(zip(c.model.names, c.coefficients)) for c in case_objs})
        # what the report says comes from the store (including how long its trials took to
        # compute), not from this run, so rebuilding it from a complete store changes no file
        meta = {"command": command, "n_trials": len(trials), **store_provenance(store),
                "methods": methods, "seeds": seeds, "cases": [c.name for c in case_objs],
                "variants": [v.name for v in variants],
                "case_objects": {c.name: c for c in case_objs}}
        rec_rows = _score_records(recs, methods, terms, quiet, joint)
        meta["records"] = rec_rows
        files = write_report(out, df, agg, meta, cache)
        cache.save()
        meta.pop("case_objects")
        wall = time.perf_counter() - t0
        meta.update(n_run=n_run, wall_s=wall, run_s=run_s,
                    trials_per_s=n_run / run_s if run_s > 0 and n_run else 0.0)
        return {"meta": meta, "aggregates": agg, "trials": df, "files": files,
                "records": rec_rows}


def _check_methods(methods: list[str] | None) -> list[str]:
    """The methods given (default: ``DEFAULT_METHODS``), each one the registry knows."""
    from ...errors import InputError
    from ...estimators import available

    methods = methods or list(DEFAULT_METHODS)
    unknown = [m for m in methods if m not in available()]
    if unknown:
        raise InputError(f"unknown method(s) {', '.join(unknown)}; available: "
                         f"{', '.join(available())}")
    return methods


def _read_records(records: Sequence[str] | Mapping[str, RollRecord] | None,
                  terms: str) -> dict[str, RollRecord]:
    """Every record read and the terms parsed before any work: a bad record is refused
    now, not after the grid (paths are read as CSV with the default columns; a mapping
    holds records already loaded with the flags they need)."""
    from ...errors import InputError
    from ...records import load_record
    from ...terms import parse_terms

    if not records:
        return {}
    if terms.strip().lower() == "auto":
        raise InputError("bench --records scores one structure: choose it first (rockid "
                         "select FILE, or identify FILE --terms auto) and give it with --terms")
    parse_terms(terms)
    if isinstance(records, Mapping):
        return dict(records)
    names = [Path(p).name for p in records]
    # the file name names a record in the report, its path where two share a name
    return {(Path(p).name if names.count(Path(p).name) == 1 else str(p)): load_record(p)
            for p in records}


def _score_records(records: Mapping[str, RollRecord], methods: list[str], terms: str,
                   quiet: bool = True, joint: bool = False) -> list[dict[str, Any]]:
    """Each record scored with each method (:func:`rockid.bench.scores.score_record`);
    with ``joint`` (and two or more records) also one model fitted to all of them, per
    method (:func:`rockid.bench.scores.score_records_joint`)."""
    from ...progress import Progress
    from ..scores import score_record, score_records_joint

    progress = Progress(len(records) * len(methods), "records", unit="fits", quiet=quiet)
    rows = []
    for name, rec in records.items():
        for method in methods:
            rows.append(score_record(rec, name, method, terms))
            progress.step()
    if joint and len(records) > 1:
        names = list(records)
        loaded = list(records.values())
        for rec, name in zip(loaded, names):
            rec.metadata["label"] = name
        for method in methods:
            rows.append(score_records_joint(loaded, names, method, terms))
    return rows


def run_records(records: Sequence[str] | Mapping[str, RollRecord],
                methods: list[str] | None, terms: str, out: Path, quiet: bool,
                command: str, joint: bool = False) -> dict[str, Any]:
    """Only the user's records scored (no grid, no truth): their report in ``out``."""
    from ...report.bench_report import write_records_report
    from ..runner import out_lock

    methods = _check_methods(methods)
    recs = _read_records(records, terms)
    with out_lock(out):
        t0 = time.perf_counter()
        rows = _score_records(recs, methods, terms, quiet, joint)
        meta = {"command": command, "methods": methods, "terms": terms,
                "records": list(recs)}
        files = write_records_report(out, rows, meta)
        wall = time.perf_counter() - t0
    return {"meta": {**meta, "n_trials": len(rows), "n_run": len(rows), "wall_s": wall,
                     "run_s": wall, "trials_per_s": len(rows) / wall if wall > 0 else 0.0},
            "records": rows, "files": files}
