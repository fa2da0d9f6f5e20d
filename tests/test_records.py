import numpy as np
import pytest

import rockid
from rockid.errors import RecordError


def _t(n=50, dt=0.01):
    return np.arange(n) * dt


def test_nan_is_refused():
    chi = np.sin(_t())
    chi[7] = np.nan
    with pytest.raises(RecordError, match="NaN"):
        rockid.RollRecord(_t(), chi)


def test_too_few_samples():
    with pytest.raises(RecordError, match="at least 2"):
        rockid.RollRecord([0.0], [0.1])


def test_unsorted_and_repeated_time():
    t = _t()
    t[[10, 11]] = t[[11, 10]]
    with pytest.raises(RecordError, match="not increasing.*sort"):
        rockid.RollRecord(t, np.zeros(t.size))
    t = _t()
    t[5] = t[4]
    with pytest.raises(RecordError, match="repeated time stamp"):
        rockid.RollRecord(t, np.zeros(t.size))


def test_length_mismatch():
    with pytest.raises(RecordError, match="differ in length"):
        rockid.RollRecord(_t(10), np.zeros(9))


def test_degrees_given_as_radians():
    t = _t(500)
    with pytest.raises(RecordError, match="degrees"):
        rockid.RollRecord(t, 30 * np.sin(5 * t))


def test_csv_round_trip_and_degrees(tmp_path, delta80):
    path = tmp_path / "rec.csv"
    delta80.to_csv(path)
    back = rockid.load_record(path)
    assert np.allclose(back.t, delta80.t) and np.allclose(back.chi, delta80.chi, atol=1e-11)
    deg = tmp_path / "deg.csv"
    deg.write_text("time;angle\n" + "\n".join(
        f"{t};{np.rad2deg(c)}" for t, c in zip(delta80.t[:300], delta80.chi[:300])))
    rec = rockid.load_record(deg, time_col="time", angle_col="angle", degrees=True)
    assert np.allclose(rec.chi, delta80.chi[:300], atol=1e-9)


def test_missing_column_names_the_columns(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("time,roll\n0,0.1\n0.01,0.2\n")
    with pytest.raises(RecordError, match=r"column 't' not found.*time, roll.*--time-col"):
        rockid.load_record(path)


def test_non_numeric_cell(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("t,chi\n0,0.1\n0.01,abc\n")
    with pytest.raises(RecordError, match="row 2.*'abc'"):
        rockid.load_record(path)


def test_no_header(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("0,0.1\n0.01,0.2\n")
    with pytest.raises(RecordError, match="no header"):
        rockid.load_record(path)


def test_missing_file():
    with pytest.raises(RecordError, match="no such file"):
        rockid.load_record("/nonexistent/run.csv")
