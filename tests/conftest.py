"""Records the tests share, made by the project's own bench (nothing outside the repository is read)."""

import math

import pytest

from flexsym.bench.experiment import simulated_record
from flexsym.bench.laws import Move
from flexsym.files.armfile import preset
from flexsym.files.record import write_record

#: the paper's experiment (Sect. 4): 180 deg in 2.2 s, degree 19, ff+fc+pd on the dma arm, 1 s after T
PAPER_MOVE = Move(theta_f=math.pi, T=2.2)


@pytest.fixture(scope="session")
def slew_record_path(tmp_path_factory):
    """The paper's slew on the bench (8 modes, stick-slip, encoder, noise), 12800 samples at 4 kHz, as a file
    named like the example record of another simulator."""
    path = tmp_path_factory.mktemp("records") / "dma_slew_180deg.csv"
    write_record(path, simulated_record(preset("dma"), PAPER_MOVE))
    return path
