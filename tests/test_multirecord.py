"""Several records, one model (issue 16 item 1): rockid.identify([rec1, rec2, ...]).

Truth is independent of the code under test: the simulated coefficients of Eq. (33),
the offsets added to the records, the closed form of the joint bound of identical
records, and the single-record fit itself for a list of one.
"""

import json

import numpy as np
import pytest

import rockid
from rockid.cli import main
from rockid.model import RollModel
from rockid.terms import parse_terms
from rockid.uncertainty import crlb, crlb_records

MODEL = rockid.get_case("delta80").model
TRUTH = np.asarray(MODEL.coefficients)
#: Eq. (33) with the stiffness D1 20 % stronger: a record of a different model
OTHER = RollModel(MODEL.terms, TRUTH * np.array([1.2, 1.0, 1.0]), 0.0)
#: three records of different starts and lengths, each with its own offset (rad)
SPECS = ((12.0, 0.1, 0.03), (9.0, 0.9, -0.02), (15.0, 0.3, 0.0))


def records(noise=0.0, model_of_last=MODEL, trims=True):
    out = []
    for k, (t_end, x0, trim) in enumerate(SPECS):
        model = model_of_last if k == len(SPECS) - 1 else MODEL
        r = rockid.simulate(model, dt=0.01, t_end=t_end, x0=x0, noise_std=noise, seed=k + 1)
        out.append(rockid.RollRecord(r.t, r.chi + (trim if trims else 0.0),
                                     metadata={"label": f"run{k + 1}"}))
    return out


@pytest.fixture(scope="module")
def clean():
    return records()


@pytest.mark.parametrize("method, rtol", [("oe", 1e-7), ("ftr", 1e-4), ("ee", 1e-3)])
def test_noise_free_records_give_the_simulated_coefficients(clean, method, rtol):
    res = rockid.identify(clean, method=method)
    np.testing.assert_allclose(res.coefficients, TRUTH, rtol=rtol)
    assert res.trusted, res.warnings
    assert [r.label for r in res.records] == ["run1", "run2", "run3"]
    assert sum(r.worst for r in res.records) == 1


def test_per_record_trims_are_recovered(clean):
    res = rockid.identify(clean, method="oe")
    np.testing.assert_allclose([r.trim for r in res.records], [s[2] for s in SPECS],
                               atol=1e-9)
    # and each record's own initial state (x0 is about the record's own trim)
    np.testing.assert_allclose([r.x0 for r in res.records], [s[1] for s in SPECS], atol=1e-9)
    ftr = rockid.identify(clean, method="ftr")  # the envelope mid-line of each record
    np.testing.assert_allclose([r.trim for r in ftr.records], [s[2] for s in SPECS],
                               atol=2e-3)


def test_predict_of_a_joint_result_takes_the_record_trim(clean):
    res = rockid.identify(clean, method="oe")
    # each record has its own trim: the result has none to give another record
    with pytest.raises(rockid.InputError, match="trim="):
        res.predict(clean[1])
    # with the second record's own trim, the free run is that record (noise-free)
    pred = res.predict(clean[1], trim=res.records[1].trim)
    assert np.max(np.abs(pred - clean[1].chi)) < 1e-6
    # the first record's trim, 0.05 rad off, shows in the prediction's offset
    off = res.predict(clean[1], trim=res.records[0].trim)
    assert abs(float(np.mean(off - pred)) - (SPECS[0][2] - SPECS[1][2])) < 1e-3


@pytest.mark.parametrize("method", ["oe", "ftr"])
def test_a_list_of_one_record_is_the_single_record_fit(method):
    rec = rockid.simulate("delta80", dt=0.01, t_end=15, noise_std=0.01, seed=4)
    one = rockid.identify(rec, method=method).to_dict()
    listed = rockid.identify([rec], method=method).to_dict()
    one.pop("runtime_s")
    listed.pop("runtime_s")
    assert "records" not in listed
    assert json.dumps(one, sort_keys=True) == json.dumps(listed, sort_keys=True)


@pytest.mark.parametrize("method", ["oe", "ftr", "ee"])
def test_a_record_of_a_different_model_is_named(method):
    res = rockid.identify(records(noise=0.01, model_of_last=OTHER), method=method)
    assert not res.trusted
    worst = [r for r in res.records if r.worst]
    assert [r.label for r in worst] == ["run3"]
    assert any(w.startswith("run3 fits worst") for w in res.warnings), res.warnings


def test_records_of_one_model_with_noise_are_trusted_and_beat_each_alone():
    recs = records(noise=0.01)
    res = rockid.identify(recs, method="oe")
    assert res.trusted, res.warnings
    alone = [rockid.identify(r, method="oe") for r in recs]
    # the joint standard errors are below every record's own
    for a in alone:
        assert np.all(res.std_errors < a.std_errors)
    assert np.all(np.abs(res.coefficients - TRUTH) < 4 * res.std_errors)


def test_joint_crlb_of_identical_records_is_the_single_bound_over_root_two():
    # two records with the same grid, start and noise: the Fisher information of the
    # coefficients, after each record's own nuisance is profiled out, doubles
    t = np.arange(0, 10.0, 0.01)
    one = crlb(MODEL, t, 0.01, x0=0.2, v0=0.0, include_trim=True)
    two = crlb_records(MODEL, [t, t], [0.01, 0.01], [0.2, 0.2], [0.0, 0.0],
                       include_trim=True)
    np.testing.assert_allclose(two.to_numpy(), one.to_numpy() / np.sqrt(2), rtol=1e-9)
    same = crlb_records(MODEL, [t], [0.01], [0.2], [0.0], include_trim=True)
    np.testing.assert_allclose(same.to_numpy(), one.to_numpy(), rtol=1e-12)


def test_forced_records_keep_their_own_inputs():
    # three records of Eq. (33) with an input term, each driven by its own multisine
    forced = RollModel(parse_terms("chi,chidot,chidot*|chi|,u"), np.r_[TRUTH, 5.0], 0.0)
    recs = []
    for k, (f, t_end) in enumerate(((1.3, 12.0), (0.7, 10.0), (2.1, 14.0))):
        t = np.arange(0.0, t_end, 0.01)
        u = np.sin(f * t) + 0.3 * np.sin(3.1 * f * t)
        sim = forced.simulate(t=t, x0=0.1 * (k + 1), v0=0.0, u=u)
        recs.append(rockid.RollRecord(t, sim.chi, u=u))
    res = rockid.identify(recs, method="oe", terms="chi,chidot,chidot*|chi|,u")
    np.testing.assert_allclose(res.coefficients, forced.coefficients, rtol=1e-7)
    assert res.trusted, res.warnings


@pytest.mark.parametrize("method", ["bt", "sindy", "fem"])
def test_methods_without_a_joint_fit_refuse_in_one_line(clean, method):
    with pytest.raises(rockid.InputError, match=f"{method} takes one record"):
        rockid.identify(clean, method=method)


def test_refusals_of_the_constant_term_and_of_no_records(clean):
    with pytest.raises(rockid.InputError, match="constant term 1"):
        rockid.identify(clean, method="ee", terms="1,chi,chidot,chidot*|chi|")
    with pytest.raises(rockid.InputError, match="empty"):
        rockid.identify([], method="oe")


def test_saved_result_keeps_the_records(clean, tmp_path):
    res = rockid.identify(clean, method="ftr")
    back = rockid.load_result(res.save(tmp_path / "joint.json"))
    assert back.records == res.records


@pytest.fixture(scope="module")
def csvs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("multi")
    paths = []
    for k, rec in enumerate(records(noise=0.005, trims=False)):
        path = folder / f"run{k + 1}.csv"
        rec.to_csv(path)
        paths.append(str(path))
    odd = rockid.simulate(OTHER, dt=0.01, t_end=12, x0=0.2, noise_std=0.005, seed=9)
    odd.to_csv(folder / "odd.csv")
    return paths, str(folder / "odd.csv")


def test_cli_identifies_several_files(csvs, capsys):
    paths, _ = csvs
    assert main(["identify", *paths, "--method", "ftr", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in doc["records"]] == paths
    np.testing.assert_allclose(list(doc["coefficients"].values()), TRUTH, rtol=5e-3)


def test_cli_single_file_json_has_no_records_key(csvs, capsys):
    paths, _ = csvs
    assert main(["identify", paths[0], "--method", "ftr", "--json"]) == 0
    assert "records" not in json.loads(capsys.readouterr().out)


def test_cli_mixed_file_exits_1_naming_it(csvs, capsys):
    paths, odd = csvs
    assert main(["identify", *paths[:2], odd, "--method", "ftr"]) == 1
    err = capsys.readouterr().err
    assert f"{odd} fits worst" in err


def test_cli_bad_file_is_one_line_exit_2(csvs, capsys):
    paths, _ = csvs
    assert main(["identify", paths[0], paths[0] + ".missing", "--method", "oe"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such file" in err


def test_bench_records_joint_scores_the_worst_record(csvs):
    from rockid.bench.studies.grid import _read_records, _score_records

    paths, odd = csvs
    terms = "chi,chidot,chidot*|chi|"
    rows = _score_records(_read_records([*paths[:2], odd], terms), ["ftr", "bt"], terms,
                          joint=True)
    joint = {r["method"]: r for r in rows if r["record"].startswith("joint: ")}
    assert len(rows) == 3 * 2 + 2
    assert joint["ftr"]["worst_record"] == "odd.csv" and not joint["ftr"]["trusted"]
    assert joint["bt"]["failed"] and "bt takes one record" in joint["bt"]["failure"]
    alone = [r for r in rows if r["record"] == "run1.csv" and r["method"] == "ftr"]
    assert alone and alone[0]["nrmse"] < 0.05


def test_bench_joint_without_records_is_one_line_exit_2(capsys, tmp_path):
    assert main(["bench", "--quick", "--joint", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--joint" in err


def test_oe_weights_each_record_by_its_own_noise():
    # a quiet record and a loud one: the joint standard errors are the joint bound with
    # each record's own sigma (crlb_records), not a bound with one pooled sigma
    sigmas = (0.002, 0.05)
    recs = [rockid.simulate(MODEL, dt=0.01, t_end=t_end, x0=x0, noise_std=s, seed=k + 11)
            for k, ((t_end, x0, _), s) in enumerate(zip(SPECS[:2], sigmas))]
    res = rockid.identify(recs, method="oe", covariance="white")
    bound = crlb_records(MODEL, [r.t for r in recs], list(sigmas), [s[1] for s in SPECS[:2]],
                         [0.0, 0.0], include_trim=True).to_numpy()
    np.testing.assert_allclose(res.std_errors, bound, rtol=0.1)
    pooled = crlb_records(MODEL, [r.t for r in recs], [float(np.hypot(*sigmas) / np.sqrt(2))] * 2,
                          [s[1] for s in SPECS[:2]], [0.0, 0.0], include_trim=True).to_numpy()
    assert np.all(res.std_errors < 0.5 * pooled)
