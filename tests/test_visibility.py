"""Occlusion and foreshortening of the registered reads (pilefit.parallax.visibility)."""

import numpy as np
import pytest

from pilefit.btf.directions import dome1_directions
from pilefit.btf.synth_height import height_map, ray_hits
from pilefit.parallax import RegisteredBTF, RegistrationError, view_shifts, visible_views


def _wall(W=20, H=5, at=10, top=2.0):
    h = np.zeros((H, W))
    h[:, at:] = top
    return h


def test_a_wall_hides_the_floor_behind_it_from_rays_that_meet_it():
    h = _wall()
    t = np.array([[3.0, 0.0], [-3.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    vis = visible_views(h, t, [2 * 20 + 5], min_stretch=-np.inf)[0]
    # from column 5 at height 0, the ray along +x reaches column 10 at z = 5/3 < 2: blocked
    assert vis.tolist() == [False, True, True, True]
    # the ray along +x at tan 0.5 from column 5 is at z = 2.5 over column 10 (above the wall)
    # and from column 9 at tan 3 at z = 1/3 < 2 over column 10: blocked
    assert not visible_views(h, t[:1], [2 * 20 + 9], min_stretch=-np.inf)[0, 0]
    # the top of the wall sees everything (nothing stands higher)
    assert visible_views(h, t, [2 * 20 + 15], min_stretch=-np.inf)[0].all()


def test_the_stretch_of_a_tilted_plane_is_its_closed_form():
    a = 0.4  # height grows 0.4 texel per column
    h = np.tile(a * np.arange(30.0), (6, 1))
    tx = np.linspace(-4, 4, 81)
    t = np.stack([tx, np.zeros_like(tx)], -1)
    vis = visible_views(h, t, [3 * 30 + 15], eps=0.0, min_stretch=0.3)[0]
    np.testing.assert_array_equal(vis, 1 - a * tx >= 0.3)
    # occlusion alone: a ray into the slope (a tx > 1) is blocked by the plane itself
    occ = visible_views(h, t, [3 * 30 + 15], eps=1e-9, min_stretch=-np.inf)[0]
    np.testing.assert_array_equal(occ[np.abs(a * tx - 1) > 0.05], (a * tx < 1)[np.abs(a * tx - 1) > 0.05])


def test_visible_points_are_the_first_hits_of_their_rays():
    """An independent oracle: the synthesis' ray march from above (ray_hits) finds texel X
    on the ray through X - h(X) t_v exactly where visible_views says X is seen (rays nearly
    tangent to the pile, stretch < MIN_STRETCH, are where the two marches may part)."""
    h = height_map(32, 32, amplitude=2.0, seed=3, offset=0.5)
    views = dome1_directions()
    t = view_shifts(views)
    tex = np.random.default_rng(0).choice(32 * 32, 200, replace=False)
    vis = visible_views(h, t, tex, mode="wrap")
    occl = visible_views(h, t, tex, mode="wrap", min_stretch=-np.inf)
    col, row = (tex % 32).astype(float), (tex // 32).astype(float)
    hh = h.ravel()[tex]
    self_hit = np.empty(vis.shape, bool)
    for v in range(len(t)):
        hx, hy = ray_hits(h, t[v:v + 1], col - hh * t[v, 0], row - hh * t[v, 1])
        self_hit[:, v] = np.hypot((hx[0] - col + 16) % 32 - 16, (hy[0] - row + 16) % 32 - 16) < 0.3
    assert self_hit[vis].mean() > 0.98  # seen: the ray's first hit is the texel itself (0.987 measured)
    unfolded = vis == occl  # where the stretch did not decide
    assert vis[self_hit & unfolded].mean() > 0.995  # the texel is the first hit: seen
    assert (~occl).mean() > 0.005 and (~vis).mean() > (~occl).mean()  # something is hidden and folded


def test_registered_reads_draw_no_pair_from_a_hidden_view(tmp_path):
    from pilefit.btf import read_btf
    from pilefit.btf.synth import synthetic_params, write_rendered_btf

    dirs = dome1_directions()[::3]
    params = synthetic_params(16, 16, seed=1)
    path = tmp_path / "s.btf"
    write_rendered_btf(path, params, lights=dirs, views=dirs, effects={"noise": 0.0}, n_components=8)
    src = read_btf(path)
    h = height_map(16, 16, amplitude=3.0, seed=2)
    L = len(dirs)
    xy = np.stack(np.meshgrid(np.arange(3, 13), np.arange(3, 13)), -1).reshape(-1, 2)
    tex = xy[:, 1] * 16 + xy[:, 0]
    seen = visible_views(h, view_shifts(dirs), tex)
    assert (~seen).any(axis=1).mean() > 0.2  # most texels have a hidden view
    dropped, kept = RegisteredBTF(src, h), RegisteredBTF(src, h, hidden="keep")
    fit, held = dropped.draw_rows(xy, 200, seed=4, n_holdout=20)
    fit_k, _ = kept.draw_rows(xy, 200, seed=4, n_holdout=20)
    for n in range(len(xy)):
        assert seen[n, fit[n] // L].all() and seen[n, held[n] // L].all()
    assert any((~seen[n, fit_k[n] // L]).any() for n in range(len(xy)))  # 'keep' draws them
    # a constant height hides nothing: the same draws as with hidden views kept
    flat = np.full((16, 16), 1.5)
    np.testing.assert_array_equal(RegisteredBTF(src, flat).draw_rows(xy, 200, seed=4)[0],
                                  RegisteredBTF(src, flat, hidden="keep").draw_rows(xy, 200, seed=4)[0])
    with pytest.raises(RegistrationError, match="hidden"):
        RegisteredBTF(src, h, hidden="maybe")


def test_bad_input_is_refused():
    h = np.zeros((4, 4))
    with pytest.raises(RegistrationError, match="finite"):
        visible_views(np.full((4, 4), np.nan), np.zeros((1, 2)))
    with pytest.raises(RegistrationError, match="texel"):
        visible_views(h, np.zeros((1, 2)), [16])
    with pytest.raises(RegistrationError, match="mode"):
        visible_views(h, np.zeros((1, 2)), mode="mirror")
    assert visible_views(h + 1.0, view_shifts(dome1_directions())).all()
