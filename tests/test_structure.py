"""House rules checked on the whole code: kernels take at most eight arguments (inputs, one
settings record, one state record, work arrays), and no module outside tests/ is over 400 lines."""

import importlib
import pkgutil
from pathlib import Path

import pipeline
import stages

ROOT = Path(__file__).resolve().parents[1]
MAX_KERNEL_ARGS = 8
MAX_LINES = 400


def _modules(package) -> list:
    return [importlib.import_module(m.name) for m in
            pkgutil.walk_packages(package.__path__, package.__name__ + ".")
            if not m.name.endswith("__main__")]


def test_kernels_take_at_most_eight_arguments():
    from numba.core.registry import CPUDispatcher

    kernels = {f"{m.__name__}.{name}": f.py_func.__code__.co_argcount
               for m in _modules(stages) + _modules(pipeline)
               for name, f in vars(m).items() if isinstance(f, CPUDispatcher) and f.__module__ == m.__name__}
    assert len(kernels) > 40
    assert {k: n for k, n in kernels.items() if n > MAX_KERNEL_ARGS} == {}


def test_no_module_outside_tests_is_over_400_lines():
    files = [p for d in ("pipeline", "stages", "benchmarks") for p in (ROOT / d).rglob("*.py")]
    long = {str(p.relative_to(ROOT)): n for p in files
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}


def test_record_fields_do_not_shadow_numpy_attributes():
    """Kernels read a state or settings record's fields by attribute (``st.total``): a field named
    like an ``np.record`` attribute (``sum``, ``mean``, ``size`` ...) reads as that attribute once
    numba's JIT is off (the pure-Python benchmark, a debugger), not as the field."""
    import numpy as np

    taken = set(dir(np.record))
    records = {f"{m.__name__}.{name}": dt for m in _modules(stages) + _modules(pipeline)
               for name, dt in vars(m).items() if isinstance(dt, np.dtype) and dt.type is np.record}
    assert len(records) > 20
    assert {k: sorted(set(dt.names) & taken) for k, dt in records.items() if set(dt.names) & taken} == {}
