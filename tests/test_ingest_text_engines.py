"""The delimited-text fast path (pyarrow's CSV reader) against pandas' C parser, the reference.

flexid reads a plain text recording with pyarrow and any other with pandas (flexid.ingest.text).
The fast path must give pandas' doubles bit for bit wherever it answers, and decline (None) every
file whose reading needs pandas' rules: a gap, a bad cell, a ragged row, a quote, a blank, a byte
that is not UTF-8, lines before the data. Both parsers round correctly on the files it reads, so
equality is exact (no tolerance): a value that differs in its last bit is a parser that does not.
The declined cases include those a differential fuzz found (helper-64: ~190 000 generated files),
each with what pandas does there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexid.errors import DataError
from flexid.ingest import text
from flexid.settings.ingest import Recording


def _rec(cols) -> Recording:
    return Recording.model_validate({"path": "x.csv", "sample_time": 0.001,
                                     "channels": {f"c{c}": {"column": c} for c in cols}})


def _pandas(path: Path, width: int, cols: list[int], header: bool, delimiter: str = "comma", first_lineno: int = 1):
    return text._pandas_columns(path, _rec(cols), delimiter, header, width, None, cols, None, first_lineno)


def _both(path: Path, width: int, cols: list[int], header: bool, delimiter: str = "comma", first_lineno: int = 1):
    fast = text._arrow_columns(path, delimiter, header, width, cols, first_lineno)
    return fast, _pandas(path, width, cols, header, delimiter, first_lineno)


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
    '.', a trailing '.', E exponents, infinities; 2 MB, so the reader's blocks split the file (pyarrow's are 1 MB)."""
    rng = np.random.default_rng(1)
    n = 100_000
    x = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    forms = [repr, lambda v: f"{v:.6e}", lambda v: f"{v:g}", lambda v: f"{v:+.17g}", lambda v: f"{v:.3E}"]
    special = [".5", "5.", "-0", "inf", "-Infinity", "1e400", "4.9e-325", "0001", "+2.20928E+25", "INF"]
    lines = ["t,a,b,label"]
    for k in range(n):
        a = forms[k % len(forms)](float(x[k]))
        b = special[k % len(special)] if k % 3 == 0 else repr(float(-x[k]))
        lines.append(f"{k * 1e-3!r},{a},{b},run_{k % 7}")
    path = _write(tmp_path, ("\n".join(lines) + "\n").encode())
    _assert_same(*_both(path, 4, [0, 1, 2], header=True))


@pytest.mark.parametrize("body, header", [
    (b"\xef\xbb\xbft,u\r\n0,1\r\n0.001,2\r\n", True),  # Excel's "CSV UTF-8": BOM and CR LF
    (b"t,u\r0,1\r0.001,2\r", True),  # classic Mac OS: lone CR
    (b"t,u\n0,1\n\n0.001,2\n\n", True),  # empty lines between rows
    (b"0,1\n0.001,2", False),  # no header, no line end at the end
    ("t,u,note\n0,1,é\n0.001,2,ok\n".encode(), True),  # a column not read holding UTF-8 text
])
def test_line_ends_byte_order_mark_and_empty_lines_read_as_pandas_reads_them(tmp_path, body, header):
    width = 3 if b"note" in body else 2
    _assert_same(*_both(_write(tmp_path, body), width, [0, 1], header))


@pytest.mark.parametrize("delimiter, sep", [("tab", "\t"), ("semicolon", ";")])
def test_tab_and_semicolon_files_read_as_pandas_reads_them(tmp_path, delimiter, sep):
    body = sep.join(["t", "u", "note"]) + "\n" + "\n".join(sep.join([repr(k * 1e-3), repr(k * 0.1), "a,b"])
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
    b"0.002, 1",  # a blank beside a number
    b'0.002,"1"',  # a quoted number
])
def test_the_fast_path_declines_what_only_pandas_rules_read_or_name(tmp_path, row):
    """Each of these is read by pandas' path: its values (a gap filled later), or its error message naming the line."""
    path = _write(tmp_path, b"t,u\n0,1\n0.001,2\n" + row + b"\n0.004,3\n")
    assert text._arrow_columns(path, "comma", True, 2, [0, 1], 1) is None


def test_a_column_not_read_must_be_utf8(tmp_path):
    """pandas reads every column (a byte that is not UTF-8 anywhere is its error); the fast path declines it."""
    bad = _write(tmp_path, b"t,u,note\n0,1,\xe9\n0.001,2,ok\n", "bad.csv")
    assert text._arrow_columns(bad, "comma", True, 3, [0, 1], 1) is None


@pytest.mark.parametrize("cell", [b"inf ", b"-inf\t", b'"inf "', b'" Infinity"', b'"-inf" ', b"\tInfinity"])
def test_an_infinity_with_a_blank_beside_it_is_declined_as_pandas_refuses_it(tmp_path, cell):
    """pyarrow trims the blanks around "inf"; pandas compares the cell to its spellings as it is and names "inf " a
    bad cell."""
    path = _write(tmp_path, b"t,u\n0,1\n0.001," + cell + b"\n0.002,2\n")
    with pytest.raises(DataError, match="is not a number"):
        _pandas(path, 2, [0, 1], True)
    assert text._arrow_columns(path, "comma", True, 2, [0, 1], 1) is None


@pytest.mark.parametrize("form, delimiter", [
    (" +{}", "comma"), ("+{} ", "comma"), ("\t+{}", "comma"), ('"+{} "', "semicolon"), ('" +{}"', "comma"),
    ('"\t+{}"', "tab"), ("  +0{}", "semicolon"),
])
def test_a_plus_signed_number_beside_a_blank_is_declined(tmp_path, form, delimiter):
    """pandas 3.1 reads " +5.103303285040674e-163" as 5.1033032850406736e-163, 1 ulp from the double its digits
    round to (a sign and a blank in one cell), where pyarrow reads the correct double; the reader of record's value
    stands, so the fast path declines the file (pandas' path reads it, values and all)."""
    sep = text.SEPARATORS[delimiter]
    cells = ["5.103303285040674e-163", "1.2610470545525327e+176", "2.20928e-256"]
    body = f"t{sep}u\n" + "".join(f"{k}{sep}{form.format(c)}\n" for k, c in enumerate(cells))
    path = _write(tmp_path, body.encode())
    assert _pandas(path, 2, [1], True, delimiter)[1] == len(cells)
    assert text._arrow_columns(path, delimiter, True, 2, [1], 1) is None


@pytest.mark.parametrize("body, delimiter, first_lineno, header", [
    (b"\t\nt\tu\n0\t1\n0.001\t2\n", "tab", 2, True),  # a tab-delimited file's lone tab: pandas' row of two gaps
    (b" \t\nt\tu\n0\t1\n0.001\t2\n", "tab", 2, True),
    (b"\x0c\nt,u\n0,1\n0.001,2\n", "comma", 2, True),  # a form feed (a page break): pandas' header row
    (b"\x0b\r0,1\r0.001,2\r", "comma", 2, False),  # a vertical tab: pandas' data row, a bad cell
    ("\u00a0\nt;u\n0;1\n0.001;2\n".encode(), "semicolon", 2, True),  # a no-break space
    (b"\x1c\nt,u\n0,1\n0.001,2\n", "comma", 2, True),
])
def test_a_line_before_the_first_data_line_that_pandas_reads_is_declined(tmp_path, body, delimiter, first_lineno, header):
    """flexid's line reader skips every line of Python whitespace before the first data line; pandas' parser reads
    some of them as the header or a row, so pyarrow's skip_rows (a count of lines) would skip a line pandas reads."""
    path = _write(tmp_path, body)
    assert text._head_line(path, "#")[0] == first_lineno
    with pytest.raises(DataError):
        _pandas(path, 2, [0, 1], header, delimiter, first_lineno)
    assert text._arrow_columns(path, delimiter, header, 2, [0, 1], first_lineno) is None


def test_empty_lines_before_the_header_are_declined_though_pandas_skips_them(tmp_path):
    path = _write(tmp_path, b"\n\n\nt,u\n0,1\n\n0.001,2\n")
    fast, reference = _both(path, 2, [0, 1], True, first_lineno=4)
    assert fast is None and reference[1] == 2


@pytest.mark.parametrize("header_line", [b"t,u\xff", b"t,\xe9", b"t,u\xed\xa0\x80"])
def test_a_header_that_is_not_utf8_is_declined(tmp_path, header_line):
    """pandas decodes the header row (its error names the line); pyarrow's skip_rows skips it unread."""
    path = _write(tmp_path, header_line + b"\n0,1\n0.001,2\n")
    with pytest.raises(DataError, match="not UTF-8"):
        _pandas(path, 2, [0, 1], True)
    assert text._arrow_columns(path, "comma", True, 2, [0, 1], 1) is None


@pytest.mark.parametrize("header_line", [b't,u,"note', b't,u,"no""te'])
def test_a_header_whose_quote_goes_on_to_the_next_line_is_declined(tmp_path, header_line):
    """pandas' header row ends where its quote closes, on the next line; pyarrow would skip one line and read the
    rest as a row (two rows where pandas has one)."""
    path = _write(tmp_path, header_line + b'\n0,1,x"\n0.001,2,y\n')
    fast, reference = _both(path, 3, [0, 1], header=True)
    assert reference[1] == 1 and fast is None


@pytest.mark.parametrize("body", [
    b't,u\n0,1\n0.001,"2',  # the last cell's quote open at the end of the file
    b't,u,note\n0,1,a\n0.001,2,"b',
    b't,u,note\n0,1,a\n0.001,2,"',
    b't,u,note\n0,1,"a\n0.001,2,b',  # a text cell's quote, open from line 2 to the end of the file
    b't,u,note\n0,1,"a\n0.001,2,b\n0.002,3,c\n',
])
def test_a_quote_open_at_the_end_of_the_file_is_declined(tmp_path, body):
    """pandas: "EOF inside string" (ragged rows); pyarrow would end the cell at the end of the file ('"2' read as 2)."""
    path = _write(tmp_path, body)
    width = 3 if b"note" in body else 2
    with pytest.raises(DataError, match="EOF inside string"):
        _pandas(path, width, [0, 1], True)
    assert text._arrow_columns(path, "comma", True, width, [0, 1], 1) is None
