"""Property-based tests of the borders (issue 20): whatever a record, an arm file or a numeric argument holds, the
command line ends in exit 0 with valid JSON, or in exit 2 (bad input) / 1 (a solver that failed) with one line on
stderr; never a traceback, never a hang past TIME_LIMIT.

Two hypothesis profiles: FAST in the default suite (a few dozen examples per property, the whole file well under a
minute), SLOW under `-m slow` (`make test-slow`), ten times as many.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexsym.cli import main

TIME_LIMIT = 60.0  #: s, per command: past it the command counts as hung
FAST = settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
# CI runs the same 250 examples each time (derandomize), so a red run is a change of the code, not a draw;
# FLEXSYM_FUZZ_RANDOM=1 draws new ones, to explore (how the payload of 3.5e14 kg was found)
SLOW = settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck),
                derandomize=not os.environ.get("FLEXSYM_FUZZ_RANDOM"))


class _Hang(Exception):
    pass


def _run(argv: list[str]) -> tuple[int, str, str]:
    """The command line in this process, with the time limit; any exception escaping it fails the test."""
    out, err = io.StringIO(), io.StringIO()

    def alarm(signum, frame):
        raise _Hang(f"{argv} ran past {TIME_LIMIT:g} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, TIME_LIMIT)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return rc, out.getvalue(), err.getvalue()


def _holds(argv: list[str]) -> None:
    """The property: exit 0 and one JSON object on stdout, or exit 1/2 and one `error:` line on stderr."""
    rc, out, err = _run(argv)
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert "Traceback" not in err and "internal error" not in err and "Warning:" not in err, (argv, err)
    if rc == 0:
        json.loads(out)
        assert not errors, (argv, err)
    else:
        assert rc in (1, 2), (argv, rc, err)
        assert len(errors) == 1 and len(errors[0]) < 2000, (argv, err)


# ---------------------------------------------------------------------------------------------
# records: random cells, columns, headers, metadata, row counts

COLUMNS = ("t", "tau", "theta_c", "theta_t", "tip_acc", "kappa_1", "kappa_2", "x", "")
CELLS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                  st.sampled_from(["", " ", "nan", "1e999", "-0", "1,2", "0x1p3", "1_0", "true", "\ufeff1"]),
                  st.text(string.printable, max_size=6))
META_VALUES = st.one_of(st.sampled_from(['"flexsym-record/1"', "4000", "4000.0", "0", "-1", "1e400", "NaN",
                                         "[0.1, 0.3]", "[]", "{}", "null", "true", '"x"', "[1, \"a\"]"]),
                        st.text(string.printable.replace("\n", "").replace("\r", ""), max_size=12))
META_KEYS = st.sampled_from(["format", "sample_rate_hz", "kappa_positions_m", "arm", "controller", "description",
                             "", "sample rate", "format "])


@st.composite
def _random_record(draw) -> str:
    """Anything: random metadata lines, header, cells (mostly refused by the reader, each for its own reason)."""
    meta = ['# format: "flexsym-record/1"'] if draw(st.booleans()) else []
    meta += [f"# {draw(META_KEYS)}: {draw(META_VALUES)}" for _ in range(draw(st.integers(0, 4)))]
    names = draw(st.lists(st.sampled_from(COLUMNS), min_size=0, max_size=7))
    body = [",".join(draw(CELLS) for _ in names) for _ in range(draw(st.integers(0, 8)))]
    return "\n".join([*meta, ",".join(names), *body]) + "\n"


@st.composite
def _valid_record(draw) -> str:
    """A record the reader takes (t, tau, theta_c and random other columns at 100 or 4000 Hz) with random numbers
    of any scale, constant or zero columns among them, and a few cells replaced: the checks past the reader and
    the numerical layers get their turn."""
    rate = draw(st.sampled_from([100, 4000]))
    extra = draw(st.lists(st.sampled_from(["theta_t", "tip_acc", "x"]), unique=True, max_size=3))
    kappas = draw(st.integers(0, 2))
    names = ["t", "tau", "theta_c", *extra] + [f"kappa_{k + 1}" for k in range(kappas)]
    rows = draw(st.integers(1, 4000))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    data = np.empty((rows, len(names)))
    for j in range(1, len(names)):
        kind = draw(st.sampled_from(["noise", "walk", "zero", "constant", "steps"]))
        scale = draw(st.sampled_from([1e-12, 1e-3, 1.0, 1e3, 1e30, 1e300]))
        column = {"noise": rng.standard_normal(rows), "walk": np.cumsum(rng.standard_normal(rows)) / 30,
                  "zero": np.zeros(rows), "constant": np.full(rows, 0.5),
                  "steps": np.round(np.cumsum(rng.standard_normal(rows)) * 10) / 10}[kind]
        data[:, j] = column * scale
    data[:, 0] = np.arange(rows) / rate
    body = [",".join(repr(float(v)) for v in row) for row in data]
    for _ in range(draw(st.integers(0, 2))):
        k = draw(st.integers(0, rows - 1))
        cells = body[k].split(",")
        cells[draw(st.integers(1, len(cells) - 1))] = draw(CELLS)
        body[k] = ",".join(cells)
    meta = ['# format: "flexsym-record/1"', f"# sample_rate_hz: {rate}"]
    if kappas:
        meta.append(f"# kappa_positions_m: {[0.1 * (k + 1) for k in range(kappas)]}")
    return "\n".join([*meta, ",".join(names), *body]) + "\n"


def record_texts() -> st.SearchStrategy[str]:
    return st.one_of(_random_record(), _valid_record())


def _records_property(tmp_path: Path, text: str) -> None:
    path = tmp_path / "record.csv"
    path.write_text(text, encoding="utf-8")
    _holds(["diagnose", str(path), "--no-experiment", "--json"])
    _holds(["identify", str(path), "--json"])
    _holds(["identify-friction", str(path), "--json"])


@FAST
@given(text=record_texts())
def test_any_record_text_ends_in_json_or_one_error_line(tmp_path_factory, text) -> None:
    _records_property(tmp_path_factory.mktemp("rec"), text)


@pytest.mark.slow
@SLOW
@given(text=record_texts())
def test_any_record_text_ends_in_json_or_one_error_line_long(tmp_path_factory, text) -> None:
    _records_property(tmp_path_factory.mktemp("rec"), text)


# ---------------------------------------------------------------------------------------------
# arm files: random keys and values

TABLES = {"": ["name"], "beam": ["length", "EI", "rho"], "hub": ["J0"], "payload": ["Mp", "Jp"],
          "modes": ["count", "damping", "frequencies_hz", "dphi0"], "friction": ["Fs", "Fv"],
          "actuator": ["torque_max", "current_gain"], "sensors": ["encoder_counts_per_rev", "sample_rate_hz"],
          "joint": ["stiffness", "rotor_inertia", "damping"], "effects.gravity": ["tilt", "phase"]}
TOML_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(lambda v: repr(v).replace("inf", "inf")
                                                                             .replace("nan", "nan")),
                        st.integers(-10**20, 10**20).map(str), st.sampled_from(['"dma"', "true", "[]", "[1e-3]",
                                                                                '[0.01, "a"]', "{}", "0", "1e308"]),
                        st.lists(st.floats(-1e3, 1e3), max_size=4).map(lambda v: "[" + ", ".join(map(repr, v)) + "]"))


@st.composite
def arm_texts(draw) -> str:
    from flexsym.files.armfile import preset_toml

    lines = preset_toml("dma").splitlines()
    for _ in range(draw(st.integers(1, 4))):
        table = draw(st.sampled_from(sorted(TABLES)))
        key = draw(st.one_of(st.sampled_from(TABLES[table]), st.text(string.ascii_letters + "_", min_size=1,
                                                                     max_size=8)))
        line = f"{key} = {draw(TOML_VALUES)}"
        if table and draw(st.booleans()):
            lines += [f"[{table}]", line]
        else:
            # replace the key where the preset has it, else add it at the top (the root table)
            hit = next((i for i, x in enumerate(lines) if x.split("=")[0].strip() == key), None)
            lines = lines[:hit] + [line] + lines[hit + 1:] if hit is not None else [line, *lines]
    return "\n".join(lines) + "\n"


def _arms_property(tmp_path: Path, text: str) -> None:
    path = tmp_path / "arm.toml"
    path.write_text(text, encoding="utf-8")
    _holds(["modes", "--arm", str(path), "--json"])
    _holds(["plan", "--arm", str(path), "--json"])


@FAST
@given(text=arm_texts())
def test_any_arm_file_ends_in_json_or_one_error_line(tmp_path_factory, text) -> None:
    _arms_property(tmp_path_factory.mktemp("arm"), text)


@pytest.mark.slow
@SLOW
@given(text=arm_texts())
def test_any_arm_file_ends_in_json_or_one_error_line_long(tmp_path_factory, text) -> None:
    _arms_property(tmp_path_factory.mktemp("arm"), text)


# ---------------------------------------------------------------------------------------------
# numeric arguments of the command line

#: numbers at the borders: absurd, non-finite, negative, zero, tiny, huge, and a few ordinary ones
NUMBERS = st.one_of(st.sampled_from(["0", "-1", "1e9", "1e308", "-1e308", "nan", "inf", "-inf", "1e-300", "5e-324",
                                     "2.2", "0.5", "180", "3", "1e999", "x", "", "1e5"]),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr))
INTEGERS = st.one_of(st.sampled_from(["0", "-1", "1", "3", "19", "10001", "99999999999999999999", "2.5", "x"]),
                     st.integers(-10**12, 10**12).map(str))

#: (command, flag, strategy); commands whose valid values would run for long take the border values only
ARGUMENTS = [
    (["plan", "--json"], "--time", NUMBERS), (["plan", "--json"], "--angle", NUMBERS),
    (["plan", "--json"], "--from", NUMBERS), (["plan", "--json"], "--degree", INTEGERS),
    (["plan", "--json"], "--modes", INTEGERS), (["modes", "--json"], "--modes", INTEGERS),
    (["simulate", "--json"], "--time", st.sampled_from(["1e9", "1e6", "nan", "-1", "0", "inf", "1e308"])),
    (["simulate", "--json"], "--window", st.sampled_from(["1e9", "1e7", "nan", "-1", "0", "inf"])),
    (["simulate", "--json"], "--modes-plant", st.sampled_from(["0", "-1", "1000000", "81", "x"])),
    (["simulate", "--json"], "--seed", st.sampled_from(["-1", "x", "2.5"])),
    (["simulate", "--json"], "--torque-max", st.sampled_from(["0", "-1", "nan", "inf", "x"])),
    (["robustness", "--json"], "--planners", st.sampled_from(["nope", "", ",", "polynomial,nope", "zvd,,"])),
    (["robustness", "--json"], "--freq", st.sampled_from(["1:2:0", "1:2:1e9", "2:1:3", "nan", "a:b:c", "1:2"])),
    (["robustness", "--json"], "--runs-per-task", st.sampled_from(["0", "-5", "x"])),
    (["robustness", "--json"], "--time", st.sampled_from(["1e9", "nan", "-1", "0"])),
    (["experiment", "sweep", "--out", "{tmp}/s.csv", "--json"], "--duration",
     st.sampled_from(["1e9", "1e7", "nan", "-1", "0", "inf"])),
    (["experiment", "sweep", "--out", "{tmp}/s.csv", "--json"], "--f1", st.sampled_from(["1e9", "0", "-1", "nan"])),
    (["experiment", "friction", "--out", "{tmp}/f.csv", "--json"], "--dwell",
     st.sampled_from(["1e9", "1e7", "nan", "-1", "0"])),
    (["experiment", "friction", "--out", "{tmp}/f.csv", "--json"], "--speeds",
     st.sampled_from(["1e9", "nan", "0", "", ",", "1,,2", "-1e300"])),
    (["compare", "--json"], "--time", st.sampled_from(["1e9", "nan", "-1", "0"])),
]


def _arguments_property(tmp_path: Path, case: int, value: str) -> None:
    base, flag, _ = ARGUMENTS[case]
    argv = [a.replace("{tmp}", str(tmp_path)) for a in base]
    _holds([*argv, f"{flag}={value}"])


@FAST
@given(data=st.data())
def test_any_numeric_argument_ends_in_json_or_one_error_line(tmp_path_factory, data) -> None:
    case = data.draw(st.integers(0, len(ARGUMENTS) - 1))
    _arguments_property(tmp_path_factory.mktemp("arg"), case, data.draw(ARGUMENTS[case][2]))


@pytest.mark.slow
@SLOW
@given(data=st.data())
def test_any_numeric_argument_ends_in_json_or_one_error_line_long(tmp_path_factory, data) -> None:
    case = data.draw(st.integers(0, len(ARGUMENTS) - 1))
    _arguments_property(tmp_path_factory.mktemp("arg"), case, data.draw(ARGUMENTS[case][2]))


def test_the_border_values_are_refused_before_any_work(capsys) -> None:
    """The two of the issue: a simulation's length against memory, an unknown planner before Dask."""
    assert main(["simulate", "--time", "1e9"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--time" in err and "memory" in err
    assert main(["robustness", "--planners", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--planners" in err and "'nope'" in err
    for argv, flag in ((["robustness", "--freq", "0.8:1.2:999999999"], "--freq"), (["plan", "--degree", "10001"],
                       "--degree"), (["experiment", "friction", "--out", "x.csv", "--dwell", "1e9"], "--dwell")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"error: {flag}"), err
