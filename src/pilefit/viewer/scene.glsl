// pilefit viewer: the 3-D scene pass. Compiled twice: with VERTEX defined (alone) as the vertex
// shader, and after common.glsl as the fragment shader. SPHERE selects the exact unit sphere
// (ray-cast per fragment over a full-screen triangle) instead of a mesh.
//
// The frame of a surface point is the texture tangent frame of pilefit.render: x along increasing
// chart s (the columns), z the outward normal, y = z x x (toward row 0). Light and view are taken
// into that frame and eq. 5 (common.glsl) is evaluated there, so the per-texel basis composes
// with the surface frame: world basis = [x y z] R(q).

#ifdef VERTEX
uniform mat4 uViewProj;
#ifdef SPHERE
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
#else
in vec3 aPos;
in vec3 aNrm;
in vec3 aTan;
in vec2 aST;
out vec3 vPos;
out vec3 vNrm;
out vec3 vTan;
out vec2 vST;
void main() {
    vPos = aPos; vNrm = aNrm; vTan = aTan; vST = aST;
    gl_Position = uViewProj * vec4(aPos, 1.0);
}
#endif

#else  // fragment shader

uniform mat4 uViewProj;
uniform mat4 uInvViewProj;
uniform vec3 uCamPos;        // perspective: camera position
uniform vec3 uCamBack;       // unit vector from the scene toward the camera (orthographic view direction)
uniform int uOrtho;          // 1: orthographic camera
uniform vec3 uLight;         // unit direction toward the directional light, world
uniform float uLightE;       // its irradiance (0: off)
uniform int uSkyCount;       // environment quadrature (pilefit.render.environment_samples of the sky)
uniform vec3 uSkyDir[64];
uniform vec3 uSkyW[64];      // radiance x solid angle
uniform float uSkyScale;

layout(location = 0) out vec4 outColor;  // linear radiance, coverage 1
layout(location = 1) out vec4 outChart;  // s, t, 1 (hit), material texel index (row * W + col)

#ifndef SPHERE
in vec3 vPos;
in vec3 vNrm;
in vec3 vTan;
in vec2 vST;
#endif

// Footprint of this fragment in level-0 field texels: the longer screen derivative of the chart
// point (a periodic axis taken the short way round, so the sphere's seam is not a huge footprint).
float footprint(vec2 st) {
    vec2 dx = dFdx(st), dy = dFdy(st);
    if (uWrap.x == 1) { dx.x -= floor(dx.x + 0.5); dy.x -= floor(dy.x + 0.5); }
    if (uWrap.y == 1) { dx.y -= floor(dx.y + 0.5); dy.y -= floor(dy.y + 0.5); }
    vec2 f = vec2(uFieldSize);
    return max(length(dx * f), length(dy * f));
}

void shadeSurface(vec3 P, vec3 N, vec3 Tu, vec2 st, float rho) {
    vec3 wo = uOrtho == 1 ? uCamBack : normalize(uCamPos - P);
    vec3 X = Tu - N * dot(Tu, N);
    float xl = length(X);
    // guard: no usable s direction (degenerate chart) -> any tangent perpendicular to N
    X = xl > 1e-12 ? X / xl : normalize(cross(N, abs(N.x) < 0.9 ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0)));
    vec3 Y = cross(N, X);
    ivec2 fx = chartTexel(st);
    Params p;
    mat3 R;
    if (uFilter == 1) {
        p = filteredParams(st, rho, R);  // the SGGX pyramid (lod.glsl)
    } else {
        p = editParams(blendedParams(fx));  // the nearest field texel
        R = quatToMatrix(p.q);
    }
    vec3 woL = vec3(dot(wo, X), dot(wo, Y), dot(wo, N));
    vec3 L = vec3(0.0);
    if (uLightE > 0.0) {
        vec3 wiL = vec3(dot(uLight, X), dot(uLight, Y), dot(uLight, N));
        L += uLightE * radianceR(p, R, wiL, woL);
    }
    for (int m = 0; m < uSkyCount; ++m) {
        vec3 d = uSkyDir[m];
        vec3 wiL = vec3(dot(d, X), dot(d, Y), dot(d, N));
        L += uSkyScale * uSkyW[m] * radianceR(p, R, wiL, woL);
    }
    ivec2 tx = materialTexel(fx);
    outColor = vec4(L, 1.0);
    outChart = vec4(st, 1.0, float(tx.y * uTexSize.x + tx.x));
}

void main() {
#ifdef SPHERE
    vec2 ndc = gl_FragCoord.xy / uViewport * 2.0 - 1.0;
    vec4 a = uInvViewProj * vec4(ndc, -1.0, 1.0);
    vec4 b = uInvViewProj * vec4(ndc, 1.0, 1.0);
    vec3 o = a.xyz / a.w;
    vec3 d = normalize(b.xyz / b.w - o);
    float bo = dot(o, d);
    float disc = bo * bo - (dot(o, o) - 1.0);
    // the hit (the tangent point where the ray misses) before any discard: the footprint's screen
    // derivatives need every fragment of the 2 x 2 quad
    float tHit = -bo - sqrt(max(disc, 0.0));
    vec3 P = normalize(o + tHit * d);  // exact unit sphere (normalize: float rounding)
    float theta = acos(clamp(P.z, -1.0, 1.0));
    float phi = atan(P.y, P.x);
    if (phi < 0.0) phi += 2.0 * PI;
    vec2 st = vec2(phi / (2.0 * PI), theta / PI);
    float rho = footprint(st);
    if (disc < 0.0 || tHit < 0.0) discard;
    vec4 clip = uViewProj * vec4(P, 1.0);
    gl_FragDepth = clamp(0.5 * clip.z / clip.w + 0.5, 0.0, 1.0);
    vec3 east = vec3(-sin(phi), cos(phi), 0.0);  // pilefit.render.render_sphere
    shadeSurface(P, P, east, st, rho);
#else
    vec3 N = normalize(vNrm);
    if (!gl_FrontFacing) N = -N;  // the back of a sheet
    shadeSurface(vPos, N, vTan, vST, footprint(vST));
#endif
}
#endif
