"""Where the project's shared contracts live: `shared/` beside the checkout (so it is in CI too)."""

from pathlib import Path

SHARED = Path(__file__).resolve().parents[2] / "shared"
EXAMPLE_RECORD = SHARED / "records" / "dma_slew_180deg.csv"
