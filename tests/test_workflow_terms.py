"""The light-transport terms in the pipeline: the terms map is a diagnostic only when the fit has
terms (dry runs), and one real run with `fit: {terms: all}` on a tiny synthetic state."""

import numpy as np
import pytest
import yaml

from test_workflow import TINY, dry_run, snakemake, write_config


@pytest.mark.slow  # three dry runs: about 15 s on the shared 2-core machine
def test_terms_map_only_when_the_fit_has_terms(tmp_path):
    plain = dry_run(tmp_path, "diagnostics")  # the default: eq. 5 alone
    assert "terms_map" not in plain and "pool_state" not in plain
    fit = dict(yaml.safe_load(TINY.read_text())["fit"], terms="all")
    counts = dry_run(tmp_path, "diagnostics", configfile=write_config(tmp_path / "c.yaml", fit=fit))
    n_states = len(yaml.safe_load(TINY.read_text())["states"])
    assert counts["terms_map"] == n_states
    assert counts["psnr_map"] == counts["terms_map"]
    # the default term_scope (sample): one term-weight job per state, before its tiles
    assert counts["pool_state"] == n_states
    own = dry_run(tmp_path, "diagnostics", configfile=write_config(tmp_path / "t.yaml", fit=dict(fit, term_scope="texel")))
    assert "pool_state" not in own and own["terms_map"] == n_states


@pytest.mark.slow
def test_terms_run_writes_the_channels_the_map_and_the_summary(tmp_path):
    from matplotlib.image import imread

    from pilefit.diagnostics import term_summary
    from pilefit.terms import MULTISCATTER_MAX, TERM_BITS, TERM_CHANNELS, TERMS_MAX, UNIDENTIFIED_BITS
    from pilefit.textures import read_texture

    fit = dict(yaml.safe_load(TINY.read_text())["fit"], terms="all")
    # one tile (one fitting process: the terms' kernels compile once where their cache is cold)
    # registered first: on the parallaxed default data the terms do not pay (the sample's
    # weights are 0) until the views are aligned
    cfg = write_config(tmp_path / "c.yaml", states=["top_right"], fit=fit, tile_size=16,
                       outputs=["textures", "diagnostics"], register={"enabled": True})
    res = tmp_path / "results" / "synthetic"
    targets = [f"results/synthetic/{p}" for p in ("svbrdf/top_right.exr", "diagnostics/top_right/terms.png",
                                                  "diagnostics/summary.html")]
    snakemake(tmp_path, "--cores", "2", *targets, configfile=cfg)
    tex = read_texture(res / "svbrdf" / "top_right.exr")
    # the state's term weights (term_scope: sample) are a result of their own, and the texture's
    from pilefit.fit.pool import read_pool

    pooled = read_pool(res / "pool" / "top_right.json")
    assert pooled["texels"] >= 64 and pooled["masking"] > 0 and pooled["multiscatter"] > 0
    assert "pilefit.terms" in tex["_attributes"]  # the formula in the header
    s, m, w, bits = tex["masking"], tex["multiscatter"], tex["lobe2"], tex["terms"]
    assert s.shape == m.shape == w.shape == bits.shape == (16, 16)
    assert np.all((s >= 0) & (s <= 1)) and np.all((m >= 0) & (m <= MULTISCATTER_MAX)) and np.all((w >= 0) & (w <= 1))
    assert np.all(bits == np.round(bits)) and np.all((bits >= 0) & (bits <= TERMS_MAX))
    b = bits.astype(int)
    # a term not kept has no weight; one not identifiable was not kept
    for t, bit in TERM_BITS.items():
        assert np.all(tex[TERM_CHANNELS[t]][(b & bit) == 0] == 0), t
        assert not np.any((b & bit) & (b & UNIDENTIFIED_BITS[t])), t
        # where kept, the weight is the state's
        assert np.allclose(tex[TERM_CHANNELS[t]][(b & bit) > 0], pooled[t], rtol=1e-3), t
    png = res / "diagnostics" / "top_right" / "terms.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and imread(png)[..., :3].std() > 0.03
    # the page across states carries the shares of the texture
    tsv = (res / "diagnostics" / "summary.tsv").read_text().splitlines()
    row = dict(zip(tsv[0].split("\t"), tsv[1].split("\t")))
    ts = term_summary(tex)
    assert float(row["masking_kept_share"]) == pytest.approx(np.mean((b & 1) > 0), abs=1e-6)
    assert float(row["multiscatter_unidentified_share"]) == pytest.approx(np.mean((b & UNIDENTIFIED_BITS["multiscatter"]) > 0),
                                                                        abs=1e-6)
    assert float(row["masking_median"]) == pytest.approx(ts["medians"]["masking"], rel=1e-5)
    assert "light-transport terms" in (res / "diagnostics" / "summary.html").read_text()
