"""The held-out PSNR in the diagnostics: the map beside the PSNR map, the page across states, the TSV."""

import numpy as np
import pytest
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.testing import synthetic_truth


def _params(held):
    p = synthetic_truth(12, 16, noise_deg=5)
    rng = np.random.default_rng(2)
    p["psnr"] = 30 + rng.standard_normal((12, 16))
    p["psnr_holdout"] = (p["psnr"] - 2 + rng.standard_normal((12, 16)) if held is None
                         else np.asarray(held, dtype=np.float64))
    return p


def test_state_summary_holdout_known_numbers():
    p = {"psnr": np.array([[30.0, 30, 30, 30]]), "psnr_holdout": np.array([[10.0, 25, 35, np.nan]])}
    s = D.state_summary(p)
    assert s["psnr_holdout_median"] == 25.0 and s["psnr_holdout_p5"] == pytest.approx(np.percentile([10, 25, 35], 5))
    assert s["psnr_holdout_good"] == 2 / 4 and s["holdout_measured"] == 3 / 4
    none = D.state_summary({"psnr": np.full((1, 4), 30.0), "psnr_holdout": np.full((1, 4), np.nan)})
    assert np.isnan(none["psnr_holdout_median"]) and none["holdout_measured"] == 0 and none["psnr_holdout_good"] == 0
    old = D.state_summary({"psnr": np.full((1, 4), 30.0)})  # a parameter set without the channel
    assert old["holdout_measured"] == 0
    with pytest.raises(ValueError, match="psnr_holdout"):
        D.state_summary({"psnr": np.ones((2, 2)), "psnr_holdout": np.ones(3)})
    rows = {"a": s, "b": none}
    page = D.summary_html(rows, "d")
    assert "held-out PSNR" in page
    assert "<th>a</th><td>30.0</td><td>30.0</td><td>100.0</td><td>25.0</td>" in page
    assert ('<th>b</th><td>30.0</td><td>30.0</td><td>100.0</td>'
            '<td colspan="3" style="text-align:center">not measured</td>') in page
    assert "Not measured in state b: no pair was held out" in page
    # all states: over the states where it is measured
    assert "<th>all states</th><td>30.0</td><td>30.0</td><td>100.0</td><td>25.0</td>" in page
    assert "<td>50.0</td><td>" in page  # 2 of a's 4 texels above 20 dB
    assert "Not measured in" not in D.summary_html({"a": s}, "d")
    assert "Not measured in any state" in D.summary_html({"b": none}, "d")
    tsv = D.summary_tsv(rows).splitlines()
    head = tsv[0].split("\t")
    a, b = (dict(zip(head, line.split("\t"))) for line in tsv[1:])
    assert float(a["psnr_holdout_median_db"]) == 25.0 and float(a["holdout_measured_share"]) == 0.75
    assert b["psnr_holdout_median_db"] == "nan" and float(b["holdout_measured_share"]) == 0


def test_psnr_map_draws_the_holdout_map_beside(tmp_path):
    pytest.importorskip("pyvista")
    two = D.plot_psnr_map(_params(None), tmp_path / "two.png", html=tmp_path / "two.html")
    img = imread(two)
    assert img.shape[1] == 1440 and img.shape[0] == 760
    # both halves below the title carry the coloured maps (magma: not grey)
    for half in (img[200:600, 150:700, :3], img[200:600, 740:1200, :3]):
        assert np.ptp(half, axis=-1).max() > 0.3
    page = (tmp_path / "two.html").read_text()
    assert "held-out: median" in page and "fit minus held-out: mean" in page
    one = D.plot_psnr_map(_params(np.full((12, 16), np.nan)), tmp_path / "one.png", html=tmp_path / "one.html")
    assert imread(one).shape[1] == 820
    assert "held-out PSNR: not measured" in (tmp_path / "one.html").read_text()
    with pytest.raises(ValueError, match="psnr_holdout"):
        D.plot_psnr_map(_params(np.ones((3, 3))), tmp_path / "bad.png")
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]
