import json
import subprocess
import sys

import numpy as np
import pytest

from rockid import RollModel
from rockid.selection import degree_table, select, stepwise

TRUTH = {"chi", "chidot", "chidot*|chi|"}


def _noisy(rec, sigma, seed):
    return rec.copy(chi=rec.chi + np.random.default_rng(seed).normal(0, sigma, rec.n))


def test_stepwise_finds_a_known_linear_structure():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(2000, 6))
    y = 2.0 * X[:, 1] - 3.0 * X[:, 4] + rng.normal(0, 0.5, 2000)
    sel = stepwise(X, y, [f"x{i}" for i in range(6)], force=[], coloured=False)
    assert set(sel.selected_terms) == {"x1", "x4"}
    assert sel.coefficients["x1"] == pytest.approx(2.0, abs=0.05)
    assert sel.steps[0].action == "start" and sel.steps[1].action == "enter"


@pytest.mark.parametrize("method", ["ftr", "ee", "bt"])
def test_noise_free_delta80_exact(delta80, method):
    assert set(select(delta80, method).selected_terms) == TRUTH


def test_ftr_selection_19_of_20_at_0p01(delta80):
    hits = sum(set(select(_noisy(delta80, 0.01, s), "ftr").selected_terms) == TRUTH
               for s in range(20))
    assert hits >= 19


@pytest.mark.parametrize("sigma", [0.001, 0.005, 0.01])
def test_bt_selection_19_of_20(delta80, sigma):
    hits = sum(set(select(_noisy(delta80, sigma, s), "bt").selected_terms) == TRUTH
               for s in range(20))
    assert hits >= 19


def test_bt_sets_aside_what_it_cannot_see(delta80):
    sel = select(delta80, "bt")
    aside = {a["term"]: a["reason"] for a in sel.set_aside}
    for even in ("chi^2", "chi*chidot", "chidot^2"):
        assert "no first harmonic" in aside[even]
    assert "confounded with chi^3" in aside["chi*chidot^2"]
    assert "confounded with chi^2*chidot" in aside["chidot^3"]


@pytest.mark.parametrize("terms,coef,kw", [
    ("chi,chidot,chi^3,chi^2*chidot", [-25.0, 0.3, -8.0, -3.0], {}),  # Nayfeh-Elzebda-Mook
    ("chi,chidot,chidot*|chi|,chi^2", [-26.6667, 0.76485, -2.92173, 10.0], {"trim": "none"}),
])
def test_other_wing_rock_structures(terms, coef, kw):
    model = RollModel(terms, coef)
    rec = model.simulate(t_end=30, x0=0.1)
    for seed in range(3):
        sel = select(_noisy(rec, 0.01, seed), "ftr", **kw)
        assert set(sel.selected_terms) == set(model.names)


def test_offset_structure_cycle_is_off_centre():
    model = RollModel("chi,chidot,chidot*|chi|,chi^2", [-26.6667, 0.76485, -2.92173, 10.0])
    assert model.limit_cycle().mean > 0.02


def test_degree_table_reproduces_table2_finding(delta80):
    rows = degree_table(delta80, "bt", 5)
    with_abs = [r["D2"] for r in rows if r["with_abs"]]
    without = [r["D2"] for r in rows if not r["with_abs"]]
    assert np.ptp(with_abs) < 0.01 * abs(np.mean(with_abs))  # D2 settles with chidot*|chi|
    assert np.ptp(without) > 0.5 * abs(np.mean(without))  # and not without it


def test_cli_select_json(tmp_path, delta80):
    path = tmp_path / "d80.csv"
    delta80.to_csv(path)
    out = subprocess.run([sys.executable, "-m", "rockid.cli", "select", str(path), "--json",
                          "--degree-table", "2"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(d) >= {"selected_terms", "coefficients", "steps", "degree_table"}
    assert set(d["selected_terms"]) == TRUTH
    out = subprocess.run([sys.executable, "-m", "rockid.cli", "identify", str(path), "--terms",
                          "auto", "--method", "ftr", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert set(json.loads(out.stdout)["terms"]) == TRUTH
