"""The studies beside the grid, one file each, behind one registry.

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
  misses a coefficient by more than max(5 %, 4 standard errors).
- ``process``: every estimator (fem included) on delta80 driven by process noise
  (random forcing on chidot, white and low-pass, at several intensities relative
  to the cycle, ``grid.process``) plus 0.005 rad of sensor noise, 20 seeds.
- ``bt``: the B–T estimator's first order (the paper's averaging) against its
  exact half-cycle map (``order="exact"``, issue 15), with issue 15's targets.
- ``analysis``: limit cycles, hysteresis, suppression (deterministic: no store).

A new study is one file here that defines ``STUDY`` (a :class:`base.Study`:
its tasks, the row of one task, its report) and one line in :data:`REGISTRY`.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from . import analysis, baselines, bt, process, selection, table1, zoo
from .base import Study, Task
from .baselines import REFERENCE_CRLB
from .process import PROCESS_METHODS
from .table1 import TABLE1_PAPER

__all__ = ["REGISTRY", "Study", "Task", "run_study", "study_tasks", "TABLE1_PAPER",
           "REFERENCE_CRLB", "PROCESS_METHODS"]

#: every study of ``rockid bench --study`` besides the grid, by name, in the order the
#: command lists them
REGISTRY: dict[str, Study] = {study.name: study for study in (
    table1.STUDY,
    baselines.STUDY,
    selection.STUDY,
    zoo.STUDY,
    process.STUDY,
    bt.STUDY,
    analysis.STUDY,
)}


def study_tasks(study: str, quick: bool = False, seeds: int | None = None,
                cache: Any = None) -> tuple[list[Any], list[str]]:
    """(tasks, store columns) of a study; ``seeds`` overrides the seeds per noisy cell."""
    room = REGISTRY.get(study)
    if room is None or room.tasks is None:
        raise ValueError(f"no tasks for study {study!r}")
    return room.tasks(quick, seeds, cache)


def run_study(study: str, *, quick: bool = False, seeds: int | None = None,
              jobs: int | None = None, scheduler: str | None = None,
              out: str | Path = "reports", quiet: bool = False, fresh: bool = False,
              command: str = "rockid bench") -> dict[str, Any]:
    """Run (or resume) one study into ``out`` (its store, summary.md, CSV/JSON)."""
    import os

    from ...errors import InputError
    from ..runner import (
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
    room = REGISTRY[study]
    if room.run is not None:
        return room.run(out, fresh=fresh, command=command)
    t0 = time.perf_counter()
    jobs = jobs if jobs is not None else (os.cpu_count() or 1)
    cache = DerivedCache(out / "derived.json")
    tasks, columns = study_tasks(study, quick, seeds, cache)
    store = store_path(out)
    # timing tasks run after the rest, one at a time in one local process: a fit timed
    # beside another worker's fits measures the two cores' contention, not the method
    timed = [t for t in tasks if getattr(t, "kind", "") in room.timed]
    n_run, run_s = run_tasks([t for t in tasks if t not in timed], store, room.row, jobs=jobs,
                             scheduler=scheduler, quiet=quiet, fresh=fresh)
    if timed:
        n_timed, timed_s = run_tasks(timed, store, room.row, jobs=1, quiet=quiet)
        n_run, run_s = n_run + n_timed, run_s + timed_s
    df = select_rows(read_store(store, columns), tasks)
    meta = {"command": command, "study": study, "n_trials": len(tasks),
            **store_provenance(store)}
    files = room.report(out, df, meta, cache)
    (out / "run.json").write_text(json.dumps(meta, indent=1) + "\n")
    cache.save()
    meta.update(n_run=n_run, wall_s=time.perf_counter() - t0, run_s=run_s,
                trials_per_s=n_run / run_s if run_s > 0 and n_run else 0.0)
    return {"meta": meta, "trials": df, "files": [out / "run.json", *files]}
