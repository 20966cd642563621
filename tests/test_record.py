"""flexsym-record/1: the example file, bit-exact round trips, and every refusal of the format page."""

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from flexsym.errors import InputError
from flexsym.files.record import FORMAT, Record, read_record, write_record

# A small valid record; the refusal tests break one thing in it. Its rows are lines 5..8.
BASE = [
    '# format: "flexsym-record/1"',
    "# sample_rate_hz: 4.0",
    "# kappa_positions_m: [0.1, 0.2]",
    "t,tau,theta_c,kappa_1,kappa_2",
    "0.0,0.0,0.0,0.0,0.0",
    "0.25,0.5,0.01,1e-05,2e-05",
    "0.5,0.5,0.02,3e-05,4e-05",
    "0.75,0.0,0.03,5e-05,6e-05",
]
HEADER = BASE[3].split(",")


def _cell(row: int, column: str, value: str):
    """Edit: set one cell, row counted from 1 as in the messages."""

    def edit(lines):
        cells = lines[3 + row].split(",")
        cells[HEADER.index(column)] = value
        lines[3 + row] = ",".join(cells)
        return lines

    return edit


def _line(number: int, text: str | None):
    """Edit: replace (or with None delete) file line `number`, counted from 1."""

    def edit(lines):
        if text is None:
            del lines[number - 1]
        else:
            lines[number - 1] = text
        return lines

    return edit


def _drop_column(name: str):
    def edit(lines):
        j = lines[3].split(",").index(name)
        for i in range(3, len(lines)):
            cells = lines[i].split(",")
            del cells[j]
            lines[i] = ",".join(cells)
        return lines

    return edit


def _rename_column(old: str, new: str):
    def edit(lines):
        lines[3] = ",".join(new if c == old else c for c in lines[3].split(","))
        return lines

    return edit


def _write_lines(path: Path, lines) -> Path:
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _bits(array: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=np.float64).view(np.int64)


def _refusal(path: Path, *fragments: str) -> str:
    with pytest.raises(InputError) as caught:
        read_record(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    return message


# --- the example ------------------------------------------------------------------------


def test_a_bench_record_reads(slew_record_path):
    record = read_record(slew_record_path)
    assert record.n_samples == 12800
    assert list(record.columns) == ["t", "tau", "theta_c", "theta_t", "tip_acc"] + [
        f"kappa_{k}" for k in range(1, 8)
    ]
    assert record.sample_rate_hz == 4000.0
    assert record.kappa_positions_m is not None and len(record.kappa_positions_m) == 7
    assert record.t[1] - record.t[0] == 0.00025
    assert record.metadata["controller"]["kp"] == 36.25
    assert record.source == str(slew_record_path)
    assert all(array.dtype == np.float64 and array.shape == (12800,) for array in record.columns.values())


def test_a_bench_record_reads_fast(slew_record_path):
    best = min(_timed(lambda: read_record(slew_record_path)) for _ in range(3))
    assert best < 0.5


def _timed(action) -> float:
    start = time.perf_counter()
    action()
    return time.perf_counter() - start


def test_record_is_frozen_and_its_arrays_read_only(slew_record_path):
    record = read_record(slew_record_path)
    with pytest.raises(dataclasses.FrozenInstanceError):
        record.source = "other"  # type: ignore[misc]
    with pytest.raises(ValueError):
        record.t[0] = 1.0


# --- round trips --------------------------------------------------------------------------


def test_round_trip_of_a_bench_record_is_bit_exact(tmp_path, slew_record_path):
    original = read_record(slew_record_path)
    target = tmp_path / "copy.csv"
    written = write_record(target, original)
    again = read_record(target)
    assert list(again.columns) == list(original.columns)
    assert again.metadata == original.metadata == written.metadata
    for name, array in original.columns.items():
        np.testing.assert_array_equal(_bits(again.columns[name]), _bits(array))
    # Writing what was read reproduces the file byte for byte.
    write_record(tmp_path / "copy2.csv", again)
    assert (tmp_path / "copy2.csv").read_bytes() == target.read_bytes()


def test_round_trip_of_awkward_floats_is_bit_exact(tmp_path):
    rng = np.random.default_rng(1)
    n = 2000
    values = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    values[:6] = [5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -0.0, 0.1, 1 / 3]
    columns = {
        "t": np.arange(n) / 3.0,
        "tau": values,
        "theta_t": values[::-1].copy(),
        "raw_adc": np.arange(n),
    }
    target = tmp_path / "awkward.csv"
    write_record(target, columns, sample_rate_hz=3, arm="dma")
    again = read_record(target)
    for name, array in columns.items():
        np.testing.assert_array_equal(_bits(again.columns[name]), _bits(array))
    assert again.metadata == {"format": FORMAT, "sample_rate_hz": 3, "arm": "dma"}


def test_written_file_has_the_format_layout_and_loads_with_numpy(tmp_path):
    target = tmp_path / "layout.csv"
    columns = {"t": [0.0, 0.5, 1.0], "tau": [0.0, 1.5, -2.0], "theta_c": [0.0, 0.0, 0.25]}
    write_record(target, columns, sample_rate_hz=2.0, description="café, «test»", controller={"kp": 1})
    lines = target.read_text(encoding="utf-8").splitlines()
    assert lines == [
        '# format: "flexsym-record/1"',
        "# sample_rate_hz: 2.0",
        '# description: "café, «test»"',
        '# controller: {"kp": 1}',
        "t,tau,theta_c",
        "0.0,0.0,0.0",
        "0.5,1.5,0.0",
        "1.0,-2.0,0.25",
    ]
    loaded = np.loadtxt(target, delimiter=",", comments="#", skiprows=5)
    np.testing.assert_array_equal(loaded, np.column_stack(list(columns.values())))


def test_unknown_metadata_and_columns_are_kept(tmp_path):
    lines = BASE[:3] + ['# rig: {"bench": 2, "notes": ["a", "b"]}', "# operator: null"] + BASE[3:]
    lines[5] += ",strain_raw"
    for i in range(6, len(lines)):
        lines[i] += f",{i}"
    record = read_record(_write_lines(tmp_path / "extra.csv", lines))
    assert record.metadata["rig"] == {"bench": 2, "notes": ["a", "b"]}
    assert "operator" in record.metadata and record.metadata["operator"] is None
    assert list(record.columns)[-1] == "strain_raw"
    np.testing.assert_array_equal(record.column("strain_raw"), [6, 7, 8, 9])
    again = read_record(write_record(tmp_path / "again.csv", record).source)
    assert again.metadata == record.metadata
    assert list(again.columns) == list(record.columns)


def test_blank_lines_crlf_and_bom_are_accepted_and_line_numbers_stay_exact(tmp_path):
    lines = BASE[:4] + [""] + BASE[4:6] + ["   "] + BASE[6:]
    path = tmp_path / "loose.csv"
    path.write_bytes(b"\xef\xbb\xbf" + ("\r\n".join(lines) + "\r\n\n").encode())
    assert read_record(path).n_samples == 4
    lines[9] = lines[9].replace("0.03", "oops")
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    _refusal(path, "row 4 (line 10)", "'theta_c'", "'oops'")


# --- the Record API -----------------------------------------------------------------------


def test_column_names_who_needs_a_missing_column(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _write_lines(tmp_path / "run.csv", BASE)
    record = read_record("run.csv")
    assert record.has("theta_c") and not record.has("theta_t")
    assert record.column("theta_c")[1] == 0.01
    with pytest.raises(InputError) as caught:
        record.column("theta_t", needed_by="diagnose")
    assert str(caught.value) == "run.csv: column 'theta_t' is required by diagnose but absent"
    with pytest.raises(InputError, match=r"^run\.csv: column 'tip_acc' is absent$"):
        record.column("tip_acc")


def test_record_properties():
    record = Record(
        {"format": FORMAT, "sample_rate_hz": 2}, {"t": [0, 0.5], "tau": [1, 2], "tip_acc": [0, 0]}
    )
    assert record.sample_rate_hz == 2.0 and isinstance(record.sample_rate_hz, float)
    assert record.kappa_positions_m is None
    np.testing.assert_array_equal(record.tau, [1.0, 2.0])
    assert record.t.dtype == np.float64
    assert "n_samples=2" in repr(record)


def test_record_in_memory_is_validated_and_copied():
    with pytest.raises(InputError, match=r"^<memory>: row 2: t = 0\.0 s is not after"):
        Record({"format": FORMAT, "sample_rate_hz": 1.0}, {"t": [0.0, 0.0], "tau": [0, 0], "theta_c": [0, 0]})
    tau = np.array([1.0, 2.0])
    metadata = {"format": FORMAT, "sample_rate_hz": 1.0, "kappa_positions_m": (0.3,)}
    record = Record(metadata, {"t": [0.0, 1.0], "tau": tau, "kappa_1": [0.0, 0.0]})
    tau[0] = 99.0
    metadata["sample_rate_hz"] = 5.0
    assert record.tau[0] == 1.0 and record.sample_rate_hz == 1.0
    assert record.metadata["kappa_positions_m"] == [0.3]  # as it would read back
    assert record.kappa_positions_m == (0.3,)


# --- what a reader must refuse --------------------------------------------------------------

REFUSALS = [
    # metadata
    ("format missing", _line(1, None), ["missing required metadata key 'format'"]),
    ("format not first", lambda ls: [ls[1], ls[0], *ls[2:]], ["line 2", "'format' must be the first"]),
    ("format other", _line(1, '# format: "flexsym-record/2"'), ['format is "flexsym-record/2"']),
    ("format not JSON", _line(1, "# format: flexsym-record/1"), ["line 1", "'format'", "not valid JSON"]),
    ("sample rate missing", _line(2, None), ["missing required metadata key 'sample_rate_hz'"]),
    ("sample rate zero", _line(2, "# sample_rate_hz: 0"), ["'sample_rate_hz' must be a positive number"]),
    ("sample rate text", _line(2, '# sample_rate_hz: "4 kHz"'), ["'sample_rate_hz'", '"4 kHz"']),
    ("sample rate true", _line(2, "# sample_rate_hz: true"), ["'sample_rate_hz' must be a positive number"]),
    ("value not JSON", _line(3, "# kappa_positions_m: [0.1, 0.2"), ["line 3", "'kappa_positions_m'", "JSON"]),
    ("NaN is not JSON", _line(2, "# sample_rate_hz: NaN"), ["line 2", "'sample_rate_hz'", "NaN is not JSON"]),
    ("no key", _line(3, "# just a remark"), ["line 3", "expected '# key: value'"]),
    ("empty key", _line(3, "# : 1"), ["line 3", "expected '# key: value'"]),
    ("key twice", _line(3, "# sample_rate_hz: 4.0"), ["line 3", "'sample_rate_hz' repeats line 2"]),
    # columns
    ("t missing", _rename_column("t", "time"), ["required column 't' is missing"]),
    ("tau missing", _drop_column("tau"), ["required column 'tau' is missing"]),
    (
        "no measured output",
        lambda ls: _line(3, None)(
            _drop_column("kappa_2")(_drop_column("kappa_1")(_drop_column("theta_c")(ls)))
        ),
        ["no measured output"],
    ),
    ("column twice", _rename_column("kappa_2", "theta_c"), ["'theta_c' appears twice"]),
    ("unnamed column", _rename_column("kappa_2", ""), ["column 5 has no name"]),
    (
        "kappa without positions",
        _line(3, '# arm: "dma"'),
        ["kappa_1..kappa_2 need metadata 'kappa_positions_m'"],
    ),
    (
        "kappa count",
        _line(3, "# kappa_positions_m: [0.1, 0.2, 0.3]"),
        ["lists 3 positions", "2 kappa columns"],
    ),
    ("kappa gap", _rename_column("kappa_2", "kappa_3"), ["kappa_1..kappa_2 without gaps", "kappa_3"]),
    ("kappa from 0", _rename_column("kappa_1", "kappa_0"), ["without gaps", "kappa_0"]),
    (
        "positions not numbers",
        _line(3, '# kappa_positions_m: ["a", 0.2]'),
        ["'kappa_positions_m'", "numbers"],
    ),
    (
        "positions unused",
        lambda ls: _drop_column("kappa_2")(_drop_column("kappa_1")(ls)),
        ["but there are 0"],
    ),
    # cells
    ("text in t", _cell(3, "t", "half"), ["row 3 (line 7)", "column 't'", "'half' is not a number"]),
    ("decimal comma", _cell(2, "tau", "0,5"), ["row 2 (line 6) has 6 cells, the header has 5"]),
    ("semicolon", _cell(4, "tau", "0;5"), ["row 4 (line 8)", "column 'tau'", "'0;5'"]),
    ("empty cell", _cell(1, "theta_c", ""), ["row 1 (line 5)", "column 'theta_c'", "is not a number"]),
    ("text in optional", _cell(4, "kappa_2", "n/a"), ["row 4 (line 8)", "column 'kappa_2'", "'n/a'"]),
    ("NaN in t", _cell(2, "t", "nan"), ["row 2 (line 6)", "column 't'", "non-finite"]),
    ("inf in tau", _cell(3, "tau", "-inf"), ["row 3 (line 7)", "column 'tau'", "non-finite value -inf"]),
    ("NaN in optional", _cell(4, "theta_c", "NaN"), ["row 4 (line 8)", "column 'theta_c'", "non-finite"]),
    ("too few cells", _line(6, "0.25,0.5,0.01,1e-05"), ["row 2 (line 6) has 4 cells, the header has 5"]),
    ("too many cells", _line(8, BASE[7] + ",1"), ["row 4 (line 8) has 6 cells"]),
    (
        "comment after header",
        _line(7, "# sample_rate_hz: 8"),
        ["line 7", "'#' lines must come before the header"],
    ),
    # time
    ("t repeats", _cell(3, "t", "0.25"), ["row 3 (line 7)", "t = 0.25 s is not after t = 0.25 s"]),
    ("t goes back", _cell(4, "t", "0.1"), ["row 4 (line 8)", "is not after"]),
    ("t not uniform", _cell(3, "t", "0.6"), ["row 3 (line 7)", "time step 0.35 s", "within 1 %"]),
    ("t just off", _cell(2, "t", "0.2526"), ["row 2 (line 6)", "within 1 %"]),
    # structure
    ("only metadata", lambda ls: ls[:3], ["no header line"]),
    ("no data rows", lambda ls: ls[:4], ["no data rows after the header on line 4"]),
]


@pytest.mark.parametrize(
    "edit, fragments", [case[1:] for case in REFUSALS], ids=[case[0] for case in REFUSALS]
)
def test_reader_refuses(tmp_path, edit, fragments):
    path = _write_lines(tmp_path / "bad.csv", edit(list(BASE)))
    _refusal(path, *fragments)


def test_base_record_is_valid(tmp_path):
    # Otherwise the refusals above would prove nothing.
    record = read_record(_write_lines(tmp_path / "good.csv", BASE))
    assert record.n_samples == 4 and record.kappa_positions_m == (0.1, 0.2)


def test_t_within_one_percent_is_accepted(tmp_path):
    path = _write_lines(tmp_path / "jitter.csv", _cell(2, "t", "0.2524")(list(BASE)))
    assert read_record(path).t[1] == 0.2524


@pytest.mark.parametrize(
    "content, fragment",
    [
        (b"", "the file is empty"),
        (b"\n  \n\n", "the file is empty"),
        (
            '# format: "flexsym-record/1"\n# description: "caf\xe9"\n'.encode("latin-1"),
            "not UTF-8 text (line 2",
        ),
    ],
    ids=["empty", "blank", "latin-1"],
)
def test_reader_refuses_unreadable_content(tmp_path, content, fragment):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    _refusal(path, fragment)


def test_reader_refuses_a_missing_file_and_a_directory(tmp_path):
    _refusal(tmp_path / "nowhere.csv", "no such file")
    _refusal(tmp_path, "is a directory")


def test_bad_cell_at_the_end_of_a_large_file_is_found_exactly_and_fast(tmp_path, slew_record_path):
    lines = slew_record_path.read_text(encoding="utf-8").splitlines()
    cells = lines[-1].split(",")
    cells[4] = "1.2.3"
    lines[-1] = ",".join(cells)
    path = _write_lines(tmp_path / "big.csv", lines)
    start = time.perf_counter()
    _refusal(path, f"row 12800 (line {len(lines)})", "column 'tip_acc'", "'1.2.3'")
    assert time.perf_counter() - start < 2.0


# --- what the writer must refuse, leaving nothing behind ------------------------------------

GOOD = {"t": [0.0, 0.25, 0.5], "tau": [0.0, 1.0, 0.0], "theta_c": [0.0, 0.1, 0.2]}

WRITE_REFUSALS = [
    ("sample rate missing", GOOD, {}, "missing required metadata key 'sample_rate_hz'"),
    ("format other", GOOD, {"sample_rate_hz": 4.0, "format": "csv"}, 'format is "csv"'),
    ("tau missing", {"t": [0.0, 0.25], "theta_c": [0, 0]}, {"sample_rate_hz": 4.0}, "'tau' is missing"),
    ("no output", {"t": [0.0, 0.25], "tau": [0, 0]}, {"sample_rate_hz": 4.0}, "no measured output"),
    ("NaN", {**GOOD, "theta_c": [0.0, np.nan, 0.2]}, {"sample_rate_hz": 4.0}, "row 2, column 'theta_c'"),
    (
        "t repeats",
        {**GOOD, "t": [0.0, 0.25, 0.25]},
        {"sample_rate_hz": 4.0},
        "row 3: t = 0.25 s is not after",
    ),
    ("t not uniform", GOOD, {"sample_rate_hz": 5.0}, "row 2: time step 0.25 s is not within 1 %"),
    (
        "lengths differ",
        {**GOOD, "tau": [0.0, 1.0]},
        {"sample_rate_hz": 4.0},
        "'tau' has 2 values but 't' has 3",
    ),
    ("no rows", {"t": [], "tau": [], "theta_c": []}, {"sample_rate_hz": 4.0}, "no data rows"),
    ("text column", {**GOOD, "tau": ["a", "b", "c"]}, {"sample_rate_hz": 4.0}, "column 'tau' holds"),
    (
        "2-D column",
        {**GOOD, "tau": np.zeros((3, 2))},
        {"sample_rate_hz": 4.0},
        "'tau' must be one-dimensional",
    ),
    ("comma in name", {**GOOD, "a,b": [1, 2, 3]}, {"sample_rate_hz": 4.0}, "'a,b' cannot be written"),
    ("hash in name", {**GOOD, "#x": [1, 2, 3]}, {"sample_rate_hz": 4.0}, "'#x' cannot be written"),
    ("colon in key", GOOD, {"sample_rate_hz": 4.0, "a:b": 1}, "key 'a:b' cannot be written"),
    ("not JSON", GOOD, {"sample_rate_hz": 4.0, "when": object()}, "'when' cannot be written as JSON"),
    ("NaN metadata", GOOD, {"sample_rate_hz": float("nan")}, "'sample_rate_hz' cannot be written as JSON"),
    (
        "kappa alone",
        {**GOOD, "kappa_1": [0, 0, 0]},
        {"sample_rate_hz": 4.0},
        "need metadata 'kappa_positions_m'",
    ),
    (
        "kappa count",
        {**GOOD, "kappa_1": [0, 0, 0]},
        {"sample_rate_hz": 4.0, "kappa_positions_m": [0.1, 0.2]},
        "lists 2 positions but there are 1",
    ),
]


@pytest.mark.parametrize(
    "columns, metadata, fragment", [c[1:] for c in WRITE_REFUSALS], ids=[c[0] for c in WRITE_REFUSALS]
)
def test_writer_refuses_and_leaves_no_file(tmp_path, columns, metadata, fragment):
    target = tmp_path / "out.csv"
    with pytest.raises(InputError) as caught:
        write_record(target, columns, **metadata)
    message = str(caught.value)
    assert message.startswith(f"{target}: ") and "\n" not in message
    assert fragment in message, message
    assert list(tmp_path.iterdir()) == []


def test_refused_write_keeps_the_existing_file(tmp_path):
    target = tmp_path / "out.csv"
    write_record(target, GOOD, sample_rate_hz=4.0)
    before = target.read_bytes()
    with pytest.raises(InputError):
        write_record(target, {**GOOD, "tau": [0.0, np.inf, 0.0]}, sample_rate_hz=4.0)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_failure_while_writing_leaves_no_file(tmp_path, monkeypatch):
    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    target = tmp_path / "out.csv"
    with pytest.raises(InputError, match="cannot write"):
        write_record(target, GOOD, sample_rate_hz=4.0)
    assert list(tmp_path.iterdir()) == []


def test_writer_into_a_missing_directory_is_refused(tmp_path):
    with pytest.raises(InputError, match=r"cannot write \(No such file or directory\)"):
        write_record(tmp_path / "missing" / "out.csv", GOOD, sample_rate_hz=4.0)


def test_writer_merges_keywords_into_a_record(tmp_path):
    record = read_record(_write_lines(tmp_path / "in.csv", BASE))
    written = write_record(tmp_path / "out.csv", record, description="second take", sample_rate_hz=4)
    assert list(written.metadata) == ["format", "sample_rate_hz", "kappa_positions_m", "description"]
    text = (tmp_path / "out.csv").read_text(encoding="utf-8")
    assert text.startswith('# format: "flexsym-record/1"\n# sample_rate_hz: 4\n')
    assert json.loads(text.splitlines()[3].partition(": ")[2]) == "second take"
