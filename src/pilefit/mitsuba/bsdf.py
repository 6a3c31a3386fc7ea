"""The ``pilefit_sggx`` BSDF: eq. 5 in Dr.Jit, for Mitsuba 3's RGB variants.

Scene parameters (XML / ``mi.load_dict``)
-----------------------------------------
``kd``, ``ks``, ``sigma``, ``basis``
    Textures (normally ``bitmap`` with ``raw=true``, ``filter_type=nearest``), encoded as in
    :mod:`pilefit.mitsuba` (``sigma``: R, G = sx, sy; ``basis``: RGB = quaternion x, y, z).
``terms``
    Optional texture of the light-transport terms of :mod:`pilefit.terms` (R = ``masking`` s,
    G = ``multiscatter`` m, B = ``lobe2`` w; ``bitmap`` with ``raw=true``,
    ``filter_type=nearest``). Without it the plugin evaluates eq. 5 alone (s = m = w = 0), by
    the same code as before; a map written before the second lobe existed has B = 0 (w = 0).
``filter``
    ``nearest`` (the default: the texel under the hit point), ``bilinear``: one of the four
    texels around the hit point, drawn with its bilinear weight by a hash of ``(u, v)``
    (stochastic texture filtering: the samples of a pixel average the bilinear blend of the
    shaded texels, so texels larger than a pixel show no blocks), or ``trilinear``: the same in
    one of the two levels of the SGGX pyramid around the pixel's footprint, drawn with its
    linear weight (texels smaller than a pixel then cost no extra samples per pixel: without
    the pyramid the samples must average the footprint).
``levels``, ``kd_1``, ``ks_1``, ``sigma_1``, ``basis_1``, ``terms_1``, ... (``trilinear``)
    The number of pyramid levels above level 0 and their maps, encoded as level 0's.
``film_x``, ``film_y``, ``resolution``, ``spp`` (``trilinear``)
    The orthographic camera's film: the world vectors its width and its height span, its side in
    pixels, and the samples per pixel (default 1). The footprint is that of a primary ray:
    ``lod = log2(rho)``, ``rho`` the longer of the steps in level-0 texels of one pixel along the
    image's columns and rows (OpenGL's isotropic rule, as ``pilefit render --filter trilinear``),
    the hit moved in the plane of the surface along the view ray, scaled by ``max(1/8,
    1/sqrt(spp))`` as pbrt-v4 scales its camera rays' differentials: each sample filters its
    share of the pixel, the samples average the rest.
``to_uv``
    Optional affine transform applied to the surface's ``(u, v)`` before the lookups and used
    for the texture frame (e.g. ``scale(1, -1)`` then ``translate(0, 1)`` flips rows, a scale
    repeats the texture). Default identity.

What the methods return (Mitsuba's contract)
--------------------------------------------
``si.wi`` and ``wo`` are in the local shading frame (z = shading normal); the plugin rotates
them into the texel's frame (see :mod:`pilefit.mitsuba`, "Frames") and evaluates

* ``eval`` = ``f(wi, wo) cos_o`` (the cosine of the sampled / light direction included); with
  the ``terms`` texture ``f = g(cos_i) g(cos_o) (ks ((1 - w) D-term(sigma) + w D-term(sigma2))
  + kd / pi) + m ks (1 + wi . wo) / (2 pi)`` with ``sigma2 = sigma ** LOBE2_EXPONENT`` per axis
  (same basis; :func:`pilefit.terms.lobe2_sigma`, :func:`pilefit.terms.mix_lobes`,
  :func:`pilefit.terms.apply_terms`);
* ``pdf`` = ``p_s ((1 - w) p_1 + w p_2) + (1 - p_s) cos_o / pi`` per steradian of ``wo``
  (both cosines > 0, else 0), ``p_k = D_k(h) / (4 sigma_k(wi))`` the visible-normal pdf of
  lobe ``k`` (``w = 0`` without terms: ``p_1`` alone), with the lobe weight ``p_s = mean(ks) /
  (mean(ks) + mean(kd) + m mean(ks))`` per texel (``m = 0`` without terms; 0.5 where all are
  0; 1 or 0 when the context enables only one lobe): the multiple-scattering fill is sampled
  with the cosine lobe, whose weight for it, ``(1 + wi . wo) / 2``, stays <= 1; the two
  specular lobes share ``p_s`` because their mixture has the albedo of one (``ks``);
* ``sample``: with probability ``p_s`` the specular branch, in which lobe 2 is taken with
  probability ``w`` (``sample1 < p_s w``; only the specular lobe enabled: ``sample1 < w``) and
  lobe 1 otherwise; the chosen lobe's SGGX visible normal (Heitz et al. 2015, the algorithm of
  :func:`pilefit.model.sample_visible_normal`: ``v = S^(1/2) wi`` normalised, a uniform disk
  point lifted to the hemisphere around ``v``, ``m = S^(1/2) u`` normalised) and ``wo`` =
  ``wi`` reflected about ``m``; otherwise a cosine-weighted direction. The returned ``pdf`` is
  the three-way mixture pdf above (one-sample MIS), the weight ``eval / pdf``: unbiased
  because every direction any branch can produce has that pdf. Samples below the horizon get
  weight 0 and pdf 0. With ``w = 0`` the second lobe is never chosen and its terms are
  multiplied by 0, so ``eval``, ``pdf`` and ``sample`` equal the one-lobe plugin bit for bit.

``f`` is 0 when ``cos_i <= 0`` or ``cos_o <= 0`` (one-sided, as :mod:`pilefit.render`);
``F = 1`` (as the authors rendered). Lobes: component 0 ``GlossyReflection`` (the SGGX term),
component 1 ``DiffuseReflection`` (the Lambert term and the multiple-scattering fill); ``ctx``
can switch either off (the second lobe belongs to component 0). The masking factor
``g(cos_i) g(cos_o)`` multiplies both components.
"""

from __future__ import annotations

import math

import numpy as np

from ..terms import LOBE2_EXPONENT, MASKING_MU0, MULTISCATTER_MAX

__all__ = ["register", "make_class"]

#: Guard for denominators (representable in float32), as :data:`pilefit.model.TINY`.
TINY = 1e-30
_INV_PI = 1.0 / math.pi
_INV_2PI = 0.5 / math.pi

_CLASSES = {}
#: The plugin's ``filter`` values.
FILTERS = ("nearest", "bilinear", "trilinear")


def _affine_2d(props):
    """``(A, t)`` of the plugin's ``to_uv`` property: ``uv' = A uv + t`` (NumPy, float64)."""
    if "to_uv" not in props:
        return np.eye(2), np.zeros(2)
    m = np.asarray(props["to_uv"].matrix, dtype=np.float64)
    A = np.array([[m[0, 0], m[0, 1]], [m[1, 0], m[1, 1]]])
    t = np.array([m[0, 3], m[1, 3]])
    if abs(np.linalg.det(A)) < 1e-12:
        raise ValueError("pilefit_sggx: 'to_uv' maps (u, v) onto a line (singular 2x2 part)")
    return A, t


def make_class():
    """Define the plugin class for Mitsuba's current variant (``mi.BSDF`` differs per variant)."""
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import drjit as dr
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import mitsuba as mi

    F = mi.Float

    def _lobe2_sigma(x):
        """``max(x, TINY) ** LOBE2_EXPONENT`` (:func:`pilefit.terms.lobe2_sigma`), one axis. Guard:
        ``x`` floored at TINY (a 0 would give 0); for 0.5 the (correctly rounded) square root
        replaces ``dr.power`` (``exp2(e log2 x)``, a few ulp off)."""
        x = dr.maximum(x, TINY)
        return dr.sqrt(x) if LOBE2_EXPONENT == 0.5 else dr.power(x, LOBE2_EXPONENT)

    def _masking(mu, s):
        """``g(mu) = 1 - s exp(-max(mu, 0) / MASKING_MU0)`` (:func:`pilefit.terms.masking_factor`)."""
        return 1.0 - s * dr.exp(-dr.maximum(mu, 0.0) * (1.0 / MASKING_MU0))

    def _local(r, x, y, z):
        """``R^T w`` for ``r = (r00, r01, ..., r22)`` row-major: components along t, b, n."""
        return (r[0] * x + r[3] * y + r[6] * z,
                r[1] * x + r[4] * y + r[7] * z,
                r[2] * x + r[5] * y + r[8] * z)

    def _world(r, a, b, c):
        """``R (a, b, c)``: back from the basis to the texel frame."""
        return (r[0] * a + r[1] * b + r[2] * c,
                r[3] * a + r[4] * b + r[5] * c,
                r[6] * a + r[7] * b + r[8] * c)

    def _sqrt_s(r, sx, sy, x, y, z):
        """``S^(1/2) w = R diag(sx, sy, 1) R^T w``."""
        a, b, c = _local(r, x, y, z)
        return _world(r, a * sx, b * sy, c)

    def _normalized(x, y, z):
        n = dr.sqrt(x * x + y * y + z * z)
        inv = dr.rcp(dr.maximum(n, TINY))  # guard: zero only for a needle seen end-on
        return x * inv, y * inv, z * inv

    class PilefitSGGX(mi.BSDF):
        """Eq. 5 of Velinov & Hullin 2016 from pilefit's texture maps (see the module docstring)."""

        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            missing = [k for k in ("kd", "ks", "sigma", "basis") if k not in props]
            if missing:
                raise ValueError(f"pilefit_sggx: missing texture(s) {missing}")
            self.m_kd = props.get_texture("kd")
            self.m_ks = props.get_texture("ks")
            self.m_sigma = props.get_texture("sigma")
            self.m_basis = props.get_texture("basis")
            self.m_terms = props.get_texture("terms") if "terms" in props else None
            self.m_names = ("kd", "ks", "sigma", "basis") + (("terms",) if self.m_terms is not None else ())
            self.m_filter = str(props["filter"]) if "filter" in props else "nearest"
            if self.m_filter not in FILTERS:
                raise ValueError(f"pilefit_sggx: filter must be one of {FILTERS}, got {self.m_filter!r}")
            res = self.m_kd.resolution()
            self.m_res = (int(res[0]), int(res[1]))  # (W, H) texels of the maps (all the same size)
            self.m_levels, self.m_pixel = [], ()
            if self.m_filter == "trilinear" or "levels" in props:  # read (Mitsuba refuses unread ones)
                self._init_pyramid(props)
            self.m_levels = self.m_levels if self.m_filter == "trilinear" else []
            A, t = _affine_2d(props)
            self.m_uv = (A, t)
            self.m_uv_identity = bool(np.allclose(A, np.eye(2)) and np.allclose(t, 0))
            Ai = np.linalg.inv(A)  # d(u, v)/d(u', v'): dp/du' = dp/du Ai[0,0] + dp/dv Ai[1,0]
            self.m_jac = tuple(float(x) for x in (Ai[0, 0], Ai[1, 0], Ai[0, 1], Ai[1, 1]))
            glossy = (mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
                      | mi.BSDFFlags.Anisotropic | mi.BSDFFlags.SpatiallyVarying)
            diffuse = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.SpatiallyVarying
            self.m_components = [glossy, diffuse]
            self.m_flags = glossy | diffuse

        def _init_pyramid(self, props):
            """The ``trilinear`` filter's levels and the camera's one-pixel steps (module docstring)."""
            need = [k for k in ("levels", "film_x", "film_y", "resolution") if k not in props]
            if need:
                raise ValueError(f"pilefit_sggx: filter 'trilinear' needs {need}")
            names = self.m_names
            for lv in range(1, int(props["levels"]) + 1):
                miss = [f"{k}_{lv}" for k in names if f"{k}_{lv}" not in props]
                if miss:
                    raise ValueError(f"pilefit_sggx: level {lv} of the pyramid lacks {miss}")
                maps = {k: props.get_texture(f"{k}_{lv}") for k in names}
                r = maps["kd"].resolution()
                self.m_levels.append(((int(r[0]), int(r[1])), maps))
            n = float(int(props["resolution"]))
            n *= min(8.0, math.sqrt(max(int(props["spp"]) if "spp" in props else 1, 1)))
            self.m_pixel = tuple(tuple(float(c) / n for c in props[k]) for k in ("film_x", "film_y"))

        # ------------------------------------------------------------------ lookups

        def _maps(self, si, uv, active):
            """The maps' RGB at ``uv`` (the texel, a bilinear draw, or one in a drawn level)."""
            names, base = self.m_names, dict(kd=self.m_kd, ks=self.m_ks, sigma=self.m_sigma, basis=self.m_basis,
                                             terms=self.m_terms)
            if self.m_filter == "nearest" and self.m_uv_identity:
                return {k: base[k].eval(si, active) for k in names}
            si2 = mi.SurfaceInteraction3f(si)
            if self.m_filter == "nearest":
                si2.uv = uv
                return {k: base[k].eval(si2, active) for k in names}
            xi = self._uv_hash(uv)
            si2.uv = self._stochastic_bilinear(uv, self.m_res, self.m_res, xi)
            out = {k: base[k].eval(si2, active) for k in names}
            if not self.m_levels:
                return out
            level = self._level(si, xi[2])
            W, H = self.m_res
            for lv, (res, maps) in enumerate(self.m_levels, start=1):
                on = active & (level == lv)
                if isinstance(on, bool) and not on:  # scalar variants: only the drawn level
                    continue
                # a texel of level lv spans 2^lv of level 0 (pilefit.lod.trilinear_taps)
                si2.uv = self._stochastic_bilinear(uv, (W / 2.0 ** lv, H / 2.0 ** lv), res, xi)
                for k in names:
                    out[k] = dr.select(on, maps[k].eval(si2, on), out[k])
            return out

        def _frame_derivatives(self, si):
            """``dp/du'``, ``dp/dv'`` (world) of the transformed texture coordinates."""
            j00, j10, j01, j11 = self.m_jac
            return si.dp_du * j00 + si.dp_dv * j10, si.dp_du * j01 + si.dp_dv * j11

        @staticmethod
        def _uv_hash(uv):
            """Draws for the texel's column, row and level: a TEA hash of ``uv`` (one per hit)."""
            bu = dr.reinterpret_array(mi.UInt32, mi.Float(uv.x))
            bv = dr.reinterpret_array(mi.UInt32, mi.Float(uv.y))
            return (mi.sample_tea_float32(bu, bv, 8), mi.sample_tea_float32(bv, bu, 8),
                    mi.sample_tea_float32(bu ^ mi.UInt32(0x9E3779B9), bv, 8))

        def _level(self, si, xi):
            """The pyramid level drawn at ``si`` (0 .. len(m_levels)) for ``lod = log2(rho)``: a
            film step ``a`` moves the hit by ``dP = a - d (a . n) / (d . n)`` (``d`` to the camera;
            guard: ``|d . n| >= 1e-6``, grazing hits take the top level), solved on ``dp/du'``,
            ``dp/dv'`` (guard: singular -> 0); ``floor(lod)`` or the next by the draw ``xi``."""
            dpdu, dpdv = self._frame_derivatives(si)
            d, n = si.to_world(si.wi), si.n
            dn = dr.dot(d, n)
            dn = dr.select(dn >= 0.0, dr.maximum(dn, 1e-6), dr.minimum(dn, -1e-6))
            a11, a12, a22 = dr.dot(dpdu, dpdu), dr.dot(dpdu, dpdv), dr.dot(dpdv, dpdv)
            det = a11 * a22 - a12 * a12
            inv = dr.select(det > TINY, dr.rcp(dr.maximum(det, TINY)), 0.0)
            W, H = self.m_res
            rho2 = F(0.0)
            for step in self.m_pixel:
                a = mi.Vector3f(*step)
                dP = a - d * (dr.dot(a, n) / dn)
                b1, b2 = dr.dot(dpdu, dP), dr.dot(dpdv, dP)
                du, dv = (a22 * b1 - a12 * b2) * inv, (a11 * b2 - a12 * b1) * inv
                rho2 = dr.maximum(rho2, du * du * (W * W) + dv * dv * (H * H))
            lod = dr.clip(0.5 * dr.log2(dr.maximum(rho2, TINY)), 0.0, float(len(self.m_levels)))
            lo = dr.floor(lod)
            up = xi < lod - lo
            return dr.minimum(lo + dr.select(up, 1.0, 0.0), float(len(self.m_levels)))

        def _lookup(self, si, active):
            """Texel parameters and the texel frame at ``si``."""
            (A, t) = self.m_uv
            u, v = si.uv.x, si.uv.y
            uv = si.uv if self.m_uv_identity else mi.Point2f(
                float(A[0, 0]) * u + float(A[0, 1]) * v + float(t[0]),
                float(A[1, 0]) * u + float(A[1, 1]) * v + float(t[1]))
            tex = self._maps(si, uv, active)
            kd, ks, sg, qv = tex["kd"], tex["ks"], tex["sigma"], tex["basis"]
            # quaternion (x, y, z, w = sqrt(1 - |xyz|^2)), normalised; R row-major
            qx, qy, qz = qv.x, qv.y, qv.z
            qw = dr.sqrt(dr.maximum(1.0 - (qx * qx + qy * qy + qz * qz), 0.0))
            qn = dr.rsqrt(dr.maximum(qx * qx + qy * qy + qz * qz + qw * qw, TINY))
            qx, qy, qz, qw = qx * qn, qy * qn, qz * qn, qw * qn
            r = (1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw),
                 2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw),
                 2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy))
            sx = dr.maximum(sg.x, 0.0)
            sy = dr.maximum(sg.y, 0.0)
            # texel frame from the UV derivatives (x along dp/du', y toward -dp/dv')
            dpdu, dpdv = self._frame_derivatives(si)
            xl = si.sh_frame.to_local(dpdu)
            vl = si.sh_frame.to_local(dpdv)
            ln = dr.sqrt(xl.x * xl.x + xl.y * xl.y)
            good = ln > 0.0  # guard: no u derivative -> the shading frame's s
            inv = dr.rcp(dr.maximum(ln, TINY))
            c = dr.select(good, xl.x * inv, 1.0)
            s = dr.select(good, xl.y * inv, 0.0)
            h = dr.select(s * vl.x - c * vl.y < 0.0, -1.0, 1.0)  # sign of y.(-dp/dv')
            ms = dr.maximum((ks.x + ks.y + ks.z) / 3.0, 0.0)
            md = dr.maximum((kd.x + kd.y + kd.z) / 3.0, 0.0)
            out = dict(kd=kd, ks=ks, sx=sx, sy=sy, r=r, c=c, s=s, h=h)
            if self.m_terms is not None:
                tm = tex["terms"]
                out["mask"] = dr.clip(tm.x, 0.0, 1.0)
                out["ms"] = dr.clip(tm.y, 0.0, MULTISCATTER_MAX)
                out["w2"] = dr.clip(tm.z, 0.0, 1.0)
                out["sx2"], out["sy2"] = _lobe2_sigma(sx), _lobe2_sigma(sy)
                md = md + out["ms"] * ms  # the fill is sampled with the cosine lobe
            tot = ms + md
            out["p_spec"] = dr.select(tot > 0.0, ms / dr.maximum(tot, TINY), 0.5)
            return out

        @staticmethod
        def _stochastic_bilinear(uv, span, res, xi):
            """The centre of one of the 4 texels around ``uv``, drawn with its bilinear weight:
            ``span = (W, H)`` texels across ``uv``'s unit square, the maps ``res`` texels wide and
            high (the same but in the coarse levels of a texture whose sides are not powers of 2).

            Stochastic texture filtering (filtering after shading): the expectation over the draw
            of the shaded value is the bilinear blend of the 4 texels' shaded values, as
            ``pilefit render --filter trilinear`` blends them at level 0; a path tracer's samples
            per pixel average it. The draw ``xi`` is :meth:`_uv_hash`'s.
            """
            W, H = res
            x, y = uv.x * span[0] - 0.5, uv.y * span[1] - 0.5
            x0, y0 = dr.floor(x), dr.floor(y)
            xs = x0 + dr.select(xi[0] < x - x0, 1.0, 0.0)
            ys = y0 + dr.select(xi[1] < y - y0, 1.0, 0.0)
            return mi.Point2f((xs + 0.5) / W, (ys + 0.5) / H)  # outside [0, 1): the maps' wrap mode

        @staticmethod
        def _to_texel(p, w):
            c, s, h = p["c"], p["s"], p["h"]
            return (c * w.x + s * w.y, h * (c * w.y - s * w.x), w.z)

        @staticmethod
        def _from_texel(p, x, y, z):
            c, s, h = p["c"], p["s"], p["h"]
            return mi.Vector3f(c * x - h * s * y, s * x + h * c * y, z)

        def _lobes(self, ctx):
            return (ctx.is_enabled(mi.BSDFFlags.GlossyReflection, 0),
                    ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1))

        # ------------------------------------------------------------------ eq. 5

        def _spec_and_pdf(self, p, wi_t, wo_t):
            """The specular lobe (``ks = 1``) and its sampling pdf, both cosines > 0.

            Eq. 5's ``D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o))`` and ``D(h) / (4 sigma(wi))``
            at the texel's ``sigma``; with the ``terms`` map the mixtures ``(1 - w) x_1 + w x_2``
            of both with the second lobe's (``sigma2``, :func:`pilefit.terms.mix_lobes`).
            """
            spec, pdf = self._lobe(p["r"], p["sx"], p["sy"], wi_t, wo_t)
            if self.m_terms is not None:
                w = p["w2"]
                spec2, pdf2 = self._lobe(p["r"], p["sx2"], p["sy2"], wi_t, wo_t)
                # w = 0: 1 x + 0 x_2 = x bit for bit (x_2 finite by the guards of _lobe)
                spec = (1.0 - w) * spec + w * spec2
                pdf = (1.0 - w) * pdf + w * pdf2
            return spec, pdf

        @staticmethod
        def _lobe(r, sx, sy, wi_t, wo_t):
            """One SGGX lobe at ``(sx, sy)``: eq. 5's D-term (``ks = 1``) and ``D(h) / (4 sigma(wi))``."""
            a0, a1, a2 = _local(r, *wi_t)
            b0, b1, b2 = _local(r, *wo_t)
            m0, m1, m2 = a0 + b0, a1 + b1, a2 + b2
            hh = dr.maximum(m0 * m0 + m1 * m1 + m2 * m2, TINY)  # |wi + wo|^2 > 0 above the horizon
            sxx, syy = sx * sx, sy * sy
            q = (syy * m0 * m0 + sxx * m1 * m1 + sxx * syy * m2 * m2) / hh
            d = (sxx * sx) * (syy * sy) * _INV_PI / dr.maximum(q * q, TINY)  # D(h), 1/sr
            sig_i = dr.sqrt(sxx * a0 * a0 + syy * a1 * a1 + a2 * a2)
            sig_o = dr.sqrt(sxx * b0 * b0 + syy * b1 * b1 + b2 * b2)
            den = 4.0 * (sig_o * wi_t[2] + sig_i * wo_t[2])
            spec = d / dr.maximum(den, TINY)  # guard: both directions grazing
            pdf = d / (4.0 * dr.maximum(sig_i, TINY))
            return spec, pdf

        def _eval_pdf(self, ctx, p, si, wo, active):
            use_s, use_d = self._lobes(ctx)
            cos_i = mi.Frame3f.cos_theta(si.wi)
            cos_o = mi.Frame3f.cos_theta(wo)
            ok = active & (cos_i > 0.0) & (cos_o > 0.0)
            spec, pdf_s = self._spec_and_pdf(p, self._to_texel(p, si.wi), self._to_texel(p, wo))
            value = mi.Color3f(0.0)
            if use_s:
                value += p["ks"] * spec
            if use_d:
                value += p["kd"] * _INV_PI
            if self.m_terms is not None:  # pilefit.terms.apply_terms
                value = value * (_masking(cos_i, p["mask"]) * _masking(cos_o, p["mask"]))
                if use_d:
                    value += p["ks"] * (p["ms"] * (1.0 + dr.dot(si.wi, wo)) * _INV_2PI)
            value = value * cos_o
            if use_s and use_d:
                ps = p["p_spec"]
            else:
                ps = 1.0 if use_s else 0.0
            pdf = ps * pdf_s + (1.0 - ps) * cos_o * _INV_PI
            if not (use_s or use_d):
                pdf = F(0.0)
            return dr.select(ok, value, 0.0), dr.select(ok, pdf, 0.0)

        # ------------------------------------------------------------------ Mitsuba API

        def eval(self, ctx, si, wo, active=True):
            p = self._lookup(si, active)
            return self._eval_pdf(ctx, p, si, wo, active)[0]

        def pdf(self, ctx, si, wo, active=True):
            p = self._lookup(si, active)
            return self._eval_pdf(ctx, p, si, wo, active)[1]

        def eval_pdf(self, ctx, si, wo, active=True):
            p = self._lookup(si, active)
            return self._eval_pdf(ctx, p, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            use_s, use_d = self._lobes(ctx)
            p = self._lookup(si, active)
            if use_s and use_d:
                choose_s = sample1 < p["p_spec"]
                cut2 = p["p_spec"]  # lobe 2 where sample1 < p_spec w: probability w within the branch
            else:
                choose_s = mi.Bool(use_s)
                cut2 = 1.0
            # specular: SGGX visible normal of the chosen lobe, reflect wi (texel frame)
            r, sx, sy = p["r"], p["sx"], p["sy"]
            if self.m_terms is not None:
                second = sample1 < cut2 * p["w2"]  # never for w = 0
                sx = dr.select(second, p["sx2"], sx)
                sy = dr.select(second, p["sy2"], sy)
            wx, wy, wz = self._to_texel(p, si.wi)
            vx, vy, vz = _normalized(*_sqrt_s(r, sx, sy, wx, wy, wz))
            e1, e2 = mi.coordinate_system(mi.Vector3f(vx, vy, vz))
            rad = dr.sqrt(sample2.x)
            sn, cs = dr.sincos(2.0 * math.pi * sample2.y)
            d1, d2 = rad * cs, rad * sn
            d3 = dr.sqrt(dr.maximum(1.0 - d1 * d1 - d2 * d2, 0.0))
            ux = d1 * e1.x + d2 * e2.x + d3 * vx
            uy = d1 * e1.y + d2 * e2.y + d3 * vy
            uz = d1 * e1.z + d2 * e2.z + d3 * vz
            mx, my, mz = _normalized(*_sqrt_s(r, sx, sy, ux, uy, uz))
            dm = 2.0 * (wx * mx + wy * my + wz * mz)
            ox, oy, oz = _normalized(dm * mx - wx, dm * my - wy, dm * mz - wz)
            wo_s = self._from_texel(p, ox, oy, oz)
            wo_d = mi.warp.square_to_cosine_hemisphere(sample2)
            wo = dr.select(choose_s, wo_s, wo_d)
            value, pdf = self._eval_pdf(ctx, p, si, wo, active)
            valid = active & (pdf > 0.0)
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = wo
            bs.pdf = dr.select(valid, pdf, 0.0)
            bs.eta = 1.0
            bs.sampled_component = dr.select(choose_s, mi.UInt32(0), mi.UInt32(1))
            bs.sampled_type = dr.select(choose_s, mi.UInt32(+mi.BSDFFlags.GlossyReflection),
                                        mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
            weight = dr.select(valid, value / dr.maximum(pdf, TINY), 0.0)
            return bs, weight

        def to_string(self):
            return (f"PilefitSGGX[kd={self.m_kd}, ks={self.m_ks}, sigma={self.m_sigma}, "
                    f"basis={self.m_basis}, terms={self.m_terms}, filter={self.m_filter}, to_uv={self.m_uv[0].tolist()} + {self.m_uv[1].tolist()}]")

    return PilefitSGGX


#: libLLVM versions seen to abort the process in Mitsuba's LLVM variants on an x86-64 AVX-512
#: CPU ("LLVM ERROR: Cannot select: fmaximum", Mitsuba's own Cornell box included): 15 and 16.
#: 19 works; 17 and 18 are untested and refused to be safe.
MIN_LLVM = (19, 0, 0)


def check_llvm():
    """Raise :class:`ValueError` if Dr.Jit's libLLVM is older than :data:`MIN_LLVM`."""
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import drjit as dr

    try:
        v = tuple(dr.detail.llvm_version() or ())
    except Exception as exc:  # no libLLVM: Dr.Jit raises on use
        raise ValueError(f"Mitsuba's LLVM variants need libLLVM, which Dr.Jit cannot find ({exc})") from exc
    if v < MIN_LLVM:
        raise ValueError(
            f"libLLVM {'.'.join(map(str, v)) or '?'} is older than {MIN_LLVM[0]}: its x86 backend aborts "
            "Dr.Jit kernels (Cannot select: fmaximum). Install libLLVM 19 (Debian: apt-get install "
            "libllvm19; or point DRJIT_LIBLLVM_PATH at it) or use the scalar_rgb variant")


def register():
    """Register ``pilefit_sggx`` for the current Mitsuba variant; returns the class."""
    # optional dependency: Mitsuba 3 / Dr.Jit (pip install pilefit[mitsuba])
    import mitsuba as mi

    variant = mi.variant()
    if variant is None:
        raise ValueError("pilefit.mitsuba.register: set a Mitsuba variant first (mi.set_variant)")
    if "_rgb" not in variant:
        raise ValueError(f"pilefit_sggx needs an RGB variant (scalar_rgb, llvm_ad_rgb, ...), not {variant!r}")
    if variant.startswith("llvm"):
        check_llvm()
    cls = _CLASSES.get(variant)
    if cls is None:
        cls = _CLASSES[variant] = make_class()
    mi.register_bsdf("pilefit_sggx", lambda props: cls(props))
    return cls
