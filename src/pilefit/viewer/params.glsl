// pilefit viewer: the parameter pass (main), after common.glsl. Writes the blended and edited
// parameters of every texel to four float targets (read back by window.pilefit.readState()).
layout(location = 0) out vec4 outA;  // kd.rgb, sigma.x
layout(location = 1) out vec4 outB;  // ks.rgb, sigma.y
layout(location = 2) out vec4 outC;  // basis quaternion
layout(location = 3) out vec4 outD;  // masking s, multiscatter m, lobe2 w (0 without the terms), validity

void main() {
    Params p = editParams(blendedParams(fragTexel()));
    outA = vec4(p.kd, p.sigma.x);
    outB = vec4(p.ks, p.sigma.y);
    outC = p.q;
    outD = vec4(p.tm, p.v);
}
