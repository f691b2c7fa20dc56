"""Result files: output folders that never overwrite silently; CSV, JSON and MAT files
that other tools read; input CSVs. Used by the identification, the experiments and the CLI."""
from __future__ import annotations

import csv
import json
import os
import re
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from .config.loader import snippet
from .errors import MAX_HORIZON_SAMPLES, InputError


MARKER = ".hocp-results"
_MARKER_HEAD = "written by hocp"


def mark(folder: Path, names) -> None:
    """Record in the folder's marker file that hocp wrote the entries ``names`` there
    (the marker is created if missing). Only recorded entries are ever replaced."""
    f = Path(folder) / MARKER
    listed = _listed(folder) or set()
    f.write_text("\n".join([_MARKER_HEAD, *sorted(listed | set(names))]) + "\n")


def _listed(folder: Path) -> set[str] | None:
    """The entries the marker lists; None for a marker of an earlier hocp, which listed
    nothing (its folders are treated as hocp's, as they were then)."""
    try:
        lines = (Path(folder) / MARKER).read_text().splitlines()[1:]
    except OSError:
        return set()
    return set(lines) if lines else None


def foreign_entries(folder: Path) -> list[str]:
    """Entries of a folder that hocp did not write there (per its marker), sorted."""
    listed = _listed(folder)
    if listed is None:
        return []
    return sorted(e.name for e in Path(folder).iterdir() if e.name != MARKER and e.name not in listed)


def refuse_foreign(path: Path, option: str = "--out") -> None:
    """An InputError naming the entries hocp did not write, if there are any."""
    foreign = foreign_entries(path)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise InputError(f"{option} {path}: holds files hocp did not write ({shown}); they are "
                         "never replaced, even with --force: move them or choose another --out")


class ResultFolder:
    """An output folder that never loses or silently overwrites anything.

    Created before the work starts, it refuses a non-empty folder unless ``force``, and
    even with ``force`` replaces only a folder that hocp wrote and that holds nothing else
    (the marker file ``.hocp-results`` lists what hocp wrote there). The files are written
    into a temporary sibling inside ``with folder as d:``; on success the old folder is
    moved aside, the new one moved in, and only then the old one deleted, so a failed run
    leaves the old results."""

    def __init__(self, path: str | Path, force: bool, option: str = "--out"):
        self.path = Path(path)
        where = f"{option} {self.path}"
        if self.path.exists() and not self.path.is_dir():
            raise InputError(f"{where}: exists and is not a folder")
        here = Path.cwd().resolve()
        if self.path.resolve() in (here, *here.parents):
            raise InputError(f"{where}: is the working folder or one above it; "
                             "name a folder for the results")
        if self.path.exists() and any(self.path.iterdir()):
            if not (self.path / MARKER).exists():
                raise InputError(f"{where}: folder holds files hocp did not write; "
                                 "it is never replaced, even with --force: choose another folder")
            if not force:
                raise InputError(f"{where}: folder already holds results; "
                                 "choose another folder or pass --force to replace them")
            refuse_foreign(self.path, option)
        # the results are written next to the folder at the end: say now, not after the
        # work, if that cannot be done
        parent = next(p for p in self.path.absolute().parents if p.exists())
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise InputError(f"{where}: cannot create it ({parent} is not a writable folder)")
        self._tmp: Path | None = None

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", dir=self.path.parent))
        os.chmod(self._tmp, 0o777 & ~_umask())   # mkdtemp's 0700 would hide the results
        (self._tmp / MARKER).write_text(_MARKER_HEAD + "\n")
        return self._tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)
            return
        old = None
        if self.path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.old.", dir=self.path.parent))
            os.replace(self.path, old / "previous")
        mark(self._tmp, [e.name for e in self._tmp.iterdir() if e.name != MARKER])
        os.replace(self._tmp, self.path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Columns of equal length to a CSV with a header row (names carry units)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow(f"{v:.10g}" for v in row)


# A data file is read with bounds, never whole and unchecked: a device (/dev/zero), a
# line without end or a file of millions of rows is refused at the bound, named.
MAX_DATA_BYTES = 256 << 20          # a 1e6-sample simulate.csv is over 100 MB
MAX_LINE_CHARS = 1 << 16
# hocp's own files: the longest horizon any command builds, and the last row of a DAC file
MAX_TABLE_ROWS = MAX_HORIZON_SAMPLES + 1


def read_csv_rows(path: str | Path, max_rows: int = MAX_TABLE_ROWS,
                  why: str = "") -> list[list[str]]:
    """The non-empty rows of a CSV file, the header and at most ``max_rows`` more (beyond
    it an InputError saying ``why``, read no further); an unreadable or non-text file, a
    line longer than MAX_LINE_CHARS or more than MAX_DATA_BYTES is an InputError naming it."""
    path = Path(path)
    rows = []
    try:
        # utf-8-sig: spreadsheet programs' "CSV UTF-8" starts with a byte-order mark,
        # which would otherwise stick to the first column's name
        with open(path, newline="", encoding="utf-8-sig") as fh:
            for r in csv.reader(_bounded_lines(fh, path)):
                if r:
                    rows.append(r)
                    if len(rows) > max_rows + 1:
                        raise InputError(f"{path}: more than {max_rows} rows below the header; "
                                         f"at most {max_rows}{' (' + why + ')' if why else ''}")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error):
        raise InputError(f"{path}: not a CSV text file") from None
    return rows


def _bounded_lines(fh, path):
    """The lines of ``fh``, each read with a bound, refused past MAX_LINE_CHARS or a total
    of MAX_DATA_BYTES (characters, which are at least as many bytes)."""
    total = 0
    while line := fh.readline(MAX_LINE_CHARS + 1):
        if len(line) > MAX_LINE_CHARS:
            raise InputError(f"{path}: a line longer than {MAX_LINE_CHARS} characters; not a "
                             "CSV of samples")
        total += len(line)
        if total > MAX_DATA_BYTES:
            raise InputError(f"{path}: larger than {MAX_DATA_BYTES >> 20} MiB, the most a data "
                             "file may have")
        yield line


def csv_header(rows: list[list[str]], path: str | Path) -> list[str]:
    """The column names of a CSV's first row, each once (a column named twice would
    leave which one is meant to chance)."""
    header = [h.strip() for h in rows[0]]
    twice = sorted(h for h, n in Counter(header).items() if n > 1)
    if twice:
        named = all(_COLUMN.match(h) for h in twice)
        shown = ", ".join(f"'{h}'" for h in twice[:3]) if named else "a name"
        raise InputError(f"{path}: column {shown} appears twice "
                         "in the header")
    return header


def parse_number(text: str) -> float:
    """A CSV cell as a number, strictly: decimal digits with an optional sign, point and
    exponent, or nan / inf; an empty cell is NaN. Python's float() would also take "1_0"
    (as 10) and non-ASCII digits, which no data file means: a ValueError."""
    t = text.strip()
    if not t:
        return np.nan
    if not t.isascii() or "_" in t:
        raise ValueError(text)
    return float(t)


def numeric_rows(rows: list[list[str]], header: list[str], path: str | Path) -> np.ndarray:
    """The rows below the header as an array (an empty cell or "nan" is NaN); a short or
    long row, or a cell that is not a number (``parse_number``), is an InputError naming
    the file, its line and the column."""
    data = np.empty((len(rows) - 1, len(header)))
    named = all(_COLUMN.match(h) for h in header)
    for line, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise InputError(f"{path}: row {line} has {len(r)} values; the header has "
                             f"{len(header)} ({describe_columns(header)})")
        for j, (name, v) in enumerate(zip(header, r)):
            try:
                data[line - 2, j] = parse_number(v)
            except ValueError:
                if not named:       # not a CSV of samples: none of its content is quoted
                    raise InputError(f"{path}: row {line} is not numbers under a header of "
                                     "column names (not a CSV of samples?)") from None
                raise InputError(f"{path}: row {line}, column '{name}': "
                                 f"{snippet(v.strip(), 20)} is not a number") from None
    return data


_COLUMN = re.compile(r"^[A-Za-z_][A-Za-z0-9_.()/ -]{0,39}$")


def describe_columns(header: list[str]) -> str:
    """A header for a message: its names (at most 12) if they are column names; else
    nothing of the row, which in a file that is not a CSV of samples may be anything."""
    if not all(_COLUMN.match(h) for h in header):
        return "a first row that is not a header of column names"
    more = f" and {len(header) - 12} more" if len(header) > 12 else ""
    return ", ".join(header[:12]) + more


def read_table(path: str | Path, max_rows: int = MAX_TABLE_ROWS,
               why: str = "") -> dict[str, np.ndarray]:
    """A CSV of numbers under a header row (NaN or an empty cell allowed), as named
    columns; a malformed one, or one of more than ``max_rows`` rows (``why``), is an
    InputError naming the file, row and column."""
    rows = read_csv_rows(path, max_rows, why)
    if not rows:
        raise InputError(f"{path}: empty file")
    header = csv_header(rows, path)
    data = numeric_rows(rows, header, path)
    return {name: data[:, j] for j, name in enumerate(header)}


def write_json(path: Path, obj) -> None:
    """Strict JSON: numpy values as numbers and lists, NaN and infinities as null (which
    is what they mean in hocp's summaries: not defined, or not reached)."""
    path.write_text(json.dumps(_finite(obj), indent=2, default=_jsonable, allow_nan=False) + "\n")


def as_written(obj):
    """``obj`` as ``write_json`` stores it and ``json.loads`` gives it back."""
    return json.loads(json.dumps(_finite(obj), default=_jsonable, allow_nan=False))


def _finite(o):
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    return o


def write_mat(path: Path, arrays: dict) -> None:
    """Named arrays, scalars and structs (nested dicts) to a MATLAB .mat file (scipy.io,
    imported on first use).

    The convention of every .mat file hocp writes: each vector has an abscissa of its own
    length beside it (``t..._s`` for signals, ``f..._Hz`` for frequency responses), so
    that ``plot(t_s, V_dac_V)`` works; a vector without one is refused (ValueError), and
    so is a matrix."""
    import scipy.io

    _check_abscissae(arrays, path.name)
    scipy.io.savemat(path, arrays)


def _check_abscissae(arrays: dict, where: str) -> None:
    vectors = {k: np.asarray(v) for k, v in arrays.items() if not isinstance(v, dict)}
    lengths = {v.size for k, v in vectors.items()
               if v.ndim == 1 and ((k.startswith("t") and k.endswith("_s"))
                                   or (k.startswith("f") and k.endswith("_Hz")))}
    for k, v in vectors.items():
        if v.ndim > 1 or (v.ndim == 1 and v.size not in lengths):
            raise ValueError(f"{where}: {k} ({v.shape}) has no time or frequency vector "
                             "of its length")
    for k, v in arrays.items():
        if isinstance(v, dict):
            _check_abscissae(v, f"{where}.{k}")


def write_table(folder: Path, stem: str, columns: dict, scalars: dict | None = None) -> list[str]:
    """The columns (equal lengths, the first the abscissa, names with units) as
    ``<stem>.csv`` and, with ``scalars`` (numbers only) added, as ``<stem>.mat``: the one
    convention of every command's tables. Returns the file names written."""
    write_csv(Path(folder) / f"{stem}.csv", columns)
    arrays = {k: np.asarray(v, float) for k, v in columns.items()}
    write_mat(Path(folder) / f"{stem}.mat", {**arrays, **(scalars or {})})
    return [f"{stem}.csv", f"{stem}.mat"]


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def read_signal_csv(path: str | Path, column: str, dt: float, min_samples: int = 2,
                    with_table: bool = False, max_samples: int = MAX_TABLE_ROWS - 1,
                    why: str = ""):
    """One column of a CSV of samples spaced dt apart (checked against a t_s column if
    any), at most ``max_samples`` of them (``why``: the reason, for the message); with
    ``with_table`` also the whole file as ``read_table`` gives it, read once."""
    path = Path(path)
    # + 1: hocp's own files end in a row whose DAC value is empty (NaN)
    table = read_table(path, max_samples + 1, why)
    if column not in table:
        raise InputError(f"{path}: no column '{column}' (has {describe_columns(list(table))})")
    values = table[column]
    if values.size and np.isnan(values[-1]):   # hocp's own files: the last sample holds no interval
        values = values[:-1]
    n = values.size
    if n < min_samples:
        raise InputError(f"{path}: needs at least {min_samples} samples")
    # only the column used (and the time) must be finite: hocp's own files leave, e.g.,
    # the reference empty over a lead-in
    t = table["t_s"][:n] if "t_s" in table else None
    if not (np.all(np.isfinite(values)) and (t is None or np.all(np.isfinite(t)))):
        raise InputError(f"{path}: column '{column}' (or t_s) contains NaN or infinite values")
    if t is not None:
        steps = np.diff(t)
        if np.max(np.abs(steps - dt)) > 1e-6 * dt:
            raise InputError(f"{path}: t_s must be uniformly spaced at the rig's sample "
                             f"period {dt:g} s (found steps {steps.min():g}..{steps.max():g} s)")
    return (values, table) if with_table else values
