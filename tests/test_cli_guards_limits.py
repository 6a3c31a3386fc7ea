"""Issue 12, command-line defects 4 and 5: size knobs are bounded and their memory estimated and
refused with the figure; non-finite or absurd exposures are refused."""

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from pilefit import memory, render
from pilefit.cli import main
from pilefit.commands._guards import GuardError, check_memory
from tests.cli_support import one_line_error

ROOT = Path(__file__).resolve().parents[1]


def test_check_memory_message(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 24e9)
    check_memory(1e9, "x")
    with pytest.raises(GuardError, match=r"--size 9 needs ~75 GB of memory, more than the 24 GB available"):
        check_memory(75e9, "--size 9")
    assert memory.format_bytes(1.5e12) == "1.5 TB" and memory.format_bytes(999) == "999 B"
    assert 1e8 < memory.available_memory() < 1 << 62


def test_fit_options_are_bounded():
    from pilefit.fit import resolve_options
    from pilefit.fit.options import MAXIMA

    for key, hi in MAXIMA.items():
        resolve_options(None, {key: hi})
        with pytest.raises(ValueError, match=key):
            resolve_options(None, {key: hi + 1})
    for bad in ({"ftol": "nan"}, {"psnr_target": "inf"}, {"sigma_bounds": "1e-3,inf"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            resolve_options(None, bad)
    # the schema of the workflow has the same bounds
    fit = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())["properties"]["fit"]
    for key, hi in MAXIMA.items():
        assert fit["properties"][key]["maximum"] == hi, key


def test_fit_memory_estimate_grows_as_documented():
    from pilefit.fit import resolve_options
    from pilefit.fit.pairs import fit_memory

    o = resolve_options(None)
    base = fit_memory(o, 64, 64, 151, 151)
    # doubling the NDF resolution quadruples the NDF terms; the pair term is 200 N P bytes
    o2 = dict(o, ndf_resolution=128)
    R2a, R2b = 64.0 ** 2, 128.0 ** 2
    k2 = round(o["ndf_samples"] ** 0.5) ** 2
    expect = (80 * 1024 + 250 + 320 * 0.7854 * k2) * (R2b - R2a)
    assert fit_memory(o2, 64, 64, 151, 151) - base == pytest.approx(expect, rel=1e-9)
    # 200 N P for the fit pairs, 150 N Q for the held-out ones (Q = round(0.1 n_pairs): 819 - 410)
    assert fit_memory(dict(o, n_pairs=8192), 64, 64, 151, 151) - base == pytest.approx(
        200 * 1024 * 4096 + 150 * 1024 * (819 - 410))
    assert base - fit_memory(dict(o, holdout=0.0), 64, 64, 151, 151) == pytest.approx(150 * 1024 * 410)
    # n_pairs beyond L V and a tile beyond the image change nothing
    assert fit_memory(dict(o, n_pairs=10**6), 8, 8, 5, 4, tile=10**6) == fit_memory(
        dict(o, n_pairs=20), 8, 8, 5, 4, tile=8)


def test_fit_refuses_with_the_memory_figure(small_btf, tmp_path, monkeypatch, capsys):
    out = tmp_path / "o.exr"
    assert main(["fit", str(small_btf), "-o", str(out), "--set", "ndf_resolution=100000"]) == 2
    assert "ndf_resolution" in one_line_error(capsys, "fit")
    assert main(["fit", str(small_btf), "-o", str(out), "--set", "ndf_resolution=4096",
                 "--set", "ndf_samples=65536"]) == 2
    msg = one_line_error(capsys, "fit")
    assert re.search(r"needs ~[\d.]+ (TB|GB) of memory, more than the [\d.]+ [kMGT]?B available", msg), msg
    monkeypatch.setattr(memory, "available_memory", lambda: 100e6)  # a 100 MB machine
    assert main(["fit", str(small_btf), "-o", str(out), "--quiet"]) == 2
    assert "more than the 100 MB available" in one_line_error(capsys, "fit")
    assert not out.exists()


def test_render_size_memory(texture, tmp_path, capsys):
    out = tmp_path / "o.png"
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "200000"]) == 2
    msg = one_line_error(capsys, "render")
    assert "--size 200000 needs ~23 TB" in msg  # (320 + 256 trilinear) B/pixel * 4e10 pixels
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "200000",
                 "--filter", "nearest"]) == 2
    assert "--size 200000 needs ~13 TB" in one_line_error(capsys, "render")  # 320 B/pixel * 4e10 pixels
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "0"]) == 2
    one_line_error(capsys, "render")
    assert not out.exists()
    assert render.render_memory(1000) == 320e6
    assert render.render_memory(1000, "trilinear") == 576e6


def test_exposure_is_finite_and_bounded(texture, tmp_path, capsys):
    out = tmp_path / "o.png"
    for bad in ("nan", "inf", "-inf", "10000", "-65"):
        assert main(["render", str(texture), "-o", str(out), f"--exposure={bad}"]) == 2
        assert "--exposure" in one_line_error(capsys, "render")
    assert not out.exists()
    assert main(["render", str(texture), "-o", str(out), "--exposure", "64"]) == 0
    for bad in (float("nan"), 1e4):
        with pytest.raises(ValueError, match="exposure"):
            render.tonemap(np.ones((2, 2, 3)), bad)
    # the largest exposure on radiance near float64's limit saturates to white, no overflow
    with np.errstate(all="raise"):
        img = render.tonemap(np.array([[[1e300, 0.5, 0.0]]]), 64, "reinhard")
        assert img.tolist() == [[[255, 255, 0]]]
        assert render.tonemap(np.full((1, 1, 3), 1e-3), -64).tolist() == [[[0, 0, 0]]]


def test_parallax_estimate_memory_bounds_what_it_holds(capsys, tmp_path, small_btf, monkeypatch):
    import tracemalloc

    from scipy.ndimage import gaussian_filter

    from pilefit.btf import dome1_directions
    from pilefit.parallax import estimate_height, estimate_memory

    views = dome1_directions()
    imgs = np.exp(gaussian_filter(np.random.default_rng(0).standard_normal((151, 24, 24)), (0, 1, 1)))
    estimate_height(imgs, views, view_search=0)  # compiled before the trace
    tracemalloc.start()
    estimate_height(imgs, views)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    need = estimate_memory(24, 24, 151)
    assert need == 24 * 24 * 8 * (5 * 151 + 3 * 61)
    assert 0.6 * need < peak <= need, (peak, need)  # measured 6.19 kB per texel against 7.5
    # pilefit register and pilefit fit's in-memory estimate refuse a machine too small for it
    monkeypatch.setattr(memory, "available_memory", lambda: 1000)
    assert main(["register", str(small_btf), "-o", str(tmp_path / "h.exr")]) == 2
    assert "the parallax estimate (4 x 3 texels, 4 views) needs ~" in one_line_error(capsys, "register")
    assert not (tmp_path / "h.exr").exists()
