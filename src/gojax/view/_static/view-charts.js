// gojax view, part 2 of 3: the two 2-D charts below the 3-D view: the time line (frames that did not
// converge or were flagged implausible, in the colour of their result code) and the joint-angle curves
// (degrees, gojax's clinical signs), each with a cursor at the current frame. Plain canvas 2-D drawing.
window.GojaxCharts = (function () {
  "use strict";
  const RESULT_COLOURS = { 1: "#d62728", 2: "#7b0000", 3: "#9e9e9e", 4: "#ff9900" };
  const short = (meaning) => meaning.split(" (")[0];

  // Draws once into an image, then the image and the cursor at each frame.
  class Timeline {
    constructor(canvas, legend, scenes) {
      this.canvas = canvas;
      this.ctx = canvas.getContext("2d");
      this.legend = legend;
      this.scenes = scenes;
      this.F = scenes[0].a.time.shape[0];
      this.image = null;
      this.drawLegend();
    }
    // the count of frames of each result code, per scene, in words
    drawLegend() {
      const F = this.F, n = this.scenes.length;
      this.legend.replaceChildren();
      this.scenes.forEach((s) => {
        const counts = {};
        for (let f = 0; f < F; f++) { const code = s.a.result.data[f]; if (code) counts[code] = (counts[code] || 0) + 1; }
        const parts = Object.keys(counts).map((code) => `${counts[code]} frame(s) ${short(s.meta.result_names[code])}`);
        const div = document.createElement("div");
        div.textContent = (n > 1 ? s.meta.model + ": " : "") + (parts.length ? parts.join("; ") : `all ${F} frames solved`);
        Object.keys(counts).forEach((code) => {
          const sw = document.createElement("span");
          sw.className = "swatch"; sw.style.background = RESULT_COLOURS[code] || "#000";
          div.prepend(sw);
        });
        this.legend.append(div);
      });
    }
    x(f) {
      return (this.F > 1 ? f / (this.F - 1) : 0.5) * this.canvas.clientWidth;
    }
    frameAt(clientX) {
      const r = this.canvas.getBoundingClientRect();
      return ((clientX - r.left) / r.width) * (this.F - 1);
    }
    draw() {
      const c = this.canvas, ctx = this.ctx, F = this.F, n = this.scenes.length;
      const w = c.clientWidth, h = c.clientHeight;
      this.image = null;
      if (!w || !h) return; // not laid out (a hidden page, a resize in progress): drawn when it is
      c.width = w; c.height = h;
      ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, w, h);
      const bw = Math.max(1, w / F);
      this.scenes.forEach((s, k) => {
        for (let f = 0; f < F; f++) {
          const code = s.a.result.data[f];
          if (code === 0) continue;
          ctx.fillStyle = RESULT_COLOURS[code] || "#000000";
          ctx.fillRect(Math.floor(this.x(f) - bw / 2), (k * h) / n, Math.ceil(bw), h / n);
        }
      });
      this.image = ctx.getImageData(0, 0, w, h);
    }
    cursor(frame) {
      if (!this.image) this.draw();
      if (!this.image) return;
      this.ctx.putImageData(this.image, 0, 0);
      this.ctx.fillStyle = "#000000";
      this.ctx.fillRect(Math.round(this.x(frame)) - 1, 0, 2, this.canvas.height);
    }
  }

  const ORDER = ["hip", "knee", "ankle"];
  const COMPONENTS = ["FE", "AA", "IER"];
  const COMPONENT_NAMES = { FE: "flexion (+)", AA: "adduction / inversion (+)", IER: "internal rotation (+)" };
  const SIDE_COLOURS = { right: "#2ca02c", left: "#d62728", "": "#1f77b4" };

  // One panel per joint (rows: hip, knee, ankle) and angle (columns: FE, AA, IER); right limb green,
  // left red (one limb: blue); a second scene dashed.
  class Curves {
    constructor(canvas, scenes) {
      this.canvas = canvas;
      this.ctx = canvas.getContext("2d");
      this.scenes = scenes;
      this.time = scenes[0].a.time.data;
      this.F = scenes[0].a.time.shape[0];
      this.image = null;
      this.panels = [];
    }
    lines(role, comp) {
      const out = [];
      this.scenes.forEach((s, si) => s.meta.angle_info.forEach((info, k) => {
        if (info.role === role && info.component === comp) out.push({ s: s, si: si, k: k, side: info.side });
      }));
      return out;
    }
    range(lines) {
      let lo = Infinity, hi = -Infinity;
      lines.forEach((ln) => {
        const d = ln.s.a.angles.data, n = ln.s.a.angles.shape[1];
        for (let f = 0; f < this.F; f++) {
          const v = d[f * n + ln.k];
          if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
        }
      });
      if (!Number.isFinite(lo)) { lo = -1; hi = 1; }
      if (hi - lo < 2) { const m = (hi + lo) / 2; lo = m - 1; hi = m + 1; }
      return [lo, hi];
    }
    draw() {
      const c = this.canvas, ctx = this.ctx, F = this.F, time = this.time;
      const w = c.clientWidth, h = c.clientHeight;
      this.image = null;
      if (!w || !h) return; // not laid out (a hidden page, a resize in progress): drawn when it is
      c.width = w; c.height = h;
      ctx.fillStyle = "#ffffff"; ctx.fillRect(0, 0, w, h);
      const roles = [], sides = new Set();
      this.scenes.forEach((s) => s.meta.angle_info.forEach((i) => {
        if (!roles.includes(i.role)) roles.push(i.role);
        sides.add(i.side);
      }));
      roles.sort((a, b) => (ORDER.indexOf(a) + 1 || 99) - (ORDER.indexOf(b) + 1 || 99));
      const notes = [];
      if (sides.has("right") && sides.has("left")) notes.push("right: green, left: red");
      if (this.scenes.length > 1) notes.push(this.scenes.map((s, k) => `${s.meta.model}: ${k ? "dashed" : "solid"}`).join(", "));
      const top = notes.length ? 14 : 0; // a line for the notes above the panels
      const pw = w / COMPONENTS.length, ph = (h - top) / Math.max(roles.length, 1), pad = { l: 34, r: 6, t: 14, b: 14 };
      const t0 = time[0], t1 = time[F - 1] > t0 ? time[F - 1] : t0 + 1;
      this.panels = [];
      ctx.font = "11px system-ui, sans-serif";
      roles.forEach((role, ri) => COMPONENTS.forEach((comp, ci) => {
        const x0 = ci * pw + pad.l, y0 = top + ri * ph + pad.t, iw = pw - pad.l - pad.r, ih = ph - pad.t - pad.b;
        const lines = this.lines(role, comp);
        const [lo, hi] = this.range(lines);
        const X = (t) => x0 + ((t - t0) / (t1 - t0)) * iw, Y = (v) => y0 + ih - ((v - lo) / (hi - lo)) * ih;
        ctx.strokeStyle = "#dddddd"; ctx.strokeRect(x0, y0, iw, ih);
        if (lo < 0 && hi > 0) { ctx.beginPath(); ctx.moveTo(x0, Y(0)); ctx.lineTo(x0 + iw, Y(0)); ctx.stroke(); }
        ctx.fillStyle = "#333333";
        ctx.fillText(`${role} ${comp} ${COMPONENT_NAMES[comp] || ""} (deg)`, x0, y0 - 3);
        ctx.fillText(hi.toFixed(0), x0 - 30, y0 + 9);
        ctx.fillText(lo.toFixed(0), x0 - 30, y0 + ih);
        lines.forEach((ln) => {
          const d = ln.s.a.angles.data, n = ln.s.a.angles.shape[1], tt = ln.s.a.time.data;
          ctx.strokeStyle = SIDE_COLOURS[ln.side] || SIDE_COLOURS[""];
          ctx.setLineDash(ln.si > 0 ? [4, 3] : []);
          ctx.lineWidth = 1.3;
          ctx.beginPath();
          let pen = false;
          for (let f = 0; f < F; f++) {
            const v = d[f * n + ln.k];
            if (!Number.isFinite(v)) { pen = false; continue; }
            if (pen) ctx.lineTo(X(tt[f]), Y(v)); else ctx.moveTo(X(tt[f]), Y(v));
            pen = true;
          }
          ctx.stroke();
        });
        ctx.setLineDash([]); ctx.lineWidth = 1;
        this.panels.push({ x0: x0, y0: y0, iw: iw, ih: ih, X: X, t0: t0, t1: t1 });
      }));
      ctx.fillStyle = "#333333";
      ctx.textAlign = "right";
      ctx.fillText(notes.join("; "), w - 6, 11);
      ctx.textAlign = "left";
      this.image = ctx.getImageData(0, 0, w, h);
    }
    cursor(frame) {
      if (!this.image) this.draw();
      if (!this.image) return;
      const ctx = this.ctx, t = this.time[frame];
      ctx.putImageData(this.image, 0, 0);
      ctx.strokeStyle = "#000000";
      this.panels.forEach((p) => {
        const x = Math.round(p.X(t)) + 0.5;
        ctx.beginPath(); ctx.moveTo(x, p.y0); ctx.lineTo(x, p.y0 + p.ih); ctx.stroke();
      });
    }
    // the frame nearest the time under a click (null outside the panels)
    frameAt(clientX) {
      const r = this.canvas.getBoundingClientRect(), x = clientX - r.left;
      const p = this.panels.find((q) => x >= q.x0 && x <= q.x0 + q.iw);
      if (!p) return null;
      const t = p.t0 + ((x - p.x0) / p.iw) * (p.t1 - p.t0);
      let best = 0;
      for (let f = 0; f < this.F; f++) if (Math.abs(this.time[f] - t) < Math.abs(this.time[best] - t)) best = f;
      return best;
    }
  }

  return { Timeline: Timeline, Curves: Curves, RESULT_COLOURS: RESULT_COLOURS };
})();
