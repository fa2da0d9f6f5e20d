import math

import numpy as np
import pytest
from tests.conftest import TRUTH

import rockid
from rockid import RollModel


def test_linear_oscillator_matches_closed_form():
    # x'' = D1 x + D2 x': x = e^{mu t}(cos w t - (mu/w) sin w t) from x0=1, v0=0... with v0 chosen
    d1, d2 = -25.0, -0.4
    mu, w = d2 / 2, math.sqrt(-d1 - (d2 / 2) ** 2)
    rec = RollModel("chi,chidot", [d1, d2]).simulate(t_end=10, dt=0.01, x0=1.0, v0=mu)
    exact = np.exp(mu * rec.t) * np.cos(w * rec.t)
    assert np.max(np.abs(rec.chi - exact)) < 1e-9


def test_noise_is_seeded():
    a = rockid.simulate("delta80", t_end=5, noise_std=0.01, seed=3)
    b = rockid.simulate("delta80", t_end=5, noise_std=0.01, seed=3)
    c = rockid.simulate("delta80", t_end=5, noise_std=0.01, seed=4)
    assert np.array_equal(a.chi, b.chi) and not np.array_equal(a.chi, c.chi)
    clean = rockid.simulate("delta80", t_end=5)
    assert np.std(a.chi - clean.chi) == pytest.approx(0.01, rel=0.1)


def test_harmonic_balance_amplitude_of_eq33():
    model = rockid.get_case("delta80").model
    (lc,) = model.harmonic_balance()
    d2, d3 = TRUTH[1], TRUTH[2]
    assert lc.amplitude == pytest.approx(3 * math.pi * d2 / (4 * abs(d3)), rel=1e-10)
    assert lc.omega == pytest.approx(math.sqrt(-TRUTH[0]), rel=1e-10)
    assert lc.stable


def test_limit_cycle_by_simulation_of_eq33():
    lc = rockid.get_case("delta80").model.limit_cycle()
    assert lc.converged and lc.stable
    # the simulated cycle sits within 0.1 % of the averaged amplitude (3 pi D2 / 4|D3|)
    assert lc.amplitude == pytest.approx(3 * math.pi * TRUTH[1] / (4 * abs(TRUTH[2])), rel=1e-3)
    assert abs(lc.mean) < 1e-9
    assert lc.harmonic is not None and abs(lc.difference["amplitude"]) < 1e-3


def test_no_limit_cycle_for_a_stable_linear_model():
    model = RollModel("chi,chidot", [-25.0, -0.5])
    assert model.limit_cycle() is None and model.harmonic_balance() == []


def test_model_dict_round_trip():
    m = RollModel("chi,chidot,chidot*|chi|", TRUTH, trim=-0.2)
    back = RollModel.from_dict(m.to_dict())
    assert back.names == m.names and np.allclose(back.coefficients, TRUTH) and back.trim == -0.2
