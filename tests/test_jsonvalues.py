"""One JSON policy for summaries and reports: non-finite -> null, numpy -> Python."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hil.jsonvalues import json_clean


def test_non_finite_floats_become_null_and_the_result_is_strict_json() -> None:
    value = {"a": math.nan, "b": (1.5, math.inf, -math.inf), "c": {"d": np.float64(2.5)},
             "e": np.int64(7), "f": np.bool_(True), 3: "three", "g": None}
    clean = json_clean(value)
    assert clean == {"a": None, "b": [1.5, None, None], "c": {"d": 2.5}, "e": 7, "f": True,
                     "3": "three", "g": None}
    assert type(clean["e"]) is int and type(clean["c"]["d"]) is float
    json.dumps(clean, allow_nan=False)


def test_a_value_that_is_not_json_is_named() -> None:
    with pytest.raises(TypeError, match="PosixPath"):
        json_clean({"figure": Path("/tmp")})
