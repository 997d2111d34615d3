"""schema.to_plain: one rule for JSON data (enums by value, dataclasses as mappings, paths as text)."""

from __future__ import annotations

import enum
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from schema import to_plain


class Mode(enum.Enum):
    FLYING = "FLYING"
    CUT = "cut"


@dataclass(frozen=True)
class Part:
    mode: Mode = Mode.CUT
    where: Path = Path("/tmp/x")
    span: tuple[float, float] = (1.0, 2.0)


def test_enums_are_written_as_their_values_and_containers_as_lists_and_mappings():
    data = {"part": Part(), "modes": [Mode.FLYING], "tags": frozenset({"a"}), 3: None}
    assert to_plain(data) == {"part": {"mode": "cut", "where": "/tmp/x", "span": [1.0, 2.0]},
                              "modes": ["FLYING"], "tags": ["a"], 3: None}


def test_numpy_arrays_and_scalars_become_numbers():
    plain = to_plain({"a": np.arange(3.0), "b": np.float32(0.5), "c": np.int64(4), "d": np.bool_(True)})
    assert json.dumps(plain) == '{"a": [0.0, 1.0, 2.0], "b": 0.5, "c": 4, "d": true}'


def test_what_has_no_json_form_is_left_for_json_to_refuse():
    thing = object()
    assert to_plain([thing])[0] is thing
    with pytest.raises(TypeError, match="object"):
        json.dumps(to_plain({"bad": thing}))
