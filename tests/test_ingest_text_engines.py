"""The delimited-text fast path (pyarrow's CSV reader) against pandas' C parser, the reference.

flexid reads a text recording with pyarrow where that is safe and with pandas otherwise
(flexid.ingest.text). The fast path must give pandas' doubles bit for bit wherever it answers, and
decline (None) every file whose reading needs pandas' rules: a gap, a bad cell, a ragged row, a
quoted line break, a byte that is not UTF-8. Both parsers round correctly, so equality is exact
(no tolerance): a value that differs in its last bit is a parser that does not.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexid.ingest import text
from flexid.settings.ingest import Recording


def _rec(channels: dict) -> Recording:
    return Recording.model_validate({"path": "x.csv", "sample_time": 0.001, "channels": channels})


def _both(path: Path, width: int, cols: list[int], header: bool, delimiter: str = "comma", first_lineno: int = 1):
    rec = _rec({f"c{c}": {"column": c} for c in cols})
    fast = text._arrow_columns(path, delimiter, header, width, cols, first_lineno)
    reference = text._pandas_columns(path, rec, delimiter, header, width, None, cols, None, first_lineno)
    return fast, reference


def _write(tmp_path: Path, body: bytes, name: str = "r.csv") -> Path:
    path = tmp_path / name
    path.write_bytes(body)
    return path


def _assert_same(fast, reference) -> None:
    assert fast is not None, "the fast path declined a file it reads"
    (fc, fn), (rc, rn) = fast, reference
    assert fn == rn
    assert fc.keys() == rc.keys()
    for c in rc:
        assert fc[c].dtype == np.float64 and fc[c].flags.writeable
        np.testing.assert_array_equal(fc[c].view(np.int64), rc[c].view(np.int64))  # the bits, -0.0 and inf included


def test_random_doubles_in_every_notation_read_bit_for_bit_as_pandas_reads_them(tmp_path):
    """10⁵ rows of doubles spread over 600 decades, written as repr (17 digits), %.6e, %g, '+' signs, a leading
    '.', a trailing '.', E exponents; 2 MB, so the reader's blocks split the file (pyarrow's are 1 MB)."""
    rng = np.random.default_rng(1)
    n = 100_000
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    forms = [repr, lambda v: f"{v:.6e}", lambda v: f"{v:g}", lambda v: f"{v:+.17g}", lambda v: f"{v:.3E}"]
    lines = ["t,a,b,label"]
    for k in range(n):
        a = forms[k % len(forms)](float(x[k]))
        b = [".5", "5.", "-0", "inf", "-Infinity", "1e400", "4.9e-325", "0001"][k % 8] if k % 3 == 0 else repr(float(-x[k]))
        lines.append(f"{k * 1e-3!r},{a},{b},run {k % 7}")
    path = _write(tmp_path, ("\n".join(lines) + "\n").encode())
    _assert_same(*_both(path, 4, [0, 1, 2], header=True))


@pytest.mark.parametrize("body, first_lineno, header", [
    (b"\xef\xbb\xbft,u\r\n0,1\r\n0.001,2\r\n", 1, True),  # Excel's "CSV UTF-8": BOM and CR LF
    (b"t,u\r0,1\r0.001,2\r", 1, True),  # classic Mac OS: lone CR
    (b"\n\n\nt,u\n0,1\n\n0.001,2\n", 4, True),  # blank lines before the header and between rows
    (b"0,1\n0.001,2", 1, False),  # no header, no line end at the end
    (b'"t","u"\n"0","1"\n"0.001"," 2 "\n', 1, True),  # quoted names and numbers, blanks inside the quotes
    (b"t,u\n 0 , 1\n0.001,2\n", 1, True),  # blanks around numbers
])
def test_line_ends_byte_order_mark_blank_lines_and_quotes_read_as_pandas_reads_them(tmp_path, body, first_lineno, header):
    _assert_same(*_both(_write(tmp_path, body), 2, [0, 1], header, first_lineno=first_lineno))


@pytest.mark.parametrize("delimiter, sep", [("tab", "\t"), ("semicolon", ";")])
def test_tab_and_semicolon_files_read_as_pandas_reads_them(tmp_path, delimiter, sep):
    body = sep.join(["t", "u", "note"]) + "\n" + "\n".join(sep.join([repr(k * 1e-3), repr(k * 0.1), "a b"])
                                                           for k in range(1000)) + "\n"
    _assert_same(*_both(_write(tmp_path, body.encode()), 3, [0, 1], True, delimiter))


@pytest.mark.parametrize("row", [
    b"0.002,",  # an empty cell: a gap (pandas: NaN)
    b"0.002,nan",  # a gap written out
    b"0.002,NA",
    b"0.002,NAN",  # pyarrow reads it as NaN, pandas refuses it: a bad cell
    b"0.002,abc",
    b"0.002,1,5",  # a row too long: ragged
    b"0.002",  # a row too short: ragged (pandas fills it with NaN, which flexid then names)
    b'0.002,"1\n"',  # a line break inside quotes
    b"0.002,0,5",
    b" ",  # a line of blanks (pandas: a row of gaps)
    b"0.002,1,",  # a trailing delimiter (an extra empty field)
    b"0.002,1\x00",  # a NUL byte
    b"0.002,1,5\n0.003,\xff\xfe",  # a byte that is not UTF-8
    b"0.002,1e5.3",
])
def test_the_fast_path_declines_what_only_pandas_rules_read_or_name(tmp_path, row):
    """Each of these is read by pandas' path: its values (a gap filled later), or its error message naming the line."""
    path = _write(tmp_path, b"t,u\n0,1\n0.001,2\n" + row + b"\n0.004,3\n")
    assert text._arrow_columns(path, "comma", True, 2, [0, 1], 1) is None


def test_a_column_not_read_may_hold_text_but_must_be_utf8(tmp_path):
    """pandas reads every column (a byte that is not UTF-8 anywhere is its error); the fast path too."""
    good = _write(tmp_path, "t,u,note\n0,1,é\n0.001,2,ok\n".encode(), "good.csv")
    _assert_same(*_both(good, 3, [0, 1], True))
    bad = _write(tmp_path, b"t,u,note\n0,1,\xe9\n0.001,2,ok\n", "bad.csv")
    assert text._arrow_columns(bad, "comma", True, 3, [0, 1], 1) is None
