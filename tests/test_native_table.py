"""fmus/native/ec_table.c against components/tables.py: the same doubles, the same refusals.

Every case reads one file with both readers: the C one must give the Python one's columns bit
for bit, or its ValueError text exactly (the file and, for a bad value, the line).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from components.tables import read_table
from native_lib import native_library, wine

FIRST = ("t", "v")
ALLOWED = ("v", "C_hx", "C_hy", "e_1")


class Table(ctypes.Structure):
    _fields_ = [("n_rows", ctypes.c_size_t), ("n_cols", ctypes.c_size_t),
                ("names", ctypes.POINTER(ctypes.c_char_p)), ("values", ctypes.POINTER(ctypes.c_double))]


@pytest.fixture(params=["pandas", "line by line"])
def reader(request, monkeypatch) -> str:
    """Both ways read_table reads plain lines: pandas' parser at once, or line by line (no pandas)."""
    from components import tables

    if request.param == "pandas":
        monkeypatch.setattr(tables, "PANDAS_BYTES", 0)  # small tables too
    else:
        monkeypatch.setitem(sys.modules, "pandas", None)  # any 'import pandas' now fails
    return request.param


@pytest.fixture(scope="module")
def lib() -> ctypes.CDLL:
    lib = native_library(["ec_table.c", "ec_repr.c"])
    lib.ec_table_read.restype = ctypes.c_int
    lib.ec_table_read.argtypes = [ctypes.c_char_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                  ctypes.POINTER(Table), ctypes.c_char_p, ctypes.c_size_t]
    lib.ec_table_free.argtypes = [ctypes.POINTER(Table)]
    lib.ec_check_table_file.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, ctypes.c_size_t]
    return lib


def _names(names) -> ctypes.Array:
    return (ctypes.c_char_p * (len(names) + 1))(*[n.encode() for n in names], None)


def c_read(lib, path: str, first=FIRST, allowed=ALLOWED, required=()):
    """The C reader's answer: ``(first, x, columns)`` as read_table's, or the message."""
    table, message = Table(), ctypes.create_string_buffer(4096)
    keep = [_names(first), _names(allowed), _names(required)]
    status = lib.ec_table_read(path.encode(), *[ctypes.cast(k, ctypes.c_void_p) for k in keep],
                               ctypes.byref(table), message, len(message))
    if status != 0:
        return message.value.decode()
    try:
        n, m = table.n_rows, table.n_cols
        names = [table.names[j].decode() for j in range(m)]
        values = np.ctypeslib.as_array(table.values, shape=(m * n,)).copy().reshape(m, n) if n else np.zeros((m, 0))
        return names[0], values[0], {c: values[j] for j, c in enumerate(names) if j > 0}
    finally:
        lib.ec_table_free(ctypes.byref(table))


def py_read(path: str, first=FIRST, allowed=ALLOWED, required=()):
    try:
        return read_table(path, first, allowed, required)
    except ValueError as exc:
        return str(exc)


def assert_same(lib, path: Path, **lists) -> object:
    """Both readers on ``path``: equal bits, or equal messages. Returns the Python answer."""
    want, got = py_read(str(path), **lists), c_read(lib, str(path), **lists)
    if isinstance(want, str):
        assert got == want
        return want
    assert not isinstance(got, str), got
    assert got[0] == want[0] and list(got[2]) == list(want[2])
    for a, b in zip([got[1], *got[2].values()], [want[1], *want[2].values()]):
        assert a.tobytes() == b.tobytes()
    return want


def _write(tmp_path: Path, data: bytes | str, name: str = "table.csv") -> Path:
    path = tmp_path / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


@pytest.mark.parametrize("text", [
    "t,v\n0,0\n1,2\n3,2\n4,0\n",
    "t,v\r\n0,0\r\n1,2.5\r\n",                  # CRLF
    "\ufefft,v\n0,0\n1,2\n",                    # UTF-8 byte-order mark
    "t,v\n0,0\n1,2",                            # no newline at the end
    "\n\n  \nt , v\n\n0, 0\n \t\n1 ,\t2\n\n",   # blank lines, spaces and tabs
    '"t","v"\n"0","1.5"\n',                     # quoted fields
    "v,C_hx,C_hy\n-1.5,+.5,1.\n2e3,-1E-3,0\n",  # number forms
    "t,v\n",                                    # header only
    "t\n0\n1\n",                                # the first column alone
])
def test_good_tables_read_the_same(lib, reader, tmp_path, text):
    assert not isinstance(assert_same(lib, _write(tmp_path, text)), str)


@pytest.mark.parametrize("data, words", [
    ("", "no header line"),
    ("\n \n\t\r\n", "no header line"),
    ("time,v\n0,1\n", "first column must be one of ['t', 'v'], got ['time']"),
    ("t,C_x,speed\n0,1,2\n", "unknown column(s) ['C_x', 'speed']"),
    ("t,v,v\n0,1,2\n", "column 'v' appears twice"),
    ("t,v\n0,1\n1,abc\n", "line 3, column 'v': 'abc' is not a finite number"),
    ("t,v\n\n0,1\n\n1,\n", "line 5, column 'v': '' is not a finite number"),
    ("t,v\n0,1\n1,2,\n", "line 3: 3 fields, the header has 2"),
    ("t,v\n0\n", "line 2: 1 fields"),
    ("t,v\n0,1e999\n", "'1e999' is not a finite number"),
    ("t,v\n0,inf\n", "'inf' is not a finite number"),
    ("t,v\n0,nan\n", "'nan' is not a finite number"),
    ("t,v\n0,0x10\n", "'0x10'"),
    ("t,v\n0,1_0\n", "'1_0'"),
    ("t,v\n0,1.5.\n", "'1.5.'"),
    ("t,v\n0,1e\n", "'1e'"),
    ("t,v\n0,'1'\n", "\"'1'\""),
    ("t,v\n0,\\\n", "'\\\\'"),
    (b"t,v\n0,1\x00\n", "'1\\\\x00'"),
    (b"t,v\n0,\xc3\xa9\x01\n", "'\\\\xc3\\\\xa9\\x01'"),
    (b"t\xff,v\n0,1\n", "got ['t\\\\xff']"),
    ("t,v\n0," + "1" * 100 + "x\n", "'" + "1" * 40 + "'... is not a finite number"),
    ("t,v\r0,1\r", "unknown column(s) ['v\\r0', '1']"),  # old Mac line ends: one line
])
def test_bad_tables_give_the_same_message(lib, reader, tmp_path, data, words):
    message = assert_same(lib, _write(tmp_path, data, "bad table.csv"))
    assert isinstance(message, str) and words in message, message
    assert message.startswith(str(tmp_path / "bad table.csv") + ": ")


def test_required_and_missing_files(lib, tmp_path):
    path = _write(tmp_path, "t\n0\n")
    message = assert_same(lib, path, first=("t",), allowed=("v",), required=("v",))
    assert message == f"{path}: missing column 'v' (have ['t'])"
    assert assert_same(lib, tmp_path / "nope.csv") == f"{tmp_path / 'nope.csv'}: file not found"
    assert assert_same(lib, tmp_path) == f"{tmp_path}: not a regular file"
    assert "cannot read (Not a directory)" in assert_same(lib, path / "x.csv")
    if os.geteuid() != 0:  # root reads anything
        locked = _write(tmp_path, "t\n0\n", "locked.csv")
        locked.chmod(0)
        assert "cannot read (Permission denied)" in assert_same(lib, locked)


def _numbers(rng: np.random.Generator, n: int) -> list[str]:
    """Decimal texts of doubles of every magnitude, in the forms tables are written in."""
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-320, 309, n)
    x[: n // 10] = rng.uniform(0, 30, n // 10)
    texts = []
    for k, value in enumerate(x):
        form = k % 6
        if form == 0:
            texts.append(repr(float(value)))
        elif form == 1:
            texts.append(f"{value:.17g}")
        elif form == 2:
            texts.append(f"{value:.{int(rng.integers(1, 25))}e}")
        elif form == 3:  # halfway-looking and long digit strings (where sloppy parsers round wrong)
            texts.append(f"{value:.40e}".replace("e", "5e", 1) if np.isfinite(value) else "0")
        elif form == 4:
            texts.append(f"{abs(value) % 1e6:.{int(rng.integers(0, 30))}f}")
        else:
            texts.append(str(int(rng.integers(-2**62, 2**62))) + "." + "0" * int(rng.integers(0, 3)))
    return [t for t in texts if t not in ("inf", "-inf", "nan")]


def test_numbers_read_to_the_same_bits(lib, reader, tmp_path, monkeypatch):
    from components import tables

    answers = []
    plain = tables._plain_numbers
    monkeypatch.setattr(tables, "_plain_numbers", lambda *a: answers.append(plain(*a)) or answers[-1])
    rng = np.random.default_rng(2026)
    texts = _numbers(rng, 6000)
    rows = ["t,v,C_hx"] + [f"{i},{a}, {b}" for i, (a, b) in enumerate(zip(texts[::2], texts[1::2]))]
    want = assert_same(lib, _write(tmp_path, "\n".join(rows) + "\n"))
    assert len(want[1]) == len(texts) // 2
    assert (answers[-1] is not None) == (reader == "pandas")  # pandas read it at once, or it was not there
    # long mantissas and exponents: float() reads them exactly rounded, so must strtod
    edge = ["0." + "0" * 400 + "1", "1" * 400, "9" * 30 + "e-330", "2.4703282292062327e-324",
            "2.4703282292062328e-324", "1.7976931348623157e308", "4.9406564584124654e-324", "-0", "0e99999999999"]
    assert_same(lib, _write(tmp_path, "t\n" + "\n".join(edge) + "\n"))


_ALPHABET = b"0123456789.,,,eE+-  \t\r\n\n\"tvx\x00\xff"


def test_random_bytes_give_the_same_answer(lib, reader, tmp_path):
    """Fuzz: short random files over the bytes that matter; the answers agree on every one."""
    rng = np.random.default_rng(7)
    kinds = set()
    for k in range(400):
        body = bytes(rng.choice(list(_ALPHABET), int(rng.integers(0, 40))))
        head = [b"t,v\n", b"v,C_hx\n", b"", b"t\n"][k % 4]
        answer = assert_same(lib, _write(tmp_path, head + body, f"f{k}.csv"))
        kinds.add(answer.split(": ", 1)[1].split(" ")[0] if isinstance(answer, str) else "ok")
    assert "ok" in kinds and "line" in kinds  # both readings and refusals were exercised


def test_huge_line_and_many_rows(lib, tmp_path):
    path = _write(tmp_path, b"t,v\n0," + b"1" * 5_000_000 + b"\n")
    assert assert_same(lib, path).endswith("... is not a finite number")
    rows = "t,v\n" + "".join(f"{i},{i * 0.001!r}\n" for i in range(20_000))
    assert len(assert_same(lib, _write(tmp_path, rows))[1]) == 20_000


def test_table_file_size_bound(lib, tmp_path, monkeypatch):
    from fmus import _runtime

    path = _write(tmp_path, "t\n0\n", "it's big.csv")
    message = ctypes.create_string_buffer(2048)
    assert lib.ec_check_table_file(str(path).encode(), b"profile_file", message, len(message)) == 0
    assert lib.ec_check_table_file(b"/nonexistent", b"profile_file", message, len(message)) == 0
    with open(path, "r+b") as stream:
        stream.truncate(_runtime.MAX_TABLE_BYTES + 1)  # sparse: no 64 MiB written
    assert lib.ec_check_table_file(str(path).encode(), b"profile_file", message, len(message)) == -1
    with pytest.raises(_runtime.StepError) as info:
        _runtime.check_table_file(str(path), "profile_file")
    assert message.value.decode() == str(info.value)


@pytest.mark.slow
def test_a_host_locale_with_a_decimal_comma_reads_the_same(lib, tmp_path):
    """A host that called setlocale (decimal comma) must not change the numbers or the messages."""
    import subprocess

    if shutil.which("localedef") is None:
        pytest.skip("localedef is needed to make a de_DE locale")
    made = subprocess.run(["localedef", "-i", "de_DE", "-f", "UTF-8", str(tmp_path / "de_DE.UTF-8")],
                          capture_output=True)
    if not (tmp_path / "de_DE.UTF-8").is_dir():
        pytest.skip(f"no de_DE locale: {made.stderr.decode()[-200:]}")
    table = _write(tmp_path, "t,v\n0,1.5\n0.25,-2.125e-3\n1,1e-400\n")
    bad = _write(tmp_path, "t,v\n0,1.5\n1,2,5\n", "bad.csv")
    script = f"""
import ctypes, locale, sys
sys.path[:0] = [{str(Path(__file__).parent)!r}, {str(Path(__file__).parents[1])!r}]
from test_native_table import c_read, lib
library = lib.__wrapped__()
assert locale.setlocale(locale.LC_ALL, "de_DE.UTF-8")
ctypes.CDLL(None).setlocale(6, b"de_DE.UTF-8")  # LC_ALL of the C library itself
first, x, cols = c_read(library, {str(table)!r})
print(repr(list(x)), repr(list(cols["v"])))
print(c_read(library, {str(bad)!r}))
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            env={**os.environ, "LOCPATH": str(tmp_path)}, timeout=120)
    assert result.returncode == 0, result.stderr
    x, v = read_table(str(table), FIRST, ALLOWED)[1], read_table(str(table), FIRST, ALLOWED)[2]["v"]
    assert result.stdout.splitlines() == [f"{list(x)!r} {list(v)!r}", py_read(str(bad))]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("x86_64-w64-mingw32-gcc") is None or wine() is None,
                    reason="mingw-w64 and wine64 are needed (Debian: apt-get install gcc-mingw-w64-x86-64 wine64)")
def test_windows_build_reads_the_same_bits_from_a_non_ascii_path(tmp_path):
    """The win64 reader under wine: a UTF-8 path outside ASCII opens (wide file functions), the
    numbers are the Python's bits (the C runtime's strtod), a bad value names its line."""
    import subprocess

    native = Path(__file__).resolve().parents[1] / "fmus" / "native"
    probe = tmp_path / "probe.exe"
    subprocess.run(["x86_64-w64-mingw32-gcc", "-std=c99", "-O2", "-ffp-contract=off", "-static", "-I", str(native),
                    str(Path(__file__).parent / "c_fmu" / "ec_table_probe.c"), str(native / "ec_table.c"),
                    str(native / "ec_repr.c"), "-o", str(probe)], check=True, capture_output=True)
    folder = tmp_path / "Jürgen Ørsted ✓"
    folder.mkdir()
    texts = _numbers(np.random.default_rng(9), 400)
    good = _write(folder, "t,v\n" + "".join(f"{a},{b}\n" for a, b in zip(texts[::2], texts[1::2])), "good.csv")
    bad = _write(folder, "t,v\n0,1\n1,x\n", "bad.csv")
    prefix = Path(os.environ.get("ELEVCOSIM_WINEPREFIX") or Path.home() / ".cache" / "elevator-cosim" / "wine")
    env = {**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(prefix)}

    def run(path: Path) -> list[str]:
        windows = ("Z:" + str(path).replace("/", "\\")).encode().hex()
        out = subprocess.run([wine(), str(probe), windows], capture_output=True, env=env, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
        return out.stdout.decode("utf-8").splitlines()

    _, t, cols = read_table(str(good), ("t",), ("v",))
    assert run(good) == [f"{np.float64(x).view(np.uint64):016x}" for x in (*t, *cols["v"])]
    assert run(bad) == ["error: Z:" + str(bad).replace("/", "\\") + ": line 3, column 'v': 'x' is not a finite number"]
