"""The detection defaults of ``pilefit fit`` and the pipeline: ``terms: auto``, ``pair_weights: auto``
(:func:`pilefit.fit.pool.decide_auto`, decided by the state's pooled subsample) and the parallax
estimate in memory (:func:`pilefit.parallax.detect_parallax`).

Each switches on where the data have the effect (and the fit gains from it) and declines on clean
data, where the fit is then the same bit for bit as the plain eq. 5 fit."""

import json

import numpy as np
import pytest

from pilefit.btf import CLEAN_EFFECTS, read_btf, synthesize_dataset
from pilefit.btf.synth import synthetic_params
from pilefit.diagnostics import detection_lines, parameter_errors
from pilefit.fit import fit_btf, resolve_options
from pilefit.fit.options import DETECT_DEFAULTS
from pilefit.fit.pool import (AUTO_MIN_GAIN_DB, AUTO_NOISE_RATIO, decide_auto, describe_auto, needs_pool,
                              read_pool, resolve_auto, write_pool)
from pilefit.fit.state import pool_state
from pilefit.parallax import RegisteredBTF, detect_parallax

# small and quick, as tests/test_pool_state.py: 256 pairs, 16 x 16 NDF maps
QUICK = {"n_pairs": 256, "ndf_resolution": 16, "max_iterations": 30, "term_pool_texels": 64}
SEED, STATE = 4, "top_left"


@pytest.fixture(scope="module")
def btfs(tmp_path_factory):
    """12 x 12 texels of one state: clean (eq. 5 + 1 % noise), with shadowing 0.5 and
    interreflection 0.05, and (16 x 16) clean with the whole-texel parallax shift, lossless."""
    out = {}
    for name, eff, n in (("clean", CLEAN_EFFECTS, 12), ("terms", dict(CLEAN_EFFECTS, shadowing=0.5, interreflection=0.05), 12),
                         ("parallax", dict(CLEAN_EFFECTS, parallax=0.5), 16)):
        d = tmp_path_factory.mktemp(name)
        synthesize_dataset(d, width=n, height=n, states=[STATE], seed=SEED, effects=eff)
        out[name] = read_btf(d / f"{STATE}.btf")
    return out


def _auto():
    return resolve_options("fast", {**QUICK, **DETECT_DEFAULTS})


def _errors(fit, n):
    e = parameter_errors(fit, synthetic_params(n, n, STATE, SEED))
    return float(np.median(e["normal_deg"])), float(np.median(fit["psnr"]))


def test_auto_declines_on_clean_data_and_the_fit_is_plain_eq5_bit_for_bit(btfs):
    opts = _auto()
    assert needs_pool(opts)  # the detection runs on the subsample ...
    pooled = pool_state(btfs["clean"], opts)
    d = pooled["auto"]
    assert d["terms"] == "none" and d["pair_weights"] == "uniform"
    assert d["noise_ratio"] < AUTO_NOISE_RATIO and "terms off" in d["why_terms"] and "uniform" in d["why_pairs"]
    # ... and the tiles fit what terms none / uniform pairs fit, every channel, bit for bit
    auto, _ = fit_btf(btfs["clean"], opts, tile=12, pooled=pooled)
    plain, _ = fit_btf(btfs["clean"], resolve_options("fast", QUICK), tile=12)
    assert sorted(auto) == sorted(plain) and "masking" not in auto
    for k in plain:
        np.testing.assert_array_equal(auto[k], plain[k], err_msg=k)


def test_auto_switches_on_the_terms_the_data_have_and_they_pay(btfs):
    pooled = pool_state(btfs["terms"], _auto())
    d = pooled["auto"]
    # the synthetic shadowing and interreflection are the masking and multiscatter terms; no second lobe
    assert d["terms"] == "masking+multiscatter", d
    assert d["gain_db"]["masking"] >= AUTO_MIN_GAIN_DB and d["gain_db"]["multiscatter"] >= AUTO_MIN_GAIN_DB
    assert "switched on" in d["why_terms"]
    auto, _ = fit_btf(btfs["terms"], _auto(), tile=12, pooled=pooled)
    plain, _ = fit_btf(btfs["terms"], resolve_options("fast", QUICK), tile=12)
    (n_auto, p_auto), (n_plain, p_plain) = _errors(auto, 12), _errors(plain, 12)
    # what it buys: a closer fit of the data and closer normals to the truth than eq. 5 alone
    assert p_auto > p_plain + 3.0, (p_auto, p_plain)
    assert n_auto < 0.5 * n_plain, (n_auto, n_plain)
    assert np.median(auto["masking"][auto["valid"] > 0]) == pytest.approx(0.5, abs=0.1)


def test_decide_auto_thresholds_and_the_lm_only_terms():
    opts = _auto()
    weights, unid = {"masking": 0.4, "multiscatter": 1e-4, "lobe2": 0.0}, {}
    gain = {"masking": 3.0, "multiscatter": 0.01, "lobe2": 0.0}
    d = decide_auto(opts, gain, [1.0, 1.0, 1.1, 1.2, 1.5, 2.5], weights, unid)
    # multiscatter is kept by half of the subsample but explains next to nothing: off
    assert d["terms"] == "masking" and d["pair_weights"] == "view_noise" and d["noise_ratio"] == pytest.approx(2.5)
    d = decide_auto(opts, gain, [1.0, 1.0, 1.1, 1.2, 1.5, 1.6], weights, {"masking": True})
    assert d["terms"] == "none" and d["pair_weights"] == "uniform"
    d = decide_auto(dict(opts, solver="nlopt:LN_BOBYQA"), gain, None, weights, unid)
    assert d["terms"] == "none" and "'lm' solver" in d["why_terms"]
    # a setting that is not auto is left as given
    d = decide_auto(dict(opts, pair_weights="uniform"), gain, None, weights, unid)
    assert d["pair_weights"] == "uniform" and "why_pairs" not in d


def test_resolve_auto_applies_the_decision_and_needs_one(btfs, tmp_path):
    plain = resolve_options("fast", QUICK)
    assert resolve_auto(plain, None) is plain  # nothing auto: the options themselves
    with pytest.raises(ValueError, match="pooled"):
        resolve_auto(_auto(), None)
    with pytest.raises(ValueError, match="no decision"):
        resolve_auto(_auto(), {"masking": 0.0})
    pooled = {"auto": {"terms": "masking", "pair_weights": "view_noise"}}
    got = resolve_auto(_auto(), pooled)
    assert got["terms"] == "masking" and got["pair_weights"] == "view_noise"
    # the JSON file keeps the decision and refuses a broken one, naming the file
    real = pool_state(btfs["clean"], _auto())
    write_pool(tmp_path / "p.json", real)
    assert read_pool(tmp_path / "p.json")["auto"] == json.loads(json.dumps(real["auto"]))
    assert describe_auto(real)[0].startswith("terms off")
    assert detection_lines(pool=tmp_path / "p.json") == describe_auto(real)
    write_pool(tmp_path / "bad.json", dict(real, auto={"terms": "auto", "pair_weights": "uniform"}))
    with pytest.raises(ValueError, match="bad.json.*'auto'"):
        read_pool(tmp_path / "bad.json")


def test_detect_parallax_registers_shifted_views_and_declines_on_clean_data(btfs):
    same, est = detect_parallax(btfs["clean"])
    assert same is btfs["clean"] and est["model"] == "none"
    reg, est = detect_parallax(btfs["parallax"])
    assert isinstance(reg, RegisteredBTF) and est["model"] != "none"  # 'height' on 16 x 16 texels
    opts = resolve_options("fast", QUICK)
    n_reg, p_reg = _errors(fit_btf(reg, opts, tile=16)[0], 16)
    n_raw, p_raw = _errors(fit_btf(btfs["parallax"], opts, tile=16)[0], 16)
    # what the registration buys: the views of one surface point, not of its neighbours
    assert n_reg < 0.5 * n_raw and p_reg > p_raw + 2.0, (n_reg, n_raw, p_reg, p_raw)


def test_fit_command_says_what_was_switched_on_and_why(btfs, tmp_path, capsys):
    from pilefit.cli import main
    from pilefit.textures import read_texture

    sets = [a for k, v in QUICK.items() for a in ("--set", f"{k}={v}")]
    out = tmp_path / "c.exr"
    assert main(["fit", str(btfs["clean"].path), "-o", str(out), "--preset", "fast", *sets, "--raw"]) == 0
    said = capsys.readouterr().out
    assert "switched on: nothing" in said
    assert "registration declined" in said and "terms off" in said and "uniform pairs" in said
    tex = read_texture(out)
    assert json.loads(tex["_attributes"]["pilefit.options"])["terms"] == "none"  # what the tiles fitted
    assert json.loads(tex["_attributes"]["pilefit.options_requested"])["terms"] == "auto"
    out = tmp_path / "t.exr"
    assert main(["fit", str(btfs["terms"].path), "-o", str(out), "--preset", "fast", *sets, "--raw"]) == 0
    said = capsys.readouterr().out
    assert "switched on: terms masking+multiscatter" in said and "terms masking+multiscatter switched on" in said
    assert "masking" in read_texture(out)
    # the user's own settings win over the detection, and --no-register skips the estimate
    assert main(["fit", str(btfs["terms"].path), "-o", str(out), "--preset", "fast", *sets, "--raw",
                 "--set", "terms=none", "--set", "pair_weights=uniform", "--no-register"]) == 0
    said = capsys.readouterr().out
    assert "switched on: nothing" in said and "registration" not in said
    assert "masking" not in read_texture(out)
