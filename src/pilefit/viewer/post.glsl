// pilefit viewer: passes after the scene (fragment shaders over a full-screen triangle).
//   default: tone mapping of the linear scene to the canvas, as pilefit.render.tonemap
//            ("clamp": x 2^exposure, clamp to [0, 1], sRGB curve) of the mean of the pixel's
//            uScale x uScale scene samples; background where nothing was hit;
//   REDUCE:  metering for the automatic exposure: each output pixel sums, over its block of
//            the scene, coverage * log2(luminance + 1e-6) and coverage (read back by viewer.js).

uniform highp sampler2D uScene;  // rgb linear radiance, a coverage
uniform vec2 uViewport;
out vec4 outColor;

#ifdef REDUCE
uniform ivec2 uBlock;  // scene pixels per output pixel (x, y)
void main() {
    ivec2 size = textureSize(uScene, 0);
    ivec2 o = ivec2(gl_FragCoord.xy) * uBlock;
    float slog = 0.0, scov = 0.0, smax = 0.0;
    for (int y = 0; y < uBlock.y; ++y) {
        for (int x = 0; x < uBlock.x; ++x) {
            ivec2 q = o + ivec2(x, y);
            if (q.x >= size.x || q.y >= size.y) continue;
            vec4 c = texelFetch(uScene, q, 0);
            float lum = dot(c.rgb, vec3(0.2126, 0.7152, 0.0722));  // pilefit.model.luminance
            slog += c.a * log2(lum + 1e-6);
            scov += c.a;
            smax = max(smax, c.a * lum);
        }
    }
    outColor = vec4(slog, scov, smax, 0.0);
}
#else
uniform float uExposure;  // stops
uniform vec3 uBackground;

vec3 srgb(vec3 x) {
    return mix(12.92 * x, 1.055 * pow(max(x, vec3(0.0031308)), vec3(1.0 / 2.4)) - 0.055,
               step(vec3(0.0031308), x));
}

uniform int uScale;  // scene samples per pixel and axis (box filter of the linear radiance)

void main() {
    ivec2 o = ivec2(gl_FragCoord.xy) * uScale;
    vec4 c = vec4(0.0);
    for (int y = 0; y < uScale; ++y)
        for (int x = 0; x < uScale; ++x) c += texelFetch(uScene, o + ivec2(x, y), 0);
    float n = float(uScale * uScale);
    float g = gl_FragCoord.y / uViewport.y;
    vec3 bg = uBackground * (0.6 + 0.4 * g);
    // partly covered pixels (silhouettes): radiance of the covered samples over the background
    vec3 fg = c.a > 0.0 ? srgb(clamp(c.rgb / c.a * exp2(uExposure), 0.0, 1.0)) : bg;
    outColor = vec4(mix(bg, fg, c.a / n), 1.0);
}
#endif
