"""Experiment records in the flexsym-record/1 format (``docs/record-format.md``).

A record is one UTF-8, comma-separated text file: ``# key: value`` metadata lines whose values
are JSON (the first is always ``# format: "flexsym-record/1"``), one header line of column
names, then one row per sample. Columns are in SI units: ``t`` [s] and ``tau`` [N m] are
required, plus at least one measured output among ``theta_c`` [rad], ``theta_t`` [rad],
``tip_acc`` [rad/s^2] and ``kappa_1`` .. ``kappa_K`` [1/m].

:func:`read_record` and :func:`write_record` refuse the same things, because both build a
:class:`Record`, and a :class:`Record` validates itself on construction: a record that exists
is a valid record. Every refusal is one :class:`~flexsym.errors.InputError` whose one-line
message starts with the file name (``"<memory>"`` for a record built in memory).

Choices the format page leaves open, made here:

* every cell of every column (unknown ones too) must be a finite number: downstream code
  cannot handle ``NaN`` or ``inf``, and an unknown column is still read as floats;
* "uniform within 1 %" holds for each time step ``t[k+1] - t[k]`` separately;
* ``kappa_positions_m`` must list exactly as many positions as there are ``kappa_k``
  columns, also when there are none;
* metadata lines are ``# key: value`` only (a free ``#`` comment is refused, as is a ``#``
  line after the header, whose metadata would otherwise be lost), and a key appears once;
* blank lines are skipped anywhere, as ``numpy.loadtxt`` and ``pandas.read_csv`` do; a
  UTF-8 byte-order mark and CRLF line ends are accepted.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import InitVar, dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from flexsym.errors import InputError
from flexsym.files.atomic import write_text

__all__ = ["FORMAT", "Record", "read_record", "write_record"]

FORMAT = "flexsym-record/1"
REQUIRED_COLUMNS = ("t", "tau")
OUTPUT_COLUMNS = ("theta_c", "theta_t", "tip_acc")
_KAPPA = re.compile(r"kappa_\d+")
# Allowed deviation of one time step from 1/sample_rate_hz (format page: "within 1 %").
_STEP_TOLERANCE = 0.01

StrPath = str | os.PathLike[str]


def _fail(source: str, message: str) -> NoReturn:
    raise InputError(f"{source}: {message}")


def _show(text: str, limit: int = 40) -> str:
    # repr() keeps the message on one line whatever the file holds.
    return repr(text if len(text) <= limit else text[:limit] + "...")


def _where(row: int, line_numbers: Sequence[int] | None) -> str:
    """Name the 0-based data row ``row`` as users count: 1-based, plus the file line if known."""
    if line_numbers is None:
        return f"row {row + 1}"
    return f"row {row + 1} (line {int(line_numbers[row])})"


# --- validation shared by the reader, the writer and in-memory construction ----------------


def _check_format(metadata: Mapping[str, Any], source: str) -> None:
    if "format" not in metadata:
        hint = f"the first line must be '# format: \"{FORMAT}\"'"
        _fail(source, f"missing required metadata key 'format' ({hint})")
    if metadata["format"] != FORMAT:
        _fail(source, f'format is {json.dumps(metadata["format"])}, this reader reads "{FORMAT}"')


def _is_number(value: Any) -> bool:
    # bool is an int to Python, but `true` is no sample rate or position.
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _normalize_metadata(metadata: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Check the metadata and return a copy holding exactly what a read of it would give."""
    if not isinstance(metadata, Mapping):
        _fail(source, f"metadata must be a mapping, got {type(metadata).__name__}")
    result: dict[str, Any] = {}
    for key, value in metadata.items():
        if not isinstance(key, str) or not key or key != key.strip() or any(c in key for c in ":\r\n"):
            _fail(source, f"metadata key {key!r} cannot be written as '# key: value'")
        try:
            # A JSON round trip both proves the value can be written and copies it, so a record
            # in memory never differs from the same record read back (tuples become lists).
            result[key] = json.loads(json.dumps(value, allow_nan=False))
        except (TypeError, ValueError) as exc:
            _fail(source, f"metadata {key!r} cannot be written as JSON ({exc})")
    _check_format(result, source)
    if "sample_rate_hz" not in result:
        _fail(source, "missing required metadata key 'sample_rate_hz'")
    rate = result["sample_rate_hz"]
    if not _is_number(rate) or rate <= 0:
        _fail(source, f"metadata 'sample_rate_hz' must be a positive number, got {json.dumps(rate)}")
    if "kappa_positions_m" in result:
        positions = result["kappa_positions_m"]
        if not isinstance(positions, list) or not all(_is_number(x) for x in positions):
            shown = json.dumps(positions)
            _fail(source, f"metadata 'kappa_positions_m' must be a list of numbers, got {shown}")
    return result


def _check_names(names: Sequence[Any], metadata: Mapping[str, Any], source: str) -> None:
    """Check the column names against the format and the (already checked) metadata."""
    seen: set[str] = set()
    for i, name in enumerate(names):
        if not isinstance(name, str) or not name:
            _fail(source, f"column {i + 1} has no name")
        # A comma or line break would split the header; '#' starts a comment for pandas.
        if name != name.strip() or any(c in name for c in ",#\r\n"):
            _fail(source, f"column name {_show(name)} cannot be written in a header")
        if name in seen:
            _fail(source, f"column {name!r} appears twice in the header")
        seen.add(name)
    for name in REQUIRED_COLUMNS:
        if name not in seen:
            _fail(source, f"required column {name!r} is missing")
    kappa = [name for name in names if _KAPPA.fullmatch(name)]
    if not kappa and not any(name in seen for name in OUTPUT_COLUMNS):
        _fail(source, "no measured output: need at least one of theta_c, theta_t, tip_acc, kappa_k")
    expected = {f"kappa_{k}" for k in range(1, len(kappa) + 1)}
    if set(kappa) != expected:
        got = ", ".join(kappa)
        _fail(source, f"curvature columns must be kappa_1..kappa_{len(kappa)} without gaps, got {got}")
    positions = metadata.get("kappa_positions_m")
    if kappa and positions is None:
        _fail(source, f"columns kappa_1..kappa_{len(kappa)} need metadata 'kappa_positions_m'")
    if positions is not None and len(positions) != len(kappa):
        _fail(
            source,
            f"'kappa_positions_m' lists {len(positions)} positions but there are {len(kappa)} kappa columns",
        )


def _normalize_columns(
    columns: Mapping[str, ArrayLike], sample_rate_hz: float, source: str, line_numbers: Sequence[int] | None
) -> dict[str, np.ndarray]:
    """Check the values and return read-only float64 copies, in the given column order."""
    result: dict[str, np.ndarray] = {}
    for name, values in columns.items():
        try:
            raw = np.asarray(values)
        except ValueError as exc:
            _fail(source, f"column {name!r} is not a sequence of numbers ({exc})")
        if raw.dtype.kind not in "iuf":
            _fail(source, f"column {name!r} holds {raw.dtype} values, not real numbers")
        if raw.ndim != 1:
            _fail(source, f"column {name!r} must be one-dimensional, got shape {raw.shape}")
        array = np.array(raw, dtype=np.float64)
        array.setflags(write=False)
        result[name] = array
    n = len(result["t"])
    for name, array in result.items():
        if len(array) != n:
            _fail(source, f"column {name!r} has {len(array)} values but 't' has {n}")
    if n == 0:
        _fail(source, "no data rows")
    # Report the earliest offending row, and the leftmost column within it.
    first_bad: tuple[int, str] | None = None
    for name, array in result.items():
        bad = np.flatnonzero(~np.isfinite(array))
        if bad.size and (first_bad is None or bad[0] < first_bad[0]):
            first_bad = (int(bad[0]), name)
    if first_bad is not None:
        row, name = first_bad
        value = float(result[name][row])
        _fail(source, f"{_where(row, line_numbers)}, column {name!r}: non-finite value {value!r}")
    t = result["t"]
    step = np.diff(t)
    back = np.flatnonzero(step <= 0)
    if back.size:
        k = int(back[0]) + 1
        where = _where(k, line_numbers)
        _fail(
            source, f"{where}: t = {float(t[k])!r} s is not after t = {float(t[k - 1])!r} s of the row before"
        )
    nominal = 1.0 / sample_rate_hz
    off = np.flatnonzero(np.abs(step - nominal) > _STEP_TOLERANCE * nominal)
    if off.size:
        k = int(off[0]) + 1
        _fail(
            source,
            f"{_where(k, line_numbers)}: time step {step[k - 1]:.6g} s is not within 1 % of "
            f"1/sample_rate_hz = {nominal:.6g} s",
        )
    return result


# --- the record -----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False, repr=False)
class Record:
    """One experiment, valid by construction (building an invalid one raises InputError).

    Fields:
        metadata: every ``# key: value`` of the file, JSON values, unknown keys included.
            ``sample_rate_hz`` [Hz] is the sampling (and control) frequency;
            ``kappa_positions_m`` [m] are the strain-gauge positions along the link.
        columns: every column in file order, unknown ones included, as read-only float64
            arrays of equal length, in SI units: ``t`` [s], ``tau`` [N m], ``theta_c`` and
            ``theta_t`` [rad], ``tip_acc`` [rad/s^2], ``kappa_k`` [1/m].
        source: the file the record came from or goes to, or ``"<memory>"``; it starts
            every error message about the record.
        line_numbers: (not stored) the file line of each data row, so that errors found
            while constructing name the line too; :func:`read_record` sets it.

    The fields are copies: changing the mappings handed in does not change the record.
    """

    metadata: dict[str, Any]
    columns: dict[str, np.ndarray]
    source: str = "<memory>"
    line_numbers: InitVar[Sequence[int] | None] = None

    def __post_init__(self, line_numbers: Sequence[int] | None) -> None:
        metadata = _normalize_metadata(self.metadata, self.source)
        if not isinstance(self.columns, Mapping):
            _fail(self.source, f"columns must be a mapping, got {type(self.columns).__name__}")
        _check_names(list(self.columns), metadata, self.source)
        columns = _normalize_columns(self.columns, metadata["sample_rate_hz"], self.source, line_numbers)
        # frozen=True forbids plain assignment; this is the one place the copies are installed.
        object.__setattr__(self, "metadata", metadata)
        object.__setattr__(self, "columns", columns)

    def __repr__(self) -> str:
        return f"Record(source={self.source!r}, n_samples={self.n_samples}, columns={list(self.columns)})"

    @property
    def n_samples(self) -> int:
        """Number of data rows."""
        return len(self.columns["t"])

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], strictly increasing, uniform at :attr:`sample_rate_hz`."""
        return self.columns["t"]

    @property
    def tau(self) -> np.ndarray:
        """Commanded motor torque [N m], held over ``[t, t + 1/sample_rate_hz)``."""
        return self.columns["tau"]

    @property
    def sample_rate_hz(self) -> float:
        """Sampling (and control) frequency [Hz]."""
        return float(self.metadata["sample_rate_hz"])

    @property
    def kappa_positions_m(self) -> tuple[float, ...] | None:
        """Positions ``x_k`` [m] of the curvature columns ``kappa_k``, or None if not given."""
        positions = self.metadata.get("kappa_positions_m")
        return None if positions is None else tuple(float(x) for x in positions)

    def has(self, name: str) -> bool:
        """Whether the record has column ``name``."""
        return name in self.columns

    def column(self, name: str, *, needed_by: str | None = None) -> np.ndarray:
        """Column ``name`` (read-only, SI units); InputError naming ``needed_by`` if it is absent."""
        if name not in self.columns:
            reason = "absent" if needed_by is None else f"required by {needed_by} but absent"
            _fail(self.source, f"column {name!r} is {reason}")
        return self.columns[name]


# --- reading --------------------------------------------------------------------------------


def _read_text(path: StrPath, source: str) -> str:
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        _fail(source, "no such file")
    except IsADirectoryError:
        _fail(source, "is a directory, not a record file")
    except OSError as exc:
        _fail(source, f"cannot read ({exc.strerror or exc})")
    try:
        # utf-8-sig: spreadsheet programs like to prepend a byte-order mark.
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        _fail(source, f"not UTF-8 text (line {line} holds byte 0x{raw[exc.start]:02x})")
    return text.replace("\r\n", "\n")


def _decode_json(raw: str, key: str, line: int, source: str) -> Any:
    def refuse_constant(name: str) -> NoReturn:
        raise ValueError(f"{name} is not JSON")

    try:
        return json.loads(raw, parse_constant=refuse_constant)
    except ValueError as exc:
        reason = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)
        _fail(source, f"line {line}: value of {key!r} is not valid JSON ({reason}): {_show(raw.strip())}")


def _parse_metadata(lines: list[tuple[int, str]], source: str) -> dict[str, Any]:
    entries: dict[str, tuple[int, str]] = {}
    for number, line in lines:
        key, colon, raw = line[1:].partition(":")
        key = key.strip()
        if not colon or not key:
            _fail(source, f"line {number}: expected '# key: value', got {_show(line)}")
        if key in entries:
            _fail(source, f"line {number}: metadata key {key!r} repeats line {entries[key][0]}")
        entries[key] = (number, raw)
    # The format decides how to read everything else, so it is judged before anything else.
    if "format" in entries:
        number, raw = entries["format"]  # so lines is not empty either
        _check_format({"format": _decode_json(raw, "format", number, source)}, source)
        if number != lines[0][0]:
            _fail(source, f"line {number}: 'format' must be the first metadata line")
    else:
        _check_format({}, source)
    metadata = {key: _decode_json(raw, key, number, source) for key, (number, raw) in entries.items()}
    return _normalize_metadata(metadata, source)


def _parses(lines: Sequence[str]) -> bool:
    try:
        _to_floats(lines)
    except ValueError:
        return False
    return True


def _to_floats(lines: Sequence[str]) -> np.ndarray:
    # numpy.loadtxt is what the format page promises the file to be readable by, so it decides
    # what a number is, on the fast path and when hunting for the offending cell alike.
    return np.loadtxt(lines, delimiter=",", comments=None, dtype=np.float64, ndmin=2)


def _first_non_number(rows: list[str], numbers: list[int], names: list[str], source: str) -> NoReturn:
    """Find and report the first cell loadtxt refused, by bisection (a few whole-file passes)."""
    lo, hi = 0, len(rows)  # rows[:lo] all parse; the first bad row is in rows[lo:hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _parses(rows[lo:mid]):
            lo = mid
        else:
            hi = mid
    for name, cell in zip(names, rows[lo].split(","), strict=True):
        # loadtxt skips a blank line instead of refusing it, so a blank cell is judged here.
        if not cell.strip() or not _parses([cell]):
            _fail(source, f"{_where(lo, numbers)}, column {name!r}: {_show(cell)} is not a number")
    _fail(source, f"{_where(lo, numbers)}: cannot be read as numbers")


def read_record(path: StrPath) -> Record:
    """Read and validate a flexsym-record/1 file; refuse anything the format does not allow.

    Refused, each with one InputError naming the file and the key, column, row or line:
    a missing, unreadable, empty or non-UTF-8 file; a metadata line that is not
    ``# key: value`` with a JSON value; a missing ``format`` or ``sample_rate_hz``, a ``format``
    other than flexsym-record/1 or not on the first metadata line; a missing ``t`` or ``tau``,
    no measured output, duplicate or unnamed columns; ``kappa_k`` columns that are not
    ``kappa_1..kappa_K``, lack ``kappa_positions_m`` or do not match its length; no data rows,
    a row with the wrong number of cells, a non-numeric cell, NaN or inf in any column
    (optional and unknown ones too: downstream code cannot handle them); ``t`` not strictly
    increasing or a time step off ``1/sample_rate_hz`` by more than 1 %.
    Unknown metadata keys and unknown columns are kept.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> import numpy as np
    >>> import flexsym as fx
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "run.csv"
    >>> t = np.arange(400) / 4000.0
    >>> _ = fx.write_record(path, {"t": t, "tau": 0.1 * np.sin(t), "theta_c": t**2}, sample_rate_hz=4000)
    >>> rec = fx.read_record(path)
    >>> rec.n_samples, rec.sample_rate_hz
    (400, 4000.0)
    >>> bool(np.array_equal(rec.columns["theta_c"], t**2))  # written so that it reads back exactly
    True
    """
    source = str(path)
    text = _read_text(path, source)
    lines = [(number, line) for number, line in enumerate(text.split("\n"), start=1) if line.strip()]
    if not lines:
        _fail(source, "the file is empty")
    header_at = next((i for i, (_, line) in enumerate(lines) if not line.startswith("#")), len(lines))
    metadata = _parse_metadata(lines[:header_at], source)
    if header_at == len(lines):
        _fail(source, "no header line after the metadata")
    header_line, header = lines[header_at]
    names = [name.strip() for name in header.split(",")]
    _check_names(names, metadata, source)

    body = lines[header_at + 1 :]
    numbers = [number for number, _ in body]
    rows = [line for _, line in body]
    if not rows:
        _fail(source, f"no data rows after the header on line {header_line}")
    commas = np.fromiter((row.count(",") for row in rows), dtype=np.int64, count=len(rows))
    wrong = np.flatnonzero(commas != len(names) - 1)
    if wrong.size:
        k = int(wrong[0])
        if rows[k].startswith("#"):
            _fail(source, f"line {numbers[k]}: '#' lines must come before the header (line {header_line})")
        _fail(source, f"{_where(k, numbers)} has {commas[k] + 1} cells, the header has {len(names)}")
    try:
        data = _to_floats(rows)
    except ValueError:
        _first_non_number(rows, numbers, names, source)
    columns = dict(zip(names, data.T, strict=True))
    return Record(metadata, columns, source, numbers)


# --- writing --------------------------------------------------------------------------------


def _format(record: Record) -> str:
    meta = [f"# format: {json.dumps(FORMAT)}"]
    meta += [
        f"# {key}: {json.dumps(value, ensure_ascii=False, allow_nan=False)}"
        for key, value in record.metadata.items()
        if key != "format"
    ]
    # repr() of a Python float is the shortest text that reads back to the same bits.
    values = [array.tolist() for array in record.columns.values()]
    rows = [",".join(map(repr, row)) for row in zip(*values, strict=True)]
    return "\n".join([*meta, ",".join(record.columns), *rows]) + "\n"


def write_record(
    path: StrPath | Record | Mapping[str, ArrayLike],
    data: Record | Mapping[str, ArrayLike] | StrPath,
    /,
    *,
    sample_rate_hz: float | None = None,
    **metadata: Any,
) -> Record:
    """Validate and write a flexsym-record/1 file atomically; return the record written.

    The record and the path may come in either order, ``write_record(path, record)`` or, like
    ``save_arm(arm, path)``, ``write_record(record, path)``: a record is never a path.

    ``data`` is a :class:`Record` (its metadata, updated by the keyword arguments) or a
    mapping of column name to values in SI units, in the order the columns are to appear;
    ``sample_rate_hz`` [Hz] and the other keyword arguments are then the metadata
    (``format`` is filled in). The same rules as :func:`read_record` apply, checked before
    anything touches the disk; a refused or failed write leaves no file behind and an
    existing file unchanged. Floats are written so that reading the file back is bit-exact.

    Examples
    --------
    A simulated run as a record, written and read back:

    >>> import math, pathlib, tempfile
    >>> import flexsym as fx
    >>> arm = fx.preset("dma")
    >>> run = fx.simulate(arm, fx.plan(arm, theta_f=math.pi / 2, T=1.5), duration=2.0, seed=0)
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "run.csv"
    >>> written = fx.write_record(run.to_record(), path)  # either order: a record is never a path
    >>> list(fx.read_record(path).columns) == list(written.columns)
    True
    """
    if isinstance(path, Record | Mapping):
        path, data = data, path
    source = str(path)
    if isinstance(data, Record):
        merged = dict(data.metadata)
        columns: Mapping[str, ArrayLike] = data.columns
    else:
        merged = {"format": FORMAT}
        columns = data
    if sample_rate_hz is not None:
        merged["sample_rate_hz"] = sample_rate_hz
    merged.update(metadata)
    record = Record(merged, dict(columns) if isinstance(columns, Mapping) else columns, source)
    try:
        write_text(path, _format(record))
    except OSError as exc:
        _fail(source, f"cannot write ({exc.strerror or exc})")
    return record
