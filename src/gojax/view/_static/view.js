// gojax view, part 3 of 3: the page. It plays the scenes that gojax computed in Python
// (src/gojax/view/_scene.py): every position is read from the embedded arrays (metres, laboratory
// frame), every angle is gojax's (degrees); nothing is computed here but the drawing.
// window.gojaxView is the API the tests drive (tests/test_view.py).
(function () {
  "use strict";
  const { decode, LAYERS, buildLayers, vec } = window.GojaxLayers;
  const DATA = JSON.parse(document.getElementById("gojax-data").textContent);
  const SCENES = DATA.scenes.map((s) => {
    const arrays = {};
    for (const k in s.arrays) arrays[k] = decode(s.arrays[k]);
    return { meta: s.meta, a: arrays };
  });
  const OVERLAY = !!DATA.overlay && SCENES.length > 1;
  const A = SCENES[0];
  const F = A.a.time.shape[0];
  const RATE = A.meta.rate;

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
    const d = 3.0;
    const side = A.meta.side === "left" ? -1 : 1;
    camera.up.copy(UP);
    if (name === "sagittal") camera.position.copy(target).addScaledVector(RIGHT, side * d);
    else if (name === "frontal") camera.position.copy(target).addScaledVector(FWD, d);
    else if (name === "transverse") camera.position.copy(target).addScaledVector(UP, d).addScaledVector(FWD, -1e-3);
    else if (name === "oblique") {  // from the front and the side, 20 degrees above
      const el = Math.PI / 9, az = Math.PI / 4;
      camera.position.copy(target).addScaledVector(RIGHT, side * d * Math.cos(el) * Math.cos(az))
        .addScaledVector(FWD, d * Math.cos(el) * Math.sin(az)).addScaledVector(UP, d * Math.sin(el));
    } else throw new Error("unknown camera preset " + name + ": sagittal, frontal, transverse or oblique");
    controls.target.copy(target);
    camera.lookAt(target);
    controls.update();
    lastCentre = target.clone();
    render();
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
    if (!canvas.clientWidth || !canvas.clientHeight) { dirty = true; return; } // not laid out yet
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
  // the frame shown is the one the clock gives: frame = first + floor(seconds x rate x speed), frames
  // skipped where drawing is slower than the trial's rate; `advanced` counts frames along the clock
  let playing = false, speed = 1, playStart = 0, playFrom = 0, played = 0, advanced = 0, advancedAt = 0;
  const playBtn = document.getElementById("play");
  function play() {
    if (playing) return;
    playing = true; playStart = performance.now(); playFrom = frame; played = 0; advanced = 0; advancedAt = playStart;
    playBtn.textContent = "pause";
  }
  function pause() { playing = false; playBtn.textContent = "play"; }
  const rafTimes = [];
  function loop(now) {
    rafTimes.push(now);
    if (rafTimes.length > 600) rafTimes.shift();
    if (playing) {
      const n = Math.floor(((now - playStart) / 1000) * RATE * speed);
      const f = (playFrom + n) % F;
      if (f !== frame) { played++; advanced = n; advancedAt = now; setFrame(f, true); }
    }
    if (dirty) render();
    requestAnimationFrame(loop);
  }

  // ------------------------------------------------------------------ time line and joint-angle curves
  const timeline = new window.GojaxCharts.Timeline(document.getElementById("timeline"),
    document.getElementById("timeline-legend"), SCENES);
  const curves = new window.GojaxCharts.Curves(document.getElementById("curves"), SCENES);
  function drawCursor() {
    timeline.cursor(frame);
    curves.cursor(frame);
  }
  timeline.canvas.addEventListener("mousedown", (ev) => { pause(); setFrame(timeline.frameAt(ev.clientX)); });
  timeline.canvas.addEventListener("mousemove", (ev) => { if (ev.buttons & 1) setFrame(timeline.frameAt(ev.clientX)); });
  curves.canvas.addEventListener("mousedown", (ev) => {
    const f = curves.frameAt(ev.clientX);
    if (f !== null) { pause(); setFrame(f); }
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
    const key = (s) => JSON.stringify([s.meta.marker_labels, s.meta.unmatched_labels, s.meta.unmatched_why]);
    const same = SCENES.every((s) => key(s) === key(A)); // two models of one trial: one check
    (same ? [A] : SCENES).forEach((s) => {
      const head = document.createElement("div");
      const n = s.meta.marker_labels.length, u = s.meta.unmatched_labels.length;
      head.textContent = (same ? "" : s.meta.model + ": ") +
        `${n} labels matched (hover a marker for its name and role); ${u} not used` + (u ? ":" : ".");
      ms.append(head);
      if (u) {
        const ul = document.createElement("ul");
        ul.className = "unmatched";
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
  window.addEventListener("resize", () => { timeline.image = null; curves.image = null; drawCursor(); render(); });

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
    timelineX: (f) => timeline.x(f),
    // renders; frames shown while playing; frames along the clock at the last one shown, and the
    // seconds from play() to it; the times of the last 600 animation frames (ms)
    stats: () => ({ renders: renders, shown: played, advanced: advanced, seconds: (advancedAt - playStart) / 1000,
      speed: speed, rafTimes: rafTimes.slice() }),
    revision: THREE.REVISION,
  };
  preset("sagittal");
  setFrame(0);
  requestAnimationFrame(loop);
  window.gojaxView.ready = true;
})();
