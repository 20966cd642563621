"""The example records of another simulator, where the user or CI names them: FLEXSYM_EXAMPLE_RECORD=path of
dma_slew_180deg.csv (the newer dma_out_and_back_latched.csv is looked for beside it), or
FLEXSYM_EXAMPLE_RECORDS=the folder holding both.

A clone of the repository has no such file; the tests that read them skip with that reason, and the suite makes
its own records (conftest.py). `.ci/run` sets the variable for the run beside the shared folder.
"""

import os
from pathlib import Path

import pytest

_path = os.environ.get("FLEXSYM_EXAMPLE_RECORD")
_folders = [Path(f) for f in (os.environ.get("FLEXSYM_EXAMPLE_RECORDS"), _path and str(Path(_path).parent)) if f]


def _find(name: str, given: str | None = None) -> Path | None:
    paths = ([Path(given)] if given else []) + [f / name for f in _folders]
    return next((p for p in paths if p.is_file()), None)


EXAMPLE_RECORD = _find("dma_slew_180deg.csv", _path)
LATCHED_RECORD = _find("dma_out_and_back_latched.csv")

needs_example_record = pytest.mark.skipif(
    EXAMPLE_RECORD is None,
    reason="no example record of another simulator: set FLEXSYM_EXAMPLE_RECORD to its path (dma_slew_180deg.csv)")
needs_latched_record = pytest.mark.skipif(
    LATCHED_RECORD is None,
    reason="no latched example record of another simulator: set FLEXSYM_EXAMPLE_RECORDS to the folder of "
           "dma_out_and_back_latched.csv")
