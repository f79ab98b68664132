"""The CSV stream's text: repr-exact floats, the same characters with and without pyarrow (fast tier)."""

import numpy as np
import pytest

from cosim import observers
from cosim.observers import CSVObserver, _csv_lines, csv_block

#: every notation repr switches between, its edges, signed zeros, NaN, inf, subnormals, integral values
SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, 0.1, 1e-5, 3.5e-05, 0.0001, -0.0001, 0.00012, 9.999999999999999e-05,
           1e-4 * (1 - 2**-52), 1e-4 * (1 + 2**-52), 0.00010000000000000002, 1e-7, 1.2e-7, 100.0, 123456789.125,
           9999999999.999998, 1e10, 1e10 * (1 - 2**-52), 999999999999999.9, 1e15, 1e16, 1.5e16, 9999999999999998.0,
           2.0**53, 2.0**53 + 2, 1e17, 1e22, 12345678901234567890.0, 5e-324, -5e-324, 2.2250738585072014e-308,
           1.7976931348623157e308, float("nan"), -float("nan"), float("inf"), -float("inf"), 128819.17525658739]


def _blocks() -> list[np.ndarray]:
    rng = np.random.default_rng(25)
    bits = rng.integers(0, 2**64, size=(1000, 40), dtype=np.uint64).view(np.float64)  # any double
    wide = rng.uniform(-1, 1, size=(2000, 40)) * 10.0 ** rng.uniform(-6, 12, size=(2000, 40))
    rounded = np.round(rng.normal(size=(1000, 40)) * 10.0 ** rng.integers(-8, 18, size=(1000, 40)), 6)
    special = np.resize(np.array(SPECIAL), (3, 40))
    return [bits, wide, rounded, special]


@pytest.mark.parametrize("block", _blocks(), ids=["bits", "wide", "rounded", "special"])
def test_block_text_is_repr(block):
    times, values = block[:, 0], block[:, 1:]
    expected = _csv_lines(times.tolist(), values.tolist())
    assert csv_block(times, values) == expected
    assert expected.splitlines()[0] == ",".join(repr(float(v)) for v in block[0])  # _csv_lines is repr


def test_without_pyarrow_the_same_text(monkeypatch):
    block = _blocks()[3]
    monkeypatch.setattr(observers, "_PYARROW", [None])
    assert csv_block(block[:, 0], block[:, 1:]) == _csv_lines(block[:, 0].tolist(), block[:, 1:].tolist())


def test_stream_of_blocks_reads_back_exactly(tmp_path):
    """What CSVObserver streams from the kernel's blocks: a header, then one repr line per row."""
    rng = np.random.default_rng(3)
    values = rng.normal(size=(600, 5)) * 10.0 ** rng.integers(-7, 7, size=(600, 5))
    values[7, 2] = 0.0
    times = np.arange(600) * 1e-3
    obs = CSVObserver(tmp_path / "r.csv")
    obs.start(list("abcde"), 600)
    obs.record(0, float(times[0]), values[0])
    for i in range(1, 600, 256):
        obs.record_block(np.arange(i, min(i + 256, 600)), times[i:i + 256], values[i:i + 256])
    obs.finish()
    text = (tmp_path / "r.csv").read_text()
    assert text == "time,a,b,c,d,e\n" + _csv_lines(times.tolist(), values.tolist())


def test_block_text_and_rows_import_no_pandas():
    """A supervised child streams its CSV and returns Rows without pandas (~0.4 s of its start)."""
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from cosim.observers import Rows, csv_block\n"
            "import cosim.execution\n"
            "csv_block(np.arange(3.0), np.array([[0.5, 1e-9], [2.0, float('nan')], [-0.0, 3.25]]))\n"
            "import pickle; pickle.dumps(Rows(np.zeros((2, 2)), ['time', 'x']))\n"
            "assert 'pandas' not in sys.modules, 'pandas imported'\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_rows_unpickle_into_the_dataframe():
    import pickle

    import pandas as pd

    data = np.arange(12.0).reshape(4, 3)
    frame = pickle.loads(pickle.dumps(observers.Rows(data, ["time", "a.x", "b.y"])))
    assert isinstance(frame, pd.DataFrame) and list(frame.columns) == ["time", "a.x", "b.y"]
    np.testing.assert_array_equal(frame.to_numpy(), data)
