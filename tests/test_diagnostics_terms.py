"""The light-transport terms in the diagnostics: term_summary, the terms map, the page across states.

Known numbers on hand-made channels (bits 1 masking, 2 multiscatter, 4 lobe2 kept; 8, 16, 32 the
same requested but not identifiable); the map's pixels are read back from the PNG.
"""

import numpy as np
import pytest
from matplotlib import colormaps
from matplotlib.colors import to_rgb
from matplotlib.image import imread

from pilefit import diagnostics as D
from pilefit.diagnostics.scales import robust_range
from pilefit.diagnostics.terms_map import COUNT_COLOURS, TERM_COMBINATIONS
from pilefit.terms import TERM_BITS, TERMS_MAX, UNIDENTIFIED_BITS


def test_constants_come_from_pilefit_terms():
    from pilefit.diagnostics import terms_map

    assert terms_map.UNIDENTIFIED_BITS is UNIDENTIFIED_BITS  # one definition, not a copy
    assert UNIDENTIFIED_BITS == {"masking": 8, "multiscatter": 16, "lobe2": 32} and TERMS_MAX == 63
    assert [c for c, _, _ in TERM_COMBINATIONS] == list(range(8))
    assert TERM_COMBINATIONS[0][1:] == ("eq5", "eq. 5 only")
    assert TERM_COMBINATIONS[5][1:] == ("masking+lobe2", "masking + lobe2")
    assert TERM_COMBINATIONS[7][1] == "masking+multiscatter+lobe2"


def _channels():
    """2 x 5 texels. Row 0: eq. 5, masking, multiscatter, all three, lobe2. Row 1: multiscatter
    (masking not identifiable), none (all three not identifiable), no data (valid 0),
    masking + lobe2, masking (lobe2 not identifiable)."""
    bits = np.array([[0, 1, 2, 7, 4], [8 | 2, 8 | 16 | 32, 0, 1 | 4, 32 | 1]], dtype=np.float64)
    s = np.array([[0, 0.2, 0, 0.6, 0], [0, 0, 0, 1.0, 0.4]])
    m = np.array([[0, 0, 0.1, 0.3, 0], [0.5, 0, 0, 0, 0]])
    w = np.array([[0, 0, 0, 0.25, 0.5], [0, 0, 0, 0.75, 0]])
    valid = np.array([[1, 1, 1, 1, 1], [1, 1, 0, 1, 1]], dtype=np.float64)
    return {"terms": bits, "masking": s, "multiscatter": m, "lobe2": w, "valid": valid}


def test_term_summary_known_numbers():
    ts = D.term_summary(_channels())
    np.testing.assert_array_equal(ts["category"], [[0, 1, 2, 7, 4], [2, 0, -1, 5, 1]])
    np.testing.assert_array_equal(ts["count"], [[0, 1, 1, 3, 1], [1, 0, -1, 2, 1]])
    sh = ts["shares"]
    want = {"eq5": 2, "masking": 2, "multiscatter": 2, "masking+multiscatter": 0, "lobe2": 1, "masking+lobe2": 1,
            "multiscatter+lobe2": 0, "masking+multiscatter+lobe2": 1, "no_data": 1,
            "count_0": 2, "count_1": 5, "count_2": 1, "count_3": 1,
            "masking_kept": 4, "multiscatter_kept": 3, "lobe2_kept": 3,
            "masking_unidentified": 2, "multiscatter_unidentified": 1, "lobe2_unidentified": 2}
    assert {k: round(sh[k] * 10, 9) for k in want} == want
    assert ts["medians"] == pytest.approx({"masking": 0.5, "multiscatter": 0.3, "lobe2": 0.5})  # of 0.2, 0.4, 0.6, 1 / ...
    assert ts["p5"]["lobe2"] == pytest.approx(np.percentile([0.25, 0.5, 0.75], 5))
    assert ts["p95"]["masking"] == pytest.approx(np.percentile([0.2, 0.6, 1.0, 0.4], 95))
    # without the bit mask: kept where the value is above 0, nothing known about identifiability
    nobits = D.term_summary({"masking": np.array([[0.0, 0.5, 0.0]]), "multiscatter": np.array([[0.2, 0.0, 0.0]]),
                             "lobe2": np.array([[0.3, 0.0, 0.9]])})
    assert not nobits["has_bits"]
    np.testing.assert_array_equal(nobits["category"], [[6, 1, 4]])
    np.testing.assert_array_equal(nobits["count"], [[2, 1, 1]])
    assert nobits["shares"]["lobe2_unidentified"] == 0 and nobits["shares"]["lobe2_kept"] == 2 / 3
    assert nobits["medians"]["lobe2"] == pytest.approx(0.6)
    # eq. 5 alone: no summary
    assert D.term_summary({"psnr": np.ones((2, 2))}) is None
    # only lobe2 written: the other terms are 0, nowhere kept, their medians undefined
    only = D.term_summary({"lobe2": np.array([[0.3, 0.0]])})
    assert only["shares"]["lobe2"] == 0.5 and only["shares"]["eq5"] == 0.5
    assert only["shares"]["masking_kept"] == 0 and np.isnan(only["medians"]["multiscatter"])


@pytest.mark.parametrize("key,value,what", [
    ("terms", 64, r"'terms' lies outside \[0, 63\]"),
    ("terms", 1.5, r"'terms' is not a whole-number bit mask \(0\.\.63\)"),
    ("masking", 1.5, r"'masking' lies outside \[0, 1\]"),
    ("multiscatter", np.nan, "'multiscatter' contains NaN"),
    ("lobe2", 1.25, r"'lobe2' lies outside \[0, 1\]"),
    ("lobe2", -0.1, r"'lobe2' lies outside \[0, 1\]"),
    ("lobe2", np.inf, "'lobe2' contains NaN or Inf"),
])
def test_term_summary_bad_channels_are_named(key, value, what):
    p = _channels()
    p[key] = p[key].copy()
    p[key][0, 1] = value
    with pytest.raises(ValueError, match=f"^x.npz: {what}"):
        D.term_summary(p, where="x.npz")
    q = _channels()
    q["lobe2"] = np.zeros(3)
    with pytest.raises(ValueError, match="'lobe2' must hold one value per texel"):
        D.term_summary(q)


def _quadrants(n=32):
    """n x n texels, a quadrant per number of kept terms: top-left none, top-right masking,
    bottom-left multiscatter + lobe2, bottom-right all three; in the top-left quadrant masking
    is not identifiable in texels [2:8, 2:8] and lobe2 in [10:14, 2:8]."""
    h = n // 2
    bits = np.zeros((n, n), dtype=np.int64)
    bits[:h, h:] = TERM_BITS["masking"]
    bits[h:, :h] = TERM_BITS["multiscatter"] | TERM_BITS["lobe2"]
    bits[h:, h:] = 7
    bits[2:8, 2:8] = UNIDENTIFIED_BITS["masking"]
    bits[10:14, 2:8] = UNIDENTIFIED_BITS["lobe2"]
    y, x = np.mgrid[0:n, 0:n]
    s = np.where(bits & 1, 0.2 + 0.6 * x / n, 0.0)
    m = np.where(bits & 2, 0.05 * y / n, 0.0)
    w = np.where(bits & 4, 0.1 + 0.5 * x / n, 0.0)
    return {"terms": bits.astype(np.float64), "masking": s, "multiscatter": m, "lobe2": w}


def _near(img, rgb, tol=0.02):
    return np.all(np.abs(img - np.asarray(rgb)) < tol, axis=-1)


def _dark(patch):
    return float(np.mean(patch.max(axis=-1) < 0.35))


def test_terms_map_count_panel_term_panels_and_hatches(tmp_path):
    p = _quadrants()
    path = D.plot_terms_map(p, tmp_path / "sub" / "terms.png", requested="all", selection="bic")
    assert path == tmp_path / "sub" / "terms.png"
    assert not [q for q in (tmp_path / "sub").iterdir() if ".tmp" in q.name], "temporary file left behind"
    img = imread(path)[..., :3]
    assert img.shape[:2] == (1070, 920)  # 2 x 2 panels, 9.2 x 10.7 inches at 100 dpi
    H2, W2 = img.shape[0] // 2, img.shape[1] // 2

    # top left: the count panel, located through the colour of "1 term" (the top-right quadrant;
    # elsewhere only in the legend at the bottom)
    mask = _near(img, to_rgb(COUNT_COLOURS[1]))
    mask[H2:] = False
    mask[:, W2:] = False
    rows, cols = np.nonzero(mask)
    top, right, h = rows.min(), cols.max(), rows.max() - rows.min() + 1
    left = right - 2 * h + 1
    assert h > 80
    t = 2 * h / 32  # pixels per texel
    for k, (i, j) in enumerate(((12, 12), (8, 24), (24, 8), (24, 24))):  # 0, 1, 2, 3 terms
        r, c = int(top + (i + 0.5) * t), int(left + (j + 0.5) * t)
        assert np.mean(_near(img[r - 4:r + 4, c - 4:c + 4], to_rgb(COUNT_COLOURS[k]))) > 0.9, k
    # the count panel has no hatching (each term panel has its own)
    assert _dark(img[int(top + 3 * t):int(top + 7 * t), int(left + 3 * t):int(left + 7 * t)]) == 0

    def term_panel(quarter, not_kept_half):
        """(top, left, pixels per texel) of a term panel from its light-grey (not kept) half."""
        r0, c0 = quarter
        grey = _near(img, to_rgb("#f4f4f4"), 0.01)
        sub = grey[r0:r0 + H2, c0:c0 + W2]
        # rows and columns with many such pixels (anti-aliased text has a few)
        rr = np.flatnonzero(sub.sum(axis=1) > 40) + r0
        cc = np.flatnonzero(sub.sum(axis=0) > 40) + c0
        if not_kept_half == "left":  # the map's left half: full height, half width
            return rr.min(), cc.min(), (rr.max() - rr.min() + 1) / 32
        return rr.min(), cc.min(), (cc.max() - cc.min() + 1) / 32  # the top half: full width

    box = lambda t0, l0, px, i0, i1, j0, j1: img[int(t0 + i0 * px):int(t0 + i1 * px), int(l0 + j0 * px):int(l0 + j1 * px)]

    def check_panel(origin, not_kept_half, hatched, clear, channel, bit, rc, value):
        """A term panel: its size, the hatched block where the term is not identifiable, no hatch
        on the other term's block, and the viridis colour of the weight at the texel ``rc``."""
        pt, pl, pp = term_panel(origin, not_kept_half)
        assert abs(pp - t) < 0.2 * t
        assert 0.05 < _dark(box(pt, pl, pp, *hatched)) < 0.7  # not identifiable: hatched
        assert _dark(box(pt, pl, pp, *clear)) == 0  # the other term's block: not hatched here
        kept = (p["terms"].astype(int) & bit) > 0  # viridis over 0 .. the 99th percentile of the kept values
        lo, hi, _, _ = robust_range(p[channel][kept], 1, 99, zero=True)
        r, c = int(pt + rc[0] * pp), int(pl + rc[1] * pp)
        want = colormaps["viridis"]((value - lo) / (hi - lo))[:3]
        assert np.mean(_near(img[r - 2:r + 2, c - 2:c + 2], want, 0.03)) > 0.9

    # top right: masking, kept in the right half of the map; its unidentifiable block top left
    check_panel((0, W2), "left", (3, 7, 3, 7), (10.5, 13.5, 3, 7), "masking", 1, (8.5, 24.5), 0.2 + 0.6 * 24 / 32)
    # bottom right: lobe2, kept in the bottom half of the map; its unidentifiable block lower left
    check_panel((H2, W2), "top", (10.5, 13.5, 3, 7), (3, 7, 3, 7), "lobe2", 4, (24.5, 4.5), 0.1 + 0.5 * 4 / 32)

def test_terms_map_needs_the_channels(tmp_path):
    with pytest.raises(ValueError, match="no light-transport term channel"):
        D.plot_terms_map({"psnr": np.ones((4, 4))}, tmp_path / "t.png")
    assert not (tmp_path / "t.png").exists()
    # none kept anywhere, every requested term unidentifiable: still a readable figure, hatched
    p = {"terms": np.full((8, 8), 8.0 + 16 + 32), "masking": np.zeros((8, 8)), "multiscatter": np.zeros((8, 8)),
         "lobe2": np.zeros((8, 8))}
    assert D.term_summary(p)["shares"]["lobe2_unidentified"] == 1.0
    img = imread(D.plot_terms_map(p, tmp_path / "none.png"))
    assert img[..., :3].std() > 0.03
    # a set with only the second lobe (no bit mask) has a map too
    img = imread(D.plot_terms_map({"lobe2": np.linspace(0, 1, 12).reshape(3, 4)}, tmp_path / "l2.png"))
    assert img.shape[:2] == (1070, 920)


def _state(extra=None):
    p = {"psnr": np.full((2, 5), 30.0), "valid": np.ones((2, 5))}
    p.update(extra or {})
    return p


def test_summary_columns_with_terms_and_unchanged_without():
    ch = _channels()
    with_t = D.state_summary(_state(ch))
    t = with_t["terms"]
    assert t["masking_kept"] == 4 / 10 and t["masking_unidentified"] == 2 / 10
    assert t["masking_median"] == pytest.approx(0.5)
    assert t["multiscatter_kept"] == 3 / 10 and t["multiscatter_unidentified"] == 1 / 10
    assert t["multiscatter_median"] == pytest.approx(0.3)
    assert t["lobe2_kept"] == 3 / 10 and t["lobe2_unidentified"] == 2 / 10 and t["lobe2_median"] == 0.5
    plain = D.state_summary(_state())
    assert "terms" not in plain
    # a set without terms: the page and the table are those of a fit without terms
    assert D.summary_html({"a": plain}, "d") == D.summary_html({"a": D.state_summary(_state())}, "d")
    assert "light-transport" not in D.summary_html({"a": plain}, "d")
    assert "masking" not in D.summary_tsv({"a": plain}) and "lobe2" not in D.summary_tsv({"a": plain})
    # with terms (and one state without): the columns, "-" for the state without, the row over both
    half = dict(ch, terms=np.array([[1.0] * 5, [0] * 5]), masking=np.array([[0.1, 0.1, 0.2, 0.2, 0.3], [0] * 5]),
                multiscatter=np.zeros((2, 5)), lobe2=np.zeros((2, 5)))
    rows = {"a": with_t, "b": D.state_summary(_state(half)), "c": plain}
    page = D.summary_html(rows, "d")
    assert '<th colspan="9">light-transport terms</th>' in page
    assert "<th>lobe2 kept<br>(%)</th><th>lobe2 not identifiable<br>(%)</th><th>median w</th>" in page
    cells = lambda *v: "".join(f"<td>{x}</td>" for x in v)  # noqa: E731
    assert cells("40.0", "20.0", "0.50", "30.0", "10.0", "0.30", "30.0", "20.0", "0.50") in page  # state a
    assert cells("50.0", "0.0", "0.20", "0.0", "0.0", "&ndash;", "0.0", "0.0", "&ndash;") in page  # state b
    assert "<td>&ndash;</td>" * 9 in page  # state c
    # all states: shares over the 20 texels of a and b, medians of the state medians
    assert cells("45.0", "10.0", "0.35", "15.0", "5.0", "0.30", "15.0", "10.0", "0.50") in page
    assert "Light-transport terms (the fit option terms)" in page and "second-lobe (lobe2, w)" in page
    tsv = D.summary_tsv(rows).splitlines()
    head = tsv[0].split("\t")
    assert head[-9:] == ["masking_kept_share", "masking_unidentified_share", "masking_median",
                         "multiscatter_kept_share", "multiscatter_unidentified_share", "multiscatter_median",
                         "lobe2_kept_share", "lobe2_unidentified_share", "lobe2_median"]
    a, b, c = (dict(zip(head, line.split("\t"))) for line in tsv[1:])
    assert float(a["masking_kept_share"]) == 0.4 and float(a["multiscatter_median"]) == pytest.approx(0.3)
    assert float(a["lobe2_kept_share"]) == 0.3 and float(a["lobe2_unidentified_share"]) == 0.2
    assert float(a["lobe2_median"]) == 0.5
    assert float(b["masking_median"]) == pytest.approx(0.2) and b["multiscatter_median"] == "nan"
    assert b["lobe2_median"] == "nan" and float(b["lobe2_kept_share"]) == 0
    assert c["masking_kept_share"] == "nan" and c["lobe2_kept_share"] == "nan"
    with pytest.raises(ValueError, match="term channels have shape"):
        D.state_summary({"psnr": np.ones((2, 2)), "lobe2": np.zeros((2, 3))})
