// The 3D viewer: one mesh (a job's mesh.glb or a snapshot) in three.js with orbit controls,
// wireframe, and colours by a per-vertex quantity:
//   qc       `_QC` of the .glb: mean quasi-conformal distortion s1/s2 (1 = conformal)
//   logm     `_LOG_M` of the .glb: the paper's log M_i
//   distance each vertex's distance to the nearest input point: `_DISTANCE` of the job's
//            mesh.glb (the report's fit.mesh_to_cloud, per vertex); for a snapshot, whose
//            positions differ and whose .glb has none, computed here from the cloud file
//            this tab uploaded (the API does not serve clouds back)
// Vertex i is neuron i in every mesh of a job (final and snapshots), so playback swaps the
// positions of one geometry.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { PLYLoader } from 'three/addons/loaders/PLYLoader.js';

export const BACKGROUND = 0xf4f4f0;

/** Google's Turbo colour map (polynomial approximation), t in [0, 1] → sRGB [r, g, b]. */
function turbo(t) {
  t = Math.min(1, Math.max(0, t));
  const r = 0.13572138 + t * (4.6153926 + t * (-42.66032258 + t * (132.13108234 + t * (-152.94239396 + t * 59.28637943))));
  const g = 0.09140261 + t * (2.19418839 + t * (4.84296658 + t * (-14.18503333 + t * (4.27729857 + t * 2.82956604))));
  const b = 0.1066733 + t * (12.64194608 + t * (-60.58204836 + t * (110.36276771 + t * (-89.90310912 + t * 27.34824973))));
  return [r, g, b].map((c) => Math.min(1, Math.max(0, c)));
}

function quantile(values, q) {
  const s = Float64Array.from(values).filter(Number.isFinite).sort();
  if (!s.length) return NaN;
  return s[Math.min(s.length - 1, Math.max(0, Math.round(q * (s.length - 1))))];
}

export class Viewer {
  constructor(canvas, legend) {
    this.canvas = canvas;
    this.legend = legend;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
    this.renderer.setClearColor(BACKGROUND);
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(35, 4 / 3, 0.001, 1000);
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x555560, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(1, 2, 3);
    this.camera.add(sun);
    this.scene.add(this.camera);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.listenToKeyEvents(canvas);
    this.controls.addEventListener('change', () => this.render());
    this.material = new THREE.MeshStandardMaterial({ color: 0xffffff, roughness: 0.7, metalness: 0, vertexColors: true, side: THREE.DoubleSide, flatShading: false });
    this.mesh = null;
    this.mode = 'qc';
    this.cloud = null; // Float32Array of the input points, when this tab has them
    this.distances = null;
    this.loader = new GLTFLoader();
    canvas.addEventListener('keydown', (e) => {
      if (e.key === '+' || e.key === '=') { this.zoom(0.85); e.preventDefault(); }
      if (e.key === '-') { this.zoom(1 / 0.85); e.preventDefault(); }
    });
    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
  }

  zoom(f) {
    const t = this.controls.target;
    this.camera.position.sub(t).multiplyScalar(f).add(t);
    this.controls.update();
  }

  resize() {
    const w = this.canvas.clientWidth || 640;
    const h = this.canvas.clientHeight || 480;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }

  /** Parses a .glb (ArrayBuffer) into its geometry. */
  async parse(buffer) {
    const gltf = await this.loader.parseAsync(buffer, '');
    let geometry = null;
    gltf.scene.traverse((o) => { if (o.isMesh && !geometry) geometry = o.geometry; });
    if (!geometry) throw new Error('the .glb has no mesh');
    return geometry;
  }

  /** Shows a geometry; `keepView` leaves the camera where the user put it. */
  show(geometry, keepView = false) {
    if (this.mesh) {
      this.scene.remove(this.mesh);
      if (this.mesh.geometry !== geometry) this.mesh.geometry.dispose();
    }
    if (!geometry.attributes.normal) geometry.computeVertexNormals();
    this.mesh = new THREE.Mesh(geometry, this.material);
    this.scene.add(this.mesh);
    this.distances = null;
    this.moved = false;
    if (!keepView) this.frame();
    this.applyColours();
    this.canvas.dataset.state = 'drawn';
    this.canvas.dataset.vertices = String(geometry.attributes.position.count);
  }

  /** Moves one frame's positions into the shown mesh (same vertex count). */
  setPositions(positions) {
    if (!this.mesh) return;
    const g = this.mesh.geometry;
    if (positions.length !== g.attributes.position.array.length) return;
    g.attributes.position.array.set(positions);
    g.attributes.position.needsUpdate = true;
    g.computeVertexNormals();
    g.computeBoundingSphere();
    this.distances = null;
    // The geometry's own `_distance` belongs to the positions it came with.
    this.moved = true;
    this.applyColours();
  }

  frame() {
    const g = this.mesh.geometry;
    g.computeBoundingSphere();
    const { center, radius } = g.boundingSphere;
    this.controls.target.copy(center);
    this.camera.near = radius / 100;
    this.camera.far = radius * 100;
    this.camera.position.copy(center).add(new THREE.Vector3(0, 0, radius * 3.2));
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this.render();
  }

  setWireframe(on) {
    this.material.wireframe = on;
    this.render();
  }

  setMode(mode) {
    this.mode = mode;
    this.applyColours();
  }

  /** The input points (a Float32Array x y z …), for the distance colouring. */
  setCloud(points) {
    this.cloud = points;
    this.grid = null;
    this.distances = null;
    if (this.mode === 'distance') this.applyColours();
  }

  /** Per-vertex values of the current mode, or null with a reason. */
  values() {
    const g = this.mesh.geometry;
    if (this.mode === 'qc') return g.attributes._qc ? { v: g.attributes._qc.array } : { why: 'this mesh has no _QC attribute' };
    if (this.mode === 'logm') return g.attributes._log_m ? { v: g.attributes._log_m.array } : { why: 'this mesh has no _LOG_M attribute' };
    if (this.mode === 'distance') {
      if (g.attributes._distance && !this.moved) return { v: g.attributes._distance.array };
      if (!this.cloud) return { why: 'distance to the data of a snapshot needs the cloud file: upload it from this tab (the API does not send clouds back)' };
      if (!this.distances) this.distances = this.nearestDistances(g.attributes.position.array);
      return { v: this.distances };
    }
    return { why: null };
  }

  applyColours() {
    if (!this.mesh) return;
    const g = this.mesh.geometry;
    const n = g.attributes.position.count;
    const { v, why } = this.values();
    const colours = new Float32Array(n * 3);
    let text = '';
    if (v) {
      let lo; let hi; let t;
      if (this.mode === 'qc') {
        // As the .glb's own COLOR_0: log2(s1/s2) over [0, 1], blue conformal to red ≥ 2.
        lo = 1; hi = 2; t = (x) => Math.log2(Math.max(x, 1));
      } else {
        lo = quantile(v, 0.02); hi = quantile(v, 0.98);
        if (this.mode === 'distance') lo = 0;
        if (!(hi > lo)) hi = lo + 1;
        t = (x) => (x - lo) / (hi - lo);
      }
      const c = new THREE.Color();
      for (let i = 0; i < n; i++) {
        const [r, gg, b] = turbo(0.08 + 0.82 * t(v[i]));
        c.setRGB(r, gg, b, THREE.SRGBColorSpace);
        colours[3 * i] = c.r; colours[3 * i + 1] = c.g; colours[3 * i + 2] = c.b;
      }
      let sum = 0;
      for (let i = 0; i < n; i++) sum += v[i];
      const mean = sum / n;
      const name = { qc: 's1/s2', logm: 'log M', distance: 'distance to the data' }[this.mode];
      text = `${name}: blue ${fmt(lo)} to red ${fmt(hi)}${this.mode === 'qc' ? ' and above' : ''}; mean ${fmt(mean)}`;
      this.legend.dataset.mean = String(mean);
    } else {
      colours.fill(0.8);
      text = why || 'shading only';
      delete this.legend.dataset.mean;
    }
    this.legend.dataset.mode = this.mode;
    this.legend.textContent = text;
    g.setAttribute('color', new THREE.BufferAttribute(colours, 3));
    this.render();
  }

  /** Each mesh vertex's distance to the nearest cloud point (a uniform grid over the cloud). */
  nearestDistances(pos) {
    const p = this.cloud;
    const np = p.length / 3;
    if (!this.grid) {
      const min = [Infinity, Infinity, Infinity];
      const max = [-Infinity, -Infinity, -Infinity];
      for (let i = 0; i < np; i++) {
        for (let k = 0; k < 3; k++) {
          min[k] = Math.min(min[k], p[3 * i + k]);
          max[k] = Math.max(max[k], p[3 * i + k]);
        }
      }
      const ext = Math.max(max[0] - min[0], max[1] - min[1], max[2] - min[2]) || 1;
      const cell = ext / Math.max(1, Math.cbrt(np / 2));
      const dims = [0, 1, 2].map((k) => Math.max(1, Math.ceil((max[k] - min[k]) / cell) + 1));
      const key = (x, y, z) => (z * dims[1] + y) * dims[0] + x;
      const count = new Uint32Array(dims[0] * dims[1] * dims[2] + 1);
      const cellOf = new Uint32Array(np);
      for (let i = 0; i < np; i++) {
        const c = [0, 1, 2].map((k) => Math.floor((p[3 * i + k] - min[k]) / cell));
        cellOf[i] = key(c[0], c[1], c[2]);
        count[cellOf[i] + 1]++;
      }
      for (let i = 1; i < count.length; i++) count[i] += count[i - 1];
      const fill = count.slice();
      const order = new Uint32Array(np);
      for (let i = 0; i < np; i++) order[fill[cellOf[i]]++] = i;
      this.grid = { min, cell, dims, key, start: count, order };
    }
    const { min, cell, dims, key, start, order } = this.grid;
    const n = pos.length / 3;
    const out = new Float32Array(n);
    for (let v = 0; v < n; v++) {
      const x = pos[3 * v]; const y = pos[3 * v + 1]; const z = pos[3 * v + 2];
      const c = [x, y, z].map((q, k) => Math.min(dims[k] - 1, Math.max(0, Math.floor((q - min[k]) / cell))));
      let best = Infinity;
      for (let r = 0; ; r++) {
        // Cells in the shell at Chebyshev distance r; stop when no nearer point can remain.
        for (let dz = -r; dz <= r; dz++) {
          const cz = c[2] + dz;
          if (cz < 0 || cz >= dims[2]) continue;
          for (let dy = -r; dy <= r; dy++) {
            const cy = c[1] + dy;
            if (cy < 0 || cy >= dims[1]) continue;
            for (let dx = -r; dx <= r; dx++) {
              if (Math.max(Math.abs(dx), Math.abs(dy), Math.abs(dz)) !== r) continue;
              const cx = c[0] + dx;
              if (cx < 0 || cx >= dims[0]) continue;
              const k = key(cx, cy, cz);
              for (let j = start[k]; j < start[k + 1]; j++) {
                const i = order[j];
                const ddx = p[3 * i] - x; const ddy = p[3 * i + 1] - y; const ddz = p[3 * i + 2] - z;
                const d = ddx * ddx + ddy * ddy + ddz * ddz;
                if (d < best) best = d;
              }
            }
          }
        }
        if (best <= (r * cell) ** 2 || r > Math.max(...dims)) break;
      }
      out[v] = Math.sqrt(best);
    }
    return out;
  }
}

export function fmt(x) {
  if (x === null || x === undefined || Number.isNaN(x)) return '–';
  if (typeof x !== 'number') return String(x);
  if (Number.isInteger(x)) return String(x);
  const a = Math.abs(x);
  if (a !== 0 && (a < 1e-3 || a >= 1e5)) return x.toExponential(3);
  return x.toPrecision(4);
}

/**
 * The points of a cloud file this tab uploaded, as a Float32Array, or null for files this
 * page cannot read (a .glb) or files with faces (the server samples those itself).
 */
export async function cloudPoints(file) {
  const name = file.name.toLowerCase();
  const buf = await file.arrayBuffer();
  const head = new TextDecoder().decode(new Uint8Array(buf, 0, Math.min(buf.byteLength, 4)));
  if (head.startsWith('ply')) {
    const g = new PLYLoader().parse(buf);
    if (g.index) return null;
    return Float32Array.from(g.attributes.position.array);
  }
  if (name.endsWith('.glb') || head === 'glTF') return null;
  const text = new TextDecoder().decode(buf);
  const out = [];
  let faces = false;
  for (const line of text.split(/\r?\n/)) {
    const t = line.trim();
    if (!t || t.startsWith('#')) continue;
    if (t.startsWith('f ')) { faces = true; break; }
    const parts = t.replace(/^v\s+/, '').split(/[\s,;]+/);
    if (/^[a-z]/i.test(t) && !t.startsWith('v ')) continue;
    const xyz = parts.slice(0, 3).map(Number);
    if (xyz.length === 3 && xyz.every(Number.isFinite)) out.push(...xyz);
  }
  return faces || !out.length ? null : Float32Array.from(out);
}
