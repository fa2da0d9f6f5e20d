"""``analysis``: limit cycles, hysteresis, suppression and stiffness studies.

Deterministic and one piece (no noise, no Monte Carlo): no task list and no
store. The fingerprint of the code that wrote the report is kept, so a rerun
by the same code finds it complete and recomputes nothing, and an interrupted
one starts over. The report itself is ``report.analysis_report``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from .base import Study


def _run(out: Path, *, fresh: bool = False, command: str = "rockid bench") -> dict[str, Any]:
    """Write the analysis report into ``out`` unless the same code wrote all of it there."""
    from ...report import analysis_report
    from ..runner import DerivedCache

    t0 = time.perf_counter()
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


STUDY = Study("analysis", run=_run)
