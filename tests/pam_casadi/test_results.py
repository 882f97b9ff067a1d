import json
from dataclasses import dataclass

import numpy as np
import pytest

from pam_casadi.errors import PamError
from pam_casadi.results import JsonResult, data_frame, jsonable


@dataclass
class _Result(JsonResult):
    values: np.ndarray

    def to_dict(self):
        return {"values": self.values, "n": np.int64(len(self.values)), "ok": np.bool_(True)}


def test_jsonable_turns_numpy_into_plain_types():
    got = jsonable({"a": np.array([1.0, np.nan, np.inf]), 2: (np.float32(0.5), np.int8(3))})
    assert got == {"a": [1.0, None, None], "2": [0.5, 3]}
    assert type(got["2"][1]) is int


def test_to_json_returns_text_and_writes_without_overwriting(tmp_path):
    r = _Result(np.array([1.5, np.nan]))
    text = r.to_json(indent=None)
    assert json.loads(text) == {"values": [1.5, None], "n": 2, "ok": True}
    path = tmp_path / "r.json"
    assert r.to_json(path) == path.read_text().rstrip("\n")
    with pytest.raises(PamError, match="not overwritten"):
        r.to_json(path)
    _Result(np.array([2.0])).to_json(path, force=True)
    assert json.loads(path.read_text())["values"] == [2.0]


def test_data_frame_keeps_column_order():
    pandas = pytest.importorskip("pandas")
    df = data_frame({"b": [1, 2], "a": np.array([0.5, 0.25])})
    assert isinstance(df, pandas.DataFrame) and list(df.columns) == ["b", "a"]
    assert df["a"].tolist() == [0.5, 0.25]


def test_a_trace_follows_the_convention():
    pytest.importorskip("pandas")
    from pam_casadi import experiments
    from pam_casadi.simulate import Simulator
    schedule, _ = experiments.exhaust_pulse(0.1)
    tr = Simulator("cvodes", dt_out=0.05).simulate(schedule, 0.5)
    frame = tr.to_frame()
    assert list(frame.columns[:3]) == ["t_s", "valve1", "valve2"] and len(frame) == 11
    np.testing.assert_array_equal(frame["theta_deg"].to_numpy(), tr.y["theta_deg"])
    d = json.loads(tr.to_json())
    assert d["p2_kpa"] == pytest.approx(tr.y["p2_kpa"].tolist())
