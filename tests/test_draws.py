"""The per-texel pair draws (pilefit.btf.draws): an integer stream, distinct sorted rows, uniform."""

import numpy as np
import pytest

from pilefit.btf import draws


def test_mix_is_splitmix64():
    """The finaliser is SplitMix64's: its first output from state 0 is the published 0xE220A8397B1DCDAF."""
    assert int(draws._mix(draws._GOLDEN)) == 0xE220A8397B1DCDAF
    assert int(draws._mix(np.uint64(2 * int(draws._GOLDEN) % 2 ** 64))) == 0x6E789E6AA1B965F4


def test_rows_are_distinct_sorted_and_uniform():
    L, V, n = 20, 30, 50
    xy = np.stack(np.meshgrid(np.arange(40), np.arange(50)), -1).reshape(-1, 2)
    fit, held = draws.draw_rows(xy, 11, n, L, V, n_holdout=25)
    assert fit.shape == (2000, n) and held.shape == (2000, 25)
    assert np.all(np.diff(fit, axis=1) > 0) and np.all(np.diff(held, axis=1) > 0)
    assert fit.min() >= 0 and fit.max() < L * V
    assert not any(set(f) & set(h) for f, h in zip(fit[:200], held[:200]))
    # every row equally likely: 2000 * 50 / 600 = 166.7 per row; a chi-square test at 5 sigma
    counts = np.bincount(fit.ravel(), minlength=L * V)
    chi2 = np.sum((counts - counts.mean()) ** 2 / counts.mean())
    dof = L * V - 1
    assert abs(chi2 - dof) < 5 * np.sqrt(2 * dof), chi2
    # the texels' draws differ, and a texel's draw does not depend on the others drawn with it
    assert len({tuple(r) for r in fit}) == len(fit)
    one, one_held = draws.draw_rows(xy[[7]], 11, n, L, V, n_holdout=25)
    np.testing.assert_array_equal(one[0], fit[7])
    np.testing.assert_array_equal(one_held[0], held[7])


def test_weighted_draw_follows_the_strata():
    L, V = 10, 6
    w = np.array([4.0, 4.0, 1.0, 1.0, 0.0, 1.0])
    views, counts = draws.strata(w, 30, L, "x")
    assert counts.sum() == 30
    fit, _ = draws.draw_rows(np.array([[3, 4], [5, 6]]), 2, 30, L, V, view_weights=w)
    per_view = np.bincount(fit[0] // L, minlength=V)
    assert per_view[4] == 0  # weight 0: never drawn
    # shares 30 x 80 / 110 = 21.8 for the 2 views of weight 4, capped at their 20 pairs; the rest
    # to the 3 views of weight 1
    assert [v.tolist() for v in views] == [[2, 3, 5], [0, 1]] and counts.tolist() == [10, 20]
    assert per_view[:2].sum() == 20 and per_view[[2, 3, 5]].sum() == 10
    views, counts = draws.strata(w, 11, L, "x")  # uncapped: 11 x 80 / 110 = 8, 11 x 30 / 110 = 3
    assert counts.tolist() == [3, 8]
    with pytest.raises(ValueError, match="x: view_weights leave"):
        draws.strata(np.eye(V)[0], 11, L, "x")
