"""The one settings path: every key of every registered table is documented, ranged and checked."""

import dataclasses
import math

import pytest

from pipeline.chains import registered
from pipeline.rig_docs import main as rig_docs
from pipeline.settings import SettingsError, fields, key, parse_table, settings_record, state_record

ALL = [(spec.name, sub, cls) for spec in registered() for sub, classes in spec.settings.items()
       for cls in classes]


def test_docs_rig_md_is_generated_from_the_types():
    assert rig_docs(["--check"]) == 0


@pytest.mark.parametrize("chain, table, cls", ALL, ids=[c.__name__ for _, _, c in ALL])
def test_every_key_has_a_doc_and_every_number_a_range_on_both_sides(chain, table, cls):
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    for f, tp, spec in fields(cls):
        assert spec.doc, f"{cls.__name__}.{f.name} has no doc"
        if any(t in str(tp) for t in ("float", "int")):
            assert spec.ge is not None or spec.gt is not None, f"{cls.__name__}.{f.name}: no lower bound"
            assert spec.le is not None or spec.lt is not None, f"{cls.__name__}.{f.name}: no upper bound"


def test_keys_of_one_table_are_claimed_once():
    for spec in registered():
        for sub, classes in spec.settings.items():
            names = [f.name for cls in classes for f, _, _ in fields(cls)]
            assert len(names) == len(set(names)), (spec.name, sub)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Demo:
    """A demo."""
    rate_hz: float = key(10.0, "a rate", "Hz", gt=0.0, le=100.0)
    count: int = key(3, "a count", ge=1, le=9)
    name: str | None = key(None, "a name")
    pair: tuple[float, ...] = key((1.0, 2.0), "two values", length=2, ge=0.0, le=5.0)
    mode: str = key("fast", "a mode", choices=("fast", "slow"))


@pytest.mark.parametrize("table, message", [
    ({"rate": 1.0}, "t.rate: unknown key (did you mean rate_hz?)"),
    ({"zzz": 1.0}, "t.zzz: unknown key (valid keys: count, mode, name, pair, rate_hz)"),
    ({"rate_hz": "fast"}, "t.rate_hz: expected a finite number > 0, ≤ 100, got 'fast'"),
    ({"rate_hz": math.nan}, "t.rate_hz: expected a finite number"),
    ({"rate_hz": 0}, "t.rate_hz: 0 is out of range (expected > 0, ≤ 100)"),
    ({"count": 2.5}, "t.count: expected an integer ≥ 1, ≤ 9, got 2.5"),
    ({"count": True}, "t.count: expected an integer"),
    ({"pair": [1.0]}, "t.pair: expected 2 values, got 1"),
    ({"pair": [1.0, 9.0]}, "t.pair[1]: 9.0 is out of range"),
    ({"name": ""}, "t.name: expected a non-empty string"),
    ({"a\nb": 1}, 't."a\\nb": unknown key'),
    ({"mode": "quick"}, "t.mode: 'quick' is not one of fast, slow"),
])
def test_the_validator_names_the_key(table, message):
    with pytest.raises(SettingsError) as e:
        parse_table(table, "t", [Demo])
    assert message in str(e.value) and "\n" not in str(e.value)


def test_defaults_and_values():
    (d,) = parse_table({"count": 4, "pair": [0, 5]}, "t", [Demo])
    assert d == Demo(count=4, pair=(0.0, 5.0)) and d.rate_hz == 10.0 and isinstance(d.pair[0], float)


def test_records_are_named_and_complete():
    import numpy as np
    dt = np.dtype([("gain", np.float64), ("n", np.int64)])
    with pytest.raises(TypeError, match="lacks"):
        settings_record(dt, gain=1.0)
    with pytest.raises(TypeError, match="no field"):
        state_record(dt, gian=1.0)
    r = state_record(dt, n=3)
    assert r["n"] == 3 and r["gain"] == 0.0
