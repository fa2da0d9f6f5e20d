"""The study engine: every Monte-Carlo study of rockid, scored against the CRLB.

``run_bench`` runs one study (``grid``, the default: every estimator on every
case variant, ``studies.grid``; the others are the rooms of ``studies``, one
file each behind its registry). Each expands to tasks, runs what its store
does not hold yet (``runner``: local processes or a Dask cluster, flushed per
trial, resumable), aggregates with confidence intervals (``scores``) and writes
Markdown beside CSV/JSON. Every study draws its records' noise from
``grid.record_rng`` and judges failure with ``scores.failure``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .grid import DEFAULT_METHODS, BenchCase, Trial, Variant

if TYPE_CHECKING:
    from ..records import RollRecord

__all__ = ["BenchCase", "Variant", "Trial", "run_bench", "DEFAULT_METHODS", "STUDIES"]


def _studies() -> tuple[str, ...]:
    """The studies ``rockid bench --study`` runs: ``grid``, the default (the main job),
    then the registry's (``studies.REGISTRY``)."""
    from .studies import REGISTRY

    return ("grid", *REGISTRY)


def __getattr__(name: str) -> Any:
    """``STUDIES`` (:func:`_studies`), read when asked: every command line imports this
    package for ``DEFAULT_METHODS``, and needs no study's room."""
    if name == "STUDIES":
        return _studies()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_bench(*, quick: bool = False, cases: list[str] | None = None,
              methods: list[str] | None = None, noise: list[float] | None = None,
              seeds: int | None = None, jobs: int | None = None, scheduler: str | None = None,
              out: str | Path | None = None, quiet: bool = False,
              records: Sequence[str] | Mapping[str, RollRecord] | None = None,
              terms: str = "chi,chidot,chidot*|chi|",
              fresh: bool = False, command: str = "rockid bench", study: str = "grid",
              grid: bool | None = None, joint: bool = False) -> dict[str, Any]:
    """Run (or resume) a study and write its report; returns the run's summary.

    ``records``: the user's own measured records (CSV paths, or a mapping of
    name to :class:`~rockid.records.RollRecord` loaded with the flags they
    need), scored for fit only (no truth): each method's identified model,
    started from its least-squares initial state, against the record (NRMSE,
    Theil), with ``terms``. Every record is read (and a bad one refused)
    before any work. With records, the grid runs only when asked (``grid``
    True); ``grid`` None means: the grid unless records are given. ``joint``
    adds, per method, one model fitted to all the records together (scored on
    the record it fits worst).
    ``study``: one of ``STUDIES``; the others take ``quick``, ``seeds``,
    ``jobs``, ``scheduler``, ``out``, ``quiet``, ``fresh`` and ``command``.
    """
    from ..errors import InputError
    from .runner import out_lock
    from .studies import run_study
    from .studies.grid import run_grid, run_records

    studies = _studies()
    if study not in studies:
        raise InputError(f"unknown study '{study}'; available: {', '.join(studies)}")
    if study != "grid":
        out = Path(out or f"reports/{study}")
        with out_lock(out):  # one bench at a time writes a folder, report included
            return run_study(study, quick=quick, seeds=seeds, jobs=jobs, scheduler=scheduler,
                             out=out, quiet=quiet, fresh=fresh, command=command)
    if records and not grid:
        return run_records(records, methods, terms, Path(out or "reports/records"), quiet,
                           command, joint)
    return run_grid(quick=quick, cases=cases, methods=methods, noise=noise, seeds=seeds,
                    jobs=jobs, scheduler=scheduler, out=Path(out or "reports/bench"),
                    quiet=quiet, records=records, terms=terms, fresh=fresh, command=command,
                    joint=joint)
