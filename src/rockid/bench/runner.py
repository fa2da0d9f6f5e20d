"""Run the grid: local processes (``jobs``) or a Dask cluster (``scheduler``).

Trials are appended to a CSV store as they finish (flushed line by line), so an
interrupted run loses nothing finished and a rerun of the same command skips
every stored trial. A progress line on stderr shows trials done, rate and ETA.
"""

from __future__ import annotations

import csv
import math
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from .grid import BenchCase, Trial, Variant, _base_config, make_record
from .scores import score_trial

__all__ = ["run_trials", "crlb_table", "truth_cycles", "store_columns", "read_store"]


def truth_cycles(cases: list[BenchCase]) -> dict[str, dict[str, float] | None]:
    out = {}
    for case in cases:
        lc = case.model.limit_cycle()
        out[case.name] = None if lc is None else {"amplitude": lc.amplitude, "omega": lc.omega}
    return out


def crlb_table(cases: list[BenchCase], variants: list[Variant]
               ) -> dict[tuple[str, str], dict[str, float]]:
    """The bound per (case, variant) and term for white noise of the variant's level.

    The bound scales with sigma, so it is computed once per record shape at
    unit sigma. Quantisation counts as white noise of step / sqrt(12); AR(1)
    and outlier variants get the white-noise bound of their sigma, as the
    reference the estimators are measured against.
    """
    from ..uncertainty import crlb

    unit: dict[tuple, dict[str, float]] = {}
    out: dict[tuple[str, str], dict[str, float]] = {}
    for case in cases:
        for var in variants:
            sigma = var.sigma if var.step == 0 else var.step / math.sqrt(12)
            if sigma <= 0:
                continue
            dt, t_end, x0, v0 = _base_config(case, var)
            key = (case, dt, t_end, x0, v0)
            if key not in unit:
                t = np.arange(int(round(t_end / dt)) + 1) * dt
                b = crlb(case.model, t, 1.0, x0=x0, v0=v0)
                unit[key] = dict(zip(b.index, b.values))
            out[(case.name, var.name)] = {k: v * sigma for k, v in unit[key].items()}
    return out


def store_columns(cases: list[BenchCase]) -> list[str]:
    cols = ["key", "case", "variant", "sigma", "method", "seed", "failed", "failure",
            "runtime_s", "lco amplitude err%", "lco omega err%", "nrmse", "theil"]
    seen = []
    for case in cases:
        for name in case.model.names:
            if name not in seen:
                seen.append(name)
    for name in seen:
        cols += [f"coef {name}", f"err% {name}", f"err/crlb {name}"]
    return cols


def read_store(path: Path):
    import pandas as pd

    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame()
    df = pd.read_csv(path)
    df["failed"] = df["failed"].astype(str).str.lower().isin(["true", "1"])
    df["failure"] = df["failure"].fillna("")
    return df


def code_fingerprint() -> str:
    """A hash of rockid's own sources and the numeric libraries' versions.

    Stored trials are reused only by the code that made them: a changed
    estimator must not mix its numbers with an older one's.
    """
    import hashlib
    import platform

    import scipy

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    h.update(f"numpy {np.__version__} scipy {scipy.__version__} "
             f"python {platform.python_version()}".encode())
    return h.hexdigest()[:16]


def _check_store(store: Path, fresh: bool, quiet: bool) -> None:
    """Set aside a store made by other code (or all of it with ``fresh``)."""
    import json

    side = store.with_suffix(".meta.json")
    fp = code_fingerprint()
    if store.exists() and store.stat().st_size:
        old = json.loads(side.read_text()).get("fingerprint") if side.exists() else None
        if fresh or old != fp:
            stale = store.with_name(f"{store.stem}.{old or 'unknown'}.stale.csv")
            store.replace(stale)
            if not quiet:
                why = "--fresh" if fresh else "the code changed since these trials were run"
                print(f"rockid: note: {why}; the old trials are kept as {stale.name}",
                      file=sys.stderr)
    side.write_text(json.dumps({"fingerprint": fp}))


def _drop_partial_line(path: Path) -> None:
    """A run killed mid-write can leave half a row: cut the file back to its last newline."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as fh:
        data = fh.read()
        if data.endswith(b"\n"):
            return
        fh.truncate(data.rfind(b"\n") + 1)


def _run_one(payload: tuple) -> dict[str, Any]:
    trial, truth_lc, bound = payload
    warnings.filterwarnings("ignore")
    record, clean = make_record(trial.case, trial.variant, trial.seed)
    return score_trial(trial, record, clean, truth_lc, bound)


class _Progress:
    def __init__(self, total: int, done: int, quiet: bool) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.t0 = time.perf_counter()
        self.quiet = quiet
        self.last = 0.0

    def step(self) -> None:
        self.done += 1
        now = time.perf_counter()
        if self.quiet or (now - self.last < 0.5 and self.done < self.total):
            return
        self.last = now
        rate = (self.done - self.start_done) / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        end = "\n" if self.done >= self.total else ""
        print(f"\r[bench] {self.done}/{self.total} trials  {rate:.1f} trials/s  "
              f"eta {eta:.0f} s   ", end=end, file=sys.stderr, flush=True)


def run_trials(trials: list[Trial], store: Path, truth_lc: dict, crlb: dict, jobs: int = 1,
               scheduler: str | None = None, quiet: bool = False,
               columns: list[str] | None = None, fresh: bool = False) -> tuple[int, float]:
    """Run every trial not already in ``store``; returns (trials run now, seconds).

    The store is reused only when the same code made it (``code_fingerprint``);
    ``fresh`` sets it aside and recomputes everything.
    """
    store.parent.mkdir(parents=True, exist_ok=True)
    _check_store(store, fresh, quiet)
    _drop_partial_line(store)
    done = set()
    if store.exists() and store.stat().st_size:
        with open(store, newline="") as fh:
            done = {row["key"] for row in csv.DictReader(fh)}
    todo = [t for t in trials if t.key not in done]
    columns = columns or store_columns(sorted({t.case for t in trials}, key=lambda c: c.name))
    new_file = not store.exists() or store.stat().st_size == 0
    progress = _Progress(len(trials), len(trials) - len(todo), quiet)
    t0 = time.perf_counter()
    payloads = [(t, truth_lc.get(t.case.name), crlb.get((t.case.name, t.variant.name)))
                for t in todo]
    with open(store, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore", restval="")
        if new_file:
            writer.writeheader()
            fh.flush()

        def keep(row: dict[str, Any]) -> None:
            writer.writerow(row)
            fh.flush()
            progress.step()

        if not todo:
            pass
        elif scheduler:
            from dask.distributed import Client
            from dask.distributed import as_completed as dask_completed

            client = Client(scheduler)
            try:
                futures = client.map(_run_one, payloads, pure=False)
                for fut in dask_completed(futures):
                    keep(fut.result())
            finally:
                client.close()
        elif jobs <= 1:
            for p in payloads:
                keep(_run_one(p))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = [pool.submit(_run_one, p) for p in payloads]
                try:
                    for fut in as_completed(futures):
                        keep(fut.result())
                except KeyboardInterrupt:
                    for fut in futures:
                        fut.cancel()
                    raise
    return len(todo), time.perf_counter() - t0
