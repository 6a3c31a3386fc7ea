"""Whether registering pays (pilefit.fit.register_check): the fit as the judge of the parallax estimate."""

import numpy as np
import pytest

from pilefit.btf import CLEAN_EFFECTS, dome1_directions, read_btf
from pilefit.btf.synth import fits_to_params, synthesize_dataset, write_rendered_btf
from pilefit.fit.register_check import check_registration, registration_gain, registration_steps
from pilefit.parallax import RegisteredBTF, btf_view_images, detect_parallax, estimate_height, write_height_map
from pilefit.parallax import read_height_map
from pilefit.workflow_config import check_register_knobs

from conftest import SHARED_DATA

DIRS = dome1_directions()


@pytest.fixture(scope="module")
def clean_real_crop(tmp_path_factory):
    """An 8 x 6 crop of the real top_left fits rendered by eq. 5 alone, lossless: no parallax at all."""
    path = SHARED_DATA / "alcantara-fits" / "top_left.npz"
    if not path.is_file():
        pytest.skip(f"real fits not available at {path}")
    d = tmp_path_factory.mktemp("clean_real")
    write_rendered_btf(d / "top_left.btf", fits_to_params(path, crop=(40, 60, 8, 6)), effects=CLEAN_EFFECTS,
                       n_components=151 * 151)
    return read_btf(d / "top_left.btf")


@pytest.fixture(scope="module")
def pile_btf(tmp_path_factory):
    """A 16 x 16 state with a pile height field of 0.5-2 texels, K = 32, a third of the directions."""
    d = tmp_path_factory.mktemp("pile")
    eff = dict(CLEAN_EFFECTS, height_field={"amplitude": 2.0}, compression=32)
    res = synthesize_dataset(d / "data", width=16, height=16, states=["top_left"], seed=0, effects=eff,
                             directions=DIRS[::3])
    return read_btf(res["states"]["top_left"]["btf"])


def test_a_fit_through_a_fooled_estimate_loses_and_the_check_declines_it(clean_real_crop, tmp_path):
    plain = clean_real_crop
    kw, select = registration_steps(check_register_knobs({}))
    est = estimate_height(btf_view_images(plain), plain.views, mode="nearest", **kw)
    # the cross-view consistency alone is fooled by the fine-grained real texture (measured:
    # model 'height', median -0.30 texel); where it is not, nothing is left to check here
    if est["model"] != "none":
        g = registration_gain(plain, RegisteredBTF(plain, est["height"], est["view_offset"]), n_texels=48)
        assert g["texels"] == 48
        assert g["gain_db"] < -10, g  # measured -22.6 dB: 54.1 -> 31.8 dB
        assert g["plain_db"] > 45, g  # clean eq. 5 data, fitted as they are
    fitted, out = detect_parallax(plain, select=select, **kw)
    assert fitted is plain and out["model"] == "none"
    assert not np.any(out["height"]) and not np.any(out["view_offset"])
    # the pipeline's register stage writes the declined estimate as height 0, saying why
    w = write_height_map(plain, tmp_path / "h.exr", select=select, **kw)
    h, e, attrs = read_height_map(tmp_path / "h.exr")
    assert w["model"] == "none" and not h.any() and not e.any()
    if est["model"] != "none":
        assert "not worth it" in attrs["pilefit.register.note"]


def test_a_fit_through_the_height_map_of_a_pile_gains_and_is_kept(pile_btf):
    kw, select = registration_steps(check_register_knobs({}))
    fitted, est = detect_parallax(pile_btf, select=select, **kw)
    assert isinstance(fitted, RegisteredBTF) and est["model"] == "height", est["note"]
    assert est["fit_check"]["gain_db"] >= 1.0, est["fit_check"]  # measured +6.7 dB (21.7 -> 29.3 dB)
    assert est["fit_check"]["texels"] >= 48
    assert "gains +" in est["note"]


def test_the_check_can_be_switched_off_and_passes_a_declined_estimate_through(pile_btf):
    est = estimate_height(btf_view_images(pile_btf), pile_btf.views, mode="nearest")
    reg = RegisteredBTF(pile_btf, est["height"], est["view_offset"])
    assert check_registration(pile_btf, reg, est, n_texels=0) is est
    none = dict(est, model="none")
    assert check_registration(pile_btf, reg, none) is none
    # a threshold above any gain declines the map it would have kept
    out = check_registration(pile_btf, reg, est, min_fit_gain_db=99.0, n_texels=16)
    assert out["model"] == "none" and not out["height"].any() and "less than min_fit_gain_db 99" in out["note"]


def test_the_checks_knobs_are_validated_as_the_config():
    k = check_register_knobs({})
    assert k["min_fit_gain_db"] == 0.5 and k["fit_check_texels"] == 64
    with pytest.raises(ValueError, match="fit_check_texels"):
        check_register_knobs({"fit_check_texels": -1})
    with pytest.raises(ValueError, match="min_fit_gain_db"):
        check_register_knobs({"min_fit_gain_db": float("nan")})


def test_local_contrast_ignores_a_views_gain_and_its_smooth_shading():
    from scipy.ndimage import gaussian_filter

    from pilefit.parallax import RegistrationError
    from pilefit.parallax.estimate import local_contrast

    rng = np.random.default_rng(3)
    tex = np.exp(gaussian_filter(rng.standard_normal((40, 40)), 1.0, mode="wrap"))
    yy, xx = np.mgrid[0:40, 0:40]
    shading = np.exp(0.5 * np.sin(2 * np.pi * xx / 40.0))  # smooth, periodic, view-dependent
    views = np.stack([tex, 7.0 * tex, tex * shading])
    c = local_contrast(views, 2.0, wrap=True)
    np.testing.assert_allclose(c[1], c[0], atol=1e-9)  # a gain is an offset in the log: removed exactly
    assert np.corrcoef(c[2].ravel(), c[0].ravel())[0, 1] > 0.97  # the smooth shading nearly so
    assert np.corrcoef(views[2].ravel(), views[0].ravel())[0, 1] < 0.95  # which the images are not
    # zeros and negative values (noise) are clamped, not NaN
    assert np.isfinite(local_contrast(np.stack([tex - 1.5]), 2.0, wrap=False)).all()
    with pytest.raises(RegistrationError, match="contrast_window"):
        estimate_height(views, DIRS[:3], contrast_window=-1.0)
