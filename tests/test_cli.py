import json
import subprocess
import sys

import pytest
from tests.conftest import TRUTH


def run(*args):
    return subprocess.run([sys.executable, "-m", "rockid.cli", *args], capture_output=True,
                          text=True)


@pytest.fixture(scope="module")
def csv_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "d80.csv"
    out = run("simulate", "--case", "delta80", "-o", str(path))
    assert out.returncode == 0, out.stderr
    return path


def test_identify_json_contract(csv_path):
    out = run("identify", str(csv_path), "--method", "bt", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["method"] == "bt" and d["terms"] == ["chi", "chidot", "chidot*|chi|"]
    for name, truth in zip(d["terms"], TRUTH):
        assert abs(d["coefficients"][name] / truth - 1) < 2e-3
    assert d["std_errors"] is None and d["trim"] == 0.0
    assert abs(d["lco"]["amplitude"] - 0.6168) < 1e-3
    assert isinstance(d["diagnostics"], dict) and d["runtime_s"] > 0


def test_bad_term_is_one_line_exit_2(csv_path):
    out = run("identify", str(csv_path), "--terms", "chi,foo")
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "unknown term 'foo'" in out.stderr
    assert "Traceback" not in out.stderr


def test_missing_file_exit_2():
    out = run("identify", "/nonexistent.csv")
    assert out.returncode == 2 and "no such file" in out.stderr


def test_failed_method_exit_1(csv_path):
    out = run("identify", str(csv_path), "--set", "solver=dae")
    assert out.returncode == 1 and "unstable" in out.stderr
    assert out.stderr.count("\n") == 1


@pytest.mark.parametrize("method", ["ee", "oe", "ftr", "sindy"])
def test_identify_json_every_method(csv_path, method):
    out = run("identify", str(csv_path), "--method", method, "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["method"] == method
    for name, truth in zip(d["terms"], TRUTH):
        assert abs(d["coefficients"][name] / truth - 1) < 0.02
    if method == "sindy":
        assert d["std_errors"] is None
    else:
        assert set(d["std_errors"]) == set(d["terms"])
