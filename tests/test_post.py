"""Tests of pilefit.post (paper section 4.3, SPEC 5): symmetry edits never change S or the BRDF,
injected flips / swaps are undone, states are aligned for short-way interpolation."""

import numpy as np
import pytest

from pilefit.model import (
    eval_brdf,
    interpolate_params,
    matrix_to_quat,
    normalize,
    quat_multiply,
    quat_to_matrix,
    sggx_matrix,
)
from pilefit.post import (
    TURN_N,
    align_states,
    label_regions,
    normal_tilt_direction,
    postprocess_state,
    sort_basis,
    state_alignment,
    tangent_disagreement,
    tangent_smoothness,
    tangents,
)
from pilefit.states import STATES, brushing_direction, state_angle
from pilefit.testing import inject, synthetic_truth


# --------------------------------------------------------------------------- synthetic fits


def random_pairs(shape, k, seed=0):
    """k random (wi, wo) per texel in the upper hemisphere, shape shape + (k, 3)."""
    rng = np.random.default_rng(seed)
    v = normalize(rng.standard_normal((2,) + shape + (k, 3)))
    v[..., 2] = np.abs(v[..., 2]) + 0.02
    v = normalize(v)
    return v[0], v[1]


def brdf(p, wi, wo):
    e = lambda a: np.asarray(a, dtype=np.float64)[..., None, :]  # noqa: E731
    return eval_brdf(wi, wo, e(p["basis"]), e(p["sigma"]), e(p["ks"]), e(p["kd"]))


def assert_same_appearance(a, b, rtol=2e-5):
    wi, wo = random_pairs(np.asarray(a["basis"]).shape[:2], 6)
    fa, fb = brdf(a, wi, wo), brdf(b, wi, wo)
    np.testing.assert_allclose(fb, fa, rtol=rtol, atol=1e-12)
    # S up to scale (eq. 5 does not see the scale; the canonical form moves the unit axis to the
    # one nearest +z): compare S / det(S)^(1/3)
    def unit_det(p):
        S = sggx_matrix(np.asarray(p["basis"], np.float64), np.asarray(p["sigma"], np.float64))
        return S / np.cbrt(np.linalg.det(S))[..., None, None]

    np.testing.assert_allclose(unit_det(b), unit_det(a), atol=1e-5 * max(1.0, float(np.max(a["sigma"])) ** 2))


# --------------------------------------------------------------------------- single steps


def test_sort_basis_orders_sigma_keeps_S_and_proper_rotation():
    gt = synthetic_truth(16, 16)
    bad = inject(gt, swap=0.5, blobs=0)
    assert np.mean(bad["sigma"][..., 0] > bad["sigma"][..., 1]) > 0.3
    out = sort_basis(bad)
    assert np.all(out["sigma"][..., 0] <= out["sigma"][..., 1])
    R = quat_to_matrix(out["basis"])
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(sggx_matrix(out["basis"], out["sigma"]), sggx_matrix(gt["basis"], gt["sigma"]),
                               atol=1e-12)
    # the sorted tangent is the truth's tangent axis again (t ~ -t)
    assert np.all(np.abs(np.sum(tangents(out["basis"]) * tangents(gt["basis"]), -1)) > 1 - 1e-9)
    assert out["ks"] is bad["ks"]


def test_tangent_disagreement_single_flipped_texel():
    q = np.tile(matrix_to_quat(np.eye(3)), (4, 5, 1))
    q[1, 2] = quat_multiply(q[1, 2], TURN_N)
    m = tangent_disagreement(q)
    assert m["horizontal"].shape == (4, 4) and m["vertical"].shape == (3, 5)
    assert m["horizontal"].sum() == 2 and m["vertical"].sum() == 2
    assert m["horizontal"][1, 1] and m["horizontal"][1, 2] and m["vertical"][0, 2] and m["vertical"][1, 2]
    expected = np.zeros((4, 5), bool)
    expected[1, 1:4] = True
    expected[0:3, 2] = True
    np.testing.assert_array_equal(m["texels"], expected)
    valid = np.ones((4, 5), bool)
    valid[1, 2] = False
    assert not tangent_disagreement(q, valid)["texels"].any()


def test_label_regions_four_connectivity():
    marks = np.zeros((5, 5), bool)
    marks[2, :] = True          # a horizontal cut: two regions
    labels, count = label_regions(marks)
    assert count == 2 and labels[2].max() == 0 and labels[0, 0] != labels[4, 4]
    diag = ~np.eye(4, dtype=bool)  # unmarked diagonal: 4 regions under 4-connectivity
    assert label_regions(diag)[1] == 4


def test_tangent_smoothness_known_fields():
    q = np.tile(matrix_to_quat(np.eye(3)), (6, 6, 1))
    r = tangent_smoothness(q)
    assert r["disagree_share"] == 0 and r["mean_angle_deg"] == pytest.approx(0, abs=1e-6)
    assert r["pairs"] == 2 * 6 * 5
    chk = (np.add.outer(np.arange(6), np.arange(6)) % 2).astype(bool)
    qf = np.where(chk[..., None], quat_multiply(q, TURN_N), q)
    r = tangent_smoothness(qf)
    assert r["disagree_share"] == 1.0
    assert r["mean_angle_deg"] == pytest.approx(180, abs=1e-4)
    assert r["mean_axis_angle_deg"] == pytest.approx(0, abs=1e-4)
    # a 30-degree step between columns
    R = np.array([[np.cos(a), -np.sin(a), 0, np.sin(a), np.cos(a), 0, 0, 0, 1] for a in
                  np.radians(30) * np.arange(3)]).reshape(3, 3, 3)
    qs = np.broadcast_to(matrix_to_quat(R)[None], (2, 3, 4))
    r = tangent_smoothness(qs)
    assert r["mean_angle_deg"] == pytest.approx((4 * 30 + 3 * 0) / 7, abs=1e-6)


# --------------------------------------------------------------------------- one state


@pytest.mark.parametrize("method", ["tree", "regions", "dominant"])
def test_postprocess_undoes_injected_flips_and_swaps(method):
    gt = synthetic_truth(noise_deg=10)
    bad = inject(gt)
    pref = (np.cos(np.radians(30)), np.sin(np.radians(30)))
    out, rep = postprocess_state(bad, preferred_direction=pref, method=method)
    assert rep["before"]["disagree_share"] > 0.2
    assert rep["after"]["disagree_share"] < 0.01
    assert rep["after"]["quat_negative_share"] < 0.01
    assert 0.2 < rep["swapped"] < 0.4 and 0.1 < rep["normals_flipped"] < 0.3
    # orientation equals the truth's (the preferred direction fixes the one global sign)
    agree = np.sum(tangents(out["basis"]) * tangents(gt["basis"]), -1) > 0
    assert agree.mean() > 0.999
    np.testing.assert_allclose(np.abs(np.sum(out["basis"] * gt["basis"], -1)), 1.0, atol=1e-9)
    np.testing.assert_allclose(out["sigma"], gt["sigma"], atol=1e-12)
    assert_same_appearance(bad, out)


def test_tree_method_handles_fields_turning_beyond_90_degrees():
    """+-60 deg of wobble around 30 deg: the dominant rule fails there, the tree does not."""
    gt = synthetic_truth(64, 64, noise_deg=10, wobble=np.radians(60), seed=0)
    bad = inject(gt, seed=10)
    pref = (np.cos(np.radians(30)), np.sin(np.radians(30)))
    truth_share = tangent_smoothness(gt["basis"])["disagree_share"]
    out, rep = postprocess_state(bad, pref, method="tree")
    assert rep["after"]["disagree_share"] <= truth_share + 1e-12
    assert np.all(np.sum(tangents(out["basis"]) * tangents(gt["basis"]), -1) > 0)
    out_d, rep_d = postprocess_state(bad, pref, method="dominant")
    assert rep_d["after"]["disagree_share"] > 0.02  # the documented weakness of the simple rule


def test_preferred_direction_turns_the_whole_field():
    gt = synthetic_truth(24, 24)
    d = brushing_direction("bottom_left")  # (-0.71, -0.71): away from the 30 deg truth
    out, rep = postprocess_state(gt, preferred_direction=d)
    t = tangents(out["basis"])
    assert np.all(t[..., :2] @ d > 0)
    assert rep["after"]["disagree_share"] == 0
    assert np.dot(rep["dominant"][:2], d) > 0
    assert_same_appearance(gt, out)


def test_invalid_texels_are_oriented_like_neighbours():
    gt = synthetic_truth(24, 24)
    bad = inject(gt)
    valid = np.ones((24, 24))
    valid[5:9, 5:9] = 0
    bad["valid"] = valid
    out, rep = postprocess_state(bad, (1.0, 0.5))
    assert rep["after"]["disagree_share"] < 0.01
    assert np.mean(np.sum(tangents(out["basis"]) * tangents(gt["basis"]), -1) > 0) > 0.999
    assert out["valid"] is valid


def test_normal_tilt_direction_is_against_the_tangent_in_the_synthetic_field():
    gt = synthetic_truth(24, 24, wobble=0.0)
    d = normal_tilt_direction(gt)
    np.testing.assert_allclose(d, -np.array([np.cos(np.radians(30)), np.sin(np.radians(30))]), atol=0.02)


def test_bad_input_raises_value_error():
    gt = synthetic_truth(8, 8)
    with pytest.raises(ValueError, match="sigma"):
        postprocess_state({"basis": gt["basis"]})
    with pytest.raises(ValueError, match="shape"):
        postprocess_state({"basis": gt["basis"][..., :3], "sigma": gt["sigma"]})
    nan = dict(gt)
    nan["basis"] = gt["basis"].copy()
    nan["basis"][0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        postprocess_state(nan)
    zero = dict(gt)
    zero["basis"] = np.zeros_like(gt["basis"])
    with pytest.raises(ValueError, match="zero"):
        postprocess_state(zero)
    with pytest.raises(ValueError, match="method"):
        postprocess_state(gt, method="magic")
    with pytest.raises(ValueError, match="preferred"):
        postprocess_state(gt, preferred_direction=(0.0, 0.0))
    with pytest.raises(ValueError, match="not in the order"):
        align_states({"sideways": gt})
    with pytest.raises(ValueError, match="differs"):
        align_states({"top_left": gt, "top_center": synthetic_truth(8, 9)})


def test_postprocess_states_checks_each_state_once_and_names_it(monkeypatch):
    import pilefit.post.canonical as canonical
    from pilefit.post import postprocess_states

    calls = []
    real = canonical.check_params
    monkeypatch.setattr(canonical, "check_params", lambda p, **kw: calls.append(kw["where"]) or real(p, **kw))
    states = {s: synthetic_truth(6, 7, seed=i) for i, s in enumerate(STATES[:3])}
    postprocess_states(states, {s: brushing_direction(s) for s in states})
    assert calls == [f"state {s!r}" for s in STATES[:3]]  # none again for the alignment across states
    bad = dict(states, top_center=dict(states[STATES[1]], sigma=-states[STATES[1]]["sigma"]))
    with pytest.raises(ValueError, match=r"^state 'top_center': 'sigma' is not positive in 42 of 42 texels$"):
        postprocess_states(bad)
    with pytest.raises(ValueError, match=r"^b\.exr: 'sigma' is not positive"):
        postprocess_states(bad, where={"top_center": "b.exr"})


# --------------------------------------------------------------------------- across states


@pytest.fixture(scope="module")
def eight_states():
    raw, gts = {}, {}
    for k, st in enumerate(STATES):
        gts[st] = synthetic_truth(32, 32, phi0=state_angle(st), wobble=np.radians(20), noise_deg=8, seed=k)
        raw[st] = inject(gts[st], seed=100 + k)
    return gts, raw


def test_align_states_short_way_between_neighbours(eight_states):
    gts, raw = eight_states
    pp = {st: postprocess_state(raw[st])[0] for st in STATES}  # no preferred direction
    before = state_alignment(pp)
    al = align_states(pp)
    after = state_alignment(al)
    pairs = list(after)
    assert len(pairs) == 8
    assert max(before[p]["tangent_disagree_share"] for p in pairs) > 0.5  # some states disagreed
    for p in pairs[:-1]:
        assert after[p]["tangent_disagree_share"] < 0.01
        assert after[p]["quat_negative_share"] == 0
        assert after[p]["mean_angle_deg"] < 60
        assert after[p]["nearest_variant_share"] > 0.99  # what interpolate_params would pick
    # the tangent turns once around the circle: the closing pair is q -> -q (documented)
    assert after[pairs[-1]]["tangent_disagree_share"] < 0.01
    for st in STATES:
        assert_same_appearance(pp[st], al[st])
        sm = tangent_smoothness(al[st]["basis"])
        assert sm["disagree_share"] < 0.01 and sm["quat_negative_share"] < 0.01
        # orientation matches the truth up to one global sign for all eight states together
    g = np.sign(np.sum(tangents(al[STATES[0]]["basis"]) * tangents(gts[STATES[0]]["basis"])))
    for st in STATES:
        agree = g * np.sum(tangents(al[st]["basis"]) * tangents(gts[st]["basis"]), -1) > 0
        assert agree.mean() > 0.999


def test_halfway_interpolation_is_no_worse_than_the_states(eight_states):
    gts, raw = eight_states
    al = align_states({st: postprocess_state(raw[st], brushing_direction(st))[0] for st in STATES})
    for a, b in zip(STATES[:-1], STATES[1:]):
        h = interpolate_params(al[a], al[b], 0.5)
        da = tangent_smoothness(al[a]["basis"])["disagree_share"]
        db = tangent_smoothness(al[b]["basis"])["disagree_share"]
        assert tangent_smoothness(h["basis"])["disagree_share"] <= max(da, db)
    # unaligned (scrambled) states interpolate badly: the measure does see a difference
    h = interpolate_params(raw[STATES[0]], raw[STATES[1]], 0.5)
    assert tangent_smoothness(h["basis"])["disagree_share"] > 0.1


# --------------------------------------------------------------------------- the real fits


def _load(path):
    d = np.load(path)
    return {"basis": d["quat_xyzw"], "sigma": d["sigma_xy"], "ks": d["ks"], "kd": d["kd"]}


def test_real_fits_with_injected_flips(alcantara_fits):
    """Alcantara (two real states): injected flips are undone down to the field's own noise
    floor; the tree result does not depend on the injected flips at all."""
    for state in ("top_left", "bottom_right"):
        p = _load(alcantara_fits[state])
        orig = tangent_smoothness(p["basis"])
        bad = inject(p, seed=3, blobs=15, blob_r=(5, 20))
        out, rep = postprocess_state(bad, brushing_direction(state))
        clean, _ = postprocess_state(p, brushing_direction(state))
        assert rep["before"]["disagree_share"] > 0.25
        assert rep["after"]["disagree_share"] <= orig["disagree_share"]
        assert rep["after"]["quat_negative_share"] < 0.01
        np.testing.assert_array_equal(np.sum(tangents(out["basis"]) * tangents(clean["basis"]), -1) > 0, True)
        assert out["basis"].dtype == np.float32
        # the authors' own orientation is matched at most texels
        assert np.mean(np.sum(tangents(out["basis"]) * tangents(p["basis"]), -1) > 0) > 0.95
        sub = {k: v[::5, ::5] for k, v in p.items()}
        osub = {k: v[::5, ::5] for k, v in out.items()}
        assert_same_appearance(sub, osub, rtol=1e-6)  # float32 storage of the 90-degree turns


def test_real_fits_align(alcantara_fits):
    ps = {st: postprocess_state(_load(alcantara_fits[st]), brushing_direction(st))[0]
          for st in ("bottom_right", "top_left")}
    flipped = dict(ps)
    flipped["top_left"] = inject(ps["top_left"], swap=0, flip_texels=1.0, blobs=0, ndown=0)
    al = align_states(flipped)
    rep = state_alignment(al)
    (pair,) = rep
    assert rep[pair]["quat_negative_share"] == 0
    np.testing.assert_array_equal(al["top_left"]["sigma"], ps["top_left"]["sigma"])


def test_report_says_where_the_alignment_across_states_turned_a_field():
    """Two states with one tangent field and opposite preferred directions: step 4 turns the second
    toward its own, the alignment turns it back to agree with the first, and its report says so."""
    from pilefit.post import postprocess_states

    gt = synthetic_truth(8, 9, seed=3)
    a, b = STATES[:2]
    _, rep = postprocess_states({a: gt}, {a: (1.0, 0.0)})
    d = np.asarray(rep[a]["dominant"][:2])
    done, rep = postprocess_states({a: gt, b: gt}, {a: tuple(d), b: tuple(-d)}, order=(a, b))
    assert rep[a]["turned_by_alignment"] is False and rep[a]["preferred_kept"] is True
    assert rep[b]["turned_by_alignment"] is True and rep[b]["preferred_kept"] is False
    np.testing.assert_allclose(rep[b]["dominant_final"], -np.asarray(rep[b]["dominant"]))
    np.testing.assert_allclose(rep[b]["dominant_final"], rep[a]["dominant_final"], atol=1e-12)
    # and that is what the written field shows: the tangents of b agree with those of a
    assert np.sum(tangents(done[a]["basis"]) * tangents(done[b]["basis"])) > 0
