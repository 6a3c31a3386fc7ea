"""The light-transport terms in the diagnostics: term_summary, the terms map, the page across states.

Known numbers on hand-made channels (bits 1 masking kept, 2 multiscatter kept, 4 / 8 requested
but not identifiable); the map's pixels are read back from the PNG.
"""

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.diagnostics.terms_map import TERM_CATEGORIES


def _channels():
    """2 x 4 texels: eq. 5, masking, multiscatter, both / masking not identifiable + multiscatter
    kept, both not identifiable, no data (valid 0), masking again."""
    bits = np.array([[0, 1, 2, 3], [4 | 2, 12, 0, 1]], dtype=np.float64)
    s = np.array([[0, 0.2, 0, 0.6], [0, 0, 0, 1.0]])
    m = np.array([[0, 0, 0.1, 0.3], [0.5, 0, 0, 0]])
    valid = np.array([[1, 1, 1, 1], [1, 1, 0, 1]], dtype=np.float64)
    return {"terms": bits, "masking": s, "multiscatter": m, "valid": valid}


def test_term_summary_known_numbers():
    ts = D.term_summary(_channels())
    np.testing.assert_array_equal(ts["category"], [[0, 1, 2, 3], [2, 0, -1, 1]])
    sh = ts["shares"]
    assert sh["eq5"] == 2 / 8 and sh["masking"] == 2 / 8 and sh["multiscatter"] == 2 / 8 and sh["both"] == 1 / 8
    assert sh["no_data"] == 1 / 8
    assert sh["masking_kept"] == 3 / 8 and sh["multiscatter_kept"] == 3 / 8
    assert sh["masking_unidentified"] == 2 / 8 and sh["multiscatter_unidentified"] == 1 / 8
    assert ts["medians"]["masking"] == 0.6 and ts["medians"]["multiscatter"] == 0.3  # of 0.2, 0.6, 1 / 0.1, 0.3, 0.5
    assert ts["p5"]["masking"] == pytest.approx(np.percentile([0.2, 0.6, 1.0], 5))
    # without the bit mask: kept where the value is above 0, nothing known about identifiability
    nobits = D.term_summary({"masking": np.array([[0.0, 0.5]]), "multiscatter": np.array([[0.2, 0.0]])})
    assert not nobits["has_bits"]
    np.testing.assert_array_equal(nobits["category"], [[2, 1]])
    assert nobits["shares"]["masking_unidentified"] == 0
    # eq. 5 alone: no summary
    assert D.term_summary({"psnr": np.ones((2, 2))}) is None
    # only masking written: multiscatter is 0, nowhere kept, its median undefined
    only = D.term_summary({"masking": np.array([[0.3, 0.0]])})
    assert only["shares"]["multiscatter_kept"] == 0 and np.isnan(only["medians"]["multiscatter"])


@pytest.mark.parametrize("key,value,what", [
    ("terms", 16, r"'terms' lies outside \[0, 15\]"),
    ("terms", 1.5, "'terms' is not a whole-number bit mask"),
    ("masking", 1.5, r"'masking' lies outside \[0, 1\]"),
    ("multiscatter", np.nan, "'multiscatter' contains NaN"),
])
def test_term_summary_bad_channels_are_named(key, value, what):
    p = _channels()
    p[key] = p[key].copy()
    p[key][0, 1] = value
    with pytest.raises(ValueError, match=f"^x.npz: {what}"):
        D.term_summary(p, where="x.npz")
    q = _channels()
    q["masking"] = np.zeros(3)
    with pytest.raises(ValueError, match="'masking' must hold one value per texel"):
        D.term_summary(q)


def _quadrants(n=32):
    """n x n texels, a quadrant per category (top-left eq. 5, top-right masking, bottom-left
    multiscatter, bottom-right both), masking not identifiable in a block of the top-left one."""
    h = n // 2
    bits = np.zeros((n, n))
    bits[:h, h:] = 1
    bits[h:, :h] = 2
    bits[h:, h:] = 3
    bits[2:8, 2:8] = 4
    y, x = np.mgrid[0:n, 0:n]
    s = np.where(bits.astype(int) & 1, 0.2 + 0.6 * x / n, 0.0)
    m = np.where(bits.astype(int) & 2, 0.05 * y / n, 0.0)
    return {"terms": bits, "masking": s, "multiscatter": m}


def test_terms_map_colours_hatches_and_titles(tmp_path):
    path = D.plot_terms_map(_quadrants(), tmp_path / "sub" / "terms.png", requested="masking+multiscatter",
                            selection="bic")
    assert path == tmp_path / "sub" / "terms.png"
    assert not [p for p in (tmp_path / "sub").iterdir() if ".tmp" in p.name], "temporary file left behind"
    img = imread(path)[..., :3]
    assert img.shape[:2] == (540, 1290)  # 3 panels of 4.3 x 5.4 inches at 100 dpi
    colours = {key: np.array(to_rgb(c)) for key, _, c in TERM_CATEGORIES}

    def share_of(rgb, box):
        r0, r1, c0, c1 = box
        patch = img[r0:r1, c0:c1]
        return float(np.mean(np.all(np.abs(patch - rgb) < 0.02, axis=-1)))

    # locate the left map through the masking colour (elsewhere only in the legend, at the
    # bottom: the value maps use viridis)
    mask = np.all(np.abs(img - colours["masking"]) < 0.02, axis=-1)
    mask[int(0.83 * img.shape[0]):] = False
    rows, cols = np.nonzero(mask)
    top, right = rows.min(), cols.max()
    h = (rows.max() - top + 1)  # the masking quadrant is a quarter of the map: half its height
    left, bottom = right - 2 * h + 1, top + 2 * h
    assert h > 50
    t = 2 * h / 32  # pixels per texel
    centres = {"eq5": (12, 12), "masking": (8, 24), "multiscatter": (24, 8), "both": (24, 24)}  # texels
    for key, (i, j) in centres.items():
        r, c = int(top + (i + 0.5) * t), int(left + (j + 0.5) * t)
        assert share_of(colours[key], (r - 5, r + 5, c - 5, c + 5)) > 0.9, key
    # the not-identifiable block (texels 2..7 of 32 in the eq. 5 quadrant) is hatched: dark lines
    blk = img[int(top + 3 * t):int(top + 7 * t), int(left + 3 * t):int(left + 7 * t)]
    dark = np.mean(blk.max(axis=-1) < 0.35)
    assert 0.05 < dark < 0.7, dark
    # elsewhere in the eq. 5 quadrant: no hatch
    clear = img[int(top + 10 * t):int(top + 15 * t), int(left + 10 * t):int(left + 15 * t)]
    assert np.mean(clear.max(axis=-1) < 0.35) == 0
    assert bottom < img.shape[0]


def test_terms_map_needs_the_channels(tmp_path):
    with pytest.raises(ValueError, match="no light-transport term channel"):
        D.plot_terms_map({"psnr": np.ones((4, 4))}, tmp_path / "t.png")
    assert not (tmp_path / "t.png").exists()
    # none kept anywhere, every requested term unidentifiable: still a readable figure
    p = {"terms": np.full((8, 8), 12.0), "masking": np.zeros((8, 8)), "multiscatter": np.zeros((8, 8))}
    img = imread(D.plot_terms_map(p, tmp_path / "none.png"))
    assert img[..., :3].std() > 0.03


def _state(extra=None):
    p = {"psnr": np.full((2, 4), 30.0), "valid": np.ones((2, 4))}
    p.update(extra or {})
    return p


def test_summary_columns_with_terms_and_unchanged_without():
    ch = _channels()
    with_t = D.state_summary(_state(ch))
    t = with_t["terms"]
    assert t["masking_kept"] == 3 / 8 and t["masking_unidentified"] == 2 / 8 and t["masking_median"] == 0.6
    assert t["multiscatter_kept"] == 3 / 8 and t["multiscatter_unidentified"] == 1 / 8
    assert t["multiscatter_median"] == 0.3
    plain = D.state_summary(_state())
    assert "terms" not in plain
    # a set without terms: the page and the table are those of a fit without terms
    assert D.summary_html({"a": plain}, "d") == D.summary_html({"a": D.state_summary(_state())}, "d")
    assert "light-transport" not in D.summary_html({"a": plain}, "d")
    assert "masking" not in D.summary_tsv({"a": plain})
    # with terms (and one state without): the columns, "-" for the state without, the row over both
    half = dict(ch, terms=np.array([[1.0, 1, 1, 1], [0, 0, 0, 0]]), masking=np.array([[0.1, 0.1, 0.2, 0.2], [0] * 4]),
                multiscatter=np.zeros((2, 4)))
    rows = {"a": with_t, "b": D.state_summary(_state(half)), "c": plain}
    page = D.summary_html(rows, "d")
    assert '<th colspan="6">light-transport terms</th>' in page
    assert "<td>37.5</td><td>25.0</td><td>0.60</td><td>37.5</td><td>12.5</td><td>0.30</td>" in page  # state a
    assert "<td>50.0</td><td>0.0</td><td>0.15</td><td>0.0</td><td>0.0</td><td>&ndash;</td>" in page  # state b
    assert "<td>&ndash;</td>" * 6 in page  # state c
    # all states: shares over the 16 texels of a and b, medians of the state medians
    assert "<td>43.8</td><td>12.5</td><td>0.38</td><td>18.8</td><td>6.2</td><td>0.30</td>" in page
    assert "Light-transport terms (the fit option terms)" in page
    tsv = D.summary_tsv(rows).splitlines()
    head = tsv[0].split("\t")
    assert head[-6:] == ["masking_kept_share", "masking_unidentified_share", "masking_median",
                         "multiscatter_kept_share", "multiscatter_unidentified_share", "multiscatter_median"]
    a, b, c = (dict(zip(head, line.split("\t"))) for line in tsv[1:])
    assert float(a["masking_kept_share"]) == 0.375 and float(a["multiscatter_median"]) == 0.3
    assert float(b["masking_median"]) == 0.15 and b["multiscatter_median"] == "nan"
    assert c["masking_kept_share"] == "nan"
    with pytest.raises(ValueError, match="term channels have shape"):
        D.state_summary({"psnr": np.ones((2, 2)), "masking": np.zeros((2, 3))})
