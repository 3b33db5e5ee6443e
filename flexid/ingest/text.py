"""Delimited text recordings (CSV, TSV, whitespace columns) through pyarrow's CSV reader or pandas' C parser.

Comma, tab, semicolon or whitespace separated; a header line or none; LF or CRLF line ends; UTF-8
with or without a byte order mark;
comment lines (and trailing comments) starting with ``comment``; blank lines skipped. The
delimiter and the header are detected from the first non-comment line unless configured. Values
are correctly rounded (pandas 3's parser; ``float_precision="round_trip"`` on pandas 2), so a file
written with 17 significant digits gives back the same doubles; one exception found by a fuzz: pandas 3.1
reads a "+"-signed number with a blank in its cell (``" +5.103303285040674e-163"``) up to 1 ulp off.

pandas' parser is the reader of record: its rules say what a file holds. A plain file of numbers
(one-character delimiter; no comment, quote or blank; every cell read a number: :func:`_arrow_columns`)
is read by pyarrow's reader instead, the same doubles in less than half the time, its import included
(docs/performance.md); any other it declines, and pandas reads the file.

Only the error path reads the file line by line, to name the line of a bad cell. The parser is
given the comment character only if the file holds it: pandas' C tokenizer takes twice as long
with a comment character set (0.16 s instead of 0.08 s for a 62 MB, 10⁶-row file), and finding
that no byte is one takes ~0.01 s (docs/performance.md).
"""

from __future__ import annotations

import csv
import io
import mmap
import re
from pathlib import Path

import numpy as np

from flexid.errors import DataError
from flexid.ingest import RawRecording

#: the first data line is read up to this many characters (a header of 10⁵ columns of 100 characters is 10⁷; a
#: binary file's "line" is the whole file, which need not be held to find its columns wanting)
HEAD_LINE_CHARS = 1 << 25
SEPARATORS = {"comma": ",", "tab": "\t", "semicolon": ";", "whitespace": r"\s+"}


#: the UTF-8 byte order mark Excel's "CSV UTF-8" starts a file with; pandas skips it, and so do the line readers here
BOM = "\ufeff"


def _lines(path: Path):
    """``(1-based line number, text)`` of every line of the file, without its line end and the byte order mark; lines
    end at LF, CR LF or a lone CR, as for pandas' parser. A line longer than :data:`HEAD_LINE_CHARS` (a binary file's)
    comes in pieces of that length."""
    with open(path, encoding="utf-8", errors="replace", newline="") as f:  # newline="": every line end, untranslated
        for lineno, line in enumerate(iter(lambda: f.readline(HEAD_LINE_CHARS), ""), 1):
            s = line.rstrip("\r\n")
            yield lineno, s.removeprefix(BOM) if lineno == 1 else s


def _head_line(path: Path, comment: str) -> tuple[int, str]:
    """(1-based line number, text) of the first line that is neither blank nor a comment, however many comment lines
    come before it and however long it is (a header of thousands of columns)."""
    with open(path, "rb") as f:
        start = f.read(2)
    if start in (b"\xff\xfe", b"\xfe\xff"):  # Windows' "Unicode" text (PowerShell 5's Out-File default)
        raise DataError(f"{path}: line 1 is UTF-16 text (byte order mark 0x{start[0]:02x} 0x{start[1]:02x}); save "
                        f"the recording as UTF-8 or ASCII")
    for lineno, s in _lines(path):
        if s.strip() and not s.lstrip().startswith(comment):
            return lineno, s.split(comment, 1)[0]
    raise DataError(f"{path}: no data line (only blank or '{comment}' comment lines)")


def _holds(path: Path, *texts: str) -> bool:
    """Whether the (non-empty) file holds any of ``texts``: memchr-speed searches over its pages, not a copy."""
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
        return any(m.find(text.encode("utf-8")) != -1 for text in texts)


#: a double-quoted field, which may hold the delimiter (RFC 4180; Excel quotes a header name holding a comma so)
QUOTED = re.compile(r'"[^"]*"')
#: a whitespace-separated field: quoted (and holding blanks), or none
WHITESPACE_FIELD = re.compile(QUOTED.pattern + r"|\S+")


def _delimiter(line: str, declared: str) -> str:
    """The delimiter of the first data line: tab, comma or semicolon outside its quoted fields, else whitespace."""
    if declared != "auto":
        return declared
    unquoted = QUOTED.sub("", line)
    for name in ("tab", "comma", "semicolon"):
        if SEPARATORS[name] in unquoted:
            return name
    return "whitespace"


def _split(line: str, delimiter: str) -> list[str]:
    """The fields of ``line``, blanks and quotes around each removed; a quoted field keeps its delimiters, as in
    pandas' parser (``"torque, N m"`` is one name)."""
    if delimiter == "whitespace":
        parts = WHITESPACE_FIELD.findall(line)
    else:
        try:
            parts = next(csv.reader([line], delimiter=SEPARATORS[delimiter], skipinitialspace=True), [""])
        except csv.Error:  # a binary file's "line": a NUL byte, a field past csv's size limit
            parts = line.split(SEPARATORS[delimiter])
    return [p.strip().strip('"').strip("'") for p in parts]


#: the cells pandas' parser reads as NaN (read_csv's default na_values): gaps, as an empty cell is
GAP_CELLS = frozenset({"", "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND", "1.#QNAN", "<NA>",
                       "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null"})


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


#: a header listed in a message: at most this many names, each cut to HEADER_NAME_CHARS (a binary file's
#: "header" was one 200 MB line, printed whole)
HEADER_NAMES_SHOWN = 20
HEADER_NAME_CHARS = 40


def shown_text(n: str) -> str:
    """A name or a cell for a message: printable (escaped), at most HEADER_NAME_CHARS long with its length said."""
    text = n if n.isprintable() else repr(n)[1:-1]
    return text if len(text) <= HEADER_NAME_CHARS else text[:HEADER_NAME_CHARS] + f"... ({len(n)} characters)"


def header_listing(names: list[str]) -> str:
    """``names`` for a message: the first HEADER_NAMES_SHOWN, each as :func:`shown_text` shows it."""
    shown = ", ".join(shown_text(n) for n in names[:HEADER_NAMES_SHOWN])
    return shown + (f", ... ({len(names)} columns)" if len(names) > HEADER_NAMES_SHOWN else "")


def _resolve(path: Path, names: list[str] | None, key, what: str, width: int) -> int:
    """Column index of ``key`` (an index, or a header name); ``width``: the fields of the first line."""
    if isinstance(key, int):
        if key >= width:
            raise DataError(f"{path}: {what}: column {key} does not exist (the file has {width} columns, 0..{width - 1})")
        return key
    if names is None:
        raise DataError(f"{path}: {what}: column {key!r} is a name but the file has no header line "
                        f"(give the 0-based column index, or header: yes)")
    if key not in names:
        raise DataError(f"{path}: {what}: no column {key!r} in the header (it has: {header_listing(names)})")
    found = [i for i, n in enumerate(names) if n == key]
    if len(found) > 1:
        raise DataError(f"{path}: {what}: column {key!r} is ambiguous: the header names columns "
                        f"{', '.join(map(str, found[:-1]))} and {found[-1]} so; give the 0-based column index")
    return found[0]


def _data_lines(path: Path, comment: str, header: bool, rows: set[int]) -> dict[int, tuple[int, str]]:
    """Data row index → (1-based line number, text) for ``rows`` (error path only); lines end at LF, CR LF or a lone CR,
    as for pandas' parser."""
    found: dict[int, tuple[int, str]] = {}
    row = -1 - int(header)
    for lineno, s in _lines(path):
        if not s.strip() or s.lstrip().startswith(comment):
            continue
        row += 1
        if row in rows:
            found[row] = (lineno, s.split(comment, 1)[0])
            if len(found) == len(rows):
                break
    return found


def read_text(path: Path, rec) -> RawRecording:
    comment = rec.comment
    first_lineno, first = _head_line(path, comment)
    if re.fullmatch(r"\s*sep=.?\s*", first):  # Excel's delimiter hint: the line would be taken for the header
        raise DataError(f"{path}: line {first_lineno} is Excel's delimiter line {first.strip()!r}, not a header or "
                        f"data: delete it or make it a comment ('{comment} {first.strip()}'); delimiter: auto detects "
                        f"the delimiter, or set it")
    delimiter = _delimiter(first, rec.delimiter)
    tokens = _split(first, delimiter)
    header = {"yes": True, "no": False}.get(rec.header, not all(_is_number(t) or t in GAP_CELLS for t in tokens))
    names = tokens if header else None
    width = len(tokens)
    wanted = {name: _resolve(path, names, ch.column, f"channel '{name}'", width) for name, ch in rec.channels.items()}
    if rec.time is not None:
        wanted["t"] = _resolve(path, names, rec.time, "time", width)
    cols = sorted(set(wanted.values()))
    if header:
        _check_header_width(path, comment, delimiter, first_lineno, width)
    parsed_comment = comment if _holds(path, comment) else None
    if parsed_comment is not None:
        _check_comments_start_cells(path, comment, delimiter)
    read = _arrow_columns(path, delimiter, header, width, cols, first_lineno) if parsed_comment is None else None
    if read is None:
        read = _pandas_columns(path, rec, delimiter, header, width, parsed_comment, cols, names, first_lineno)
    by_index, rows = read
    channels = {name: by_index[c] for name, c in wanted.items() if name != "t"}
    raw = RawRecording(path, channels, time=by_index[wanted["t"]] * rec.time_scale if "t" in wanted else None,
                       time_source=f"column {rec.time!r}" if rec.time is not None else "sample_time",
                       info={"format": "text", "delimiter": delimiter, "header": header, "rows": rows})
    raw.where = lambda name, k: f"{_line(path, comment, header, k)}, {_column_label(wanted[name], names)}"
    _check_short_rows(raw, path, comment, header, delimiter, cols)
    return raw


def _check_header_width(path: Path, comment: str, delimiter: str, header_lineno: int, width: int) -> None:
    """The header names as many columns as the first data row has fields (one more, empty, is a trailing delimiter):
    pandas read a header of fewer names as the first columns and dropped the last ones, with a warning only."""
    for lineno, s in _lines(path):
        if lineno > header_lineno and s.strip() and not s.lstrip().startswith(comment):
            fields = _split(s.split(comment, 1)[0], delimiter)
            if len(fields) != width and not (len(fields) == width + 1 and fields[-1] == ""):
                raise DataError(f"{path}: line {header_lineno} (the header) names {width} columns, but line {lineno}, "
                                f"the first data line, has {len(fields)} fields: give every column a name (or "
                                f"header: no, and columns by index)")
            return


def _check_comments_start_cells(path: Path, comment: str, delimiter: str) -> None:
    """A ``comment`` character starts a comment at a line's start or after a blank or the delimiter; pandas' parser
    also cuts a cell at one inside it, so MSVC's ``1.#QNAN`` and ``-1.#INF`` were read as 1 and -1, silently."""
    mark, allowed = comment.encode(), b" \t\r\n\f\v" + SEPARATORS.get(delimiter, "").replace(r"\s+", "").encode()
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as m:
        at = m.find(mark)  # each comment character, a memchr-speed search apart; the file may start with one (or a BOM)
        while at != -1 and (at == 0 or m[at - 1] in allowed or (at == 3 and m[:3] == BOM.encode())):
            at = m.find(mark, at + 1)
        if at == -1:
            return
        lineno, start, end = m[:at].count(b"\n") + 1, m.rfind(b"\n", 0, at) + 1, m.find(b"\n", at)
        text = m[start:end if end != -1 else len(m)].decode("utf-8", "replace").rstrip("\r")
    cell = next((c for c in _split(text, delimiter) if comment in c), text)
    raise DataError(f"{path}: line {lineno}: '{shown_text(cell)}' holds the comment character {comment!r} inside a "
                    f"cell (a comment starts a line, or follows a blank or the delimiter; MSVC writes NaN as 1.#QNAN): "
                    f"write the number out (nan, inf), or set comment: to a character the data does not hold")


#: what a file read by pyarrow may not hold, by delimiter, where its reading and pandas' part (a differential fuzz of
#: ~190 000 files, docs/performance.md): a quote (pandas' header row goes on past a quoted line end, a quote open at
#: the end of the file is its error), a blank (pandas names "inf " a bad cell where pyarrow trims it, and reads
#: " +1.5" 1 ulp off), a tab that is not the delimiter (a blank too)
ARROW_DECLINES = {"comma": ('"', " ", "\t"), "semicolon": ('"', " ", "\t"), "tab": ('"', " ")}


def _first_line_utf8(path: Path) -> bool:
    """Whether the file's first line is UTF-8 (pandas decodes the header and names a bad byte; pyarrow skips it)."""
    with open(path, "rb") as f:
        line = f.readline(HEAD_LINE_CHARS)
    try:
        line.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _arrow_columns(path: Path, delimiter: str, header: bool, width: int, cols: list[int],
                   first_lineno: int) -> tuple[dict[int, np.ndarray], int] | None:
    """The columns ``cols`` as float64 and the number of rows, through pyarrow's CSV reader, for a plain file of
    numbers; None for any other (:func:`_pandas_columns` then reads it, and names what is wrong).

    Plain: delimited by one character (pyarrow's reader knows no runs of blanks), no comment character (nor
    comments; the caller's check), the data from line 1 on (pandas reads some lines flexid skips before them), a
    UTF-8 first line, nothing of :data:`ARROW_DECLINES`, and every cell of ``cols`` a number: pyarrow also reads
    "NAN" as NaN, which pandas refuses, and an empty cell as a value only if asked to, so no cell may be NaN here
    (a gap, a bad cell, a ragged row, a byte that is not UTF-8 fail the read). Its values are then pandas' to the bit
    (both round correctly there); pyarrow imports in 0.02 s where numpy is imported, pandas in 0.2 s.
    """
    if delimiter not in ARROW_DECLINES or first_lineno != 1 or _holds(path, *ARROW_DECLINES[delimiter]) \
            or not _first_line_utf8(path):
        return None
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [str(i) for i in range(width)]
    # the other columns as text, which must be UTF-8 as for pandas (inferred, a bad byte's column is binary)
    types = {name: pa.float64() if c in cols else pa.string() for c, name in enumerate(names)}
    try:
        table = pacsv.read_csv(
            path, read_options=pacsv.ReadOptions(column_names=names, skip_rows=int(header)),  # the data from line 1
            parse_options=pacsv.ParseOptions(delimiter=SEPARATORS[delimiter]),
            convert_options=pacsv.ConvertOptions(column_types=types, null_values=[],
                                                 strings_can_be_null=False, quoted_strings_can_be_null=False))
    except pa.ArrowException:
        return None
    columns = {}
    for c in cols:
        chunks = table.column(c).chunks
        # a copy (writable) of the chunks' buffers; a chunk has no null (null_values=[])
        column = np.concatenate([np.from_dlpack(chunk) for chunk in chunks]) if chunks else np.empty(0)
        if np.isnan(column).any():
            return None
        columns[c] = column
    return columns, table.num_rows


def _pandas_columns(path: Path, rec, delimiter: str, header: bool, width: int, comment: str | None, cols: list[int],
                    names, first_lineno: int) -> tuple[dict[int, np.ndarray], int]:
    """The columns ``cols`` as float64 and the number of rows, through pandas' C parser (``comment``: None where the
    file holds none); a comment line pandas read as a row (indented) is read again without its indent."""
    import pandas as pd

    args = (path, rec, delimiter, header, width, comment, cols, names, first_lineno)
    try:
        frame, error = _parsed(pd, path, *args), None
    except DataError as exc:
        frame, error = None, exc
    if comment is not None and (error is not None or frame[cols].isna().to_numpy().any()):
        unindented = _unindented_comments(path, comment)
        if unindented is not None:  # pandas read each "  # ..." line as a row: a row of gaps, or a bad cell
            frame, error = _parsed(pd, unindented, *args), None
    if error is not None:
        raise error
    return {c: frame[c].to_numpy(dtype=np.float64) for c in cols}, int(len(frame))


def _parsed(pd, source, path: Path, rec, delimiter: str, header: bool, width: int, comment: str | None,
            cols: list[int], names, first_lineno: int):
    """The frame of ``source`` (``path``, or its bytes) through :func:`_frame`; its faults as DataErrors naming ``path``."""
    try:
        try:
            frame = _frame(pd, source, delimiter, header, width, comment, cols, padded=False)
        except UnicodeDecodeError:
            raise
        except ValueError:
            if delimiter == "whitespace":
                raise
            frame = _frame(pd, source, delimiter, header, width, comment, cols, padded=True)
    except pd.errors.ParserError as exc:
        why = str(exc).strip().replace("Error tokenizing data. C error: ", "")
        raise DataError(f"{path}: ragged rows: {why} (every row needs the same number of "
                        f"{delimiter}-separated fields as line {first_lineno}: {width})") from None
    except UnicodeDecodeError:  # a ValueError too: before the bad-cell branch, which would read the file again
        raise _not_utf8(path) from None
    except ValueError as exc:
        raise _bad_cell(source, path, rec, delimiter, header, cols, names, exc, width) from None
    return frame


def _unindented_comments(path: Path, comment: str) -> bytes | None:
    """The file's bytes without the blanks before its comment lines, or None if no comment line is indented.

    pandas' parser reads ``"   # the rig paused"`` as a row (of gaps, or of a blank cell), where this reader's
    comment lines (:func:`_head_line`, :func:`_data_lines`) skip it. Only where a read met a gap or a bad cell:
    the search is a regular expression's pass over the file (0.5 s for 75 MB).
    """
    data = path.read_bytes()
    unindented, count = re.subn(rb"(?m)^(\xef\xbb\xbf)?[ \t]+(?=" + re.escape(comment.encode()) + rb")", rb"\1", data)
    return unindented if count else None


def _readable(source: Path | bytes):
    """What pandas reads: the file, or its bytes (:func:`_unindented_comments`)."""
    return io.BytesIO(source) if isinstance(source, bytes) else source


def _frame(pd, path: Path | bytes, delimiter: str, header: bool, width: int, comment: str | None, cols: list[int], padded: bool):
    """The file through pandas' C parser, the columns ``cols`` as float64 (``comment``: None where the file has none).

    Every column is tokenised (no usecols: pandas would drop a row's extra fields silently); names
    0..width-1, so the columns read are addressed by index with or without a header. The parser
    skips blanks around a number itself; ``padded`` (skipinitialspace, 20 % slower on a 10⁶-row
    file) is needed only where a cell is blanks alone (a gap) or a blank precedes a quote, so it is
    the second try after a cell that did not convert.
    """
    return pd.read_csv(_readable(path), sep=SEPARATORS[delimiter], header=0 if header else None, names=list(range(width)),
                       comment=comment, index_col=False, dtype={c: np.float64 for c in cols}, engine="c",
                       skip_blank_lines=True, skipinitialspace=padded, **_precision(pd))


def _not_utf8(path: Path) -> DataError:
    """The first line that is not UTF-8, named with the offending byte (error path only)."""
    with open(path, "rb") as f:
        for lineno, raw in enumerate(f, 1):
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                return DataError(f"{path}: line {lineno} is not UTF-8 text (byte 0x{raw[exc.start]:02x} at "
                                 f"character {exc.start + 1}); save the recording as UTF-8 or ASCII")
    return DataError(f"{path}: not UTF-8 text; save the recording as UTF-8 or ASCII")


def _precision(pd) -> dict:
    """pandas < 3 needs float_precision="round_trip" for correctly rounded values (3's default is, and deprecates it)."""
    return {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}


def _column_label(c: int, names) -> str:
    return f"column {c}" + (f" ('{names[c]}')" if names is not None and c < len(names) else "")


def _line(path: Path, comment: str, header: bool, k: int) -> str:
    """``line N``, the file's line of data row ``k`` (``data row k`` where the file ends before it; error path only)."""
    found = _data_lines(path, comment, header, {k})
    return f"line {found[k][0]}" if k in found else f"data row {k}"


def _check_short_rows(raw: RawRecording, path, comment, header, delimiter, cols) -> None:
    """A row with fewer fields than the file's columns (pandas fills them with NaN): ragged."""
    arrays = [raw.channels[n] for n in raw.channels] + ([raw.time] if raw.time is not None else [])
    bad = np.zeros(arrays[0].size, dtype=bool)
    for a in arrays:
        bad |= np.isnan(a)
    if not bad.any():
        return
    need = max(cols) + 1
    candidates = np.flatnonzero(bad)[:10_000]
    lines = _data_lines(path, comment, header, set(int(k) for k in candidates))
    for k in candidates:
        lineno, text = lines.get(int(k), (None, ""))
        if lineno is not None and len(_split(text, delimiter)) < need:
            raise DataError(f"{path}: ragged rows: line {lineno} has {len(_split(text, delimiter))} fields, "
                            f"the columns read need {need} (every row needs the same number of fields)")


#: a number written with a decimal comma ("0,001", "-1,5e-3"): a cell of a file delimited otherwise
DECIMAL_COMMA = re.compile(r"[+-]?\d*,\d+(?:[eE][+-]?\d+)?")


def _bad_cell(source, path, rec, delimiter, header, cols, names, exc, width) -> DataError:
    """The first cell of the columns ``cols`` that is not a number, named by line and column (``source``, ``path`` or
    its bytes, read again as text)."""
    import pandas as pd

    frame = pd.read_csv(_readable(source), sep=SEPARATORS[delimiter], header=0 if header else None, names=list(range(width)),
                        comment=rec.comment, index_col=False, dtype=str, engine="c", skip_blank_lines=True,
                        keep_default_na=True, skipinitialspace=delimiter != "whitespace",
                        encoding_errors="replace")  # a later byte that is not UTF-8: still the first bad cell
    first = None
    for c in cols:
        text = frame[c]
        bad = pd.to_numeric(text, errors="coerce").isna() & text.notna()
        if bad.any():
            k = int(np.flatnonzero(bad.to_numpy())[0])
            if first is None or k < first[0]:
                first = (k, c, text.iloc[k])
    if first is None:
        return DataError(f"{path}: cannot read the numbers ({exc})")
    k, c, value = first
    where = _line(path, rec.comment, header, k)
    hint = ""
    if "\x00" in value:
        hint = ("; NUL bytes are a part of the file never written, e.g. its end at a power loss while logging: cut them "
                "out of the file")
    elif DECIMAL_COMMA.fullmatch(value.strip()):
        hint = "; a decimal comma (a spreadsheet or DAQ set to a European locale): export the file with decimal points"
    return DataError(f"{path}: {where}, {_column_label(c, names)}: '{shown_text(value)}' is not a number "
                     f"(cells must be decimal numbers; an empty cell, nan, NA, null or pandas' other NA spellings mark a gap{hint})")
