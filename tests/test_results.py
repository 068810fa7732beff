import json
import math

import numpy as np

from rdmemory.results import strict_json, write_json


def test_write_json_writes_strict_json_with_null_for_missing_metrics(tmp_path):
    value = {"f1": float("nan"), "n": np.int64(3), "scores": np.array([0.5, np.inf]), 4: (np.float32(0.25), True),
             "ok": np.bool_(True)}
    path = write_json(tmp_path / "r.json", value)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))  # strict parse
    assert back == {"f1": None, "n": 3, "scores": [0.5, None], "4": [0.25, True], "ok": True}


def test_strict_json_keeps_finite_values():
    assert strict_json({"a": [1, 2.5, "x", None]}) == {"a": [1, 2.5, "x", None]}
    assert math.isclose(strict_json(np.float64(0.1)), 0.1)
