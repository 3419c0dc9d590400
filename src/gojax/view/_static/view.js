// gojax view: plays the scenes that gojax computed in Python (src/gojax/view/_scene.py).
// The page computes no kinematics: every position is read from the embedded arrays (metres,
// laboratory frame), every angle is gojax's (degrees). window.gojaxView is the API the tests drive.
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("gojax-data").textContent);

  // ------------------------------------------------------------------ data
  const TYPES = { f4: Float32Array, f8: Float64Array, i1: Int8Array };
  function decode(a) {
    const bin = atob(a.data);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return { shape: a.shape, data: new TYPES[a.dtype](bytes.buffer) };
  }
  const SCENES = DATA.scenes.map((s) => {
    const arrays = {};
    for (const k in s.arrays) arrays[k] = decode(s.arrays[k]);
    return { meta: s.meta, a: arrays };
  });
  const OVERLAY = !!DATA.overlay && SCENES.length > 1;
  const A = SCENES[0];
  const F = A.a.time.shape[0];
  const RATE = A.meta.rate;

  // ------------------------------------------------------------------ colours (sRGB hex)
  const C = {
    measured: 0x1f77b4, model: 0xff7f0e, modelB: 0xe377c2, residual: 0x7f7f7f, unmatched: 0xb0b0b0,
    segment: 0x404040, u: 0x8c564b, w: 0x17becf, X: 0xe41a1c, Y: 0x4daf4a, Z: 0x377eb8,
    joint: 0x000000, e1: 0x984ea3, e2: 0xa6761d, e3: 0x666666, sphere: 0x8c6d31, plane: 0xbcbd22,
    ligShort: 0x2166ac, ligZero: 0xbababa, ligLong: 0xb2182b,
  };
  const RESULT_COLOURS = { 1: "#d62728", 2: "#7b0000", 3: "#9e9e9e", 4: "#ff9900" };
  const LIGAMENT_SCALE_MM = 2.0;
  const AXIS = { u: 0.1, w: 0.1, frame: 0.08, jcs: 0.12, plane: 0.05 };
  const LAYERS = [
    ["measured", "measured markers", C.measured],
    ["model", "model markers", C.model],
    ["residuals", "marker residuals", C.residual],
    ["unmatched", "markers not in the model", C.unmatched],
    ["segments", "natural coordinates (rP, rD, u, w)", C.segment],
    ["frames", "anatomical frames (X Y Z)", C.X],
    ["joints", "joint centres", C.joint],
    ["jcs", "JCS axes (e1 e2 e3)", C.e1],
    ["ligaments", "ligaments", C.ligLong],
    ["contacts", "contact spheres and planes", C.sphere],
    ["grid", "floor grid", 0xcccccc],
  ];

  function colour3(hex) {
    const c = new THREE.Color(hex);
    return [c.r, c.g, c.b];
  }
  function mix(a, b, t) {
    return [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t];
  }
  const LIG = [colour3(C.ligShort), colour3(C.ligZero), colour3(C.ligLong)];
  function ligamentColour(err) {
    if (!Number.isFinite(err)) return LIG[1];
    const t = Math.max(-1, Math.min(1, err / LIGAMENT_SCALE_MM));
    return t < 0 ? mix(LIG[1], LIG[0], -t) : mix(LIG[1], LIG[2], t);
  }

  // ------------------------------------------------------------------ layers
  const finite3 = (d, o) => Number.isFinite(d[o]) && Number.isFinite(d[o + 1]) && Number.isFinite(d[o + 2]);
  const BIG = new THREE.Sphere(new THREE.Vector3(), 1e6); // no bounding box computed over NaN

  // Points of an [F, N, 3] array; only the finite ones drawn, `shown` keeps their indices (hover).
  class PointLayer {
    constructor(arr, colour, size, opacity) {
      this.arr = arr;
      this.n = arr.shape[1];
      this.geom = new THREE.BufferGeometry();
      this.pos = new Float32Array(Math.max(this.n, 1) * 3);
      this.geom.setAttribute("position", new THREE.BufferAttribute(this.pos, 3));
      this.geom.boundingSphere = BIG;
      const mat = new THREE.PointsMaterial({ color: colour, size: size, sizeAttenuation: false });
      if (opacity < 1) Object.assign(mat, { transparent: true, opacity: opacity });
      this.object = new THREE.Points(this.geom, mat);
      this.object.frustumCulled = false;
      this.shown = [];
    }
    update(f) {
      const d = this.arr.data;
      let k = 0;
      this.shown = [];
      for (let i = 0; i < this.n; i++) {
        const o = (f * this.n + i) * 3;
        if (!finite3(d, o)) continue;
        this.pos.set(d.subarray(o, o + 3), 3 * k++);
        this.shown.push(i);
      }
      this.geom.setDrawRange(0, k);
      this.geom.attributes.position.needsUpdate = true;
    }
  }

  // Line segments with per-vertex colours; `fill(f, push)` calls push(a, b, colour) per segment.
  class LineLayer {
    constructor(maxSegments, fill, opacity) {
      this.fill = fill;
      const n = Math.max(maxSegments, 1) * 2;
      this.pos = new Float32Array(n * 3);
      this.col = new Float32Array(n * 3);
      this.geom = new THREE.BufferGeometry();
      this.geom.setAttribute("position", new THREE.BufferAttribute(this.pos, 3));
      this.geom.setAttribute("color", new THREE.BufferAttribute(this.col, 3));
      this.geom.boundingSphere = BIG;
      const mat = new THREE.LineBasicMaterial({ vertexColors: true });
      if (opacity < 1) Object.assign(mat, { transparent: true, opacity: opacity });
      this.object = new THREE.LineSegments(this.geom, mat);
      this.object.frustumCulled = false;
    }
    update(f) {
      let k = 0;
      const pos = this.pos, col = this.col;
      this.fill(f, (a, b, c) => {
        if (!a.every(Number.isFinite) || !b.every(Number.isFinite)) return;
        pos.set(a, 6 * k); pos.set(b, 6 * k + 3); col.set(c, 6 * k); col.set(c, 6 * k + 3);
        k++;
      });
      this.geom.setDrawRange(0, 2 * k);
      this.geom.attributes.position.needsUpdate = true;
      this.geom.attributes.color.needsUpdate = true;
    }
  }

  const vec = (arr, f, i) => {
    const n = arr.shape[1], o = (f * n + i) * 3;
    return [arr.data[o], arr.data[o + 1], arr.data[o + 2]];
  };
  const axisRow = (arr, f, i, r) => {
    const n = arr.shape[1], o = ((f * n + i) * 3 + r) * 3;
    return [arr.data[o], arr.data[o + 1], arr.data[o + 2]];
  };
  const along = (p, d, s) => [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]];

  // Spheres and planes: one mesh each, moved per frame, hidden where not finite.
  class MeshLayer {
    constructor(scene, opacity) {
      const a = scene.a;
      this.a = a;
      this.object = new THREE.Group();
      this.spheres = [];
      this.planes = [];
      const K = a.sphere_centre.shape[1], P = a.plane_point.shape[1];
      for (let k = 0; k < K; k++) {
        const r = a.sphere_radius.data[k];
        const m = new THREE.Mesh(new THREE.SphereGeometry(r, 16, 10),
          new THREE.MeshBasicMaterial({ color: C.sphere, wireframe: true, transparent: true, opacity: 0.6 * opacity }));
        this.spheres.push(m);
        this.object.add(m);
      }
      for (let k = 0; k < P; k++) {
        const m = new THREE.Mesh(new THREE.PlaneGeometry(AXIS.plane, AXIS.plane),
          new THREE.MeshBasicMaterial({ color: C.plane, side: THREE.DoubleSide, transparent: true,
            opacity: 0.45 * opacity, depthWrite: false }));
        this.planes.push(m);
        this.object.add(m);
      }
      this.z = new THREE.Vector3(0, 0, 1);
    }
    update(f) {
      this.spheres.forEach((m, k) => {
        const c = vec(this.a.sphere_centre, f, k);
        m.visible = c.every(Number.isFinite);
        if (m.visible) m.position.set(c[0], c[1], c[2]);
      });
      this.planes.forEach((m, k) => {
        const p = vec(this.a.plane_point, f, k), n = vec(this.a.plane_normal, f, k);
        m.visible = p.every(Number.isFinite) && n.every(Number.isFinite);
        if (!m.visible) return;
        m.position.set(p[0], p[1], p[2]);
        m.quaternion.setFromUnitVectors(this.z, new THREE.Vector3(n[0], n[1], n[2]).normalize());
      });
    }
  }

  function buildLayers(scene, second) {
    const a = scene.a;
    const op = second ? 0.45 : 1.0;
    const S = a.rP.shape[1], J = a.joint_centre.shape[1], L = a.ligament_origin.shape[1];
    const M = a.measured.shape[1];
    const cu = colour3(C.u), cw = colour3(C.w), cs = colour3(C.segment), cr = colour3(C.residual);
    const cx = [colour3(C.X), colour3(C.Y), colour3(C.Z)], ce = [colour3(C.e1), colour3(C.e2), colour3(C.e3)];
    const layers = {
      measured: new PointLayer(a.measured, C.measured, 9, 1.0),
      model: new PointLayer(a.model, second ? C.modelB : C.model, 5, 1.0),
      residuals: new LineLayer(M, (f, push) => {
        for (let i = 0; i < M; i++) push(vec(a.measured, f, i), vec(a.model, f, i), cr);
      }, op),
      unmatched: new PointLayer(a.unmatched, C.unmatched, 6, 1.0),
      segments: new LineLayer(3 * S, (f, push) => {
        for (let s = 0; s < S; s++) {
          const p = vec(a.rP, f, s), d = vec(a.rD, f, s);
          push(p, d, cs);
          push(p, along(p, vec(a.u, f, s), AXIS.u), cu);
          push(d, along(d, vec(a.w, f, s), AXIS.w), cw);
        }
      }, op),
      frames: new LineLayer(3 * S, (f, push) => {
        for (let s = 0; s < S; s++) {
          const o = vec(a.frame_origin, f, s);
          for (let r = 0; r < 3; r++) push(o, along(o, axisRow(a.frame_axes, f, s, r), AXIS.frame), cx[r]);
        }
      }, op),
      joints: new PointLayer(a.joint_centre, C.joint, 9, op),
      jcs: new LineLayer(3 * J, (f, push) => {
        for (let j = 0; j < J; j++) {
          const o = vec(a.joint_centre, f, j);
          for (let r = 0; r < 3; r++) push(o, along(o, axisRow(a.jcs_axes, f, j, r), AXIS.jcs), ce[r]);
        }
      }, op),
      ligaments: new LineLayer(L, (f, push) => {
        for (let l = 0; l < L; l++) {
          push(vec(a.ligament_origin, f, l), vec(a.ligament_insertion, f, l),
            ligamentColour(a.ligament_error.data[f * L + l]));
        }
      }, 1.0),
      contacts: new MeshLayer(scene, op),
    };
    // markers on top of the lines and meshes, the model's (smaller) on top of the measured ones
    layers.model.object.material.depthTest = false;
    layers.model.object.renderOrder = second ? 3 : 2;
    layers.measured.object.material.depthTest = false;
    layers.measured.object.renderOrder = 1;
    layers.segmentPoints = new PointLayer(a.rP, C.segment, 5, op); // rP and rD drawn with the segments
    layers.segmentPointsD = new PointLayer(a.rD, C.segment, 5, op);
    return layers;
  }

  // ------------------------------------------------------------------ three.js scenes and views
  const canvas = document.getElementById("canvas");
  const renderer = new THREE.WebGLRenderer({ canvas: canvas, antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setClearColor(0xffffff, 1);
  const camera = new THREE.PerspectiveCamera(30, 1, 0.05, 200);
  const controls = new THREE.OrbitControls(camera, canvas);
  controls.enableDamping = false;
  controls.addEventListener("change", () => requestRender());

  const views = []; // {three: THREE.Scene, scenes: [scene indices]}
  const allLayers = []; // {name, layers of one scene}
  function newView(indices) {
    const three = new THREE.Scene();
    views.push({ three: three, scenes: indices });
    return three;
  }
  const groups = {}; // layer name -> [objects]
  function addLayers(three, scene, second) {
    const layers = buildLayers(scene, second);
    for (const name in layers) {
      const key = name.startsWith("segmentPoints") ? "segments" : name;
      (groups[key] = groups[key] || []).push(layers[name].object);
      three.add(layers[name].object);
    }
    allLayers.push({ scene: scene, layers: layers, second: second, three: three });
  }
  if (OVERLAY || SCENES.length === 1) {
    const three = newView(SCENES.map((_, k) => k));
    SCENES.forEach((s, k) => addLayers(three, s, k > 0));
  } else {
    SCENES.forEach((s, k) => addLayers(newView([k]), s, false));
  }

  const dirs = A.meta.directions;
  const UP = new THREE.Vector3().fromArray(dirs.up).normalize();
  const FWD = new THREE.Vector3().fromArray(dirs.forward).normalize();
  const RIGHT = new THREE.Vector3().fromArray(dirs.right).normalize();
  camera.up.copy(UP);
  // floor grid at the lowest measured marker, around the trial's path
  (function grid() {
    const m = A.a.measured.data, c = A.a.centre.data;
    let low = Infinity;
    for (let i = 0; i < m.length; i += 3) {
      const h = m[i] * UP.x + m[i + 1] * UP.y + m[i + 2] * UP.z;
      if (Number.isFinite(h) && h < low) low = h;
    }
    if (!Number.isFinite(low)) low = 0;
    const mid = new THREE.Vector3(c[0], c[1], c[2]).add(new THREE.Vector3(c[3 * F - 3], c[3 * F - 2], c[3 * F - 1]))
      .multiplyScalar(0.5);
    mid.addScaledVector(UP, low - mid.dot(UP));
    views.forEach((v) => {
      const g = new THREE.GridHelper(10, 20, 0xcccccc, 0xe6e6e6);
      g.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), UP);
      g.position.copy(mid);
      v.three.add(g);
      (groups.grid = groups.grid || []).push(g);
    });
  })();

  // ------------------------------------------------------------------ camera
  let frame = 0;
  let follow = true;
  const centreAt = (f) => new THREE.Vector3().fromArray(A.a.centre.data, 3 * f);
  function preset(name) {
    const target = centreAt(frame);
    const d = 2.6;
    const side = A.meta.side === "left" ? -1 : 1;
    camera.up.copy(UP);
    if (name === "sagittal") camera.position.copy(target).addScaledVector(RIGHT, side * d);
    else if (name === "frontal") camera.position.copy(target).addScaledVector(FWD, d);
    else if (name === "transverse") camera.position.copy(target).addScaledVector(UP, d).addScaledVector(FWD, -1e-3);
    else throw new Error("unknown camera preset " + name + ": sagittal, frontal or transverse");
    controls.target.copy(target);
    camera.lookAt(target);
    controls.update();
    lastCentre = target.clone();
    requestRender();
  }
  let lastCentre = centreAt(0);

  function resize() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== Math.floor(w * renderer.getPixelRatio()) ||
        canvas.height !== Math.floor(h * renderer.getPixelRatio())) renderer.setSize(w, h, false);
    camera.aspect = w / views.length / h;
    camera.updateProjectionMatrix();
    document.querySelectorAll(".view-title").forEach((e, k) => { e.style.left = (k * w / views.length + 4) + "px"; });
  }
  function viewport(k) {
    const w = canvas.clientWidth, h = canvas.clientHeight, vw = w / views.length;
    return [k * vw, 0, vw, h];
  }

  // ------------------------------------------------------------------ frame and drawing
  let dirty = true;
  let renders = 0;
  function requestRender() { dirty = true; }
  function render() {
    resize();
    renderer.setScissorTest(views.length > 1);
    views.forEach((v, k) => {
      const [x, y, w, h] = viewport(k);
      renderer.setViewport(x, y, w, h);
      renderer.setScissor(x, y, w, h);
      renderer.render(v.three, camera);
    });
    renders++;
    dirty = false;
  }
  const statusEl = document.getElementById("status");
  const slider = document.getElementById("slider");
  slider.max = String(F - 1);
  function setFrame(f, fromPlay) {
    f = Math.max(0, Math.min(F - 1, Math.round(Number(f))));
    if (!Number.isFinite(f)) throw new Error("setFrame needs a frame number 0.." + (F - 1));
    frame = f;
    if (follow) {
      const c = centreAt(f);
      const delta = c.clone().sub(lastCentre);
      camera.position.add(delta);
      controls.target.add(delta);
      lastCentre = c;
      camera.lookAt(controls.target);
    }
    allLayers.forEach((x) => { for (const n in x.layers) x.layers[n].update(f); });
    slider.value = String(f);
    const t = A.a.time.data[f];
    const codes = SCENES.map((s) => s.a.result.data[f]);
    statusEl.replaceChildren();
    statusEl.append(`frame ${f} / ${F - 1}   t = ${t.toFixed(3)} s   `);
    codes.forEach((code, k) => {
      const span = document.createElement("span");
      if (code !== 0) span.className = "bad";
      span.textContent = (SCENES.length > 1 ? SCENES[k].meta.model + ": " : "") +
        (SCENES[k].meta.result_names[String(code)] || "code " + code).split(" (")[0] + "  ";
      statusEl.append(span);
    });
    drawCursor();
    if (!fromPlay) render(); else requestRender();
  }

  // ------------------------------------------------------------------ play
  let playing = false, speed = 1, playStart = 0, playFrom = 0, played = 0;
  const playBtn = document.getElementById("play");
  function play() {
    if (playing) return;
    playing = true; playStart = performance.now(); playFrom = frame; played = 0;
    playBtn.textContent = "pause";
  }
  function pause() { playing = false; playBtn.textContent = "play"; }
  const rafTimes = [];
  function loop(now) {
    rafTimes.push(now);
    if (rafTimes.length > 600) rafTimes.shift();
    if (playing) {
      const advanced = Math.floor(((now - playStart) / 1000) * RATE * speed);
      const f = (playFrom + advanced) % F;
      if (f !== frame) { played++; setFrame(f, true); }
    }
    if (dirty) render();
    requestAnimationFrame(loop);
  }

  // ------------------------------------------------------------------ timeline
  const timeline = document.getElementById("timeline");
  const tctx = timeline.getContext("2d");
  const timelineX = (f) => (F > 1 ? (f / (F - 1)) : 0.5) * timeline.clientWidth;
  let timelineImage = null;
  function drawTimeline() {
    const w = timeline.clientWidth, h = timeline.clientHeight;
    timeline.width = w; timeline.height = h;
    tctx.fillStyle = "#ffffff"; tctx.fillRect(0, 0, w, h);
    const bw = Math.max(1, w / F);
    SCENES.forEach((s, k) => {
      const y0 = (k * h) / SCENES.length, hh = h / SCENES.length;
      for (let f = 0; f < F; f++) {
        const code = s.a.result.data[f];
        if (code === 0) continue;
        tctx.fillStyle = RESULT_COLOURS[code] || "#000000";
        tctx.fillRect(Math.floor(timelineX(f) - bw / 2), y0, Math.ceil(bw), hh);
      }
    });
    timelineImage = tctx.getImageData(0, 0, w, h);
    const legend = document.getElementById("timeline-legend");
    legend.replaceChildren();
    SCENES.forEach((s) => {
      const counts = {};
      for (let f = 0; f < F; f++) { const c = s.a.result.data[f]; if (c) counts[c] = (counts[c] || 0) + 1; }
      const parts = Object.keys(counts).map((c) => `${counts[c]} frame(s) ${s.meta.result_names[c].split(" (")[0]}`);
      const div = document.createElement("div");
      div.textContent = (SCENES.length > 1 ? s.meta.model + ": " : "") + (parts.length ? parts.join("; ") :
        `all ${F} frames solved`);
      Object.keys(counts).forEach((c) => {
        const sw = document.createElement("span");
        sw.className = "swatch"; sw.style.background = RESULT_COLOURS[c] || "#000";
        div.prepend(sw);
      });
      legend.append(div);
    });
  }
  function drawCursor() {
    if (!timelineImage) drawTimeline();
    tctx.putImageData(timelineImage, 0, 0);
    tctx.fillStyle = "#000000";
    tctx.fillRect(Math.round(timelineX(frame)) - 1, 0, 2, timeline.height);
    drawCurvesCursor();
  }
  function seekTimeline(ev) {
    const r = timeline.getBoundingClientRect();
    setFrame(((ev.clientX - r.left) / r.width) * (F - 1));
  }
  timeline.addEventListener("mousedown", (ev) => { pause(); seekTimeline(ev); });
  timeline.addEventListener("mousemove", (ev) => { if (ev.buttons & 1) seekTimeline(ev); });

  // ------------------------------------------------------------------ joint-angle curves
  const curves = document.getElementById("curves");
  const cctx = curves.getContext("2d");
  const ORDER = ["hip", "knee", "ankle"];
  const COMPONENTS = ["FE", "AA", "IER"];
  const COMPONENT_NAMES = { FE: "flexion (+)", AA: "adduction / inversion (+)", IER: "internal rotation (+)" };
  const SIDE_COLOURS = { right: "#2ca02c", left: "#d62728", "": "#1f77b4" };
  let curvesImage = null, panels = [];
  function drawCurves() {
    const w = curves.clientWidth, h = curves.clientHeight;
    curves.width = w; curves.height = h;
    cctx.fillStyle = "#ffffff"; cctx.fillRect(0, 0, w, h);
    const roles = [];
    SCENES.forEach((s) => s.meta.angle_info.forEach((i) => { if (!roles.includes(i.role)) roles.push(i.role); }));
    roles.sort((a, b) => (ORDER.indexOf(a) + 1 || 99) - (ORDER.indexOf(b) + 1 || 99));
    const cols = COMPONENTS.length, rows = Math.max(roles.length, 1);
    const pw = w / cols, ph = h / rows, pad = { l: 34, r: 6, t: 14, b: 14 };
    const t0 = A.a.time.data[0], t1 = A.a.time.data[F - 1] > t0 ? A.a.time.data[F - 1] : t0 + 1;
    panels = [];
    cctx.font = "11px system-ui, sans-serif";
    roles.forEach((role, ri) => COMPONENTS.forEach((comp, ci) => {
      const x0 = ci * pw + pad.l, y0 = ri * ph + pad.t, iw = pw - pad.l - pad.r, ih = ph - pad.t - pad.b;
      const lines = [];
      SCENES.forEach((s, si) => s.meta.angle_info.forEach((info, k) => {
        if (info.role === role && info.component === comp) lines.push({ s: s, si: si, k: k, side: info.side });
      }));
      let lo = Infinity, hi = -Infinity;
      lines.forEach((ln) => {
        const d = ln.s.a.angles.data, A_ = ln.s.a.angles.shape[1];
        for (let f = 0; f < F; f++) { const v = d[f * A_ + ln.k]; if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
      });
      if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
      if (hi - lo < 2) { const m = (hi + lo) / 2; lo = m - 1; hi = m + 1; }
      const X = (t) => x0 + ((t - t0) / (t1 - t0)) * iw, Y = (v) => y0 + ih - ((v - lo) / (hi - lo)) * ih;
      cctx.strokeStyle = "#dddddd"; cctx.strokeRect(x0, y0, iw, ih);
      if (lo < 0 && hi > 0) { cctx.beginPath(); cctx.moveTo(x0, Y(0)); cctx.lineTo(x0 + iw, Y(0)); cctx.stroke(); }
      cctx.fillStyle = "#333333";
      cctx.fillText(`${role} ${comp} ${COMPONENT_NAMES[comp] || ""} (deg)`, x0, y0 - 3);
      cctx.fillText(hi.toFixed(0), x0 - 30, y0 + 9);
      cctx.fillText(lo.toFixed(0), x0 - 30, y0 + ih);
      lines.forEach((ln) => {
        const d = ln.s.a.angles.data, A_ = ln.s.a.angles.shape[1];
        cctx.strokeStyle = SIDE_COLOURS[ln.side] || "#1f77b4";
        cctx.setLineDash(ln.si > 0 ? [4, 3] : []);
        cctx.lineWidth = 1.3;
        cctx.beginPath();
        let pen = false;
        for (let f = 0; f < F; f++) {
          const v = d[f * A_ + ln.k];
          if (!Number.isFinite(v)) { pen = false; continue; }
          const x = X(ln.s.a.time.data[f]), y = Y(v);
          if (pen) cctx.lineTo(x, y); else cctx.moveTo(x, y);
          pen = true;
        }
        cctx.stroke();
      });
      cctx.setLineDash([]); cctx.lineWidth = 1;
      panels.push({ x0: x0, y0: y0, iw: iw, ih: ih, X: X });
    }));
    if (SCENES.length > 1) {
      cctx.fillStyle = "#333333";
      cctx.fillText(SCENES.map((s, k) => `${s.meta.model}: ${k ? "dashed" : "solid"}`).join("   "), w - 220, 11);
    }
    curvesImage = cctx.getImageData(0, 0, w, h);
  }
  function drawCurvesCursor() {
    if (!curvesImage) drawCurves();
    cctx.putImageData(curvesImage, 0, 0);
    cctx.strokeStyle = "#000000";
    const t = A.a.time.data[frame];
    panels.forEach((p) => {
      const x = Math.round(p.X(t)) + 0.5;
      cctx.beginPath(); cctx.moveTo(x, p.y0); cctx.lineTo(x, p.y0 + p.ih); cctx.stroke();
    });
  }
  curves.addEventListener("mousedown", (ev) => {
    const r = curves.getBoundingClientRect(), x = ev.clientX - r.left;
    const p = panels.find((q) => x >= q.x0 && x <= q.x0 + q.iw);
    if (!p) return;
    const t0 = A.a.time.data[0], t1 = A.a.time.data[F - 1];
    const t = t0 + ((x - p.x0) / p.iw) * (t1 - t0);
    let best = 0;
    for (let f = 0; f < F; f++) if (Math.abs(A.a.time.data[f] - t) < Math.abs(A.a.time.data[best] - t)) best = f;
    pause(); setFrame(best);
  });

  // ------------------------------------------------------------------ hover: the nearest marker on screen
  const tooltip = document.getElementById("tooltip");
  function pv() {
    camera.updateMatrixWorld();
    return new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
  }
  function project(m, p, k) {
    const v = new THREE.Vector3(p[0], p[1], p[2]).applyMatrix4(m);
    const [x, y, w, h] = viewport(k);
    return [x + ((v.x + 1) / 2) * w, y + ((1 - v.y) / 2) * h, v.z];
  }
  function pick(px, py) {
    const m = pv();
    let best = null;
    views.forEach((v, k) => v.scenes.forEach((si) => {
      const s = SCENES[si], meta = s.meta, L = allLayers.find((x) => x.scene === s).layers;
      const kinds = [["measured", s.a.measured, meta.marker_labels], ["model", s.a.model, meta.marker_labels],
        ["unmatched", s.a.unmatched, meta.unmatched_labels], ["joints", s.a.joint_centre, meta.joint_names]];
      kinds.forEach(([kind, arr, labels]) => {
        if (!L[kind].object.visible) return;
        for (const i of L[kind].shown) {
          const q = project(m, vec(arr, frame, i), k);
          const d = Math.hypot(q[0] - px, q[1] - py);
          if (q[2] < 1 && d < 10 && (!best || d < best.d)) best = { d: d, kind: kind, i: i, s: s, x: q[0], y: q[1] };
        }
      });
    }));
    return best;
  }
  function describe(b) {
    const meta = b.s.meta, a = b.s.a;
    if (b.kind === "joints") return `${meta.joint_names[b.i]} centre (${meta.joint_kinds[b.i]} joint)`;
    if (b.kind === "unmatched") return `${meta.unmatched_labels[b.i]}: not used\n${meta.unmatched_why[b.i]}`;
    const lab = meta.marker_labels[b.i], role = meta.marker_roles[b.i];
    const p = vec(a.measured, frame, b.i), q = vec(a.model, frame, b.i);
    const r = Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]) * 1000;
    return `${lab}${role ? " = " + role : ""} (${meta.marker_segment[b.i]})\n${b.kind}` +
      (SCENES.length > 1 ? ` (${meta.model})` : "") + (Number.isFinite(r) ? `, residual ${r.toFixed(1)} mm` : "");
  }
  canvas.addEventListener("mousemove", (ev) => {
    const r = canvas.getBoundingClientRect();
    const b = pick(ev.clientX - r.left, ev.clientY - r.top);
    if (!b) { tooltip.style.display = "none"; return; }
    tooltip.textContent = describe(b);
    tooltip.style.display = "block";
    tooltip.style.left = (b.x + 12) + "px";
    tooltip.style.top = (b.y + 8) + "px";
  });
  canvas.addEventListener("mouseleave", () => { tooltip.style.display = "none"; });

  // ------------------------------------------------------------------ side panel and controls
  function toggle(name, on) {
    if (!groups[name]) throw new Error(`no layer ${name}; layers: ${Object.keys(groups).join(", ")}`);
    const visible = on === undefined ? !groups[name][0].visible : !!on;
    groups[name].forEach((o) => { o.visible = visible; });
    const box = document.querySelector(`#layers input[data-layer="${name}"]`);
    if (box) box.checked = visible;
    render();
    return visible;
  }
  (function sidePanel() {
    const box = document.getElementById("layers");
    LAYERS.forEach(([name, text, colour]) => {
      if (!groups[name]) return;
      const lab = document.createElement("label"), input = document.createElement("input");
      input.type = "checkbox"; input.checked = true; input.dataset.layer = name;
      input.addEventListener("change", () => toggle(name, input.checked));
      const sw = document.createElement("span");
      sw.className = "swatch"; sw.style.background = "#" + colour.toString(16).padStart(6, "0");
      lab.append(input, sw, text);
      box.append(lab);
    });
    if (OVERLAY) {
      const note = document.createElement("div");
      note.className = "small";
      note.textContent = `overlaid: ${SCENES[0].meta.model} (model markers orange), ` +
        `${SCENES[1].meta.model} (model markers pink, other layers faded)`;
      box.append(note);
    }
    if (!SCENES.some((s) => s.meta.ligament_names.length)) document.getElementById("ligament-legend").style.display = "none";
    const ms = document.getElementById("markerset");
    SCENES.forEach((s) => {
      const head = document.createElement("div");
      const n = s.meta.marker_labels.length, u = s.meta.unmatched_labels.length;
      head.textContent = (SCENES.length > 1 ? s.meta.model + ": " : "") +
        `${n} labels matched (hover a marker for its name and role); ${u} not used` + (u ? ":" : ".");
      ms.append(head);
      if (u) {
        const ul = document.createElement("ul");
        ul.id = "unmatched";
        s.meta.unmatched_labels.forEach((lab, k) => {
          const li = document.createElement("li"), why = document.createElement("span");
          why.className = "why"; why.textContent = " " + s.meta.unmatched_why[k];
          li.append(lab, why);
          ul.append(li);
        });
        ms.append(ul);
      }
    });
    document.getElementById("title").textContent = SCENES.map((s) => s.meta.title).join("  |  ");
    if (views.length > 1) {
      views.forEach((v, k) => {
        const t = document.createElement("div");
        t.className = "view-title"; t.textContent = SCENES[v.scenes[0]].meta.model;
        document.getElementById("views").append(t);
      });
    }
  })();
  document.getElementById("first").onclick = () => { pause(); setFrame(0); };
  document.getElementById("last").onclick = () => { pause(); setFrame(F - 1); };
  document.getElementById("prev").onclick = () => { pause(); setFrame(frame - 1); };
  document.getElementById("next").onclick = () => { pause(); setFrame(frame + 1); };
  playBtn.onclick = () => (playing ? pause() : play());
  slider.addEventListener("input", () => { pause(); setFrame(Number(slider.value)); });
  document.getElementById("speed").addEventListener("change", (ev) => {
    const was = playing; pause(); speed = Number(ev.target.value); if (was) play();
  });
  document.querySelectorAll("[data-preset]").forEach((b) => { b.onclick = () => preset(b.dataset.preset); });
  document.getElementById("follow").addEventListener("change", (ev) => { follow = ev.target.checked; lastCentre = centreAt(frame); });
  document.addEventListener("keydown", (ev) => {
    if (ev.target.tagName === "INPUT" || ev.target.tagName === "SELECT") return;
    if (ev.key === " ") { ev.preventDefault(); playing ? pause() : play(); }
    else if (ev.key === "ArrowRight") { pause(); setFrame(frame + 1); }
    else if (ev.key === "ArrowLeft") { pause(); setFrame(frame - 1); }
    else if (ev.key === "Home") { pause(); setFrame(0); }
    else if (ev.key === "End") { pause(); setFrame(F - 1); }
  });
  window.addEventListener("resize", () => { timelineImage = null; curvesImage = null; drawCursor(); render(); });

  // ------------------------------------------------------------------ the API the tests drive
  window.gojaxView = {
    nFrames: F,
    rate: RATE,
    frame: () => frame,
    setFrame: (f) => { pause(); setFrame(f); return frame; },
    play: play,
    pause: pause,
    playing: () => playing,
    setSpeed: (s) => { speed = Number(s); },
    layers: () => Object.keys(groups),
    toggle: toggle,
    preset: preset,
    setFollow: (on) => { follow = !!on; lastCentre = centreAt(frame); },
    // projection x view matrix (column-major, as three.js stores it) and each view's viewport
    // (CSS pixels from the canvas's top-left corner: x, y, width, height)
    cameraMatrix: () => ({
      pv: pv().elements.slice(), viewports: views.map((_, k) => viewport(k)),
      canvas: [canvas.clientWidth, canvas.clientHeight], dpr: renderer.getPixelRatio(),
    }),
    timelineX: timelineX,
    stats: () => ({ renders: renders, played: played, rafTimes: rafTimes.slice() }),
    revision: THREE.REVISION,
  };
  preset("sagittal");
  setFrame(0);
  requestAnimationFrame(loop);
  window.gojaxView.ready = true;
})();
