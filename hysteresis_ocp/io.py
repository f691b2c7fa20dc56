"""Result files: output folders that never overwrite silently; CSV, JSON and MAT files
that other tools read; input CSVs. Used by the identification, the experiments and the CLI."""
from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .errors import InputError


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


def read_csv_rows(path: str | Path) -> list[list[str]]:
    """The non-empty rows of a CSV file; an unreadable or non-text file is an InputError
    naming it."""
    path = Path(path)
    try:
        # utf-8-sig: spreadsheet programs' "CSV UTF-8" starts with a byte-order mark,
        # which would otherwise stick to the first column's name
        with open(path, newline="", encoding="utf-8-sig") as fh:
            return [r for r in csv.reader(fh) if r]
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error):
        raise InputError(f"{path}: not a CSV text file") from None


def csv_header(rows: list[list[str]], path: str | Path) -> list[str]:
    """The column names of a CSV's first row, each once (a column named twice would
    leave which one is meant to chance)."""
    header = [h.strip() for h in rows[0]]
    twice = sorted({h for h in header if header.count(h) > 1})
    if twice:
        raise InputError(f"{path}: column {', '.join(repr(h) for h in twice)} appears twice "
                         "in the header")
    return header


def numeric_rows(rows: list[list[str]], header: list[str], path: str | Path) -> np.ndarray:
    """The rows below the header as an array (an empty cell or "nan" is NaN); a short or
    long row, or a cell that is not a number, is an InputError naming the file, its line
    and the column."""
    for line, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise InputError(f"{path}: row {line} has {len(r)} values; the header has "
                             f"{len(header)} ({', '.join(header)})")
        for name, v in zip(header, r):
            try:
                float(v) if v.strip() else None
            except ValueError:
                raise InputError(f"{path}: row {line}, column '{name}': {v.strip()[:20]!r} "
                                 "is not a number") from None
    return np.array([[float(v) if v.strip() else np.nan for v in r] for r in rows[1:]],
                    float).reshape(-1, len(header))


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """A CSV of numbers under a header row (NaN or an empty cell allowed), as named
    columns; a malformed one is an InputError naming the file, row and column."""
    rows = read_csv_rows(path)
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
    """Named arrays and scalars to a MATLAB .mat file (scipy.io, imported on first use)."""
    import scipy.io

    scipy.io.savemat(path, arrays)


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def read_signal_csv(path: str | Path, column: str, dt: float, min_samples: int = 2,
                    with_table: bool = False):
    """One column of a CSV of samples spaced dt apart (checked against a t_s column if
    any); with ``with_table`` also the whole file as ``read_table`` gives it, read once."""
    path = Path(path)
    table = read_table(path)
    if column not in table:
        raise InputError(f"{path}: no column '{column}' (columns: {', '.join(table)})")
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
