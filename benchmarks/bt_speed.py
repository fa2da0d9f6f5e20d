"""Time the B–T estimator: one identification on a 3001-sample record, and the whole CLI.

Targets (issue: foundation): below 5 ms a fit; `rockid identify FILE --method bt --json`
below 1 s wall-clock as a fresh process.

    python benchmarks/bt_speed.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rockid


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    rec = rockid.simulate("delta80", dt=0.01, t_end=30.0)
    assert rec.n == 3001
    est = rockid.get_estimator("bt")
    est.fit(rec)  # warm imports and caches
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        est.fit(rec)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"bt fit, 3001 samples: median {1e3 * med:.2f} ms, "
          f"min {1e3 * min(times):.2f} ms over {args.repeats} fits (target < 5 ms)")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "d80.csv"
        rec.to_csv(path)
        walls = []
        for _ in range(5):
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-m", "rockid.cli", "identify", str(path),
                                  "--method", "bt", "--json"], capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            if out.returncode != 0:
                sys.exit(f"rockid identify failed: {out.stderr.strip()}")
    print(f"rockid identify --method bt --json, whole process: median "
          f"{statistics.median(walls):.3f} s over 5 runs (target < 1 s)")


if __name__ == "__main__":
    main()
