"""The closed-form glTF 2.0 BRDF: metal-rough core + KHR_materials_anisotropy + KHR_materials_sheen.

What is implemented (the Khronos texts: glTF 2.0 Appendix B, the two extensions' README)
-----------------------------------------------------------------------------------------
Directions are unit vectors in the texture's tangent frame (x = tangent T along the texture
columns, y = bitangent toward row 0, z = geometric normal), ``l`` to the light and ``v`` to the
viewer, both pointing away from the surface; ``h = normalize(l + v)``. ``n`` is the per-texel
shading normal of the normal map. All the cosines below are taken with ``n``; where
``n.l <= 0`` or ``n.v <= 0`` the BRDF is a documented 0.

* Core (Appendix B) with KHR_materials_specular: ``alpha = roughness^2``; the dielectric's
  Fresnel is the extension's ``fresnel_mix``: ``F_c = s (f0_c + (1 - f0_c) (1 - |v.h|)^5)``
  per colour channel, with ``f0_c = min(((ior - 1) / (ior + 1))^2 specularColor_c, 1)``
  (parameter ``specular_color``, the clamped product, in [0, 1]) and ``s = specularFactor``
  (parameter ``specular``): F0 = ``s f0_c``, F90 = ``s``. Without the extension ``f0_c = 0.04``
  (ior 1.5) and ``s = 1``, the core's Schlick ``F(0.04)``.
  ``dielectric_c = (1 - F_c) baseColor_c / pi + F_c V D`` (``diffuse = baseColor / pi``,
  ``specular = V D``); ``metal = F(baseColor) V D`` (``conductor_fresnel``, Schlick to 1);
  ``base = mix(dielectric, metal, metallic)``.
* Anisotropy (KHR_materials_anisotropy, the extension's reference implementation): direction
  ``d = (cos phi, sin phi)`` in the T, B plane (phi = anisotropyRotation plus the texture's
  direction); ``T_a = (cos phi, sin phi, 0)``, ``B_a = normalize(n_geometric x T_a)``;
  ``alpha_t = mix(alpha, 1, strength^2)`` along ``T_a``, ``alpha_b = alpha``;
  ``D = a2 w2^2 / pi``, ``a2 = alpha_t alpha_b``, ``w2 = a2 / |(alpha_b T_a.h, alpha_t B_a.h, a2 n.h)|^2``;
  height-correlated Smith ``V = 0.5 / (n.l |(alpha_t T_a.v, alpha_b B_a.v, n.v)| +
  n.v |(alpha_t T_a.l, alpha_b B_a.l, n.l)|)``, clamped to [0, 1] as the reference code does.
  With strength 0 and ``n = z`` this is exactly the core isotropic GGX ``D`` and ``V``.
* Sheen (KHR_materials_sheen): ``alpha_s = sheenRoughness`` (not squared, as the extension
  says); Charlie ``D_s = (2 + 1/alpha_s) (1 - (n.h)^2)^(0.5/alpha_s) / (2 pi)``; the extension's
  Charlie visibility ``V_s = 1 / ((1 + Lambda(n.v) + Lambda(n.l)) 4 n.v n.l)`` with its
  ``l(x)`` fit and the 0.5 mirror; sheen Fresnel 1; ``f_sheen = sheenColor D_s V_s``.
  Layering by the extension's albedo scaling (the full, reciprocal form)
  ``f = f_sheen + base * (1 - max3(sheenColor) max(E(n.v), E(n.l)))``; ``E(mu, alpha_s)`` is the
  directional albedo of that same sheen BRDF (colour 1), computed here by quadrature once
  (:func:`sheen_albedo_table`, 32 x 32 nodes, bilinear lookup) rather than taken from an
  external table.

Rendered value of a texel: ``f(l, v) * (n.l)``: the shading normal's cosine, as real-time
glTF renderers compute it. That is what is compared with eq. 5 times ``cos_i``.

Parameter vector of a texel (``(17,)``, :data:`PARAM_NAMES`)::

    base.R base.G base.B metallic roughness anisotropy_strength anisotropy_angle
    sheen.R sheen.G sheen.B sheen_roughness normal.p normal.q
    specular_color.R specular_color.G specular_color.B specular

``anisotropy_angle`` (radians, counter-clockwise from T) is the direction of increased
roughness; the shading normal is ``normalize(p, q, 1)`` (slopes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = [
    "PARAM_NAMES", "N_PARAMS", "SPECULAR_COLOR", "SPECULAR", "F0_DIELECTRIC", "dielectric_fresnel", "SHEEN_ROUGHNESS_MIN", "ROUGHNESS_MIN",
    "sheen_albedo_table", "eval_gltf", "eval_gltf_batch", "ggx_specular", "charlie_sheen",
    "sheen_albedo",
]

PARAM_NAMES = ("base.R", "base.G", "base.B", "metallic", "roughness", "anisotropy_strength",
               "anisotropy_angle", "sheen.R", "sheen.G", "sheen.B", "sheen_roughness", "normal.p", "normal.q",
               "specular_color.R", "specular_color.G", "specular_color.B", "specular")
#: Index of ``specular_color.R`` (then G, B) and of ``specular`` in :data:`PARAM_NAMES`.
SPECULAR_COLOR, SPECULAR = 13, 16
N_PARAMS = len(PARAM_NAMES)

#: Normal-incidence reflectance of the glTF dielectric (ior 1.5).
F0_DIELECTRIC = 0.04
#: Lower bounds used by the fit (and the table): alpha = roughness^2 >= 0.0025; alpha_s >= 0.07.
ROUGHNESS_MIN = 0.05
SHEEN_ROUGHNESS_MIN = 0.07

_TABLE_N = 32
#: Quadrature nodes (cos theta, phi over [0, pi]) of the table.
_TABLE_QUAD = (128, 48)


# --------------------------------------------------------------------------- scalar kernels


@njit(cache=True, fastmath=False)
def ggx_specular(lx, ly, lz, vx, vy, vz, hx, hy, hz, nx, ny, nz, ca, sa, at, ab):
    """Anisotropic GGX ``D V`` (no Fresnel) of KHR_materials_anisotropy, 1/sr.

    ``(ca, sa)``: unit direction of ``alpha_t`` in the tangent plane; ``n`` the shading normal.
    Assumes ``n.l > 0`` and ``n.v > 0`` (the callers check).
    """
    # T_a = (ca, sa, 0); B_a = normalize(z x T_a) = (-sa, ca, 0)
    th = ca * hx + sa * hy
    bh = -sa * hx + ca * hy
    nh = nx * hx + ny * hy + nz * hz
    a2 = at * ab
    f0 = ab * th
    f1 = at * bh
    f2 = a2 * nh
    w2 = a2 / max(f0 * f0 + f1 * f1 + f2 * f2, 1e-300)
    D = a2 * w2 * w2 / math.pi
    tv = ca * vx + sa * vy
    bv = -sa * vx + ca * vy
    tl = ca * lx + sa * ly
    bl = -sa * lx + ca * ly
    nl = nx * lx + ny * ly + nz * lz
    nv = nx * vx + ny * vy + nz * vz
    ggxv = nl * math.sqrt((at * tv) ** 2 + (ab * bv) ** 2 + nv * nv)
    ggxl = nv * math.sqrt((at * tl) ** 2 + (ab * bl) ** 2 + nl * nl)
    V = min(0.5 / max(ggxv + ggxl, 1e-300), 1.0)
    return D * V


@njit(cache=True, fastmath=False)
def _sheen_l(x, a):
    t = (1.0 - a) * (1.0 - a)
    pa = 21.5473 + (25.3245 - 21.5473) * t
    pb = 3.82987 + (3.32435 - 3.82987) * t
    pc = 0.19823 + (0.16801 - 0.19823) * t
    pd = -1.97760 + (-1.27393 + 1.97760) * t
    pe = -4.32054 + (-4.85967 + 4.32054) * t
    return pa / (1.0 + pb * math.pow(x, pc)) + pd * x + pe


@njit(cache=True, fastmath=False)
def _sheen_lambda(c, a):
    if c < 0.5:
        return math.exp(_sheen_l(c, a))
    return math.exp(2.0 * _sheen_l(0.5, a) - _sheen_l(1.0 - c, a))


@njit(cache=True, fastmath=False)
def charlie_sheen(nl, nv, nh, a):
    """Charlie sheen ``D_s V_s`` (colour 1, Fresnel 1) of KHR_materials_sheen, 1/sr.

    ``nl, nv > 0`` assumed; ``a`` = sheenRoughness (= alpha_s).
    """
    sin2 = max(1.0 - nh * nh, 0.0)
    D = (2.0 + 1.0 / a) * math.pow(sin2, 0.5 / a) / (2.0 * math.pi)
    V = 1.0 / ((1.0 + _sheen_lambda(nv, a) + _sheen_lambda(nl, a)) * (4.0 * nv * nl))
    return D * V


@njit(cache=True, fastmath=False)
def _table_lookup(table, mu, a):
    """Bilinear lookup of E(mu, alpha_s) in the (32, 32) table (mu in [0, 1], alpha_s in [amin, 1])."""
    n = table.shape[0]
    x = min(max(mu, 0.0), 1.0) * (n - 1)
    y = (min(max(a, SHEEN_ROUGHNESS_MIN), 1.0) - SHEEN_ROUGHNESS_MIN) / (1.0 - SHEEN_ROUGHNESS_MIN) * (n - 1)
    i = min(int(x), n - 2)
    j = min(int(y), n - 2)
    fx = x - i
    fy = y - j
    return ((1 - fx) * (1 - fy) * table[i, j] + fx * (1 - fy) * table[i + 1, j]
            + (1 - fx) * fy * table[i, j + 1] + fx * fy * table[i + 1, j + 1])


@njit(cache=True, fastmath=False, parallel=True)
def _albedo_table(mus, alphas, nt, nphi):
    out = np.zeros((mus.size, alphas.size))
    for k in prange(mus.size * alphas.size):
        i = k // alphas.size
        j = k % alphas.size
        mu = max(mus[i], 1e-4)
        a = alphas[j]
        vx, vz = math.sqrt(1 - mu * mu), mu
        acc = 0.0
        # midpoint rule in (cos theta_l, phi_l): d omega = d(cos) d phi
        for it in range(nt):
            cl = (it + 0.5) / nt
            sl = math.sqrt(1 - cl * cl)
            for ip in range(nphi):
                ph = (ip + 0.5) / nphi * math.pi  # symmetric in phi: integrate [0, pi], double
                lx, ly, lz = sl * math.cos(ph), sl * math.sin(ph), cl
                hx, hy, hz = lx + vx, ly, lz + vz
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                acc += charlie_sheen(cl, mu, hz / hn, a) * cl
        out[i, j] = acc * 2.0 * math.pi / (nt * nphi)
    return out


_TABLE = None


def sheen_albedo_table():
    """Directional albedo ``E(mu, alpha_s)`` of the Charlie sheen BRDF (colour 1), shape (32, 32).

    Rows: ``mu = n.v`` at 32 equal steps in [0, 1]; columns: ``alpha_s`` at 32 equal steps in
    [:data:`SHEEN_ROUGHNESS_MIN`, 1]. Midpoint quadrature over the hemisphere (128 x 48 nodes in
    ``cos theta`` and ``phi`` in [0, pi], the integrand being symmetric in ``phi``). Computed
    once per process (about 1 s).
    """
    global _TABLE
    if _TABLE is None:
        mus = np.linspace(0.0, 1.0, _TABLE_N)
        alphas = np.linspace(SHEEN_ROUGHNESS_MIN, 1.0, _TABLE_N)
        _TABLE = _albedo_table(mus, alphas, _TABLE_QUAD[0], _TABLE_QUAD[1])
    return _TABLE


def sheen_albedo(mu, alpha_s):
    """``E(mu, alpha_s)`` by the table's bilinear lookup (scalar floats)."""
    return float(_table_lookup(sheen_albedo_table(), float(mu), float(alpha_s)))


# --------------------------------------------------------------------------- per-pair components


@njit(cache=True, fastmath=False)
def _normal(p, q):
    s = 1.0 / math.sqrt(p * p + q * q + 1.0)
    return p * s, q * s, s


@njit(cache=True, fastmath=False)
def components(lx, ly, lz, vx, vy, vz, theta, table, out):
    """Per-pair pieces of the model at parameters ``theta`` (17,), written to ``out[0:6]``:

    ``[n.l, F (the core's dielectric Schlick F(0.04); :func:`combine` uses the specular
    extension's instead), w5 = (1 - |v.h|)^5, D V (GGX), D_s V_s (sheen), Emax]``
    (all 0 where ``n.l <= 0`` or ``n.v <= 0``).
    """
    nx, ny, nz = _normal(theta[11], theta[12])
    nl = nx * lx + ny * ly + nz * lz
    nv = nx * vx + ny * vy + nz * vz
    if nl <= 0.0 or nv <= 0.0:
        for k in range(6):
            out[k] = 0.0
        return
    hx, hy, hz = lx + vx, ly + vy, lz + vz
    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / hn, hy / hn, hz / hn
    vh = abs(vx * hx + vy * hy + vz * hz)
    w5 = (1.0 - vh) ** 5
    r = theta[4]
    alpha = r * r
    s = theta[5]
    at = alpha + (1.0 - alpha) * s * s
    ca, sa = math.cos(theta[6]), math.sin(theta[6])
    out[0] = nl
    out[1] = F0_DIELECTRIC + (1.0 - F0_DIELECTRIC) * w5
    out[2] = w5
    out[3] = ggx_specular(lx, ly, lz, vx, vy, vz, hx, hy, hz, nx, ny, nz, ca, sa, at, alpha)
    nh = nx * hx + ny * hy + nz * hz
    a_s = theta[10]
    out[4] = charlie_sheen(nl, nv, nh, a_s)
    out[5] = max(_table_lookup(table, nv, a_s), _table_lookup(table, nl, a_s))


@njit(cache=True, fastmath=False)
def dielectric_fresnel(f0, s, w5):
    """KHR_materials_specular's ``fresnel_mix`` weight: ``s (f0 + (1 - f0) w5)``, ``w5 = (1 - |v.h|)^5``."""
    return s * (f0 + (1.0 - f0) * w5)


@njit(cache=True, fastmath=False)
def combine(theta, comp, c):
    """Rendered value ``f * n.l`` of channel ``c`` from the components of :func:`components`."""
    nl, w5, DV, S, Emax = comp[0], comp[2], comp[3], comp[4], comp[5]
    base = theta[c]
    m = theta[3]
    smax = max(theta[7], max(theta[8], theta[9]))
    scale = 1.0 - smax * Emax
    F = dielectric_fresnel(theta[SPECULAR_COLOR + c], theta[SPECULAR], w5)
    dielectric = (1.0 - F) * base / math.pi + F * DV
    metal = (base + (1.0 - base) * w5) * DV
    return (scale * ((1.0 - m) * dielectric + m * metal) + theta[7 + c] * S) * nl


@njit(cache=True, fastmath=False, parallel=True)
def _eval_batch(wi, wo, theta, table, cosine):
    N, P = wi.shape[0], wi.shape[1]
    out = np.zeros((N, P, 3))
    for n in prange(N):
        comp = np.empty(6)
        for p in range(P):
            components(wi[n, p, 0], wi[n, p, 1], wi[n, p, 2], wo[n, p, 0], wo[n, p, 1], wo[n, p, 2],
                       theta[n], table, comp)
            for c in range(3):
                v = combine(theta[n], comp, c)
                out[n, p, c] = v if cosine or comp[0] <= 0.0 else v / comp[0]
    return out


def _as_theta(theta):
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    if theta.shape[-1] != N_PARAMS:
        raise ValueError(f"glTF parameter vectors must have {N_PARAMS} entries {PARAM_NAMES}, got {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError("glTF parameters contain NaN or Inf")
    return theta


def eval_gltf_batch(wi, wo, theta, cosine=True):
    """The glTF BRDF (times ``n.l`` if ``cosine``) for per-texel pairs.

    Parameters
    ----------
    wi, wo : ndarray (N, P, 3)    unit directions to light and viewer, tangent frame.
    theta : ndarray (N, 17)       parameters (:data:`PARAM_NAMES`).
    cosine : bool                 multiply by the shading cosine ``n.l`` (default).

    Returns
    -------
    ndarray (N, P, 3) float64, linear RGB; 1/sr for ``cosine=False``.
    """
    wi = np.ascontiguousarray(wi, dtype=np.float64)
    wo = np.ascontiguousarray(wo, dtype=np.float64)
    theta = _as_theta(theta)
    if wi.ndim != 3 or wi.shape != wo.shape or wi.shape[2] != 3 or theta.shape != (wi.shape[0], N_PARAMS):
        raise ValueError(f"eval_gltf_batch: wi, wo (N, P, 3) and theta (N, 17) expected, got "
                         f"{wi.shape}, {wo.shape}, {theta.shape}")
    if not (np.all(np.isfinite(wi)) and np.all(np.isfinite(wo))):
        raise ValueError("eval_gltf_batch: a direction contains NaN or Inf")
    return _eval_batch(wi, wo, theta, sheen_albedo_table(), bool(cosine))


def eval_gltf(wi, wo, theta, cosine=False):
    """The glTF BRDF for broadcastable ``wi, wo`` (..., 3) and one parameter vector ``theta`` (17,).

    Returns (..., 3), 1/sr (times ``n.l`` if ``cosine``).
    """
    theta = _as_theta(theta)
    wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=np.float64), np.asarray(wo, dtype=np.float64))
    shape = wi.shape[:-1]
    out = eval_gltf_batch(wi.reshape(1, -1, 3), wo.reshape(1, -1, 3), theta.reshape(1, N_PARAMS), cosine)
    return out.reshape(shape + (3,))
