"""A default stroke reads as a trail on the real Alcantara fits and on the built-in suede of
``make run`` (pilefit.viewer.trails, the measure of benchmarks/bench_trails.py): the default scene
was chosen on the real fits. Needs headless Chromium (conftest.py); the real fits' case needs them
beside the repository (skipped otherwise)."""

import numpy as np
import pytest

from pilefit.btf.synth import fits_to_params, synthetic_params
from pilefit.states import STATES
from pilefit.textures import write_texture
from pilefit.viewer.trails import measure


@pytest.mark.slow
def test_default_stroke_reads_as_a_trail_on_the_real_fits(browser, alcantara_fits, tmp_path):
    if not {"top_left", "bottom_right"} <= set(alcantara_fits):
        pytest.skip("the real fits top_left and bottom_right are not both present")
    for s in ("top_left", "bottom_right"):
        p = fits_to_params(alcantara_fits[s])
        p["psnr"] = np.full(p["kd"].shape[:2], 30.0, np.float32)
        write_texture(tmp_path / f"{s}.exr", p)
    _check(measure(browser, tmp_path, "top_left", "bottom_right", ("plane", "sphere", "cloth")))


@pytest.mark.slow
def test_default_stroke_reads_as_a_trail_on_the_built_in_suede(browser, tmp_path):
    # the eight states of make run's dataset (seed 0); the stroke's direction picks the target
    for s in STATES:
        p = synthetic_params(64, 64, s, 0, fabric="suede")
        p["psnr"] = np.full((64, 64), 30.0, np.float32)
        write_texture(tmp_path / f"{s}.exr", p)
    _check(measure(browser, tmp_path, None, None, ("plane", "sphere", "cloth")))


def _check(rows):
    for r in rows:
        print(f"\n{r['object']}: band std {r['band_std']:.1f}, mean |change| {r['mean_abs_change']:.1f} "
              f"(ratio {r['ratio']:.2f}), band mean {r['band_mean_change']:+.1f}, outside {r['max_change_outside']:.0f}")
        assert r["band_pixels"] > 2000, r["object"]
        assert r["ratio"] >= 1.0, f"{r['object']}: the stroke changes its band by {r['ratio']:.2f} x its std"
        assert r["max_change_outside"] <= 2, f"{r['object']}: pixels away from the stroke changed"
