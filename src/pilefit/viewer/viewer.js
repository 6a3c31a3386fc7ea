// pilefit viewer: brushing the fabric in real time (paper section 5, SPEC 6).
//
// The brushing model is pilefit.brush, line by line, in float64 (Float64Array): a unit
// stretch vector per texel, capsule strokes with linear fall-off, the vector turning toward
// the stroke direction. The state blend, the edits and eq. 5 run in the fragment shader
// (common.glsl). Test hooks live on window.pilefit (see the bottom of this file).
"use strict";

(function () {
  const api = { ready: false, error: null, strokes: [], fps: null };
  window.pilefit = api;

  const NSTATES = 8;
  const canvas = document.getElementById("view");
  const statusEl = document.getElementById("status");
  let gl, W, H, V, manifest;
  let progRender, progParams, texA, texB, texC, texStretch, vao;
  let fboLinear = null, fboParams = null, fboDisplay = null;
  // Shading: "texel" (default) shades each texel once into an RGBA8 target of the texture's
  // size and blits it (nearest) to the canvas -- the flat patch is orthographic with one light
  // and view, so every canvas pixel of a texel has the same value; "pixel" shades every canvas
  // pixel. While brushing only the dirty rectangle is re-shaded (scissor).
  let shading = "texel";
  let dirty = null;  // [r0, r1, c0, c1] texels to re-shade, "all", or null
  const ui = {
    light: [30, 0], view: [0, 0], exposure: 0, radius: 15, strength: 1,
    kdTint: [1, 1, 1], ksTint: [1, 1, 1], smoothness: 1, anisotropy: 1, initialState: 0,
  };

  function fail(msg) {
    api.error = String(msg);
    statusEl.textContent = "error: " + msg;
    statusEl.style.color = "#f88";
    throw new Error(msg);
  }

  // ------------------------------------------------------------------ brushing model (pilefit.brush)

  function initialStretch(state) {
    let k = state;
    if (typeof state === "string") k = manifest.states.indexOf(state);
    if (!(Number.isInteger(k) && k >= 0 && k < NSTATES)) throw new Error("bad initial_state " + state);
    const a = (((180 + 45 * k) % 360) * Math.PI) / 180;
    const out = new Float64Array(W * H * 2);
    const cx = Math.cos(a), cy = Math.sin(a);
    for (let i = 0; i < W * H; ++i) { out[2 * i] = cx; out[2 * i + 1] = cy; }
    return out;
  }

  // One capsule from (x0, y0) to (x1, y1), texel coordinates (col, row). Returns the dirty
  // rectangle [r0, r1, c0, c1] or null. Same arithmetic as pilefit.brush._apply_segment.
  function applySegment(x0, y0, x1, y1, radius, strength) {
    const dx = x1 - x0, dy = y1 - y0;
    const L2 = dx * dx + dy * dy;
    if (!(L2 > 1e-18)) return null;
    const L = Math.sqrt(L2);
    const ux = dx / L, uy = -dy / L;
    const c0 = Math.max(0, Math.floor(Math.min(x0, x1) - radius));
    const c1 = Math.min(W - 1, Math.ceil(Math.max(x0, x1) + radius));
    const r0 = Math.max(0, Math.floor(Math.min(y0, y1) - radius));
    const r1 = Math.min(H - 1, Math.ceil(Math.max(y0, y1) + radius));
    for (let r = r0; r <= r1; ++r) {
      for (let c = c0; c <= c1; ++c) {
        const px = c - x0, py = r - y0;
        let t = (px * dx + py * dy) / L2;
        if (t < 0) t = 0; else if (t > 1) t = 1;
        const ex = px - t * dx, ey = py - t * dy;
        const d = Math.sqrt(ex * ex + ey * ey);
        let w = 1 - d / radius;
        if (!(w > 0)) continue;
        w = w * strength;
        const i = 2 * (r * W + c);
        const vx = (1 - w) * V[i] + w * ux, vy = (1 - w) * V[i + 1] + w * uy;
        const n = Math.sqrt(vx * vx + vy * vy);
        if (n > 1e-12) { V[i] = vx / n; V[i + 1] = vy / n; } else { V[i] = ux; V[i + 1] = uy; }
      }
    }
    return r0 <= r1 && c0 <= c1 ? [r0, r1, c0, c1] : null;
  }

  function markDirty(rect) {
    if (!rect || dirty === "all") return;
    if (rect === "all" || dirty === null) { dirty = rect === "all" ? "all" : rect.slice(); return; }
    dirty = [Math.min(dirty[0], rect[0]), Math.max(dirty[1], rect[1]),
             Math.min(dirty[2], rect[2]), Math.max(dirty[3], rect[3])];
  }

  function uploadRows(rows) {
    if (!rows) return;
    const [r0, r1] = rows;
    const data = new Float32Array(V.subarray(2 * r0 * W, 2 * (r1 + 1) * W));
    gl.bindTexture(gl.TEXTURE_2D, texStretch);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, r0, W, r1 - r0 + 1, gl.RG, gl.FLOAT, data);
  }

  function applyStroke(points, radius, strength) {
    let lo = Infinity, hi = -Infinity;
    for (let k = 0; k + 1 < points.length; ++k) {
      const rect = applySegment(points[k][0], points[k][1], points[k + 1][0], points[k + 1][1], radius, strength);
      if (rect) { lo = Math.min(lo, rect[0]); hi = Math.max(hi, rect[1]); }
    }
    if (lo <= hi) uploadRows([lo, hi]);
    markDirty("all");
  }

  // ------------------------------------------------------------------ WebGL

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) fail("shader: " + gl.getShaderInfoLog(s));
    return s;
  }

  function program(common, main) {
    const vs = "#version 300 es\nvoid main() { vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));" +
      " gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0); }\n";
    const fs = "#version 300 es\nprecision highp float;\nprecision highp int;\nprecision highp sampler2DArray;\n" + common + "\n" + main;
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) fail("link: " + gl.getProgramInfoLog(p));
    return p;
  }

  function floatTexArray(data) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, t);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, gl.RGBA32F, W, H, NSTATES, 0, gl.RGBA, gl.FLOAT, data);
    return t;
  }

  function floatTarget(internal) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texStorage2D(gl.TEXTURE_2D, 1, internal, W, H);
    return t;
  }

  function makeFbo(n) {
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    const bufs = [];
    for (let i = 0; i < n; ++i) {
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.TEXTURE_2D, floatTarget(gl.RGBA32F), 0);
      bufs.push(gl.COLOR_ATTACHMENT0 + i);
    }
    gl.drawBuffers(bufs);
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) fail("float framebuffer incomplete");
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return fbo;
  }

  function dir(thetaDeg, phiDeg) {
    const t = (thetaDeg * Math.PI) / 180, p = (phiDeg * Math.PI) / 180;
    return [Math.sin(t) * Math.cos(p), Math.sin(t) * Math.sin(p), Math.cos(t)];
  }

  function setCommon(p, vw, vh) {
    gl.useProgram(p);
    const u = (n) => gl.getUniformLocation(p, n);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texA); gl.uniform1i(u("uStateA"), 0);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texB); gl.uniform1i(u("uStateB"), 1);
    gl.activeTexture(gl.TEXTURE2); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texC); gl.uniform1i(u("uStateC"), 2);
    gl.activeTexture(gl.TEXTURE3); gl.bindTexture(gl.TEXTURE_2D, texStretch); gl.uniform1i(u("uStretch"), 3);
    gl.uniform2i(u("uTexSize"), W, H);
    gl.uniform2f(u("uViewport"), vw, vh);
    gl.uniform3fv(u("uKdTint"), ui.kdTint);
    gl.uniform3fv(u("uKsTint"), ui.ksTint);
    gl.uniform1f(u("uSmoothness"), ui.smoothness);
    gl.uniform1f(u("uAnisotropy"), ui.anisotropy);
    gl.viewport(0, 0, vw, vh);
    return u;
  }

  // linear: float radiance at texture resolution into fboLinear; otherwise the display.
  // rect: [r0, r1, c0, c1] texels to re-shade (scissor), or null for everything.
  function draw(linear, light, view, rect) {
    const texel = linear || shading === "texel";
    const vw = texel ? W : canvas.width, vh = texel ? H : canvas.height;
    gl.bindFramebuffer(gl.FRAMEBUFFER, linear ? fboLinear : texel ? fboDisplay : null);
    const u = setCommon(progRender, vw, vh);
    gl.uniform3fv(u("uLight"), dir(light[0], light[1]));
    gl.uniform3fv(u("uView"), dir(view[0], view[1]));
    gl.uniform1f(u("uExposure"), ui.exposure);
    gl.uniform1i(u("uLinear"), linear ? 1 : 0);
    if (rect && !linear) {
      // texel rows r0..r1 (top to bottom) are framebuffer rows H-1-r1 .. H-1-r0
      const sx = vw / W, sy = vh / H;
      const x0 = Math.floor(rect[2] * sx), x1 = Math.ceil((rect[3] + 1) * sx);
      const y0 = Math.floor((H - 1 - rect[1]) * sy), y1 = Math.ceil((H - rect[0]) * sy);
      gl.enable(gl.SCISSOR_TEST);
      gl.scissor(x0, y0, x1 - x0, y1 - y0);
    }
    gl.bindVertexArray(vao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.disable(gl.SCISSOR_TEST);
    if (texel && !linear) {
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, fboDisplay);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
      const kx = canvas.width / W, ky = canvas.height / H;
      if (rect && Number.isInteger(kx) && Number.isInteger(ky)) {
        // integer magnification: copying only the dirty texels maps pixels exactly as a full blit
        const x0 = rect[2], x1 = rect[3] + 1, y0 = H - 1 - rect[1], y1 = H - rect[0];
        gl.blitFramebuffer(x0, y0, x1, y1, x0 * kx, y0 * ky, x1 * kx, y1 * ky, gl.COLOR_BUFFER_BIT, gl.NEAREST);
      } else {
        gl.blitFramebuffer(0, 0, W, H, 0, 0, canvas.width, canvas.height, gl.COLOR_BUFFER_BIT, gl.NEAREST);
      }
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    }
  }

  function drawDirty() {
    const rect = dirty;
    dirty = null;
    if (rect) draw(false, ui.light, ui.view, rect === "all" ? null : rect);
  }

  // readPixels gives the bottom row first; return rows top to bottom (texture order).
  function readTarget(attachment, comps) {
    gl.readBuffer(gl.COLOR_ATTACHMENT0 + attachment);
    const buf = new Float32Array(W * H * 4);
    gl.readPixels(0, 0, W, H, gl.RGBA, gl.FLOAT, buf);
    const out = new Array(W * H * comps.length);
    for (let r = 0; r < H; ++r) {
      const src = (H - 1 - r) * W;
      for (let c = 0; c < W; ++c)
        for (let k = 0; k < comps.length; ++k) out[(r * W + c) * comps.length + k] = buf[(src + c) * 4 + comps[k]];
    }
    return out;
  }

  let pending = false;
  function requestDraw(rect) {
    markDirty(rect === undefined ? "all" : rect);
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; drawDirty(); });
  }

  // ------------------------------------------------------------------ interaction

  let stroke = null;
  function texelAt(ev) {
    const rect = canvas.getBoundingClientRect();
    return [((ev.clientX - rect.left) / rect.width) * W - 0.5, ((ev.clientY - rect.top) / rect.height) * H - 0.5];
  }
  function onDown(ev) {
    canvas.setPointerCapture && ev.pointerId !== undefined && canvas.setPointerCapture(ev.pointerId);
    stroke = { points: [texelAt(ev)], radius: ui.radius, strength: ui.strength };
    api.strokes.push(stroke);
  }
  function onMove(ev) {
    if (!stroke) return;
    const p = texelAt(ev), q = stroke.points[stroke.points.length - 1];
    stroke.points.push(p);
    const rect = applySegment(q[0], q[1], p[0], p[1], stroke.radius, stroke.strength);
    if (!rect) return;
    uploadRows(rect);
    requestDraw(rect);
  }
  function onUp() { stroke = null; }

  function hexToRgb(h) { return [1, 3, 5].map((i) => parseInt(h.substr(i, 2), 16) / 255); }

  function bindControls() {
    const el = (id) => document.getElementById(id);
    const show = (id, v) => { el(id).nextElementSibling.textContent = v; };
    const sliders = {
      lightTheta: (v) => (ui.light[0] = v), lightPhi: (v) => (ui.light[1] = v),
      viewTheta: (v) => (ui.view[0] = v), viewPhi: (v) => (ui.view[1] = v),
      exposure: (v) => (ui.exposure = v), radius: (v) => (ui.radius = v), strength: (v) => (ui.strength = v),
      smoothness: (v) => (ui.smoothness = v), anisotropy: (v) => (ui.anisotropy = v),
    };
    for (const [id, set] of Object.entries(sliders)) {
      const f = () => { set(parseFloat(el(id).value)); show(id, el(id).value); requestDraw(); };
      el(id).addEventListener("input", f); f();
    }
    for (const id of ["kdTint", "ksTint"]) {
      const f = () => { ui[id] = hexToRgb(el(id).value); show(id, el(id).value); requestDraw(); };
      el(id).addEventListener("input", f); f();
    }
    el("reset").addEventListener("click", () => api.reset());
    el("export").addEventListener("click", () => {
      const blob = new Blob([JSON.stringify(api.exportStrokes(), null, 1)], { type: "application/json" });
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob); a.download = "strokes.json"; a.click();
    });
    canvas.addEventListener("pointerdown", onDown);
    canvas.addEventListener("pointermove", onMove);
    window.addEventListener("pointerup", onUp);
  }

  // ------------------------------------------------------------------ test hooks (window.pilefit)

  api.reset = function (state) {
    ui.initialState = state === undefined ? 0 : state;
    V = initialStretch(ui.initialState);
    api.strokes = [];
    uploadRows([0, H - 1]);
    requestDraw();
  };
  // Replay a stroke document (format of pilefit.brush): same result as `pilefit brush`.
  api.replay = function (doc) {
    api.reset(doc.initial_state === undefined ? 0 : doc.initial_state);
    const R = doc.radius === undefined ? manifest.radius : doc.radius;
    const S = doc.strength === undefined ? 1 : doc.strength;
    for (const s of doc.strokes || []) {
      const st = { points: s.points, radius: s.radius === undefined ? R : s.radius,
                   strength: s.strength === undefined ? S : s.strength };
      applyStroke(st.points, st.radius, st.strength);
      api.strokes.push(st);
    }
    api.setEdit(doc.edit || {});
  };
  api.setEdit = function (e) {
    ui.kdTint = e.kd_tint || [1, 1, 1]; ui.ksTint = e.ks_tint || [1, 1, 1];
    ui.smoothness = e.smoothness === undefined ? 1 : e.smoothness;
    ui.anisotropy = e.anisotropy === undefined ? 1 : e.anisotropy;
    requestDraw();
  };
  api.exportStrokes = function () {
    return { initial_state: ui.initialState, radius: ui.radius, strength: ui.strength,
             strokes: api.strokes.map((s) => ({ points: s.points, radius: s.radius, strength: s.strength })),
             edit: { kd_tint: ui.kdTint, ks_tint: ui.ksTint, smoothness: ui.smoothness, anisotropy: ui.anisotropy } };
  };
  api.setLight = (t, p) => { ui.light = [t, p]; requestDraw(); };
  api.setView = (t, p) => { ui.view = [t, p]; requestDraw(); };
  api.setExposure = (e) => { ui.exposure = e; requestDraw(); };
  api.setStretch = function (arr) {  // (H, W, 2) row-major, as pilefit.brush's stretch field
    if (arr.length !== W * H * 2) throw new Error("stretch must have W*H*2 values");
    V = Float64Array.from(arr); uploadRows([0, H - 1]); requestDraw();
  };
  // Blended + edited parameters as the shader sees them, and the stretch field (row-major, row 0 first).
  api.readState = function () {
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboParams);
    setCommon(progParams, W, H);
    gl.bindVertexArray(vao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const st = { width: W, height: H, stretch: Array.from(V),
                 kd: readTarget(0, [0, 1, 2]), sigma_x: readTarget(0, [3]),
                 ks: readTarget(1, [0, 1, 2]), sigma_y: readTarget(1, [3]), basis: readTarget(2, [0, 1, 2, 3]) };
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return st;
  };
  // Linear radiance f cos_i at texture resolution (row 0 first), as pilefit.render.render_flat.
  api.renderLinear = function (light, view) {
    draw(true, light || ui.light, view || ui.view);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboLinear);
    const out = readTarget(0, [0, 1, 2]);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return out;
  };
  // Frames per second while brushing: per frame one stroke segment (a circle around the
  // centre, radius `radius` texels), its upload, the draw to the canvas, and a 1-pixel readback
  // of the canvas to wait for the GPU. opts.shading "texel" | "pixel"; opts.dirtyOnly: re-shade
  // only the segment's rectangle (what mouse brushing does) instead of the whole frame.
  api.benchmark = function (frames, opts) {
    opts = opts || {};
    frames = Math.max(1, Math.min(frames | 0, 10000));
    const radius = opts.radius || ui.radius, saved = shading;
    shading = opts.shading || shading;
    const px = new Uint8Array(4);
    const t0 = performance.now();
    for (let f = 0; f < frames; ++f) {
      const a = (2 * Math.PI * f) / frames, b = (2 * Math.PI * (f + 1)) / frames;
      const cx = W / 2, cy = H / 2, rr = W / 3;
      const rect = applySegment(cx + rr * Math.cos(a), cy + rr * Math.sin(a), cx + rr * Math.cos(b), cy + rr * Math.sin(b), radius, 1);
      uploadRows(rect);
      draw(false, ui.light, ui.view, opts.dirtyOnly ? rect : null);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    }
    const dt = (performance.now() - t0) / 1000;
    shading = saved;
    api.fps = frames / dt;
    return { frames: frames, seconds: dt, fps: api.fps, canvas: [canvas.width, canvas.height], texture: [W, H],
             shading: opts.shading || shading, dirtyOnly: !!opts.dirtyOnly };
  };
  api.info = () => ({ width: W, height: H, canvas: [canvas.width, canvas.height], shading: shading,
                     renderer: gl.getParameter(gl.RENDERER) });
  api.setShading = (m) => { if (m !== "texel" && m !== "pixel") throw new Error("shading: texel or pixel"); shading = m; requestDraw(); };

  // ------------------------------------------------------------------ start

  async function start() {
    const q = new URLSearchParams(location.search);
    if (q.get("canvas")) { const n = parseInt(q.get("canvas"), 10); canvas.width = n; canvas.height = n; }
    if (q.get("shading") === "pixel") shading = "pixel";
    canvas.style.width = canvas.width + "px"; canvas.style.height = canvas.height + "px";
    gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) fail("WebGL2 is not available");
    if (!gl.getExtension("EXT_color_buffer_float")) fail("EXT_color_buffer_float is not available");
    const get = async (u, kind) => { const r = await fetch(u); if (!r.ok) fail(u + ": HTTP " + r.status); return r[kind](); };
    const [man, bin, common, renderMain, paramsMain] = await Promise.all([
      get("api/manifest.json", "json"), get("api/states.bin", "arrayBuffer"),
      get("common.glsl", "text"), get("render.glsl", "text"), get("params.glsl", "text")]);
    manifest = man; W = man.width; H = man.height;
    // keep the texture's aspect ratio: the canvas height follows its width
    canvas.height = Math.max(1, Math.round((canvas.width * H) / W));
    canvas.style.width = canvas.width + "px"; canvas.style.height = canvas.height + "px";
    const all = new Float32Array(bin);
    if (all.length !== 3 * NSTATES * H * W * 4) fail("states.bin has the wrong size");
    const plane = NSTATES * H * W * 4;
    texA = floatTexArray(all.subarray(0, plane));
    texB = floatTexArray(all.subarray(plane, 2 * plane));
    texC = floatTexArray(all.subarray(2 * plane, 3 * plane));
    texStretch = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, texStretch);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RG32F, W, H);
    progRender = program(common, renderMain);
    progParams = program(common, paramsMain);
    vao = gl.createVertexArray();
    fboLinear = makeFbo(1);
    fboParams = makeFbo(3);
    fboDisplay = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboDisplay);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, floatTarget(gl.RGBA8), 0);
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) fail("display framebuffer incomplete");
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    ui.radius = man.radius;
    document.getElementById("radius").value = man.radius;
    bindControls();
    api.reset(0);
    draw(false, ui.light, ui.view, null);
    statusEl.textContent = W + "x" + H + " texels, " + NSTATES + " states; drag to brush";
    api.ready = true;
  }
  start().catch((e) => { if (!api.error) { api.error = String(e); statusEl.textContent = "error: " + e; } });
})();
