"""rotorscope export: tidy tables with units in the column names, a row per sample or passage."""

import numpy as np
import pyarrow.csv as pcsv
import pyarrow.parquet as pq
import pytest

from pipeline.cli import main
from pipeline.export import dataframes, tables
from pipeline.testing import write_recording

T0 = 1_700_000_000_000_000_000


@pytest.fixture
def results(tmp_path):
    n = 2500
    x = np.arange(n, dtype=np.float64)
    path = tmp_path / "r.results.mcap"
    write_recording(path, {"/torque/speed": (1000.0, x * 2.0, "rad/s"),
                           "/torque/torque": (1000.0, x * 3.0, "N*m"),
                           "/torque/twist": (1000.0, x * 1e-4, "rad"),
                           "/torque/tracker/gearbox/nu": (1000.0, x[:10], "Hz")},
                    message_len=300, t0_ns=T0,
                    passages={"/clearance/ecs1/passages": {
                        "t_ns": [T0 + 5, T0 + 1005], "blade": [0, 1], "revolution": [3, 3],
                        "code_blade": [10.0, 11.0], "code_gap": [20.0, 22.0],
                        "delta_code": [10.0, 11.0], "clearance_mm": [0.9, 1.1]}})
    return path


def test_one_table_per_grid_and_per_passage_topic(results):
    t = tables(results)
    assert set(t) == {"torque_1000Hz", "clearance_ecs1_passages"}   # intermediates left out
    g = t["torque_1000Hz"]
    assert g.column_names == ["t_s", "t_ns", "speed [rad/s]", "torque [N*m]", "twist [rad]"]
    assert g.num_rows == 2500
    assert np.array_equal(g["torque [N*m]"].to_numpy(), np.arange(2500) * 3.0)
    assert np.allclose(g["t_s"].to_numpy(), np.arange(2500) / 1000.0)
    assert g["t_ns"].to_numpy()[1] == T0 + 1_000_000
    p = t["clearance_ecs1_passages"]
    assert p.column_names[:4] == ["t_s", "t_ns", "blade", "revolution"]
    assert "clearance [mm]" in p.column_names and "code_gap [code]" in p.column_names
    assert p["clearance [mm]"].to_pylist() == [0.9, 1.1] and p["t_s"].to_pylist() == [5e-9, 1.005e-6]


def test_the_command_writes_csv_and_parquet(results, tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["export", str(results), "--out-dir", str(out)]) == 0
    csv = pcsv.read_csv(out / "torque_1000Hz.csv")
    assert csv.num_rows == 2500 and csv.column_names[2] == "speed [rad/s]"
    assert main(["export", str(results), "--out-dir", str(out), "--format", "parquet", "--all"]) == 0
    assert pq.read_table(out / "clearance_ecs1_passages.parquet").num_rows == 2
    grids = sorted(p.name for p in out.glob("*.parquet"))
    assert len(grids) == 3           # the 10-sample intermediate is a grid of its own
    assert "rows" in capsys.readouterr().err


def test_a_pattern_that_matches_nothing_is_an_error(results, capsys):
    assert main(["export", str(results), "--topics", "/torque/torqe"]) == 2
    assert "no topic matches /torque/torqe" in capsys.readouterr().err


def test_dataframes(results):
    import pandas as pd
    d = dataframes(results, ["/torque/*"])
    assert isinstance(d["torque_1000Hz"], pd.DataFrame) and len(d["torque_1000Hz"]) == 2500
