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


@pytest.fixture
def texture(tmp_path):
    """A small valid state texture (6 x 5 texels) on disk."""
    from pilefit import brush
    from pilefit.textures import write_texture

    path = tmp_path / "tex.exr"
    write_texture(path, brush.demo_states((6, 5), seed=2)[0])
    return path


@pytest.fixture
def small_btf(tmp_path):
    """A tiny valid DFMF file: 4 x 3 texels, 5 lights x 4 views (Lambertian); its ``ppmm`` is NaN."""
    import numpy as np

    from pilefit import render
    from pilefit.btf import write_btf

    lights = np.array([render.direction(t, f) for t, f in [(0, 0), (30, 20), (45, 135), (60, 250), (75, 300)]])
    views = np.array([render.direction(t, f) for t, f in [(0, 0), (23.5, 90), (52.5, 200), (67.5, 330)]])
    vals = np.broadcast_to((0.2 / np.pi * lights[:, 2])[None, None, None, :, None], (3, 4, 4, 5, 3))
    path = tmp_path / "in.btf"
    write_btf(path, np.ascontiguousarray(vals, dtype=np.float32), lights, views,
              metadata={"ppmm": float("nan")})
    return path
