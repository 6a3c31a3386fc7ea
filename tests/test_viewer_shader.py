"""The viewer's shaders (headless Chromium) against the CPU: the compiled renderer
(pilefit.render.render_flat) and the NumPy model, eq. 5 and the light-transport terms. Fixtures and
helpers: ``conftest.py``, ``viewer_support.py``."""

import numpy as np
import pytest

from pilefit import brush, model, render
from viewer_support import ATOL_REL, DOC, RTOL, assert_params_close, open_viewer, read_state, render_gpu


def _gpu_against_cpu(page, params, light_views):
    """The WebGL render of a 48 x 64 field against render_flat for each (light, view) (degrees),
    asserted within RTOL + ATOL_REL; returns the largest relative error."""
    worst = 0.0
    for light, view in light_views:
        gpu = render_gpu(page, light, view, (48, 64))
        cpu = render.render_flat(params, render.direction(*light), render.direction(*view)).astype(np.float64)
        err = np.abs(gpu - cpu)
        bound = RTOL * np.abs(cpu) + ATOL_REL * cpu.max()
        assert np.all(err <= bound), f"light {light} view {view}: max rel err {np.max(err / (np.abs(cpu) + 1e-30))}"
        worst = max(worst, float(np.max(err / np.maximum(np.abs(cpu), 1e-3 * cpu.max()))))
    return worst


def test_shader_matches_compiled_renderer(viewer, textures):
    """WebGL eq. 5 (+ blend + edits) vs pilefit.render.render_flat of the brushed textures."""
    viewer.evaluate("(d) => window.pilefit.importStrokes(d)", DOC)
    params, _ = brush.brush_states(brush.load_states([textures])[0], DOC)
    worst = _gpu_against_cpu(viewer, params, [((30, 20), (0, 0)), ((45, 135), (52.5, 315)), ((60, 200), (60, 20)),
                                              ((75, 0), (11, 15)), ((23.5, 300), (67.5, 120))])
    print(f"\nshader vs compiled renderer: max relative error {worst:.2e} (tolerance {RTOL:g})")


def test_shader_with_terms_matches_compiled_renderer(browser):
    """States with the light-transport channels (masking, multiscatter differing per state),
    strokes and edits: the WebGL render against pilefit.render.render_flat of `pilefit brush`'s
    result (which blends the terms as the viewer does)."""
    states = brush.demo_states((48, 64), seed=11)
    rng = np.random.default_rng(12)
    for s in states:
        s["masking"] = rng.uniform(0, 1, (48, 64))
        s["multiscatter"] = rng.uniform(0, 1, (48, 64))
    states = [{k: v.astype(np.float32) for k, v in s.items()} for s in states]  # what the GPU receives
    server, page = open_viewer(browser, states, "repeats=1&ss=1&w=256&h=192")
    try:
        page.evaluate("(d) => window.pilefit.importStrokes(d)", DOC)
        params, _ = brush.brush_states(states, DOC)
        assert "masking" in params and "multiscatter" in params
        got = read_state(page)
        st = page.evaluate("window.pilefit.readState()")
        for key in ("masking", "multiscatter"):
            np.testing.assert_allclose(np.asarray(st[key]).reshape(48, 64), params[key], atol=1e-6, err_msg=key)
        assert_params_close(got, params)
        worst = _gpu_against_cpu(page, params, [((30, 20), (0, 0)), ((60, 200), (60, 20)), ((80, 0), (84, 150)),
                                                ((23.5, 300), (67.5, 120))])
        print(f"\nshader with terms vs compiled renderer: max relative error {worst:.2e} (tolerance {RTOL:g})")
    finally:
        page.close()
        server.shutdown()


def test_angle_sweep_has_no_seams(browser):
    """Texel i brushed toward 360 i / N degrees: GPU == CPU, and continuous in the angle."""
    base = brush.demo_states((1, 1), seed=12)
    H, W = 16, 192
    states = [{k: np.broadcast_to(v[0, 0], (H, W) + v.shape[2:]).copy() for k, v in s.items()} for s in base]
    server, page = open_viewer(browser, states, "repeats=1&ss=1&w=192&h=64")
    try:
        ang = np.radians(np.arange(H * W) * 360.0 / (H * W))
        V = np.stack([np.cos(ang), np.sin(ang)], -1).reshape(H, W, 2)
        page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
        light, view = (40, 30), (30, 200)
        gpu = render_gpu(page, light, view, (H, W)).reshape(-1, 3)
        params = brush.blend_states(brush.stack_states([{k: v.astype(np.float32) for k, v in s.items()}
                                                        for s in states]), V)
        cpu = render.render_flat(params, render.direction(*light), render.direction(*view)).reshape(-1, 3)
        np.testing.assert_allclose(gpu, cpu, rtol=RTOL, atol=ATOL_REL * cpu.max())
        jumps_gpu = np.abs(np.diff(gpu, axis=0)).max()
        jumps_cpu = np.abs(np.diff(cpu, axis=0)).max()
        spread = cpu.max() - cpu.min()
        assert spread > 20 * jumps_cpu  # the sweep really varies, in small steps
        assert jumps_gpu <= 1.5 * jumps_cpu + 2 * ATOL_REL * cpu.max()
    finally:
        page.close()
        server.shutdown()


#: GLSL eq. 5 vs the NumPy model, relative (float32 on the GPU; measured 7.1e-6 with SwiftShader).
GLSL_RTOL = 1e-4

#: Light / view pairs of the GLSL-vs-NumPy tests: (40, 25) -> (40, 205) is the mirror direction of
#: the unrotated texels (the peak of D); 85 degrees is where the masking term matters; the last two
#: pairs lie below the horizon.
GLSL_PAIRS = [((40, 25), (40, 205)), ((30, 20), (0, 0)), ((60, 200), (60, 20)), ((85, 10), (85, 190)),
              ((0, 0), (75, 300)), ((88, 120), (80, 330)), ((95, 0), (10, 0)), ((20, 0), (92, 0))]


def _extreme_params(H=8, W=16, seed=55):
    """Random texels plus extremes (sigma 1e-3 to 5, zero albedos), float32 as the GPU receives them."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(H * W, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    sigma = np.exp(rng.uniform(np.log(0.02), np.log(3.0), size=(H * W, 2)))
    ks, kd = rng.uniform(0, 2, size=(H * W, 3)), rng.uniform(0, 1, size=(H * W, 3))
    q[:6] = [0, 0, 0, 1]
    sigma[:6] = [(1e-3, 1.0), (1.0, 1e-3), (0.05, 0.05), (5.0, 5.0), (1.0, 1.0), (5.0, 0.02)]
    ks[6], kd[7] = 0.0, 0.0
    p = {"kd": kd.reshape(H, W, 3), "ks": ks.reshape(H, W, 3), "basis": q.reshape(H, W, 4),
         "sigma": sigma.reshape(H, W, 2)}
    return {k: v.astype(np.float32) for k, v in p.items()}


def _reference(wi, wo, ref_p, terms=None):
    """NumPy reference ``f cos_i`` (H, W, 3): eq. 5 (pilefit.model.eval_brdf) and, with ``terms =
    (s, m, w)`` (H, W) each, the second lobe (pilefit.terms.mix_lobes of eq. 5 at sigma and at
    pilefit.terms.lobe2_sigma(sigma)) and then masking and fill (pilefit.terms.apply_terms)."""
    from pilefit.terms import apply_terms, lobe2_sigma, mix_lobes

    f = model.eval_brdf(wi, wo, ref_p["basis"], ref_p["sigma"], ref_p["ks"], ref_p["kd"])
    if terms is not None:
        s, m, w = terms
        if np.any(w > 0):  # w = 0 everywhere: mix_lobes would return f unchanged
            f2 = model.eval_brdf(wi, wo, ref_p["basis"], lobe2_sigma(ref_p["sigma"]), ref_p["ks"], ref_p["kd"])
            f = mix_lobes(f, f2, w)
        f = apply_terms(f, wi, wo, ref_p["ks"], s, m)
    return f * max(wi[2], 0.0)


def _predicted(wi, wo, ref_p, terms=None):
    """The same through the library's evaluation, pilefit.params.predict (compiled kernels), (H, W, 3)."""
    from pilefit.params import predict
    from pilefit.terms import TERM_CHANNELS, TERM_NAMES

    H, W = ref_p["kd"].shape[:2]
    flat = {k: v.reshape(H * W, -1) for k, v in ref_p.items()}
    if terms is not None:
        flat.update({TERM_CHANNELS[t]: np.reshape(v, -1) for t, v in zip(TERM_NAMES, terms)})

    def pairs(d):  # one direction for every texel: (N, 1, 3)
        return np.broadcast_to(np.asarray(d, np.float64), (H * W, 1, 3))

    return predict(pairs(wi), pairs(wo), flat).reshape(H, W, 3)


def _glsl_vs_numpy(page, ref_p, shape, terms=None):
    """Max relative errors of the viewer's flat render over GLSL_PAIRS against :func:`_reference`
    (NumPy) and :func:`_predicted` (pilefit.params.predict), and the largest reference value;
    ``terms = (s, m, w)`` per texel or None (eq. 5 alone)."""
    worst = worst_pred = top = 0.0
    for light, view in GLSL_PAIRS:
        wi, wo = render.direction(*light), render.direction(*view)
        gpu = render_gpu(page, light, view, shape)
        ref = _reference(wi, wo, ref_p, terms)
        pred = _predicted(wi, wo, ref_p, terms)
        if wi[2] <= 0 or wo[2] <= 0:
            assert np.all(gpu == 0), f"light {light} view {view}: below the horizon must be 0"
            assert np.all(ref == 0) and np.all(pred == 0)
            continue
        # the two CPU evaluations agree to float64 rounding (ref > 0: kd or ks > 0 at every texel)
        assert np.max(np.abs(pred - ref) / ref) < 1e-9, f"light {light} view {view}: predict vs NumPy"
        rel = np.abs(gpu - ref) / ref
        assert rel.max() <= GLSL_RTOL, f"light {light} view {view}: max rel err {rel.max():.3g}"
        worst = max(worst, float(rel.max()))
        worst_pred = max(worst_pred, float(np.max(np.abs(gpu - pred) / pred)))
        top = max(top, float(ref.max()))
    return worst, worst_pred, top


def test_shader_eq5_matches_numpy_model(browser):
    """The GLSL lobe (common.glsl ``radiance``) against the NumPy oracle pilefit.model.eval_brdf,
    at random parameters and at extremes (sigma 1e-3 to 5, zero albedos, the mirror peak of D,
    grazing and below-horizon directions); all eight states equal, so the blend is the identity."""
    H, W = 8, 16
    p = _extreme_params(H, W)
    ref_p = {k: v.astype(np.float64) for k, v in p.items()}
    server, page = open_viewer(browser, [p] * 8, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
    try:
        assert page.evaluate("window.pilefit.info().terms") is False
        worst, worst_pred, top = _glsl_vs_numpy(page, ref_p, (H, W))
        print(f"\nGLSL eq. 5 vs pilefit.model.eval_brdf: max relative error {worst:.2e} (vs "
              f"pilefit.params.predict {worst_pred:.2e}; tolerance {GLSL_RTOL:g}), values up to {top:.3g}")
    finally:
        page.close()
        server.shutdown()


def _terms_sweep(H, W):
    """Per-state terms (8, H, W) each, float32: s, m, w random (w in (0, 1]) with the corners of
    the ranges at row 0 in every state (s, m at columns 0-3; w = 0 at columns 4-5, the second lobe
    skipped, and w = 1 at 6-7), and a stretch sweep (H, W, 2) that gives every texel its own blend."""
    from pilefit.terms import MULTISCATTER_MAX

    rng = np.random.default_rng(56)
    s = rng.uniform(0, 1, size=(8, H, W)).astype(np.float32)
    m = rng.uniform(0, MULTISCATTER_MAX, size=(8, H, W)).astype(np.float32)
    w = (1.0 - rng.uniform(0, 1, size=(8, H, W))).astype(np.float32)  # (0, 1]
    s[:, 0, :4], m[:, 0, :4] = [0, 1, 0, 1], [0, 0, 1, 1]
    w[:, 0, 4:6], w[:, 0, 6:8] = 0, 1
    ang = np.radians(np.arange(H * W) * 360.0 / (H * W) + 0.37)
    V = np.stack([np.cos(ang), np.sin(ang)], -1).reshape(H, W, 2)
    return {"masking": s, "multiscatter": m, "lobe2": w}, V


@pytest.mark.parametrize("channels", [("masking", "multiscatter"), ("masking", "multiscatter", "lobe2"), ("lobe2",)],
                         ids="+".join)
def test_shader_terms_match_numpy_model(browser, channels):
    """The light-transport terms in GLSL against NumPy (pilefit.terms.mix_lobes and apply_terms on
    pilefit.model.eval_brdf) and pilefit.params.predict: the eight states share eq. 5's parameters
    and differ in the terms' channels, a stretch sweep blends them (linearly, like kd and ks), and
    every texel's s, m, w and radiance are compared. A set without ``lobe2`` is shaded with one
    lobe (w = 0), a set with only ``lobe2`` with s = m = 0."""
    from pilefit.terms import TERM_NAMES

    H, W = 8, 16
    p = _extreme_params(H, W)
    per_state, V = _terms_sweep(H, W)
    states = [dict(p, **{c: per_state[c][k] for c in channels}) for k in range(8)]
    k0, k1, t = brush.stretch_to_states(V)
    rows, cols = np.indices((H, W))
    blended = {c: ((1 - t) * per_state[c][k0, rows, cols] + t * per_state[c][k1, rows, cols]) if c in channels
               else np.zeros((H, W)) for c in TERM_NAMES}
    terms = tuple(blended[c] for c in TERM_NAMES)  # (s, m, w)
    ref_p = {k: v.astype(np.float64) for k, v in p.items()}
    server, page = open_viewer(browser, states, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
    try:
        assert page.evaluate("window.pilefit.info().terms") is True
        page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
        st = page.evaluate("window.pilefit.readState()")
        got = {c: np.asarray(st[c], np.float64).reshape(H, W) for c in TERM_NAMES}
        blend_err = max(float(np.abs(got[c] - blended[c]).max()) for c in TERM_NAMES)
        assert blend_err < 1e-5, f"blended terms differ by {blend_err:.3g}"
        for c in TERM_NAMES:  # an absent channel reads 0 exactly
            assert c in channels or np.all(got[c] == 0), c
        assert_params_close({k: np.asarray(st[k], np.float64).reshape(H, W, -1) for k in ("kd", "ks", "basis")}
                            | {"sigma": np.stack([st["sigma_x"], st["sigma_y"]], -1).reshape(H, W, 2)}, ref_p)
        worst, worst_pred, top = _glsl_vs_numpy(page, ref_p, (H, W), terms=terms)
        # the terms are not negligible at these directions: without them the error would be large
        if "masking" in channels:  # grazing light and view: the masking
            wi, wo = render.direction(85, 10), render.direction(85, 190)
            plain = _reference(wi, wo, ref_p)
            assert np.max(np.abs(render_gpu(page, (85, 10), (85, 190), (H, W)) - plain) / plain) > 0.5
        lobe2_effect = None
        if "lobe2" in channels:  # the mirror direction of the unrotated texels: the peak of the first lobe
            wi, wo = render.direction(40, 25), render.direction(40, 205)
            one_lobe = _reference(wi, wo, ref_p, terms[:2] + (np.zeros((H, W)),))
            lobe2_effect = float(np.max(np.abs(render_gpu(page, (40, 25), (40, 205), (H, W)) - one_lobe) / one_lobe))
            assert lobe2_effect > 0.5
        print(f"\nGLSL eq. 5 + terms ({'+'.join(channels)}) vs NumPy (pilefit.terms.mix_lobes, apply_terms of "
              f"pilefit.model.eval_brdf): max relative error {worst:.2e}, vs pilefit.params.predict "
              f"{worst_pred:.2e} (tolerance {GLSL_RTOL:g}), values up to {top:.3g}; blended terms to "
              f"{blend_err:.1e}" + ("" if lobe2_effect is None else
                                    f"; one lobe instead would be off by up to {lobe2_effect:.2f}"))
    finally:
        page.close()
        server.shutdown()


def test_shader_zero_terms_render_as_eq5(browser):
    """Textures whose terms are all 0 (masking, multiscatter and lobe2 channels present) render bit
    for bit as textures without the channels (g = 1 - 0 exp(.) = 1, + 0 ks fill, w = 0 skips the
    second lobe)."""
    H, W = 8, 16
    p = _extreme_params(H, W)
    _, V = _terms_sweep(H, W)
    zero = np.zeros((H, W), np.float32)
    images = []
    for src in ([dict(p, masking=zero, multiscatter=zero, lobe2=zero)] * 8, [p] * 8):
        server, page = open_viewer(browser, src, f"repeats=1&ss=1&w={8 * W}&h={8 * H}")
        try:
            assert page.evaluate("window.pilefit.info().terms") is ("lobe2" in src[0])
            page.evaluate("(v) => window.pilefit.setStretch(v)", V.ravel().tolist())
            images.append([render_gpu(page, light, view, (H, W)) for light, view in GLSL_PAIRS])
        finally:
            page.close()
            server.shutdown()
    for a, b in zip(*images):
        np.testing.assert_array_equal(a, b)
    assert max(float(a.max()) for a in images[0]) > 0
