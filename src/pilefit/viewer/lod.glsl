// pilefit viewer: the SGGX level-of-detail pyramid of the brushed field, after common.glsl
// (pilefit.lod.build_pyramid on the GPU; docs/viewer.md, "Filtering").
//
// The pyramid lives in one atlas of four RGBA32F textures: level l occupies the rows
// [uLevelRow[l], uLevelRow[l] + h_l) and the columns [0, w_l), with w_l = ceil(w_{l-1} / 2) as in
// pilefit.lod.level_shapes; texel (c, r) of level l, field row r counted from row 0, sits at
// pixel (c, uLevelRow[l] + r). A level texel holds SUMS over its footprint of level-0 texels (the
// 2^l x 2^l block it covers, clipped to the field), each term times the texel's validity v (1
// valid, 0 where the fit marked it invalid: left out, as pilefit.lod does):
//   atlas 0: v a S.xx, v a S.yy, v a S.zz, v     a = luminance(ks) + LOBE_FLOOR (the lobe's weight)
//   atlas 1: v a S.xy, v a S.xz, v a S.yz, v lobe2 w
//   atlas 2: v ks.rgb, v masking s
//   atlas 3: v kd.rgb, v multiscatter m
// with S = R diag(sx^2, sy^2, 1) R^T / (sx sy)^(2/3) (unit determinant, pilefit.lod.S_SCALE "det").
// The sum of v a is luminance(sum v ks) + LOBE_FLOOR sum v (for ks >= 0): it is not stored.
//
// MOMENTS (fragment shader over level 0): the sums of one texel of the blended, edited field.
// DOWN: level uLevel from level uLevel - 1 of the atlas (up to 2 x 2 children), into a scratch
//       target that viewer.js copies into the atlas.
// Otherwise (LOOKUP, the scene pass): filteredParams(), the trilinear lookup.

const float LOBE_FLOOR = 1e-6;  // guard: a footprint of diffuse-only texels (ks = 0) still has a lobe

float luminance3(vec3 c) { return dot(c, vec3(0.2126, 0.7152, 0.0722)); }  // pilefit.model.luminance
const int MAX_LEVELS = 16;

uniform highp sampler2D uLod0;
uniform highp sampler2D uLod1;
uniform highp sampler2D uLod2;
uniform highp sampler2D uLod3;
uniform int uLevels;                   // levels of the pyramid (level 0 = the field)
uniform int uLevelRow[MAX_LEVELS];     // first atlas row of each level
uniform ivec2 uLevelSize[MAX_LEVELS];  // (w, h) of each level, ceil-halved (pilefit.lod.level_shapes)

#if defined(MOMENTS) || defined(DOWN)
layout(location = 0) out vec4 out0;
layout(location = 1) out vec4 out1;
layout(location = 2) out vec4 out2;
layout(location = 3) out vec4 out3;
#endif

#ifdef MOMENTS
void main() {
    ivec2 fx = ivec2(gl_FragCoord.xy);  // field texel (column, row from row 0): the atlas is not flipped
    Params p = editParams(blendedParams(fx));
    mat3 R = quatToMatrix(p.q);
    vec2 s2 = p.sigma * p.sigma;
    float k = pow(max(s2.x * s2.y, TINY), -1.0 / 3.0);  // 1 / cbrt(det): unit determinant
    vec3 lam = vec3(s2, 1.0) * k;
    mat3 S = R * mat3(lam.x, 0.0, 0.0, 0.0, lam.y, 0.0, 0.0, 0.0, lam.z) * transpose(R);
    float v = clamp(p.v, 0.0, 1.0);
    float a = v * (max(luminance3(p.ks), 0.0) + LOBE_FLOOR);
    out0 = vec4(a * S[0][0], a * S[1][1], a * S[2][2], v);
    out1 = vec4(a * S[0][1], a * S[0][2], a * S[1][2], v * p.tm.z);
    out2 = v * vec4(p.ks, p.tm.x);
    out3 = v * vec4(p.kd, p.tm.y);
}
#endif

#ifdef DOWN
uniform int uLevel;  // the level written (>= 1)
void main() {
    ivec2 t = ivec2(gl_FragCoord.xy);
    ivec2 child = uLevelSize[uLevel - 1];
    int row = uLevelRow[uLevel - 1];
    vec4 s0 = vec4(0.0), s1 = vec4(0.0), s2 = vec4(0.0), s3 = vec4(0.0);
    for (int dy = 0; dy < 2; ++dy) {
        for (int dx = 0; dx < 2; ++dx) {
            ivec2 c = 2 * t + ivec2(dx, dy);
            if (c.x >= child.x || c.y >= child.y) continue;  // clipped: an odd side has one child
            ivec2 q = ivec2(c.x, row + c.y);
            s0 += texelFetch(uLod0, q, 0); s1 += texelFetch(uLod1, q, 0);
            s2 += texelFetch(uLod2, q, 0); s3 += texelFetch(uLod3, q, 0);
        }
    }
    out0 = s0; out1 = s1; out2 = s2; out3 = s3;
}
#endif

#if !defined(MOMENTS) && !defined(DOWN)
uniform int uFilter;    // 0: the nearest field texel (no pyramid); 1: trilinear in the pyramid
uniform ivec2 uWrap;    // 1: the field is periodic along that axis (the sphere's columns)

// Eigen-decomposition of a symmetric 3 x 3 matrix by cyclic Jacobi rotations: A = V diag(lam) V^T,
// eigenvectors as the columns of V. Six sweeps bring a float32 matrix to its rounding level.
void eigSym3(mat3 A, out mat3 V, out vec3 lam) {
    V = mat3(1.0);
    for (int sweep = 0; sweep < 6; ++sweep) {
        for (int k = 0; k < 3; ++k) {
            int p = k == 2 ? 1 : 0;
            int q = k == 0 ? 1 : 2;
            float apq = A[q][p];
            if (abs(apq) <= 1e-30 * (abs(A[p][p]) + abs(A[q][q]))) continue;  // guard: already diagonal
            float theta = 0.5 * (A[q][q] - A[p][p]) / apq;
            float t = (theta >= 0.0 ? 1.0 : -1.0) / (abs(theta) + sqrt(theta * theta + 1.0));
            float c = inversesqrt(t * t + 1.0), s = t * c;
            mat3 J = mat3(1.0);
            J[p][p] = c; J[q][q] = c; J[q][p] = s; J[p][q] = -s;  // J[column][row]
            A = transpose(J) * A * J;
            V = V * J;
        }
    }
    lam = vec3(A[0][0], A[1][1], A[2][2]);
}

// Basis and sigmas of a mean S in the texture's canonical form (pilefit.lod.sggx_decompose): n the
// eigenvector nearest +z, the scale fixed by its eigenvalue (sigma_z = 1), t the smaller of the
// other two; the signs of t and b do not matter to eq. 5 (it sees R only in quadratic forms).
void decomposeS(mat3 S, out mat3 R, out vec2 sigma) {
    mat3 V;
    vec3 lam;
    eigSym3(S, V, lam);
    float big = max(max(abs(lam.x), abs(lam.y)), abs(lam.z));
    lam = max(lam, vec3(1e-30 * big + 1e-30));  // guard: a degenerate S gives a tiny sigma, never 0 or NaN
    int k = 0;
    if (abs(V[1].z) > abs(V[k].z)) k = 1;
    if (abs(V[2].z) > abs(V[k].z)) k = 2;
    int i = k == 0 ? 1 : 0, j = k == 2 ? 1 : 2;
    if (lam[j] < lam[i]) { int tmp = i; i = j; j = tmp; }
    vec3 n = V[k] * (V[k].z < 0.0 ? -1.0 : 1.0);
    vec3 t = V[i];
    R = mat3(t, cross(n, t), n);
    sigma = sqrt(vec2(lam[i], lam[j]) / lam[k]);
}

// Adds the footprint means of level-l texel t (wrapped or clamped into the level), times w.
void addTap(inout vec4 m0, inout vec4 m1, inout vec4 m2, inout vec4 m3, ivec2 t, int l, float w) {
    if (!(w > 0.0)) return;
    ivec2 size = uLevelSize[l];
    t.x = uWrap.x == 1 ? (t.x % size.x + size.x) % size.x : clamp(t.x, 0, size.x - 1);
    t.y = uWrap.y == 1 ? (t.y % size.y + size.y) % size.y : clamp(t.y, 0, size.y - 1);
    ivec2 lo = t * (1 << l);
    ivec2 hi = min((t + 1) * (1 << l), uFieldSize);
    float n = float((hi.x - lo.x) * (hi.y - lo.y));  // level-0 texels in the footprint
    ivec2 q = ivec2(t.x, uLevelRow[l] + t.y);
    float f = w / n;
    m0 += f * texelFetch(uLod0, q, 0); m1 += f * texelFetch(uLod1, q, 0);
    m2 += f * texelFetch(uLod2, q, 0); m3 += f * texelFetch(uLod3, q, 0);
}

// Bilinear in level l at field position x (level-0 texels, texel centres at i + 0.5), times w.
void addLevel(inout vec4 m0, inout vec4 m1, inout vec4 m2, inout vec4 m3, vec2 x, int l, float w) {
    vec2 u = x / float(1 << l) - 0.5;
    vec2 f0 = floor(u);
    vec2 f = u - f0;
    ivec2 t = ivec2(f0);
    addTap(m0, m1, m2, m3, t, l, w * (1.0 - f.x) * (1.0 - f.y));
    addTap(m0, m1, m2, m3, t + ivec2(1, 0), l, w * f.x * (1.0 - f.y));
    addTap(m0, m1, m2, m3, t + ivec2(0, 1), l, w * (1.0 - f.x) * f.y);
    addTap(m0, m1, m2, m3, t + ivec2(1, 1), l, w * f.x * f.y);
}

// The filtered parameters at chart point st seen with a footprint of rho level-0 texels: trilinear
// in the pyramid (bilinear in the two levels around log2(rho), linear across), the SGGX lobes mixed
// by their mean S (Heitz et al. 2015), kd, ks and the term weights averaged. R: the basis as a matrix.
Params filteredParams(vec2 st, float rho, out mat3 R) {
    vec2 x = st * vec2(uFieldSize);
    float lod = clamp(log2(max(rho, 1.0)), 0.0, float(uLevels - 1));
    int l0 = int(floor(lod));
    float f = lod - float(l0);
    vec4 m0 = vec4(0.0), m1 = vec4(0.0), m2 = vec4(0.0), m3 = vec4(0.0);
    addLevel(m0, m1, m2, m3, x, l0, 1.0 - f);
    if (f > 0.0 && l0 + 1 < uLevels) addLevel(m0, m1, m2, m3, x, l0 + 1, f);
    Params p;
    p.q = vec4(0.0, 0.0, 0.0, 1.0);  // not used: the caller shades with R
    float v = m0.w;  // the valid texels' share of the footprint
    if (!(v > 0.0)) {  // guard: no valid texel under the footprint -> the fit's fallback (black)
        p.kd = vec3(0.0); p.ks = vec3(0.0); p.sigma = vec2(1.0); p.tm = vec3(0.0); p.v = 0.0;
        R = mat3(1.0);
        return p;
    }
    float a = luminance3(m2.rgb) + LOBE_FLOOR * v;
    mat3 S = mat3(m0.x, m1.x, m1.y, m1.x, m0.y, m1.z, m1.y, m1.z, m0.z) / max(a, TINY);
    vec2 sigma;
    decomposeS(S, R, sigma);
    p.sigma = sigma;
    p.ks = m2.rgb / v; p.kd = m3.rgb / v;
    p.tm = vec3(m2.a, m3.a, m1.w) / v;
    p.v = 1.0;
    return p;
}
#endif
