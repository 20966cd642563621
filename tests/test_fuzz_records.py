"""The mutation fuzz of records (tests/fuzz_records.py, issue 20), a few dozen cases: no traceback, no hang, and
every broken channel refused or found (slow: `make test-slow`; the 200-case run's counts are in
benchmarks/results/fuzz_records.json)."""

from __future__ import annotations

import pytest
from fuzz_records import fuzz


@pytest.mark.slow
def test_mutated_records_never_crash_and_broken_channels_are_found(tmp_path) -> None:
    lines: list[str] = []
    tally = fuzz(30, seed=7, timeout=120.0, folder=tmp_path, say=lines.append)
    report = "\n".join(lines)
    assert tally["cases"] == 30
    assert tally["tracebacks"] == 0 and tally["hangs"] == 0, report
    assert tally["unflagged"] == 0 and tally["other_violations"] == 0, report
    assert tally["faults"] > 0 and tally["faults_refused"] + tally["faults_found"] == tally["faults"], report
