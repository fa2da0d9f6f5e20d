import json
import math
import subprocess
import sys

import numpy as np
import pytest
from tests.conftest import TRUTH

import rockid
from rockid import RollModel
from rockid.analysis import analyze, hysteresis, parameter_study, suppressing_damping

EQ34 = RollModel("chi,chidot,chidot*|chi|,chi^2,chi*chidot,chidot^2",
                 [-130.414, 1.081, -11.553, 43.390, -0.711, -0.248])


def test_eq33_limit_cycle_within_0p1_percent():
    lc = rockid.get_case("delta80").model.limit_cycle()
    assert lc.amplitude == pytest.approx(0.6168, rel=1e-3)
    assert lc.omega == pytest.approx(5.161, rel=1e-3)


def test_eq33_suppressing_damping_is_D2():
    sup = suppressing_damping(rockid.get_case("delta80").model)
    assert sup["delta"] == pytest.approx(TRUTH[1], rel=0.01)
    assert sup["check"]["confirmed"]


def test_eq33_stiffness_keeps_amplitude_raises_frequency():
    rows = parameter_study(rockid.get_case("delta80").model, "chi", [-15.0, -26.6667, -60.0])
    amps = [r["sim_amplitude"] for r in rows]
    oms = [r["sim_omega"] for r in rows]
    assert max(amps) - min(amps) < 1e-3 * amps[1]
    assert oms[0] < oms[1] < oms[2]


def test_hysteresis_energy_balances_and_gain_zone_is_the_centre():
    h = hysteresis(rockid.get_case("delta80").model)
    assert abs(h.net) < 1e-4 * h.energy_gained
    # chidot (D2 + D3 |chi|) feeds energy in where |chi| < D2 / |D3|
    (lo, hi), = h.gain_zone
    assert hi == pytest.approx(TRUTH[1] / abs(TRUTH[2]), rel=0.01)
    assert lo == pytest.approx(-TRUTH[1] / abs(TRUTH[2]), rel=0.01)


def test_eq34_cycle_and_its_suppression():
    sup = suppressing_damping(EQ34)
    assert sup["delta"] == pytest.approx(1.081, rel=0.01) and sup["check"]["confirmed"]


def test_eq34_stiffness_does_not_suppress_the_cycle():
    # the paper's Fig. 7 says stiffer suppresses body rock; Eq. (34) as printed does not
    rows = parameter_study(EQ34, "chi", [-130.414, -400.0])
    assert all(r["sim_amplitude"] is not None for r in rows)
    assert rows[1]["sim_omega"] > rows[0]["sim_omega"]


def test_analyze_json_contract():
    out = analyze(rockid.get_case("delta80").model)
    assert set(out["limit_cycle"]) >= {"amplitude", "omega", "mean"}
    assert out["suppressing_damping"] == pytest.approx(TRUTH[1], rel=0.01)


def test_cli_analyze_from_identify_json(tmp_path):
    rec = rockid.simulate("delta80")
    res = rockid.identify(rec, "ftr")
    path = tmp_path / "model.json"
    path.write_text(res.to_json())
    out = subprocess.run([sys.executable, "-m", "rockid.cli", "analyze", str(path), "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    amp = 3 * math.pi * TRUTH[1] / (4 * abs(TRUTH[2]))
    assert d["limit_cycle"]["amplitude"] == pytest.approx(amp, rel=2e-3)
    assert d["suppressing_damping"] == pytest.approx(TRUTH[1], rel=0.01)


def test_no_cycle_means_nulls():
    out = analyze(RollModel("chi,chidot", [-25.0, -0.3]))
    assert out["limit_cycle"] is None and out["suppressing_damping"] is None
    with pytest.raises(rockid.InputError, match="no limit cycle"):
        hysteresis(RollModel("chi,chidot", [-25.0, -0.3]))


def test_second_mode_reports_rms(delta80):
    from rockid.analysis import second_mode

    res = rockid.identify(delta80, "oe")
    out = second_mode(delta80, res.model, res.diagnostics["x0"], res.diagnostics["v0"])
    assert out["rms_first_mode"] < 1e-4  # the first mode already explains a clean record
    # a record made of two modes: the second is found and the residual falls
    second = RollModel("chi,chidot", [-400.0, -0.2]).simulate(t=delta80.t, x0=0.02)
    two = delta80.copy(chi=delta80.chi + second.chi)
    out = second_mode(two, res.model, res.diagnostics["x0"], res.diagnostics["v0"])
    assert out["second_mode"]["omega"] == pytest.approx(20.0, rel=0.01)
    assert out["improvement"] > 0.9 and np.isfinite(out["rms_two_modes"])
