"""Robust loading of delimited text tables: :func:`load_table`, :func:`peek`, :class:`Table`.

:func:`load_table` is the one place where a measurement file meets pandas: it checks that the
file exists, is text (not binary), decodes as declared, has a header and data rows, uses the
separator the format expects (and says which one it looks like otherwise), and turns every
pandas/numpy failure into a :class:`~calibkit.core.errors.DataError` naming the file, the row
(0-based data row, with the 1-based file line) and the column. Parsing uses pandas' C parser on
the file itself, so a 10⁶-row file parses in about a second without an extra in-memory copy.
"""

from __future__ import annotations

import csv
import difflib
import io
import re
import warnings as warnings_mod
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from calibkit.core.errors import DataError

_SAMPLE_BYTES = 256 * 1024
_SEPARATORS = (";", ",", "\t", "|")
_SEP_NAMES = {";": "';'", ",": "','", "\t": "tab", "|": "'|'"}
_CONTROL_BYTES = bytes(b for b in range(32) if b not in (9, 10, 13)) + b"\x7f"
_DECIMAL_COMMA = re.compile(r"^[+-]?\d+,\d+([eE][+-]?\d+)?$")


@dataclass
class Table:
    """A parsed text table and what is known about where its rows came from.

    Attributes
    ----------
    df : pandas.DataFrame
        The table as parsed (column names stripped of surrounding whitespace).
    path : Path
    sep, decimal : str
    comments : list of str
        Leading comment lines (without the comment prefix), e.g. a format header.
    warnings : list of str
        What the loader noticed and worked around (NUL bytes, BOM, empty trailing column...).
    """

    df: pd.DataFrame
    path: Path
    sep: str
    decimal: str
    comments: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    _buffer: bytes | None = None
    _encoding: str = "utf-8-sig"
    _first_data_line: int = 2

    @property
    def where(self) -> str:
        return str(self.path)

    def _open_text(self):
        if self._buffer is not None:
            return io.TextIOWrapper(io.BytesIO(self._buffer), encoding=self._encoding,
                                    errors="replace", newline="")
        return open(self.path, encoding=self._encoding, errors="replace", newline="")

    def lines_of(self, rows) -> dict:
        """1-based file line of each 0-based data row in ``rows`` (scans the file: error paths)."""
        wanted = set(int(r) for r in rows)
        out, row = {}, -1
        if not wanted:
            return out
        last = max(wanted)
        with self._open_text() as f:
            for lineno, line in enumerate(f, start=1):
                if lineno < self._first_data_line or not line.strip():
                    continue
                row += 1
                if row in wanted:
                    out[row] = lineno
                if row >= last:
                    break
        return out

    def row_text(self, row: int) -> str:
        """Human location of a data row: ``"row 7 (line 9)"``."""
        line = self.lines_of([row]).get(int(row))
        return f"row {int(row)} (line {line})" if line else f"row {int(row)}"

    def field_counts(self, rows) -> dict:
        """Number of fields on the file line of each data row in ``rows``."""
        lines = self.lines_of(rows)
        inv = {v: k for k, v in lines.items()}
        out = {}
        with self._open_text() as f:
            for lineno, line in enumerate(f, start=1):
                if lineno in inv:
                    text = line.rstrip("\r\n")
                    if '"' in text:
                        out[inv[lineno]] = len(next(csv.reader([text], delimiter=self.sep)))
                    else:
                        out[inv[lineno]] = text.count(self.sep) + 1
                    if len(out) == len(inv):
                        break
        return out

    def column(self, name: str) -> np.ndarray:
        """A numeric column as float (N,); text in it raises a DataError naming row and column."""
        s = self.df[name]
        if pd.api.types.is_bool_dtype(s.dtype):
            return s.to_numpy(dtype=float)
        if pd.api.types.is_numeric_dtype(s.dtype):
            return s.to_numpy(dtype=float)
        num = pd.to_numeric(s, errors="coerce")
        text = s.astype("string").str.strip()
        bad = np.flatnonzero((num.isna() & s.notna() & (text != "")).to_numpy(dtype=bool))
        if bad.size == 0:
            return num.to_numpy(dtype=float)
        value = str(s.iloc[bad[0]])
        hint = ""
        if _DECIMAL_COMMA.match(value.strip()) and self.decimal != ",":
            hint = " It looks like a decimal comma: the file may use decimal=','."
        more = f" ({bad.size} rows in all)" if bad.size > 1 else ""
        raise DataError(
            f"Text {value[:40]!r} in numeric column {name!r}{more}.{hint}",
            where=f"{self.path}, {self.row_text(bad[0])}, column {name!r}",
            fix="Correct or delete that cell (leave it empty for a missing value).")

    def columns(self, names) -> np.ndarray:
        """Several numeric columns as a float (N, len(names)) array."""
        if not names:
            return np.zeros((len(self.df), 0))
        return np.column_stack([self.column(n) for n in names])

    def require(self, names, what: str = "this format", fix: str | None = None) -> None:
        """Raise a DataError listing the columns of ``names`` that the table lacks."""
        missing = [n for n in names if n not in self.df.columns]
        if not missing:
            return
        present = [str(c) for c in self.df.columns]
        hints = []
        for m in missing[:6]:
            close = difflib.get_close_matches(m, present, n=2, cutoff=0.75)
            if close:
                hints.append(f"{m!r} → {' or '.join(repr(c) for c in close)}?")
        hint = f" Near matches: {', '.join(hints)}." if hints else ""
        shown = ", ".join(repr(p) for p in present[:30]) + (" …" if len(present) > 30 else "")
        raise DataError(f"Missing column(s) {missing} required by {what}.{hint}",
                        where=f"{self.path} (columns: {shown})",
                        fix=fix or "Rename the columns in the file, or use read_generic_csv "
                                   "with a column mapping.")


def _fail(path, what, fix=None, where=None):
    raise DataError(what, where=where or str(path), fix=fix)


def _check_binary(path: Path, sample: bytes) -> tuple[bool, str | None]:
    """Return (needs_nul_strip, warning). Raise DataError on binary content."""
    if b"\x00" in sample:
        # Some exports end every line with a NUL (ipa-ur10 calibration_handeye_D.csv): harmless.
        stripped = re.sub(rb"\x00+(?=\r?\n|$)", b"", sample)
        if b"\x00" not in stripped:
            return True, "removed NUL bytes at line ends (export artefact)"
        off = sample.index(b"\x00")
        _fail(path, f"The file is not a text table: it contains binary data (NUL byte at "
                    f"offset {off}).",
              fix="Export the measurements as CSV text; a spreadsheet (.xlsx) or a binary "
                  "log cannot be read directly.")
    ctrl = len(sample) - len(sample.translate(None, _CONTROL_BYTES))
    if ctrl > max(3, 0.005 * len(sample)):
        _fail(path, f"The file is not a text table: {ctrl} control bytes in its first "
                    f"{len(sample)} bytes.",
              fix="Export the measurements as CSV text; a spreadsheet (.xlsx) or a binary "
                  "log cannot be read directly.")
    return False, None


def _decode_sample(path: Path, sample: bytes, encoding: str, complete: bool) -> tuple[str, str]:
    enc = encoding
    if enc.lower().replace("_", "-") in ("utf-8", "utf8"):
        enc = "utf-8-sig"
    body = sample
    if not complete:  # do not split a multi-byte character at the sample's end
        cut = sample.rfind(b"\n")
        body = sample[: cut + 1] if cut >= 0 else sample
    try:
        return body.decode(enc), enc
    except UnicodeDecodeError as e:
        before = body[: e.start]
        line = before.count(b"\n") + 1
        col = e.start - (before.rfind(b"\n") + 1) + 1
        _fail(path, f"The file is not {encoding.upper()} text: byte 0x{body[e.start]:02X} at "
                    f"line {line}, column {col} cannot be decoded.",
              fix="Re-save the file as UTF-8 (e.g. Excel: 'CSV UTF-8'), or pass "
                  "encoding='cp1252' (or the encoding it was written in).")
    except LookupError:
        _fail(path, f"Unknown text encoding {encoding!r}.", fix="Use e.g. 'utf-8' or 'cp1252'.")
    raise AssertionError  # pragma: no cover


def sniff_separator(header: str) -> str | None:
    """The most frequent of ``; , tab |`` in a header line, or None."""
    counts = {s: header.count(s) for s in _SEPARATORS}
    best = max(counts, key=counts.get)
    return best if counts[best] > 0 else None


@dataclass
class _Head:
    """What :func:`peek` learnt from the start of a file."""

    path: Path
    text: str
    header: str
    comments: list
    skip: int
    encoding: str
    buffer: bytes | None
    warnings: list


def peek(path, encoding: str = "utf-8", comment: str | None = "#",
         what: str = "measurement file") -> _Head:
    """Check that ``path`` is a readable, non-empty text file and find its header line.

    Returns
    -------
    _Head
        The decoded first 256 kB, the header line, leading comment lines and how many lines
        precede the header.

    Raises
    ------
    DataError
        Missing, empty, binary or undecodable file; no header line.
    """
    path = Path(path)
    if not path.exists():
        _fail(path, f"The {what} does not exist.", fix="Check the path.")
    if path.is_dir():
        _fail(path, f"The {what} path is a folder, not a file.", fix="Give the file's path.")
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            sample = f.read(_SAMPLE_BYTES)
    except OSError as e:
        _fail(path, f"Cannot read the {what}: {e.strerror or e}.", fix="Check the permissions.")
    complete = size <= _SAMPLE_BYTES
    if not sample.strip(b" \t\r\n\x00"):
        _fail(path, f"The {what} is empty.", fix="Export the measurements again; the file has no "
                                                 "content.")
    strip_nul, warn = _check_binary(path, sample)
    warnings = [warn] if warn else []
    buffer = None
    if strip_nul:
        raw = path.read_bytes()
        buffer = re.sub(rb"\x00+(?=\r?\n|$)", b"", raw)
        if b"\x00" in buffer:
            _fail(path, "The file is not a text table: it contains NUL bytes inside lines.",
                  fix="Export the measurements as CSV text.")
        sample = buffer[:_SAMPLE_BYTES]
        complete = len(buffer) <= _SAMPLE_BYTES
    text, enc = _decode_sample(path, sample, encoding, complete)
    if sample.startswith(b"\xef\xbb\xbf"):
        warnings.append("skipped a UTF-8 byte-order mark")
    comments, skip, header = [], 0, None
    for line in text.splitlines():
        s = line.strip()
        if not s:
            skip += 1
            continue
        if comment and s.startswith(comment):
            comments.append(s[len(comment):].strip())
            skip += 1
            continue
        header = line
        break
    if header is None:
        _fail(path, f"The {what} has only comment lines, no header and no data.",
              fix="Export the measurements again with a header row and data rows.")
    return _Head(path, text, header, comments, skip, enc, buffer, warnings)


def load_table(path, sep: str | None = None, decimal: str | None = None,
               comment: str | None = "#", encoding: str = "utf-8",
               what: str = "measurement file", format_hint: str | None = None) -> Table:
    """Load a delimited text table with checks and clear errors.

    Parameters
    ----------
    path : str or Path
    sep : str, optional
        Expected separator. If the header does not contain it but contains another separator,
        a DataError says which one the file looks like. Default: sniffed from the header.
    decimal : {".", ","}, optional
        Decimal mark. Default: ``","`` when the separator is not ``","`` and numbers like
        ``0,5`` appear, else ``"."``.
    comment : str or None
        Prefix of leading comment lines (collected in ``Table.comments``).
    encoding : str
        Text encoding (a UTF-8 byte-order mark is accepted).
    what : str
        What the file is, for messages.
    format_hint : str, optional
        Appended to the wrong-separator message (e.g. "use read_figaroh").

    Returns
    -------
    Table

    Raises
    ------
    DataError
        Missing, empty, binary or undecodable file; no header; header only; wrong separator;
        duplicated column names; rows with more or fewer fields than the header.
    """
    head = peek(path, encoding, comment, what)
    path, header, skip, enc, buffer = head.path, head.header, head.skip, head.encoding, head.buffer
    comments, warnings, lines = head.comments, head.warnings, head.text.splitlines()
    sample = head.text
    found = sniff_separator(header)
    if sep is None:
        if found is None:
            _fail(path, f"Cannot find the column separator in the header line {header[:80]!r}.",
                  where=f"{path}, line {skip + 1}",
                  fix="Use ';', ',' or tab between column names, or give sep= explicitly.")
        sep = found
    elif sep not in header:
        looks = f"; it looks like {_SEP_NAMES.get(found, repr(found))}-separated" if found else ""
        hint = f" ({format_hint})" if format_hint else ""
        fix = (f"Read it with the reader for its format{hint}, or with read_generic_csv and "
               f"sep={found!r}." if found else "Check the file's separator.")
        _fail(path, f"The header line has no {_SEP_NAMES.get(sep, repr(sep))} separator"
                    f"{looks}.", where=f"{path}, line {skip + 1}", fix=fix)
    if decimal is None:
        decimal = "."
        if sep != ",":
            body = "\n".join(lines[skip + 1: skip + 200])
            if re.search(r"(^|[" + re.escape(sep) + r"])\s*[+-]?\d+,\d", body, re.M):
                decimal = ","
    names = [c.strip().strip('"').strip() for c in next(csv.reader([header], delimiter=sep))]
    seen = {}
    for k, c in enumerate(names):
        if c and c in seen:
            _fail(path, f"Column {c!r} appears twice in the header (columns {seen[c] + 1} and "
                        f"{k + 1}).", where=f"{path}, line {skip + 1}",
                  fix="Rename or delete one of them.")
        seen[c] = k
    src = io.BytesIO(buffer) if buffer is not None else path
    try:
        with warnings_mod.catch_warnings(record=True) as caught:
            warnings_mod.simplefilter("always", pd.errors.ParserWarning)
            # index_col=False: a first data row longer than the header must not become an index
            df = pd.read_csv(src, sep=sep, decimal=decimal, skiprows=skip, header=0,
                             engine="c", encoding=enc, skipinitialspace=True, low_memory=False,
                             skip_blank_lines=True, index_col=False)
    except pd.errors.EmptyDataError:
        _fail(path, f"The {what} is empty.", fix="Export the measurements again.")
    except pd.errors.ParserError as e:
        m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", str(e))
        if m:
            _fail(path, f"Line {m.group(2)} has {m.group(3)} fields but the header has "
                        f"{m.group(1)} columns.", where=f"{path}, line {m.group(2)}",
                  fix="Remove the extra separator on that line (a decimal comma in a "
                      "','-separated file does this), or complete the header.")
        _fail(path, f"Cannot parse the {what}: {str(e).strip()[:200]}",
              fix="Check the file is a delimited text table.")
    except UnicodeDecodeError as e:
        _fail(path, f"The file is not {encoding.upper()} text: byte 0x{e.object[e.start]:02X} "
                    f"cannot be decoded (past the first {len(sample)} bytes).",
              fix="Re-save the file as UTF-8, or pass encoding='cp1252' (or the encoding it "
                  "was written in).")
    except ValueError as e:  # pandas' other conversion failures
        _fail(path, f"Cannot parse the {what}: {str(e).strip()[:200]}",
              fix="Check the separator and the decimal mark.")
    df.columns = [str(c).strip() for c in df.columns]
    long_rows = any("Length of header" in str(w.message) for w in caught)
    table = Table(df=df, path=path, sep=sep, decimal=decimal, comments=comments,
                  warnings=warnings, _buffer=buffer, _encoding=enc, _first_data_line=skip + 2)
    # Trailing separators make an empty unnamed column: drop it.
    for c in list(df.columns):
        if c.startswith("Unnamed:") and df[c].isna().all():
            df.drop(columns=c, inplace=True)
            table.warnings.append("ignored an empty unnamed column (trailing separator)")
    if len(df) == 0:
        _fail(path, f"The {what} has a header but no data rows.",
              fix="Export the measurements again; the table is empty.")
    if long_rows:
        _check_long_rows(table, len(names))
    _check_short_rows(table, len(names) - sum(1 for c in names if not c))
    return table


def _check_long_rows(table: Table, n_header: int) -> None:
    """pandas drops the extra fields of a long first row (with a warning): find and refuse it."""
    with table._open_text() as f:
        for lineno, line in enumerate(f, start=1):
            if lineno < table._first_data_line or not line.strip():
                continue
            text = line.rstrip("\r\n")
            count = (len(next(csv.reader([text], delimiter=table.sep))) if '"' in text
                     else text.count(table.sep) + 1)
            if count > n_header:
                raise DataError(f"Line {lineno} has {count} fields but the header has "
                                f"{n_header} columns.", where=f"{table.path}, line {lineno}",
                                fix="Remove the extra separator on that line (a decimal comma "
                                    "in a ','-separated file does this), or complete the "
                                    "header.")


def _check_short_rows(table: Table, n_header: int) -> None:
    """Rows with fewer fields than the header come back NaN-padded by pandas: refuse them."""
    df = table.df
    if df.shape[1] == 0:
        return
    last = df.iloc[:, -1]
    cand = np.flatnonzero(last.isna().to_numpy())
    if cand.size == 0:
        return
    counts = table.field_counts(cand[:2000])
    short = [r for r in cand[:2000] if counts.get(r, n_header) < n_header]
    if short:
        r = short[0]
        more = f" ({len(short)} such rows)" if len(short) > 1 else ""
        raise DataError(f"{table.row_text(r).capitalize()} has {counts[r]} fields but the header "
                        f"has {n_header} columns{more}.",
                        where=f"{table.path}, {table.row_text(r)}",
                        fix="Complete or delete that row (the file may have been truncated); "
                            "leave a cell empty, with its separator, for a missing value.")
