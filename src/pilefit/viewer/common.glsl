// pilefit viewer: shared GLSL (WebGL2 / GLSL ES 3.00), prepended to render.glsl, params.glsl
// and scene.glsl.
//
// A second implementation, on the GPU, of
//   * eq. 5 of Velinov & Hullin 2016 with F = 1 (pilefit.kernels.specular_value):
//       f = ks D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o)) + kd / pi,
//       D in the division-free form sx^3 sy^3 / (pi Q^2), Q = sy^2 m_t^2 + sx^2 m_b^2 + sx^2 sy^2 m_n^2;
//   * the state blend of pilefit.brush.blend_states / pilefit.model.interpolate_params
//     (nearest symmetry variant, slerp on the basis, linear on kd, ks, sigma);
//   * the edits of pilefit.brush.edit_params;
//   * the optional light-transport terms of pilefit.terms (uTerms == 1):
//       f = g(cos_i) g(cos_o) (ks ((1 - w) D'(sigma) + w D'(sigma2)) + kd / pi) + m ks (1 + wi.wo) / (2 pi),
//       g(mu) = 1 - s exp(-max(mu, 0) / mu0),  sigma2 = sigma ** uLobe2Exponent per axis
//     (D' the specular term of eq. 5 with ks = 1), s = masking, m = multiscatter, w = lobe2
//     (blended between states linearly, like kd and ks); the second lobe is evaluated only
//     where w > 0, so w = 0 gives eq. 5's value bit for bit.
//     With uTerms == 0 (no state has the channels) the terms are skipped: plain eq. 5.
// tests/test_viewer_shader.py checks both against the Python code.

const float PI = 3.14159265358979;
const float TINY = 1e-30;
const int NSTATES = 8;

uniform highp sampler2DArray uStateA;   // layer k: kd.rgb, sigma.x of state k
uniform highp sampler2DArray uStateB;   // ks.rgb, sigma.y
uniform highp sampler2DArray uStateC;   // basis quaternion (x, y, z, w)
uniform highp sampler2DArray uStateD;   // rgb: masking s, multiscatter m, lobe2 w (read only when uTerms == 1)
uniform highp sampler2DArray uStateV;   // r: 1 where the state's texel is valid, 0 where the fit marked it invalid
uniform int uTerms;                     // 1: apply the light-transport terms
uniform float uMaskingMu0;              // pilefit.terms.MASKING_MU0
uniform float uMultiscatterMax;         // pilefit.terms.MULTISCATTER_MAX
uniform float uLobe2Exponent;           // pilefit.terms.LOBE2_EXPONENT
uniform highp sampler2D uStretch;       // rg: stretch vector (x right, y toward row 0), field size
uniform ivec2 uTexSize;                 // (W, H) of the state textures
uniform ivec2 uFieldSize;               // (Fw, Fh) of the stretch field; the textures repeat across it
uniform vec2 uViewport;                 // framebuffer size, pixels
uniform vec3 uKdTint;
uniform vec3 uKsTint;
uniform float uSmoothness;
uniform float uAnisotropy;

// Field texel under this fragment of a flat pass: the field fills the viewport, row 0 at the top.
ivec2 fragTexel() {
    int c = int(floor(gl_FragCoord.x / uViewport.x * float(uFieldSize.x)));
    int r = uFieldSize.y - 1 - int(floor(gl_FragCoord.y / uViewport.y * float(uFieldSize.y)));
    return clamp(ivec2(c, r), ivec2(0), uFieldSize - 1);
}

// Field texel of chart coordinates (s, t) (s along columns, t along rows, row 0 at t = 0).
ivec2 chartTexel(vec2 st) {
    return clamp(ivec2(floor(st * vec2(uFieldSize))), ivec2(0), uFieldSize - 1);
}

// State-texture texel shown at a field texel: the textures repeat across the field.
ivec2 materialTexel(ivec2 fx) { return fx % uTexSize; }

// Rotation with columns t, b, n of a Hamilton quaternion (x, y, z, w) (pilefit.model.quat_to_matrix).
mat3 quatToMatrix(vec4 q) {
    q = normalize(q);
    float x = q.x, y = q.y, z = q.z, w = q.w;
    return mat3(1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y + z * w), 2.0 * (x * z - y * w),
                2.0 * (x * y - z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z + x * w),
                2.0 * (x * z + y * w), 2.0 * (y * z - x * w), 1.0 - 2.0 * (x * x + y * y));
}

vec4 quatMul(vec4 a, vec4 b) {
    return vec4(a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
                a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
                a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z);
}

// Symmetry variant of q (same S) nearest to ref, sign matched (pilefit.model.align_quaternion).
vec4 alignQuat(vec4 q, vec4 ref) {
    vec4 best = q;
    float bd = dot(q, ref);
    vec4 v[3];
    v[0] = quatMul(q, vec4(1.0, 0.0, 0.0, 0.0));
    v[1] = quatMul(q, vec4(0.0, 1.0, 0.0, 0.0));
    v[2] = quatMul(q, vec4(0.0, 0.0, 1.0, 0.0));
    for (int i = 0; i < 3; ++i) {
        float d = dot(v[i], ref);
        if (abs(d) > abs(bd)) { best = v[i]; bd = d; }
    }
    return bd < 0.0 ? -best : best;
}

// pilefit.model.slerp; nearly equal rotations fall back to normalised lerp (0/0 guard).
vec4 slerpQuat(vec4 q0, vec4 q1, float t) {
    float d = dot(q0, q1);
    if (d < 0.0) { q1 = -q1; d = -d; }
    float th = acos(clamp(d, -1.0, 1.0));
    float s = sin(th);
    float w0 = 1.0 - t, w1 = t;
    if (s >= 1e-6) { w0 = sin((1.0 - t) * th) / s; w1 = sin(t * th) / s; }
    return normalize(w0 * q0 + w1 * q1);
}

// tm: masking s, multiscatter m, lobe2 w; v: validity (1 valid, 0 invalid; blended between states)
struct Params { vec3 kd; vec3 ks; vec4 q; vec2 sigma; vec3 tm; float v; };

Params stateParams(ivec2 tx, int k) {
    vec4 a = texelFetch(uStateA, ivec3(tx, k), 0);
    vec4 b = texelFetch(uStateB, ivec3(tx, k), 0);
    Params p;
    p.kd = a.rgb; p.ks = b.rgb; p.sigma = vec2(a.a, b.a);
    p.q = texelFetch(uStateC, ivec3(tx, k), 0);
    p.tm = uTerms == 1 ? texelFetch(uStateD, ivec3(tx, k), 0).rgb : vec3(0.0);
    p.v = texelFetch(uStateV, ivec3(tx, k), 0).r;
    return p;
}

// Blend of the two states around the stretch angle (pilefit.brush.stretch_to_states):
// state k was brushed toward 180 + 45 k degrees. fx: field texel.
Params blendedParams(ivec2 fx) {
    vec2 V = texelFetch(uStretch, fx, 0).rg;
    ivec2 tx = materialTexel(fx);
    float a = (V.x == 0.0 && V.y == 0.0) ? 0.0 : degrees(atan(V.y, V.x));  // guard: atan(0, 0)
    float s = mod(a - 180.0, 360.0) / (360.0 / float(NSTATES));
    float fk = floor(s);
    float t = s - fk;
    int k0 = int(fk) % NSTATES;  // guard: mod may round up to 360
    int k1 = (k0 + 1) % NSTATES;
    Params pa = stateParams(tx, k0);
    Params pb = stateParams(tx, k1);
    Params p;
    p.q = slerpQuat(pa.q, alignQuat(pb.q, pa.q), t);
    p.sigma = mix(pa.sigma, pb.sigma, t);
    p.kd = mix(pa.kd, pb.kd, t);
    p.ks = mix(pa.ks, pb.ks, t);
    p.tm = mix(pa.tm, pb.tm, t);
    p.v = mix(pa.v, pb.v, t);
    return p;
}

// pilefit.brush.edit_params: tints, sigma scale, shrink the smaller sigma.
Params editParams(Params p) {
    p.kd *= uKdTint;
    p.ks *= uKsTint;
    p.sigma *= uSmoothness;
    if (p.sigma.x <= p.sigma.y) p.sigma.x *= uAnisotropy; else p.sigma.y *= uAnisotropy;
    return p;
}

// Eq. 5 specular lobe, ks = F = 1; 0 below the horizon (pilefit.kernels.specular_value).
float specularValue(vec3 wi, vec3 wo, mat3 R, float sx, float sy) {
    if (!(wi.z > 0.0 && wo.z > 0.0)) return 0.0;
    vec3 h = normalize(wi + wo);
    vec3 m = h * R;  // R^T h
    float sx2 = sx * sx, sy2 = sy * sy;
    float q = sy2 * m.x * m.x + sx2 * m.y * m.y + sx2 * sy2 * m.z * m.z;
    float D = (sx2 * sx) * (sy2 * sy) / (PI * max(q * q, TINY));  // guard: degenerate ellipsoid
    vec3 a = wi * R;
    vec3 b = wo * R;
    float si = sqrt(sx2 * a.x * a.x + sy2 * a.y * a.y + a.z * a.z);
    float so = sqrt(sx2 * b.x * b.x + sy2 * b.y * b.y + b.z * b.z);
    return D / max(4.0 * (so * wi.z + si * wo.z), TINY);  // guard: both grazing
}

// pilefit.terms.masking_factor: g(mu) = 1 - s exp(-max(mu, 0) / mu0), s in [0, 1].
float maskingFactor(float mu, float s) { return 1.0 - clamp(s, 0.0, 1.0) * exp(-max(mu, 0.0) / uMaskingMu0); }

// pilefit.terms.lobe2_sigma: the second lobe's sigma ** uLobe2Exponent per axis; guard: sigma
// floored at TINY (GLSL's pow(x, e) is undefined for x < 0, and for x = 0 with e <= 0).
vec2 lobe2Sigma(vec2 sigma) { return pow(max(sigma, vec2(TINY)), vec2(uLobe2Exponent)); }

// The specular D-term (ks = 1) with the second lobe, (1 - w) D'(sigma) + w D'(sigma2) with w in
// [0, 1] (pilefit.terms.mix_lobes; pilefit.terms_kernels.specular_mixed); w = 0 returns D'(sigma) alone,
// without evaluating the second lobe.
float specularMixed(vec3 wi, vec3 wo, mat3 R, vec2 sigma, float w) {
    float s1 = specularValue(wi, wo, R, sigma.x, sigma.y);
    w = clamp(w, 0.0, 1.0);
    if (!(w > 0.0)) return s1;
    vec2 sigma2 = lobe2Sigma(sigma);
    return (1.0 - w) * s1 + w * specularValue(wi, wo, R, sigma2.x, sigma2.y);
}

// pilefit.terms.apply_terms of eq. 5's value f, both directions above the horizon (the caller checks).
vec3 applyTerms(vec3 f, Params p, vec3 wi, vec3 wo) {
    float g = maskingFactor(wi.z, p.tm.x) * maskingFactor(wo.z, p.tm.x);
    float m = clamp(p.tm.y, 0.0, uMultiscatterMax);
    return g * f + (m * (1.0 + dot(wi, wo)) / (2.0 * PI)) * p.ks;
}

// Reflected radiance f cos_i for a unit-irradiance directional light (pilefit.render.render_flat);
// R = quatToMatrix(p.q), computed once per fragment by the caller.
vec3 radianceR(Params p, mat3 R, vec3 wi, vec3 wo) {
    if (!(wi.z > 0.0 && wo.z > 0.0)) return vec3(0.0);
    // with the terms, the specular lobe is the mixture with the second lobe (w = p.tm.z)
    float s = uTerms == 1 ? specularMixed(wi, wo, R, p.sigma, p.tm.z) : specularValue(wi, wo, R, p.sigma.x, p.sigma.y);
    vec3 f = p.ks * s + p.kd / PI;
    if (uTerms == 1) f = applyTerms(f, p, wi, wo);
    return f * wi.z;
}

vec3 radiance(Params p, vec3 wi, vec3 wo) { return radianceR(p, quatToMatrix(p.q), wi, wo); }
