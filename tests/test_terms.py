import math

import numpy as np
import pytest

from rockid.errors import TermError
from rockid.terms import Term, first_harmonic_numeric, parse_term, parse_terms, poly_terms


def test_canonical_names_in_eq32_order():
    names = [t.name for t in parse_terms("poly:3+abs")]
    assert names == ["chi", "chidot", "chidot*|chi|", "chi^2", "chi*chidot", "chidot^2",
                     "chi^3", "chi^2*chidot", "chi*chidot^2", "chidot^3"]
    assert [t.name for t in poly_terms(4)][-5:] == ["chi^4", "chi^3*chidot", "chi^2*chidot^2",
                                                    "chi*chidot^3", "chidot^4"]


def test_parse_normalises_order_and_whitespace():
    assert parse_term(" |chi| * chidot ").name == "chidot*|chi|"
    assert parse_term("chi*chi*chidot").name == "chi^2*chidot"
    assert parse_term("chidot*|chidot|") == Term(0, 1, 0, 1)
    assert parse_term("1").is_constant and parse_term("u").is_input
    assert [t.name for t in parse_terms("chi, chidot ,chidot*|chi|")] == [
        "chi", "chidot", "chidot*|chi|"]


@pytest.mark.parametrize("bad", ["foo", "chi^", "chi**2", "chidot^0", ""])
def test_unknown_term_lists_known_ones(bad):
    with pytest.raises(TermError, match="known terms"):
        parse_terms(bad) if bad else parse_term(bad)


def test_duplicate_term_is_an_error():
    with pytest.raises(TermError, match="twice"):
        parse_terms("chi,chidot,chi")


def test_evaluate():
    chi, chidot = np.array([-0.5, 0.2]), np.array([1.5, -3.0])
    assert np.allclose(parse_term("chidot*|chi|").evaluate(chi, chidot), chidot * np.abs(chi))
    assert np.allclose(parse_term("chi^2*chidot").evaluate(chi, chidot), chi**2 * chidot)
    with pytest.raises(TermError, match="input"):
        parse_term("u").evaluate(chi, chidot)


def test_describing_function_of_chidot_abs_chi():
    # classical result: first harmonic of chidot|chi| on a cos, -a w sin is (4 a / 3 pi) q'
    cc, cs = parse_term("chidot*|chi|").harmonic(0.6, 5.0)
    assert cc == pytest.approx(0.0, abs=1e-15)
    assert cs == pytest.approx(4 * 0.6 / (3 * math.pi), rel=1e-14)
    cc, cs = parse_term("chi^3").harmonic(0.6, 5.0)
    assert cc == pytest.approx(0.75 * 0.36) and cs == pytest.approx(0.0, abs=1e-15)


ALL = list(poly_terms(5, True)) + list(parse_terms(
    "chidot*|chidot|,chi*|chi|,chi^2*|chidot|,chi*|chidot|,chidot^3*|chi|"))


@pytest.mark.parametrize("term", ALL, ids=lambda t: t.name)
@pytest.mark.parametrize("mu", [0.0, 0.25, -0.4])
def test_harmonic_closed_form_matches_quadrature(term, mu):
    a, w = 0.7, 5.2
    cc, cs = term.harmonic(a, w, mu)
    ncc, ncs = first_harmonic_numeric(term, a, w, mu, nodes=4000)
    scale = 1 + abs(ncc) + abs(ncs)
    assert abs(float(cc) - ncc) < 2e-6 * scale
    assert abs(float(cs) - ncs) < 2e-6 * scale


def test_even_terms_have_no_first_harmonic():
    for name in ("chi^2", "chi*chidot", "chidot^2", "chi^2*chidot^2", "chi^2*|chidot|"):
        cc, cs = parse_term(name).harmonic(0.5, 5.0, 0.1)
        assert float(cc) == 0.0 and float(cs) == 0.0
    assert not parse_term("chi^2").is_odd and parse_term("chidot*|chi|").is_odd
