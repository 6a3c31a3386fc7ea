// pilefit viewer: the brushed fabric on objects, in real time (paper section 5, figures 7 and 8).
//
// The brushing model is pilefit.brush, line by line, in float64 (Float64Array): a unit stretch
// vector per texel of a *field* laid over the object's chart (scene.py), capsule strokes with
// linear fall-off, the vector turning toward the stroke direction. The state blend, the edits of
// section 5 and eq. 5 (with the optional light-transport terms of pilefit.terms where the textures
// have them) run in the fragment shaders (common.glsl, scene.glsl); post.glsl tone maps
// and meters the automatic exposure. Test hooks live on window.pilefit (bottom of this file).
// One file (over 500 lines) on purpose: the page's one job, drawing and brushing one scene, shares a
// single closure (GL context, targets, stroke field, controls); server.py serves a fixed file list.
"use strict";

(function () {
  const api = { ready: false, error: null, strokes: [], fps: null, frameMs: null };
  window.pilefit = api;

  const NSTATES = 8;
  const KEY = 0.18;          // automatic exposure: the log-average luminance maps to this
  const METER = 16;          // metering grid (output pixels of the REDUCE pass per axis)
  // Default scene, chosen on the two real Alcantara fits (benchmarks/bench_trails.py, docs/viewer.md
  // "Why this default view"): camera at 70 degrees from the normal (elevation 20, azimuth 110),
  // the light 30 degrees from the zenith at azimuth 200, a brighter sky (0.8). There a
  // default stroke from top_left toward bottom_right changes its band by more than the band's
  // pixel standard deviation on the plane, the sphere and the cloth.
  const DEFAULT_STATE = 0;
  // At 96 texels per cm a pixel covers several texels (the trilinear filter averages them, lod.glsl);
  // the default brush is 30 texels (about 3 mm) wide on each side.
  const BRUSH_RADIUS = 30;
  const canvas = document.getElementById("view");
  const statusEl = document.getElementById("status");
  const hudEl = document.getElementById("hud");
  let gl, W, H, FW = 0, FH = 0, V, manifest;
  let texA, texB, texC, texD, texV, texStretch = null, triVao;
  let progs = {}, fboScene = null, texScene = null, texChart = null, fboReduce = null;
  let fboLinear = null, fboParams = null, flatSize = [0, 0];
  // SGGX pyramid of the brushed field (lod.glsl): the atlas of every level, a scratch target for
  // the level being built, the first atlas row of each level, and what it was built from
  let lodAtlas = null, lodScratch = null, lodRows = [], lodBuiltFor = null, fieldVersion = 0;
  const objects = {};
  let redoStack = [];        // undone stroke groups
  let groupCounter = 0;
  let autoExposure = 0;      // stops, from the last metering
  let needMeter = true;
  let meteredOn = null;      // [state, blend] the automatic exposure was last metered on
  let fixedCanvas = false;   // ?w=, ?h= or ?canvas= given: the canvas keeps that size
  const frameTimes = [];
  const ui = {
    object: "plane", tpc: 96, repeats: null,
    light: [30, 200], lightE: 1, sky: 0.8,
    exposureAuto: true, exposureComp: 0, exposure: 0, exposureHold: true,  // hold: state changes keep it
    radius: 15, strength: 1,
    kdTint: [1, 1, 1], ksTint: [1, 1, 1], smoothness: 1, anisotropy: 1,
    initialState: DEFAULT_STATE, blend: 0, target: -1,  // target: -1 = the stroke's direction, else a state
    filter: "trilinear",  // texture filter of the scene: "trilinear" (the SGGX pyramid) or "nearest"
    ss: 2, ssDrag: 1,  // supersampling (ss x ss shading samples per pixel) when idle / while dragging
    cam: { az: 110, el: 20, dist: 3.4, fov: 35, ortho: false, orthoHalf: 1.0, target: [0, 0, 0] },
  };

  function fail(msg) {
    api.error = String(msg);
    statusEl.textContent = "error: " + msg;
    statusEl.style.color = "#f88";
    throw new Error(msg);
  }
  function say(msg, bad) { statusEl.textContent = msg; statusEl.style.color = bad ? "#f88" : "#9c9"; }

  // ------------------------------------------------------------------ brushing model (pilefit.brush)

  function stateIndex(state) {
    const k = typeof state === "string" ? manifest.states.indexOf(state) : state;
    if (!(Number.isInteger(k) && k >= 0 && k < NSTATES)) throw new Error("initial_state must be a state name or 0-7, got " + JSON.stringify(state));
    if (!manifest.measured.includes(manifest.states[k]))
      throw new Error("state " + manifest.states[k] + " was not measured; these were: " + manifest.measured.join(", "));
    return k;
  }

  // Uniform field brushed toward state k, blended the fraction t toward state k + 1.
  function initialStretch(k, t) {
    const a = (((180 + 45 * (k + t)) % 360) * Math.PI) / 180;
    const out = new Float64Array(FW * FH * 2);
    const cx = Math.cos(a), cy = Math.sin(a);
    for (let i = 0; i < FW * FH; ++i) { out[2 * i] = cx; out[2 * i + 1] = cy; }
    return out;
  }

  // One capsule from (x0, y0) to (x1, y1), field texel coordinates (col, row). Returns the
  // touched rows [r0, r1] or null. Same arithmetic as pilefit.brush._apply_segment.
  // With `target` (a state index) the stroke turns the vectors toward that state's angle instead
  // of its own direction, along the shorter arc by the fraction w (a vector opposite the target
  // turns counter-clockwise), so that two opposite states blend gradually.
  function applySegment(x0, y0, x1, y1, radius, strength, target) {
    const dx = x1 - x0, dy = y1 - y0;
    const L2 = dx * dx + dy * dy;
    if (!(L2 > 1e-18)) return null;
    const L = Math.sqrt(L2);
    const ux = dx / L, uy = -dy / L;
    const toward = target !== undefined && target >= 0, at = ((180 + 45 * target) * Math.PI) / 180;
    const c0 = Math.max(0, Math.floor(Math.min(x0, x1) - radius));
    const c1 = Math.min(FW - 1, Math.ceil(Math.max(x0, x1) + radius));
    const r0 = Math.max(0, Math.floor(Math.min(y0, y1) - radius));
    const r1 = Math.min(FH - 1, Math.ceil(Math.max(y0, y1) + radius));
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
        const i = 2 * (r * FW + c);
        if (toward) {
          const a = Math.atan2(V[i + 1], V[i]);
          let da = at - a; da -= 2 * Math.PI * Math.floor(da / (2 * Math.PI));  // [0, 2 pi)
          if (da > Math.PI + 1e-12) da -= 2 * Math.PI;
          V[i] = Math.cos(a + w * da); V[i + 1] = Math.sin(a + w * da);
          continue;
        }
        const vx = (1 - w) * V[i] + w * ux, vy = (1 - w) * V[i + 1] + w * uy;
        const n = Math.sqrt(vx * vx + vy * vy);
        if (n > 1e-12) { V[i] = vx / n; V[i + 1] = vy / n; } else { V[i] = ux; V[i + 1] = uy; }
      }
    }
    return r0 <= r1 && c0 <= c1 ? [r0, r1] : null;
  }

  function uploadRows(rows) {
    if (!rows) return;
    const [r0, r1] = rows;
    const data = new Float32Array(V.subarray(2 * r0 * FW, 2 * (r1 + 1) * FW));
    gl.bindTexture(gl.TEXTURE_2D, texStretch);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, r0, FW, r1 - r0 + 1, gl.RG, gl.FLOAT, data);
    fieldVersion += 1;  // the pyramid is rebuilt before the next filtered frame
  }

  function paintStroke(s) {
    let lo = Infinity, hi = -Infinity;
    for (let k = 0; k + 1 < s.points.length; ++k) {
      const p = s.points[k], q = s.points[k + 1];
      const rows = applySegment(p[0], p[1], q[0], q[1], s.radius, s.strength, s.target);
      if (rows) { lo = Math.min(lo, rows[0]); hi = Math.max(hi, rows[1]); }
    }
    return lo <= hi ? [lo, hi] : null;
  }

  // Recompute the field from the initial state and every stroke (undo, redo, import).
  function rebuildField() {
    V = initialStretch(ui.initialState, ui.blend);
    for (const s of api.strokes) paintStroke(s);
    uploadRows([0, FH - 1]);
    requestDraw();
  }

  // The subset of pilefit.brush.validate_strokes the viewer needs, with the same messages.
  function validateDoc(doc) {
    if (doc === null || typeof doc !== "object" || Array.isArray(doc)) throw new Error("a stroke file holds a JSON object");
    const known = ["initial_state", "radius", "strength", "strokes", "edit", "field"];
    const extra = Object.keys(doc).filter((k) => !known.includes(k));
    if (extra.length) throw new Error("unknown keys " + JSON.stringify(extra.sort()) + "; expected " + JSON.stringify(known.slice().sort()));
    const fin = (v) => typeof v === "number" && Number.isFinite(v);
    const checkRS = (r, s, where) => {
      if (!(fin(r) && r > 0)) throw new Error(where + "stroke radius must be a positive number of texels, got " + JSON.stringify(r));
      if (!(fin(s) && s >= 0 && s <= 1)) throw new Error(where + "stroke strength must lie in [0, 1], got " + JSON.stringify(s));
    };
    const init = doc.initial_state === undefined ? 0 : doc.initial_state;
    stateIndex(init);
    const R = doc.radius === undefined ? manifest.radius : doc.radius;
    const S = doc.strength === undefined ? 1 : doc.strength;
    checkRS(R, S, "");
    const strokes = doc.strokes === undefined ? [] : doc.strokes;
    if (!Array.isArray(strokes)) throw new Error("'strokes' must be a list");
    // a recorded field of another size (another object or texels per cm): same place on the chart
    let sx = 1, sy = 1;
    if (doc.field !== undefined && doc.field !== null) {
      const f = doc.field, two = (v) => Array.isArray(v) && v.length === 2 && v.every((x) => fin(x) && x > 0);
      if (!(typeof f === "object" && two(f.size) && two(f.repeats)))
        throw new Error("'field' must be an object with 'size' [width, height] and 'repeats' [rx, ry], positive numbers");
      sx = FW / f.size[0]; sy = FH / f.size[1];
    }
    const out = [];
    strokes.forEach((s, i) => {
      if (s === null || typeof s !== "object" || !Array.isArray(s.points)) throw new Error("stroke " + i + " must be an object with a 'points' list");
      if (!s.points.every((p) => Array.isArray(p) && p.length === 2 && fin(p[0]) && fin(p[1])))
        throw new Error("stroke " + i + ": every point must be [x, y] with finite numbers");
      const r = s.radius === undefined ? R : s.radius, st = s.strength === undefined ? S : s.strength;
      checkRS(r, st, "stroke " + i + ": ");
      let target = -1;
      if (s.target !== undefined) target = stateIndex(s.target);
      const pts = sx === 1 && sy === 1 ? s.points.map((p) => [p[0], p[1]])
                                       : s.points.map((p) => [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]);
      out.push({ points: pts, radius: r * Math.sqrt(sx * sy), strength: st, target });
    });
    const edit = doc.edit || {};
    if (typeof edit !== "object" || Object.keys(edit).some((k) => !["kd_tint", "ks_tint", "smoothness", "anisotropy"].includes(k)))
      throw new Error("'edit' may hold only kd_tint, ks_tint, smoothness, anisotropy");
    const tint = (t, name) => {
      if (t === undefined) return [1, 1, 1];
      if (!(Array.isArray(t) && t.length === 3 && t.every((v) => fin(v) && v >= 0))) throw new Error("edit: " + name + " must be three non-negative numbers");
      return t.slice();
    };
    const e = { kdTint: tint(edit.kd_tint, "kd_tint"), ksTint: tint(edit.ks_tint, "ks_tint"),
                smoothness: edit.smoothness === undefined ? 1 : edit.smoothness,
                anisotropy: edit.anisotropy === undefined ? 1 : edit.anisotropy };
    if (!(fin(e.smoothness) && e.smoothness > 0)) throw new Error("edit: smoothness must be a positive factor");
    if (!(fin(e.anisotropy) && e.anisotropy > 0 && e.anisotropy <= 1)) throw new Error("edit: anisotropy must lie in (0, 1]");
    return { initial: stateIndex(init), radius: R, strength: S, strokes: out, edit: e };
  }

  // ------------------------------------------------------------------ matrices (column-major)

  const M4 = {
    mul(a, b) {
      const o = new Float32Array(16);
      for (let c = 0; c < 4; ++c) for (let r = 0; r < 4; ++r) {
        let s = 0; for (let k = 0; k < 4; ++k) s += a[k * 4 + r] * b[c * 4 + k]; o[c * 4 + r] = s;
      }
      return o;
    },
    lookAt(eye, at, up) {
      const f = norm(sub(at, eye)), r = norm(cross(f, up)), u = cross(r, f);
      return new Float32Array([r[0], u[0], -f[0], 0, r[1], u[1], -f[1], 0, r[2], u[2], -f[2], 0,
        -dot(r, eye), -dot(u, eye), dot(f, eye), 1]);
    },
    perspective(fovDeg, aspect, n, f) {
      const t = 1 / Math.tan((fovDeg * Math.PI) / 360);
      return new Float32Array([t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (f + n) / (n - f), -1, 0, 0, (2 * f * n) / (n - f), 0]);
    },
    ortho(hw, hh, n, f) {
      return new Float32Array([1 / hw, 0, 0, 0, 0, 1 / hh, 0, 0, 0, 0, -2 / (f - n), 0, 0, 0, -(f + n) / (f - n), 1]);
    },
    invert(m) {  // general 4x4 inverse: Gauss-Jordan elimination with partial pivoting, float64
      const I4 = [0, 1, 2, 3];
      const A = I4.map((r) => I4.map((c) => m[c * 4 + r]).concat(I4.map((c) => (c === r ? 1 : 0))));  // [M | I] rows
      for (const c of I4) {
        let p = c;
        for (let r = c + 1; r < 4; ++r) if (Math.abs(A[r][c]) > Math.abs(A[p][c])) p = r;
        [A[c], A[p]] = [A[p], A[c]];
        const d = A[c][c];
        A[c] = A[c].map((v) => v / d);
        for (const r of I4) if (r !== c) { const f = A[r][c]; A[r] = A[r].map((v, k) => v - f * A[c][k]); }
      }
      return Float32Array.from({ length: 16 }, (_, i) => A[i % 4][4 + Math.floor(i / 4)]);  // column-major
    },
  };
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { const l = Math.hypot(a[0], a[1], a[2]); return [a[0] / l, a[1] / l, a[2] / l]; }
  function dir(thetaDeg, phiDeg) {
    const t = (thetaDeg * Math.PI) / 180, p = (phiDeg * Math.PI) / 180;
    return [Math.sin(t) * Math.cos(p), Math.sin(t) * Math.sin(p), Math.cos(t)];
  }

  // Orbit camera around the target: azimuth / elevation of the camera direction, degrees.
  function camera() {
    const c = ui.cam;
    const back = dir(90 - c.el, c.az);  // from the target toward the camera
    const eye = [c.target[0] + c.dist * back[0], c.target[1] + c.dist * back[1], c.target[2] + c.dist * back[2]];
    const up = Math.abs(back[2]) < 0.999 ? [0, 0, 1] : [0, 1, 0];  // pilefit.render._camera
    const view = M4.lookAt(eye, c.target, up);
    const aspect = canvas.width / canvas.height;
    const proj = c.ortho ? M4.ortho(c.orthoHalf * aspect, c.orthoHalf, 0.01, 2 * c.dist + 10)
                         : M4.perspective(c.fov, aspect, 0.05, 2 * c.dist + 10);
    const vp = M4.mul(proj, view);
    return { eye, back, vp, inv: M4.invert(vp) };
  }

  // ------------------------------------------------------------------ WebGL resources

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) fail("shader: " + gl.getShaderInfoLog(s));
    return s;
  }
  function link(vs, fs, attribs) {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fs));
    (attribs || []).forEach((a, i) => gl.bindAttribLocation(p, i, a));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) fail("link: " + gl.getProgramInfoLog(p));
    const cache = {};
    p.u = (n) => (n in cache ? cache[n] : (cache[n] = gl.getUniformLocation(p, n)));
    return p;
  }
  const FS_HEAD = "#version 300 es\nprecision highp float;\nprecision highp int;\nprecision highp sampler2DArray;\n";
  const VS_TRI = "#version 300 es\nvoid main() { vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));" +
    " gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0); }\n";

  // Texture array (w x h x layers, default the states' W x H x 8), nearest lookups, rows packed.
  function texArray(data, internal, format, type, w, h, layers) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, t);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);  // byte rows of any width (the validity)
    gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, internal, w || W, h || H, layers || NSTATES, 0, format, type, data);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    return t;
  }
  // Float texture array: RGBA by default, RGB for the light-transport terms.
  function floatTexArray(data, rgb, w, h, layers) {
    return texArray(data, rgb ? gl.RGB32F : gl.RGBA32F, rgb ? gl.RGB : gl.RGBA, gl.FLOAT, w, h, layers);
  }
  function tex2d(internal, w, h) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    gl.texStorage2D(gl.TEXTURE_2D, 1, internal, w, h);
    return t;
  }
  function makeFbo(w, h, n, depth) {
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    const bufs = [], texs = [];
    for (let i = 0; i < n; ++i) {
      const t = tex2d(gl.RGBA32F, w, h);
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.TEXTURE_2D, t, 0);
      bufs.push(gl.COLOR_ATTACHMENT0 + i); texs.push(t);
    }
    if (depth) {
      const rb = gl.createRenderbuffer();
      gl.bindRenderbuffer(gl.RENDERBUFFER, rb);
      gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, w, h);
      gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, rb);
    }
    gl.drawBuffers(bufs);
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE) fail("float framebuffer incomplete");
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    fbo.texs = texs; fbo.w = w; fbo.h = h;
    return fbo;
  }

  function uploadMesh(name, info, buf) {
    const N = info.vertices, M = info.triangles;
    const f = new Float32Array(buf, 0, N * 11), idx = new Uint32Array(buf, N * 11 * 4, M * 3);
    if (buf.byteLength !== N * 44 + M * 12) fail("mesh " + name + " has the wrong size");
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const vb = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, vb);
    gl.bufferData(gl.ARRAY_BUFFER, f, gl.STATIC_DRAW);
    [[0, 3, 0], [1, 3, N * 12], [2, 3, N * 24], [3, 2, N * 36]].forEach(([loc, n, off]) => {
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, n, gl.FLOAT, false, 0, off);
    });
    const ib = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ib);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    return { vao, count: M * 3 };
  }

  // Field size of the current object: its chart extent (cm) x texels per cm, or repeats of the texture.
  function fieldSize() {
    if (ui.repeats) return [Math.max(1, Math.round(ui.repeats[0] * W)), Math.max(1, Math.round(ui.repeats[1] * H))];
    const e = objects[ui.object].extent_cm;
    const c = (v) => Math.max(8, Math.min(manifest.maxField, Math.round(v * ui.tpc)));
    return [c(e[0]), c(e[1])];
  }

  function setField(keepStrokes, scale) {
    const [fw, fh] = fieldSize();
    if (scale && FW && (fw !== FW || fh !== FH)) {  // texels per cm changed: strokes stay in place on the chart
      const sx = fw / FW, sy = fh / FH, sr = Math.sqrt(sx * sy);
      api.strokes = api.strokes.map((s) => ({ points: s.points.map((p) => [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]),
                                               radius: s.radius * sr, strength: s.strength, target: s.target, group: s.group }));
    } else if (!keepStrokes) { api.strokes = []; redoStack = []; }
    FW = fw; FH = fh;
    if (texStretch) gl.deleteTexture(texStretch);
    texStretch = tex2d(gl.RG32F, FW, FH);
    rebuildField();
    needMeter = true;
  }

  function sceneScale() { return drag ? Math.min(ui.ss, ui.ssDrag) : ui.ss; }
  function ensureCanvasTargets() {
    const k = sceneScale(), w = canvas.width * k, h = canvas.height * k;
    if (fboScene && fboScene.w === w && fboScene.h === h) return;
    if (fboScene) { gl.deleteFramebuffer(fboScene); fboScene.texs.forEach((t) => gl.deleteTexture(t)); }
    fboScene = makeFbo(w, h, 2, true);
    texScene = fboScene.texs[0]; texChart = fboScene.texs[1];
  }
  function ensureFlatTargets() {
    if (flatSize[0] === FW && flatSize[1] === FH) return;
    fboLinear = makeFbo(FW, FH, 1, false);
    fboParams = makeFbo(FW, FH, 4, false);  // kd + sigma.x, ks + sigma.y, basis, terms
    flatSize = [FW, FH];
  }

  // ------------------------------------------------------------------ drawing

  function setMaterial(p, vw, vh) {
    gl.useProgram(p);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texA); gl.uniform1i(p.u("uStateA"), 0);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texB); gl.uniform1i(p.u("uStateB"), 1);
    gl.activeTexture(gl.TEXTURE2); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texC); gl.uniform1i(p.u("uStateC"), 2);
    gl.activeTexture(gl.TEXTURE3); gl.bindTexture(gl.TEXTURE_2D, texStretch); gl.uniform1i(p.u("uStretch"), 3);
    gl.activeTexture(gl.TEXTURE4); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texD); gl.uniform1i(p.u("uStateD"), 4);
    gl.activeTexture(gl.TEXTURE9); gl.bindTexture(gl.TEXTURE_2D_ARRAY, texV); gl.uniform1i(p.u("uStateV"), 9);
    for (let i = 0; i < 4; ++i) gl.uniform1i(p.u("uLod" + i), 5 + i);  // units 5-8 (bindLod), never a state's
    gl.uniform1i(p.u("uTerms"), manifest.terms ? 1 : 0);
    gl.uniform1f(p.u("uMaskingMu0"), manifest.maskingMu0);
    gl.uniform1f(p.u("uMultiscatterMax"), manifest.multiscatterMax);
    gl.uniform1f(p.u("uLobe2Exponent"), manifest.lobe2Exponent);
    gl.uniform2i(p.u("uTexSize"), W, H);
    gl.uniform2i(p.u("uFieldSize"), FW, FH);
    gl.uniform2f(p.u("uViewport"), vw, vh);
    gl.uniform3fv(p.u("uKdTint"), ui.kdTint);
    gl.uniform3fv(p.u("uKsTint"), ui.ksTint);
    gl.uniform1f(p.u("uSmoothness"), ui.smoothness);
    gl.uniform1f(p.u("uAnisotropy"), ui.anisotropy);
    gl.viewport(0, 0, vw, vh);
  }

  // ------------------------------------------------------------------ SGGX pyramid (lod.glsl)

  // Level shapes [w, h] of the field, ceil-halved down to 1 x 1 (pilefit.lod.level_shapes).
  function lodShapes() {
    const out = [[FW, FH]];
    while (out[out.length - 1][0] > 1 || out[out.length - 1][1] > 1) {
      const [w, h] = out[out.length - 1];
      out.push([Math.ceil(w / 2), Math.ceil(h / 2)]);
    }
    return out;
  }

  // Everything the pyramid is built from: the field, the states shown and the edits.
  function lodKey() {
    return [fieldVersion, FW, FH, ui.kdTint, ui.ksTint, ui.smoothness, ui.anisotropy].join("|");
  }

  function setLodUniforms(p) {
    const shapes = lodShapes();
    gl.uniform1i(p.u("uLevels"), shapes.length);
    gl.uniform1iv(p.u("uLevelRow"), new Int32Array(16).map((_, i) => (i < lodRows.length ? lodRows[i] : 0)));
    gl.uniform2iv(p.u("uLevelSize"), new Int32Array(32).map((_, i) => (i < 2 * shapes.length ? shapes[i >> 1][i & 1] : 1)));
  }

  // The atlas on units 5-8 (null: unbound, while the atlas itself is drawn into).
  function bindLod(atlas) {
    for (let i = 0; i < 4; ++i) {
      gl.activeTexture(gl.TEXTURE5 + i);
      gl.bindTexture(gl.TEXTURE_2D, atlas ? atlas.texs[i] : null);
    }
  }

  // Builds the pyramid of the field as it is now: level 0 from the blended, edited field (MOMENTS),
  // then each level from the one below (DOWN, into the scratch target, copied into the atlas).
  function buildPyramid() {
    const shapes = lodShapes();
    if (shapes.length > 16) fail("field too large for the pyramid");
    lodRows = [];
    let rows = 0;
    for (const [, h] of shapes) { lodRows.push(rows); rows += h; }
    if (!lodAtlas || lodAtlas.w !== FW || lodAtlas.h !== rows) {
      if (lodAtlas) { gl.deleteFramebuffer(lodAtlas); lodAtlas.texs.forEach((t) => gl.deleteTexture(t)); }
      if (lodScratch) { gl.deleteFramebuffer(lodScratch); lodScratch.texs.forEach((t) => gl.deleteTexture(t)); }
      lodAtlas = makeFbo(FW, rows, 4, false);
      const [sw, sh] = shapes[Math.min(1, shapes.length - 1)];  // level 1, the largest one built from another
      lodScratch = makeFbo(sw, sh, 4, false);
    }
    bindLod(null);
    gl.bindFramebuffer(gl.FRAMEBUFFER, lodAtlas);
    setMaterial(progs.lodMoments, FW, FH);
    setLodUniforms(progs.lodMoments);
    gl.bindVertexArray(triVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);  // level 0: rows [0, FH) of the atlas
    const p = progs.lodDown;
    for (let l = 1; l < shapes.length; ++l) {
      const [w, h] = shapes[l];
      gl.bindFramebuffer(gl.FRAMEBUFFER, lodScratch);
      setMaterial(p, w, h);
      setLodUniforms(p);
      bindLod(lodAtlas);
      gl.uniform1i(p.u("uLevel"), l);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
      // copy the level into its atlas rows, one target at a time
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, lodScratch);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, lodAtlas);
      for (let i = 0; i < 4; ++i) {
        gl.readBuffer(gl.COLOR_ATTACHMENT0 + i);
        gl.drawBuffers([0, 1, 2, 3].map((k) => (k === i ? gl.COLOR_ATTACHMENT0 + i : gl.NONE)));
        gl.blitFramebuffer(0, 0, w, h, 0, lodRows[l], w, lodRows[l] + h, gl.COLOR_BUFFER_BIT, gl.NEAREST);
      }
      gl.drawBuffers([0, 1, 2, 3].map((k) => gl.COLOR_ATTACHMENT0 + k));
      gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
    }
    gl.bindVertexArray(null);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    lodBuiltFor = lodKey();
  }

  // The pyramid of the field as it is now: rebuilt only when what it is built from changed.
  function ensurePyramid() { if (lodBuiltFor !== lodKey()) buildPyramid(); }

  // The scene in linear radiance (+ chart) into fboScene.
  function drawScene() {
    ensureCanvasTargets();
    const obj = objects[ui.object];
    const p = obj.kind === "sphere" ? progs.sphere : progs.mesh;
    const filtered = ui.filter === "trilinear";
    if (filtered) ensurePyramid();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboScene);
    setMaterial(p, fboScene.w, fboScene.h);
    gl.uniform1i(p.u("uFilter"), filtered ? 1 : 0);
    const wrap = obj.wrap || [false, false];
    gl.uniform2i(p.u("uWrap"), wrap[0] ? 1 : 0, wrap[1] ? 1 : 0);
    if (filtered) { setLodUniforms(p); bindLod(lodAtlas); }
    gl.clearBufferfv(gl.COLOR, 0, [0, 0, 0, 0]);
    gl.clearBufferfv(gl.COLOR, 1, [0, 0, 0, 0]);
    gl.clearBufferfv(gl.DEPTH, 0, [1]);
    const cam = camera();
    gl.uniformMatrix4fv(p.u("uViewProj"), false, cam.vp);
    gl.uniformMatrix4fv(p.u("uInvViewProj"), false, cam.inv);
    gl.uniform3fv(p.u("uCamPos"), cam.eye);
    gl.uniform3fv(p.u("uCamBack"), cam.back);
    gl.uniform1i(p.u("uOrtho"), ui.cam.ortho ? 1 : 0);
    gl.uniform3fv(p.u("uLight"), dir(ui.light[0], ui.light[1]));
    gl.uniform1f(p.u("uLightE"), ui.lightE);
    const sky = manifest.sky, n = ui.sky > 0 ? sky.dirs.length : 0;
    gl.uniform1i(p.u("uSkyCount"), n);
    if (n) {
      gl.uniform3fv(p.u("uSkyDir"), sky.flatDirs);
      gl.uniform3fv(p.u("uSkyW"), sky.flatWeights);
      gl.uniform1f(p.u("uSkyScale"), ui.sky);
    }
    gl.enable(gl.DEPTH_TEST);
    if (obj.kind === "sphere") {
      gl.bindVertexArray(triVao);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
    } else {
      gl.bindVertexArray(obj.vao);
      gl.drawElements(gl.TRIANGLES, obj.count, gl.UNSIGNED_INT, 0);
    }
    gl.disable(gl.DEPTH_TEST);
    gl.bindVertexArray(null);
  }

  // Automatic exposure: log-average luminance of the object's pixels -> KEY.
  function meter() {
    const p = progs.reduce;
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboReduce);
    gl.useProgram(p);
    gl.viewport(0, 0, METER, METER);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, texScene); gl.uniform1i(p.u("uScene"), 0);
    gl.uniform2i(p.u("uBlock"), Math.ceil(fboScene.w / METER), Math.ceil(fboScene.h / METER));
    gl.bindVertexArray(triVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const buf = new Float32Array(METER * METER * 4);
    gl.readPixels(0, 0, METER, METER, gl.RGBA, gl.FLOAT, buf);
    let slog = 0, scov = 0, smax = 0;
    for (let i = 0; i < METER * METER; ++i) { slog += buf[4 * i]; scov += buf[4 * i + 1]; smax = Math.max(smax, buf[4 * i + 2]); }
    if (scov > 0 && smax > 0) autoExposure = Math.max(-20, Math.min(20, Math.log2(KEY) - slog / scov));
    needMeter = false;
    meteredOn = [ui.initialState, ui.blend];
    exposureLabel();
  }

  function exposure() { return ui.exposureAuto ? autoExposure + ui.exposureComp : ui.exposure; }

  // What the exposure does now, in words (the panel line next to the checkboxes, the HUD, info()).
  function exposureMode() {
    if (!ui.exposureAuto) return { mode: "fixed", text: "fixed at " + ui.exposure.toFixed(2) + " stops (manual)" };
    const name = (st) => manifest.states[st[0]] + (st[1] ? " + " + st[1].toFixed(2) : "");
    if (!ui.exposureHold) return { mode: "metered", text: "metered on every change: all states come out equally bright" };
    if (meteredOn && (meteredOn[0] !== ui.initialState || meteredOn[1] !== ui.blend))
      return { mode: "held", text: "held: metered on " + name(meteredOn) + "; states compare at one exposure" };
    return { mode: "metered", text: "metered on " + (meteredOn ? name(meteredOn) : "this view") + "; held when the state changes" };
  }
  function exposureLabel() {
    const e = document.getElementById("exposureMode");
    if (e) e.textContent = "exposure " + exposureMode().text;
  }

  function toneMap() {
    const p = progs.tone;
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.useProgram(p);
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, texScene); gl.uniform1i(p.u("uScene"), 0);
    gl.uniform2f(p.u("uViewport"), canvas.width, canvas.height);
    gl.uniform1i(p.u("uScale"), fboScene.w / canvas.width);
    gl.uniform1f(p.u("uExposure"), exposure());
    gl.uniform3fv(p.u("uBackground"), [0.16, 0.17, 0.19]);
    gl.bindVertexArray(triVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  const px1 = new Uint8Array(4);
  function frame() {
    const t0 = performance.now();
    drawScene();
    if (needMeter && ui.exposureAuto) meter();
    toneMap();
    exposureLabel();
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px1);  // wait for the GPU: honest frame times
    const dt = performance.now() - t0;
    frameTimes.push(dt);
    if (frameTimes.length > 20) frameTimes.shift();
    const mean = frameTimes.reduce((a, b) => a + b, 0) / frameTimes.length;
    api.frameMs = mean; api.fps = 1000 / mean;
    hud();
    return dt;
  }

  function hud() {
    if (!hudEl) return;
    hudEl.textContent = (api.fps ? api.fps.toFixed(1) + " fps (" + api.frameMs.toFixed(1) + " ms/frame)" : "") +
      "  exposure " + exposure().toFixed(2) + " (" + exposureMode().mode + ")" +
      "  field " + FW + "x" + FH + "  strokes " + api.strokes.length;
  }

  let pending = false;
  function requestDraw(remeter) {
    if (remeter) needMeter = true;
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; frame(); });
  }

  // Flat passes at field resolution, in the texture frame (tests against pilefit.render.render_flat).
  function drawFlat(prog, fbo, light, view) {
    ensureFlatTargets();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    setMaterial(prog, FW, FH);
    if (light) {
      gl.uniform3fv(prog.u("uLight"), dir(light[0], light[1]));
      gl.uniform3fv(prog.u("uView"), dir(view[0], view[1]));
      gl.uniform1f(prog.u("uExposure"), 0);
      gl.uniform1i(prog.u("uLinear"), 1);
    }
    gl.bindVertexArray(triVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  // readPixels gives the bottom row first; return rows top to bottom.
  function readTarget(attachment, comps, w, h) {
    gl.readBuffer(gl.COLOR_ATTACHMENT0 + attachment);
    const buf = new Float32Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, buf);
    const out = new Array(w * h * comps.length);
    for (let r = 0; r < h; ++r) {
      const src = (h - 1 - r) * w;
      for (let c = 0; c < w; ++c)
        for (let k = 0; k < comps.length; ++k) out[(r * w + c) * comps.length + k] = buf[(src + c) * 4 + comps[k]];
    }
    return out;
  }

  // ------------------------------------------------------------------ interaction

  // Chart point under a client position: field texel coordinates, or null (background).
  function pick(ev) {
    const rect = canvas.getBoundingClientRect();
    const k = fboScene.w / canvas.width;
    const x = Math.floor(((ev.clientX - rect.left) / rect.width) * fboScene.w);
    const y = Math.floor(((ev.clientY - rect.top) / rect.height) * fboScene.h);
    if (x < 0 || y < 0 || x >= fboScene.w || y >= fboScene.h || !(k > 0)) return null;
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboScene);
    gl.readBuffer(gl.COLOR_ATTACHMENT1);
    const b = new Float32Array(4);
    gl.readPixels(x, fboScene.h - 1 - y, 1, 1, gl.RGBA, gl.FLOAT, b);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    if (!(b[2] > 0.5)) return null;
    return [b[0] * FW - 0.5, b[1] * FH - 0.5];
  }

  let drag = null;  // {mode: "brush" | "orbit", ...}
  function startStroke(p, group) {
    const s = { points: [p], radius: ui.radius, strength: ui.strength, target: ui.target, group };
    api.strokes.push(s);
    return s;
  }
  function onDown(ev) {
    canvas.setPointerCapture && ev.pointerId !== undefined && canvas.setPointerCapture(ev.pointerId);
    const orbit = ev.button === 2 || ev.button === 1 || ev.shiftKey || document.getElementById("mode").value === "orbit";
    if (orbit) { drag = { mode: "orbit", x: ev.clientX, y: ev.clientY, az: ui.cam.az, el: ui.cam.el }; return; }
    const p = pick(ev);
    const group = ++groupCounter;
    redoStack = [];
    drag = { mode: "brush", group, stroke: p ? startStroke(p, group) : null };
  }
  function onMove(ev) {
    if (!drag) return;
    if (drag.mode === "orbit") {
      ui.cam.az = drag.az - (ev.clientX - drag.x) * 0.4;
      ui.cam.el = Math.max(-89, Math.min(89, drag.el + (ev.clientY - drag.y) * 0.4));
      syncCameraControls();
      requestDraw(true);
      return;
    }
    const p = pick(ev);
    if (!p) { drag.stroke = null; return; }  // left the object: the next hit starts a new stroke
    const s = drag.stroke;
    if (!s) { drag.stroke = startStroke(p, drag.group); return; }
    const q = s.points[s.points.length - 1];
    const wrap = objects[ui.object].wrap || [false, false];
    if ((wrap[0] && Math.abs(p[0] - q[0]) > FW / 2) || (wrap[1] && Math.abs(p[1] - q[1]) > FH / 2)) {
      drag.stroke = startStroke(p, drag.group);  // crossed the chart's seam: split the stroke
      return;
    }
    s.points.push(p);
    const rows = applySegment(q[0], q[1], p[0], p[1], s.radius, s.strength, s.target);
    if (rows) { uploadRows(rows); requestDraw(false); }
  }
  function onUp() {
    if (drag && drag.mode === "brush") {
      api.strokes = api.strokes.filter((s) => s.points.length > 1 || s.group !== drag.group);  // drop bare clicks
      hud();
    }
    const was = drag;
    drag = null;
    if (was && ui.ssDrag < ui.ss) requestDraw(false);  // refine: full supersampling again
  }
  function onWheel(ev) {
    ev.preventDefault();
    ui.cam.dist = Math.max(1.2, Math.min(30, ui.cam.dist * Math.exp(ev.deltaY * 0.001)));
    ui.cam.orthoHalf = Math.max(0.2, Math.min(10, ui.cam.orthoHalf * Math.exp(ev.deltaY * 0.001)));
    requestDraw(true);
  }

  function hexToRgb(h) { return [1, 3, 5].map((i) => parseInt(h.substr(i, 2), 16) / 255); }
  function rgbToHex(c) { return "#" + c.map((v) => Math.round(Math.max(0, Math.min(1, v)) * 255).toString(16).padStart(2, "0")).join(""); }
  const el = (id) => document.getElementById(id);
  function show(id) { const o = el(id).nextElementSibling; if (o && o.tagName === "OUTPUT") o.textContent = el(id).value; }
  function setControl(id, v) { el(id).value = v; show(id); }
  function syncCameraControls() { setControl("camAz", ((ui.cam.az % 360) + 360) % 360); setControl("camEl", ui.cam.el); }
  function syncEditControls() {
    setControl("kdTint", rgbToHex(ui.kdTint)); setControl("ksTint", rgbToHex(ui.ksTint));
    setControl("smoothness", ui.smoothness); setControl("anisotropy", ui.anisotropy);
  }

  function bindControls() {
    const sliders = {
      lightTheta: [(v) => (ui.light[0] = v), true], lightPhi: [(v) => (ui.light[1] = v), true],
      lightE: [(v) => (ui.lightE = v), true], sky: [(v) => (ui.sky = v), true],
      camAz: [(v) => (ui.cam.az = v), true], camEl: [(v) => (ui.cam.el = v), true],
      exposureComp: [(v) => (ui.exposureComp = v), false],
      radius: [(v) => (ui.radius = v), false], strength: [(v) => (ui.strength = v), false],
      smoothness: [(v) => (ui.smoothness = v), true], anisotropy: [(v) => (ui.anisotropy = v), true],
    };
    for (const [id, [set, remeter]] of Object.entries(sliders)) {
      const f = (init) => { set(parseFloat(el(id).value)); show(id); if (!init) requestDraw(remeter); };
      el(id).addEventListener("input", () => f(false)); f(true);
    }
    for (const id of ["kdTint", "ksTint"]) {
      const f = (init) => { ui[id] = hexToRgb(el(id).value); show(id); if (!init) requestDraw(true); };
      el(id).addEventListener("input", () => f(false)); f(true);
    }
    el("autoExposure").addEventListener("change", () => {
      if (!el("autoExposure").checked) { ui.exposure = exposure(); ui.exposureComp = 0; setControl("exposureComp", 0); }
      ui.exposureAuto = el("autoExposure").checked; requestDraw(true);
    });
    el("holdExposure").addEventListener("change", () => { ui.exposureHold = el("holdExposure").checked; requestDraw(!ui.exposureHold); });
    el("meterNow").addEventListener("click", () => api.meter());
    el("object").addEventListener("change", () => api.setObject(el("object").value));
    el("ss").value = ui.ss;
    el("filter").value = ui.filter;
    el("filter").addEventListener("change", () => api.setFilter(el("filter").value));
    el("ss").addEventListener("change", () => api.setSupersampling(parseInt(el("ss").value, 10), 1));
    el("tpc").addEventListener("change", () => { api.setObject(ui.object, { tpc: parseFloat(el("tpc").value) }); });
    el("tpc").addEventListener("input", () => show("tpc"));
    const st = el("state");
    const tg = el("target");
    manifest.states.forEach((s, i) => {
      if (!manifest.measured.includes(s)) return;  // only the states the folder holds
      const o = document.createElement("option"); o.value = i; o.textContent = i + " " + s; st.appendChild(o);
      const t = document.createElement("option"); t.value = i; t.textContent = "state " + i + " " + s; tg.appendChild(t);
    });
    tg.addEventListener("change", () => { ui.target = parseInt(tg.value, 10); });
    const applyState = () => { api.reset(parseInt(st.value, 10), parseFloat(el("blend").value)); };
    st.addEventListener("change", applyState);
    el("blend").addEventListener("input", () => { show("blend"); applyState(); });
    show("blend");
    el("reset").addEventListener("click", applyState);
    el("undo").addEventListener("click", () => api.undo());
    el("redo").addEventListener("click", () => api.redo());
    el("export").addEventListener("click", () => {
      let doc;
      try { doc = api.exportStrokes(); } catch (e) { say(String(e.message || e), true); return; }
      const blob = new Blob([JSON.stringify(doc, null, 1)], { type: "application/json" });
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob); a.download = "strokes.json"; a.click();
      say("exported " + doc.strokes.length + " strokes (field " + FW + "x" + FH + " texels, texture repeated " +
          doc.field.repeats.map((r) => +r.toFixed(3)).join("x") + ")");
    });
    el("import").addEventListener("change", async () => {
      const f = el("import").files[0];
      if (!f) return;
      try { api.importStrokes(JSON.parse(await f.text())); say(f.name + ": " + api.strokes.length + " strokes"); }
      catch (e) { say(f.name + ": " + (e.message || e), true); }
      el("import").value = "";
    });
    window.addEventListener("keydown", (ev) => {
      if (!(ev.ctrlKey || ev.metaKey)) return;
      if (ev.key === "z" && !ev.shiftKey) { api.undo(); ev.preventDefault(); }
      else if (ev.key === "y" || (ev.key === "Z" && ev.shiftKey) || (ev.key === "z" && ev.shiftKey)) { api.redo(); ev.preventDefault(); }
    });
    canvas.addEventListener("pointerdown", onDown);
    canvas.addEventListener("pointermove", onMove);
    canvas.addEventListener("contextmenu", (ev) => ev.preventDefault());
    canvas.addEventListener("wheel", onWheel, { passive: false });
    window.addEventListener("pointerup", onUp);
  }

  // ------------------------------------------------------------------ hooks (window.pilefit)

  // Fabric brushed uniformly toward state k, blended the fraction `blend` toward state k + 1.
  api.reset = function (state, blend) {
    ui.initialState = stateIndex(state === undefined ? DEFAULT_STATE : state);
    ui.blend = blend === undefined ? 0 : Math.max(0, Math.min(1, +blend));
    if (el("state")) { el("state").value = ui.initialState; setControl("blend", ui.blend); }
    api.strokes = []; redoStack = [];
    rebuildField();
    requestDraw(!ui.exposureHold || !meteredOn);  // comparing states: the exposure holds (unless unticked)
  };
  // A stroke document (format of pilefit.brush): the same field as `pilefit brush`.
  api.importStrokes = function (doc) {
    const d = validateDoc(doc);
    ui.initialState = d.initial; ui.blend = 0;
    if (el("state")) { el("state").value = d.initial; setControl("blend", 0); }
    const group = ++groupCounter;
    api.strokes = d.strokes.map((s) => Object.assign(s, { group }));
    redoStack = [];
    ui.radius = d.radius; ui.strength = d.strength;
    setControl("radius", d.radius); setControl("strength", d.strength);
    ui.kdTint = d.edit.kdTint; ui.ksTint = d.edit.ksTint; ui.smoothness = d.edit.smoothness; ui.anisotropy = d.edit.anisotropy;
    syncEditControls();
    rebuildField();  // like brushing, importing strokes keeps the exposure (no re-metering)
  };
  api.replay = api.importStrokes;
  api.setEdit = function (e) {
    ui.kdTint = e.kd_tint || [1, 1, 1]; ui.ksTint = e.ks_tint || [1, 1, 1];
    ui.smoothness = e.smoothness === undefined ? 1 : e.smoothness;
    ui.anisotropy = e.anisotropy === undefined ? 1 : e.anisotropy;
    syncEditControls();
    requestDraw(true);
  };
  api.exportStrokes = function () {
    if (ui.blend !== 0) throw new Error("the stroke format has no blended initial state: set blend to 0 to export");
    return { initial_state: manifest.states[ui.initialState], radius: ui.radius, strength: ui.strength,
             strokes: api.strokes.map((s) => Object.assign({ points: s.points, radius: s.radius, strength: s.strength },
                                                           s.target >= 0 ? { target: manifest.states[s.target] } : {})),
             edit: { kd_tint: ui.kdTint, ks_tint: ui.ksTint, smoothness: ui.smoothness, anisotropy: ui.anisotropy },
             // the stroke coordinates' extent and the texture repeats across it (pilefit brush wraps them)
             field: { size: [FW, FH], repeats: [FW / W, FH / H] } };
  };
  api.undo = function () {
    if (!api.strokes.length) return false;
    const g = api.strokes[api.strokes.length - 1].group;
    redoStack.push(api.strokes.filter((s) => s.group === g));
    api.strokes = api.strokes.filter((s) => s.group !== g);
    rebuildField();
    return true;
  };
  api.redo = function () {
    if (!redoStack.length) return false;
    api.strokes = api.strokes.concat(redoStack.pop());
    rebuildField();
    return true;
  };
  // Object and field: name in manifest.objects; opts.tpc texels per cm, opts.repeats [ru, rv] (texture repeats).
  api.setObject = function (name, opts) {
    if (!(name in objects)) throw new Error("unknown object " + name + "; have " + Object.keys(objects).join(", "));
    opts = opts || {};
    const same = name === ui.object;
    ui.object = name;
    if (opts.tpc !== undefined) { ui.tpc = opts.tpc; setControl("tpc", opts.tpc); }
    if (opts.repeats !== undefined) ui.repeats = opts.repeats;
    el("object").value = name;
    setField(false, same);
    if (!same) say(name + ": field " + FW + "x" + FH + " texels (strokes cleared)");
    requestDraw(true);
  };
  api.setLight = (t, p, E) => { ui.light = [t, p]; if (E !== undefined) ui.lightE = E; setControl("lightTheta", t); setControl("lightPhi", p); requestDraw(true); };
  api.setView = (t, p) => { ui.cam.el = 90 - t; ui.cam.az = p; syncCameraControls(); requestDraw(true); };
  api.setCamera = (c) => { Object.assign(ui.cam, c); syncCameraControls(); requestDraw(true); };
  api.setSupersampling = (ss, ssDrag) => {  // shading samples per pixel and axis, idle / while dragging
    if (!([1, 2, 3, 4].includes(ss) && [1, 2, 3, 4].includes(ssDrag === undefined ? 1 : ssDrag))) throw new Error("supersampling: 1-4");
    ui.ss = ss; ui.ssDrag = ssDrag === undefined ? Math.min(ss, ui.ssDrag) : ssDrag;
    if (el("ss")) el("ss").value = ss;
    requestDraw(true);
  };
  // Texture filter of the scene: "trilinear" (the SGGX pyramid, the default) or "nearest" (the field texel).
  api.setFilter = (f) => {
    if (!(f === "trilinear" || f === "nearest")) throw new Error("filter: trilinear or nearest, got " + JSON.stringify(f));
    ui.filter = f;
    if (el("filter")) el("filter").value = f;
    requestDraw(false);
  };
  // Level l of the pyramid as it is now (built first if stale): per texel the footprint sums of
  // lod.glsl's four targets, rows from row 0: {width, height, data: [w * h * 16]} (target-major per texel).
  api.readPyramid = function (l) {
    ensurePyramid();
    const shapes = lodShapes();
    if (!(Number.isInteger(l) && l >= 0 && l < shapes.length)) throw new Error("level 0-" + (shapes.length - 1));
    const [w, h] = shapes[l];
    gl.bindFramebuffer(gl.FRAMEBUFFER, lodAtlas);
    const out = new Array(w * h * 16);
    const buf = new Float32Array(w * h * 4);
    for (let i = 0; i < 4; ++i) {
      gl.readBuffer(gl.COLOR_ATTACHMENT0 + i);
      gl.readPixels(0, lodRows[l], w, h, gl.RGBA, gl.FLOAT, buf);
      for (let t = 0; t < w * h; ++t) for (let c = 0; c < 4; ++c) out[t * 16 + 4 * i + c] = buf[4 * t + c];
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return { width: w, height: h, data: out };
  };
  api.setBrush = (radius, strength) => {
    const r = +radius, st = strength === undefined ? ui.strength : +strength;
    if (!(r > 0 && st >= 0 && st <= 1)) throw new Error("brush: radius > 0, strength in [0, 1]");
    ui.radius = r; ui.strength = st; setControl("radius", r); setControl("strength", st);
  };
  // Strokes turn the fibres toward this state (a name or index of a measured state), or null: their direction.
  api.setTarget = (t) => {
    ui.target = t === null || t === undefined || t === -1 ? -1 : stateIndex(t);
    el("target").value = ui.target;
  };
  api.meter = () => { needMeter = true; requestDraw(false); };  // meter the exposure on what is shown now
  api.setHold = (h) => { ui.exposureHold = !!h; el("holdExposure").checked = ui.exposureHold; requestDraw(!h); };
  api.setSky = (s) => { ui.sky = s; setControl("sky", s); requestDraw(true); };
  // {auto: bool, comp: stops} or {auto: false, value: stops}
  api.setExposure = (e) => {
    if (typeof e === "number") e = { auto: false, value: e };
    ui.exposureAuto = !!e.auto; el("autoExposure").checked = ui.exposureAuto;
    if (e.comp !== undefined) { ui.exposureComp = e.comp; setControl("exposureComp", e.comp); }
    if (e.value !== undefined) ui.exposure = e.value;
    requestDraw(true);
  };
  api.setStretch = function (arr) {  // (FH, FW, 2) row-major, as pilefit.brush's stretch field
    if (arr.length !== FW * FH * 2) throw new Error("stretch must have FW*FH*2 values");
    V = Float64Array.from(arr); uploadRows([0, FH - 1]); requestDraw(false);
  };
  api.draw = (remeter) => { if (remeter) needMeter = true; return frame(); };  // one frame now; returns ms
  // Blended + edited parameters of every field texel as the shaders see them, and the stretch field.
  api.readState = function () {
    ensureFlatTargets();
    drawFlat(progs.params, fboParams, null, null);
    const st = { width: FW, height: FH, stretch: Array.from(V),
                 kd: readTarget(0, [0, 1, 2], FW, FH), sigma_x: readTarget(0, [3], FW, FH),
                 ks: readTarget(1, [0, 1, 2], FW, FH), sigma_y: readTarget(1, [3], FW, FH),
                 basis: readTarget(2, [0, 1, 2, 3], FW, FH),
                 masking: readTarget(3, [0], FW, FH), multiscatter: readTarget(3, [1], FW, FH),
                 lobe2: readTarget(3, [2], FW, FH), valid: readTarget(3, [3], FW, FH) };
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return st;
  };
  // Linear radiance f cos_i of the flat field (row 0 first), light / view [theta, phi] in the texture frame.
  api.renderLinear = function (light, view) {
    ensureFlatTargets();
    drawFlat(progs.flat, fboLinear, light, view);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboLinear);
    const out = readTarget(0, [0, 1, 2], FW, FH);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return out;
  };
  // The 3-D scene as drawn: linear radiance (rgb) and chart (s, t, hit, material texel), rows top first.
  api.readScene = function () {
    drawScene();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fboScene);
    const w = fboScene.w, h = fboScene.h;
    const out = { width: w, height: h, radiance: readTarget(0, [0, 1, 2], w, h), chart: readTarget(1, [0, 1, 2, 3], w, h),
                  exposure: exposure() };
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return out;
  };
  // The canvas as displayed: 8-bit RGB, rows top first (gl.readPixels of the drawing buffer).
  api.readCanvas = function () {
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    const w = canvas.width, h = canvas.height, buf = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, buf);
    const out = new Array(w * h * 3);
    for (let r = 0; r < h; ++r)
      for (let c = 0; c < w; ++c)
        for (let k = 0; k < 3; ++k) out[(r * w + c) * 3 + k] = buf[((h - 1 - r) * w + c) * 4 + k];
    return { width: w, height: h, rgb: out };
  };
  // Frames per second while brushing: per frame one stroke segment (a circle on the field,
  // radius `radius` texels), its upload, the full frame (scene, tone mapping) and a 1-pixel readback.
  api.benchmark = function (frames, opts) {
    opts = opts || {};
    frames = Math.max(1, Math.min(frames | 0, 10000));
    const radius = opts.radius || ui.radius;
    const saved = V.slice();
    const t0 = performance.now();
    for (let f = 0; f < frames; ++f) {
      const a = (2 * Math.PI * f) / frames, b = (2 * Math.PI * (f + 1)) / frames;
      const cx = FW / 2, cy = FH / 2, rr = Math.min(FW, FH) / 3;
      uploadRows(applySegment(cx + rr * Math.cos(a), cy + rr * Math.sin(a), cx + rr * Math.cos(b), cy + rr * Math.sin(b), radius, 1));
      frame();
    }
    const dt = (performance.now() - t0) / 1000;
    V = saved; uploadRows([0, FH - 1]); requestDraw(false);
    return { frames, seconds: dt, fps: frames / dt, canvas: [canvas.width, canvas.height], field: [FW, FH],
             texture: [W, H], object: ui.object };
  };
  api.info = () => ({ width: W, height: H, field: [FW, FH], canvas: [canvas.width, canvas.height], object: ui.object,
                      objects: Object.keys(objects), exposure: exposure(), autoExposure: ui.exposureAuto,
                      exposureHold: ui.exposureHold, exposureMode: exposureMode(), filter: ui.filter, measured: manifest.measured.slice(),
                      target: ui.target,
                      light: ui.light, camera: Object.assign({}, ui.cam), sky: ui.sky, initialState: ui.initialState,
                      blend: ui.blend, terms: !!manifest.terms, supersampling: [ui.ss, ui.ssDrag],
                      renderer: gl.getParameter(gl.RENDERER) });

  // ------------------------------------------------------------------ start

  // The canvas fills the window beside the panel (which keeps its width and scrolls if too tall).
  function fitCanvas() {
    const stage = document.getElementById("stage");
    const w = Math.max(160, Math.min(4096, Math.floor(stage.clientWidth)));
    const h = Math.max(120, Math.min(4096, Math.floor(stage.clientHeight)));
    if (canvas.width === w && canvas.height === h && canvas.style.width === w + "px") return false;
    canvas.width = w; canvas.height = h;
    canvas.style.width = w + "px"; canvas.style.height = h + "px";
    return true;
  }
  window.addEventListener("resize", () => { if (!fixedCanvas && gl && fitCanvas()) requestDraw(true); });

  async function start() {
    const q = new URLSearchParams(location.search);
    if (q.get("canvas")) { const n = parseInt(q.get("canvas"), 10); canvas.width = n; canvas.height = n; }
    if (q.get("w")) canvas.width = parseInt(q.get("w"), 10);
    if (q.get("h")) canvas.height = parseInt(q.get("h"), 10);
    fixedCanvas = !!(q.get("canvas") || q.get("w") || q.get("h"));
    if (fixedCanvas) { canvas.style.width = canvas.width + "px"; canvas.style.height = canvas.height + "px"; }
    else fitCanvas();
    gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
    if (!gl) fail("WebGL2 is not available");
    if (!gl.getExtension("EXT_color_buffer_float")) fail("EXT_color_buffer_float is not available");
    const get = async (u, kind) => { const r = await fetch(u); if (!r.ok) fail(u + ": HTTP " + r.status); return r[kind](); };
    const [man, bin, common, renderMain, paramsMain, sceneSrc, postSrc, lodSrc, validBin] = await Promise.all([
      get("api/manifest.json", "json"), get("api/states.bin", "arrayBuffer"),
      get("common.glsl", "text"), get("render.glsl", "text"), get("params.glsl", "text"),
      get("scene.glsl", "text"), get("post.glsl", "text"), get("lod.glsl", "text"), get("api/valid.bin", "arrayBuffer")]);
    manifest = man; W = man.width; H = man.height;
    manifest.measured = Array.isArray(man.measured) ? man.measured : man.states.slice();
    manifest.maxField = man.maxField || 2048;
    manifest.sky.flatDirs = new Float32Array(man.sky.dirs.flat());
    manifest.sky.flatWeights = new Float32Array(man.sky.weights.flat());
    if (man.sky.dirs.length > 64) fail("sky has more than 64 samples");
    const all = new Float32Array(bin);
    if (all.length !== 3 * NSTATES * H * W * 4) fail("states.bin has the wrong size");
    const plane = NSTATES * H * W * 4;
    texA = floatTexArray(all.subarray(0, plane));
    texB = floatTexArray(all.subarray(plane, 2 * plane));
    texC = floatTexArray(all.subarray(2 * plane, 3 * plane));
    // validity (1 valid, 0 invalid) per state texel: the texture filter leaves invalid texels out
    const valid = new Uint8Array(validBin);
    if (valid.length !== NSTATES * H * W) fail("valid.bin has the wrong size");
    texV = texArray(valid.map((x) => (x ? 255 : 0)), gl.R8, gl.RED, gl.UNSIGNED_BYTE);
    // light-transport terms (masking s, multiscatter m, lobe2 w), only where the textures have
    // them; else a 1-texel placeholder the shaders never read (uTerms = 0: plain eq. 5)
    manifest.terms = !!man.terms;
    if (manifest.terms) {
      for (const k of ["maskingMu0", "multiscatterMax", "lobe2Exponent"])
        if (!Number.isFinite(man[k])) fail("manifest lacks " + k + " (a server of another version?)");
      const tm = new Float32Array(await get("api/terms.bin", "arrayBuffer"));
      if (tm.length !== NSTATES * H * W * 3) fail("terms.bin has the wrong size");
      texD = floatTexArray(tm, true);
    } else {
      texD = floatTexArray(new Float32Array(3), true, 1, 1, 1);
    }
    const attribs = ["aPos", "aNrm", "aTan", "aST"];
    progs.mesh = link("#version 300 es\n#define VERTEX\n" + sceneSrc, FS_HEAD + common + "\n" + lodSrc + "\n" + sceneSrc, attribs);
    progs.sphere = link("#version 300 es\n#define VERTEX\n#define SPHERE\n" + sceneSrc,
                        FS_HEAD + "#define SPHERE\n" + common + "\n" + lodSrc + "\n" + sceneSrc);
    progs.lodMoments = link(VS_TRI, FS_HEAD + "#define MOMENTS\n" + common + "\n" + lodSrc);
    progs.lodDown = link(VS_TRI, FS_HEAD + "#define DOWN\n" + common + "\n" + lodSrc);
    progs.tone = link(VS_TRI, FS_HEAD + postSrc);
    progs.reduce = link(VS_TRI, FS_HEAD + "#define REDUCE\n" + postSrc);
    progs.flat = link(VS_TRI, FS_HEAD + common + "\n" + renderMain);
    progs.params = link(VS_TRI, FS_HEAD + common + "\n" + paramsMain);
    triVao = gl.createVertexArray();
    fboReduce = makeFbo(METER, METER, 1, false);
    for (const [name, info] of Object.entries(man.objects)) {
      objects[name] = Object.assign({}, info);
      if (info.kind === "sphere") { objects[name].wrap = [true, false]; continue; }
      const buf = await get("api/mesh/" + name + ".bin", "arrayBuffer");
      Object.assign(objects[name], uploadMesh(name, info, buf));
    }
    const sel = el("object");
    for (const name of Object.keys(objects)) {
      const o = document.createElement("option"); o.value = name; o.textContent = objects[name].name ? name + " (" + objects[name].name + ")" : name;
      sel.appendChild(o);
    }
    if (q.get("filter")) ui.filter = q.get("filter") === "nearest" ? "nearest" : "trilinear";
    if (q.get("ss")) ui.ss = Math.max(1, Math.min(4, parseInt(q.get("ss"), 10) || 1));
    if (q.get("object")) ui.object = q.get("object");
    if (q.get("tpc")) ui.tpc = parseFloat(q.get("tpc"));
    if (q.get("repeats")) { const r = q.get("repeats").split(",").map(parseFloat); ui.repeats = [r[0], r.length > 1 ? r[1] : r[0]]; }
    if (!(ui.object in objects)) fail("unknown object " + ui.object);
    sel.value = ui.object; setControl("tpc", ui.tpc);
    ui.radius = BRUSH_RADIUS;
    setControl("radius", BRUSH_RADIUS);
    bindControls();
    syncCameraControls();
    setField(false, false);
    api.reset(manifest.measured.includes(manifest.states[DEFAULT_STATE]) ? DEFAULT_STATE : manifest.measured[0]);
    frame();
    const nm = manifest.measured.length;
    const bad = Object.entries(man.invalid || {}).filter(([, n]) => n > 0);
    say(W + "x" + H + " texels, " + (nm === NSTATES ? NSTATES + " states" : nm + " of " + NSTATES + " states (" +
        manifest.measured.join(", ") + "; the others blended from them)") + " on the " + ui.object +
        (bad.length ? "; invalid texels " + bad.map(([k, n]) => k + " " + n).join(", ") + " (left out of the filter)" : "") +
        "; drag to brush, right-drag or shift-drag to orbit");
    api.ready = true;
  }
  start().catch((e) => { if (!api.error) { api.error = String(e); say("error: " + e, true); } });
})();
