import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from rockid.bench import run_bench
from rockid.bench.grid import builtin_case, load_cases, make_record, white

SMALL = dict(methods=["ftr", "bt"], noise=[0.01], seeds=3, quiet=True)


def _agg(res):
    cols = ["case", "variant", "method", "term", "bias", "spread", "failures", "efficiency"]
    return res["aggregates"][cols].sort_values(cols[:4]).reset_index(drop=True)


def test_records_are_reproducible_per_seed():
    case = builtin_case("delta80")
    a, _ = make_record(case, white(0.01), 3)
    b, _ = make_record(case, white(0.01), 3)
    c, _ = make_record(case, white(0.01), 4)
    assert np.array_equal(a.chi, b.chi) and not np.array_equal(a.chi, c.chi)


def test_repeated_run_gives_identical_aggregates(tmp_path):
    one = run_bench(quick=True, out=tmp_path / "a", jobs=1, **SMALL)
    two = run_bench(quick=True, out=tmp_path / "b", jobs=2, **SMALL)
    pd.testing.assert_frame_equal(_agg(one), _agg(two))
    assert (tmp_path / "a" / "summary.md").exists()
    assert (tmp_path / "a" / "delta80_spread_vs_noise.png").exists()
    # a rerun in the same folder computes nothing
    again = run_bench(quick=True, out=tmp_path / "a", jobs=1, **SMALL)
    assert again["meta"]["n_run"] == 0
    pd.testing.assert_frame_equal(_agg(one), _agg(again))


def test_killed_run_resumes_without_recomputing(tmp_path):
    out = tmp_path / "k"
    cmd = [sys.executable, "-m", "rockid.cli", "bench", "--quick", "--methods", "ftr", "bt",
           "oe", "--noise", "0.01", "--seeds", "4", "--jobs", "1", "--quiet", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = out / "trials.csv"
    deadline = time.time() + 120
    while time.time() < deadline:
        if store.exists() and store.read_text().count("\n") > 6:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    stored = len(pd.read_csv(store))
    res = run_bench(quick=True, methods=["ftr", "bt", "oe"], noise=[0.01], seeds=4, jobs=1,
                    quiet=True, out=out)
    total = res["meta"]["n_trials"]
    assert 0 < stored < total
    assert res["meta"]["n_run"] == total - stored
    df = pd.read_csv(store)
    assert len(df) == total and df["key"].is_unique
    fresh = run_bench(quick=True, methods=["ftr", "bt", "oe"], noise=[0.01], seeds=4, jobs=1,
                      quiet=True, out=tmp_path / "fresh")
    pd.testing.assert_frame_equal(_agg(res), _agg(fresh))


def test_dask_local_cluster_matches_local_run(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = run_bench(quick=True, out=tmp_path / "local", jobs=1, **SMALL)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        remote = run_bench(quick=True, out=tmp_path / "dask", scheduler=cluster.scheduler_address,
                           **SMALL)
    pd.testing.assert_frame_equal(_agg(local), _agg(remote))
    assert "Dask" in remote["meta"]["workers"]


def test_user_cases_from_toml(tmp_path):
    path = tmp_path / "cases.toml"
    path.write_text('[cases.nayfeh]\nterms = ["chi", "chidot", "chi^3", "chi^2*chidot"]\n'
                    'coefficients = [-25.0, 0.3, -8.0, -3.0]\nt_end = 30.0\n')
    (case,) = load_cases(path)
    assert case.model.names == ["chi", "chidot", "chi^3", "chi^2*chidot"]
    res = run_bench(quick=True, cases=[str(path)], methods=["ftr"], noise=[0.005], seeds=2,
                    jobs=1, quiet=True, out=tmp_path / "u")
    agg = res["aggregates"]
    assert set(agg["term"]) == set(case.model.names)
    assert (agg["failures"] == 0).all()
    assert np.all(np.abs(agg["bias_pct"]) < 5)


def test_bad_case_file(tmp_path):
    from rockid.errors import InputError

    path = tmp_path / "bad.toml"
    path.write_text("[cases.x]\nterms = [\"chi\", \"foo\"]\ncoefficients = [1, 2]\n")
    with pytest.raises(InputError, match="unknown term 'foo'"):
        load_cases(path)


def test_measured_records_scored_for_fit(tmp_path):
    import rockid

    rec = rockid.simulate("delta80", noise_std=0.01, seed=5)
    path = tmp_path / "run.csv"
    rec.to_csv(path)
    res = run_bench(quick=True, methods=["ftr", "oe"], noise=[0.01], seeds=1, jobs=1,
                    quiet=True, out=tmp_path / "r", records=[str(path)])
    rows = {r["method"]: r for r in res["records"]}
    # a good model from the true structure: the response misses the record by the noise only
    for method in ("ftr", "oe"):
        assert not rows[method]["failed"]
        assert rows[method]["nrmse"] < 0.05
    assert "Measured records" in (tmp_path / "r" / "summary.md").read_text()
    assert (tmp_path / "r" / "records.csv").exists()


def test_store_from_other_code_is_set_aside(tmp_path):
    out = tmp_path / "s"
    run_bench(quick=True, out=out, jobs=1, **SMALL)
    side = out / "trials.meta.json"
    side.write_text('{"fingerprint": "0000000000000000"}')  # as if another version ran them
    again = run_bench(quick=True, out=out, jobs=1, **SMALL)
    assert again["meta"]["n_run"] == again["meta"]["n_trials"]
    assert (out / "trials.0000000000000000.stale.csv").exists()
    fresh = run_bench(quick=True, out=out, jobs=1, fresh=True, **SMALL)
    assert fresh["meta"]["n_run"] == fresh["meta"]["n_trials"]
