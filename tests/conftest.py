"""Shared fixtures."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Real data lent to the project (never committed): ``../shared/data`` beside the checkout.
SHARED_DATA = ROOT.parent / "shared" / "data"


@pytest.fixture
def shared_data():
    """Path of ``../shared/data``; the test is skipped when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not available at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture
def alcantara_fits(shared_data):
    """Paths of the real Alcantara fits, by state name; skipped when absent."""
    d = shared_data / "alcantara-fits"
    files = {p.stem: p for p in sorted(d.glob("*.npz"))}
    if not files:
        pytest.skip(f"no Alcantara fits in {d}")
    return files
