// pilefit viewer: the display / linear render pass (main), after common.glsl.
uniform vec3 uLight;       // direction to the light, texture frame
uniform vec3 uView;        // direction to the camera
uniform float uExposure;   // stops
uniform int uLinear;       // 1: write linear radiance (float target), 0: tone-mapped sRGB
out vec4 outColor;

vec3 srgb(vec3 x) {
    return mix(12.92 * x, 1.055 * pow(max(x, vec3(0.0031308)), vec3(1.0 / 2.4)) - 0.055,
               step(vec3(0.0031308), x));
}

void main() {
    ivec2 tx = fragTexel();
    vec3 L = radiance(editParams(blendedParams(tx)), uLight, uView);
    if (uLinear == 1) {
        outColor = vec4(L, 1.0);
    } else {
        outColor = vec4(srgb(clamp(L * exp2(uExposure), 0.0, 1.0)), 1.0);
    }
}
