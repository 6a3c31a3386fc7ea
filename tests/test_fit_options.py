"""Options, presets and their validation (pilefit.fit.options)."""

import pytest

from pilefit.fit.options import DEFAULTS, PRESETS, resolve_options


def test_defaults_match_the_paper():
    o = resolve_options()
    assert o["n_pairs"] == 4096 and o["ndf_resolution"] == 64 and o["solver"] == "lm"
    assert set(o) == set(DEFAULTS)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_resolve(name):
    o = resolve_options(name)
    assert set(o) == set(DEFAULTS)


def test_string_overrides_are_coerced():
    o = resolve_options("fast", ["n_pairs=512", "ftol=1e-8", "mode=luminance", "solver=nlopt:LN_BOBYQA",
                                 "sigma_bounds=0.01,10", "fresnel_ior=None"])
    assert o["n_pairs"] == 512 and o["ftol"] == 1e-8 and o["mode"] == "luminance"
    assert o["sigma_bounds"] == (0.01, 10.0) and o["fresnel_ior"] is None


@pytest.mark.parametrize("bad, key", [
    ({"nope": 1}, "nope"), ({"n_pairs": "many"}, "n_pairs"), ({"mode": "xyz"}, "mode"),
    ({"solver": "nlopt:NOT_AN_ALGORITHM"}, "solver"), ({"solver": "bfgs"}, "solver"),
    ({"sigma_bounds": (2, 1)}, "sigma_bounds"), ({"max_iterations": 0}, "max_iterations"),
    ({"fresnel_ior": 1.5}, "fresnel_ior"), ({"n_pairs": 2.5}, "n_pairs"),
    ({"terms_ftol": -1e-6}, "terms_ftol"), ({"terms_ftol": float("nan")}, "terms_ftol"),
])
def test_bad_values_name_the_key(bad, key):
    with pytest.raises(ValueError, match=key):
        resolve_options(None, bad)


def test_unknown_preset():
    with pytest.raises(ValueError, match="preset"):
        resolve_options("turbo")


def test_terms_ftol_defaults_and_accurate_preset():
    # the terms fit's own tolerance: 1e-6 by default, the accurate preset converges as far as eq. 5
    assert resolve_options("balanced")["terms_ftol"] == 1e-6
    assert resolve_options("accurate")["terms_ftol"] == 1e-10
    assert resolve_options("balanced", {"terms_ftol": "1e-8"})["terms_ftol"] == 1e-8
