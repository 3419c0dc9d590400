// gojax view, part 1 of 3: the embedded arrays decoded, the colours, and the three.js objects that draw
// one scene's layers (markers, residuals, natural coordinates, frames, joints, ligaments, contacts).
// Positions are metres in the laboratory frame, as gojax computed them; nothing is computed here.
window.GojaxLayers = (function () {
  "use strict";

  // ------------------------------------------------------------------ data
  const TYPES = { f4: Float32Array, f8: Float64Array, i1: Int8Array };
  function decode(a) {
    const bin = atob(a.data);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return { shape: a.shape, data: new TYPES[a.dtype](bytes.buffer) };
  }

  // ------------------------------------------------------------------ colours (sRGB hex)
  const C = {
    measured: 0x1f77b4, model: 0xff7f0e, modelB: 0xe377c2, residual: 0x7f7f7f, unmatched: 0xb0b0b0,
    segment: 0x404040, u: 0x8c564b, w: 0x17becf, X: 0xe41a1c, Y: 0x4daf4a, Z: 0x377eb8,
    joint: 0x000000, e1: 0x984ea3, e2: 0xa6761d, e3: 0x666666, sphere: 0x8c6d31, plane: 0xbcbd22,
    ligShort: 0x2166ac, ligZero: 0xbababa, ligLong: 0xb2182b,
  };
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


  return { decode: decode, C: C, LAYERS: LAYERS, LIGAMENT_SCALE_MM: LIGAMENT_SCALE_MM, buildLayers: buildLayers, vec: vec };
})();
