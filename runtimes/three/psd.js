// Pose-space deformation for three.js: the correctives of a psd rig, live.
//
//   import { PoseSpaceDeformer } from './psd.js';
//   const gltf = await new GLTFLoader().loadAsync('rig.glb');
//   const psd = new PoseSpaceDeformer(gltf);
//   psd.set('elbow', 90);          // or move the joints any way you like: IK, physics, an AnimationMixer
//   psd.update();                  // each frame, after the joints moved and before rendering
//
// A rig made with `psd` is a glTF file whose root `extras.psd` holds its pose space (docs/rig-format.md, versions 1
// and 2) and whose morph targets hold the examples' correctives in the rest frame. Per frame, `update()` reads the
// driving joints' local rotations, turns them into axis values (the twist about `rotation_axis`, or the two swing
// components about `twist_axis`, exactly as docs/rig-format.md defines them), evaluates each driver's cardinal
// weights (the Lagrange form of the RBF solve, `ℓ(u) = (A⁻¹ a(u))[:N]`, with the small system inverted once here in
// the constructor) and writes them to `morphTargetInfluences` of the affected meshes; three.js then applies the
// morph targets before skinning, as PSD does. Helper joints get their interpolated offsets on top of whatever
// transform they had. One ES module, no build step, importing only three.

import { Quaternion, Vector3 } from 'three';

/** The rig-format versions this runtime reads. */
export const SUPPORTED_VERSIONS = [1, 2];

/** An example closer than this to the default pose (normalised units) is the default pose (no implicit example). */
const IMPLICIT_DEFAULT_TOLERANCE = 1e-9;
/** Below this |q| a quaternion is the zero quaternion (normalising it would amplify rounding to a random turn). */
const QUAT_ZERO_NORM = 1e-12;

/** Every fault of a rig this runtime cannot play: names the field (a JSON pointer) and what was expected. */
export class PoseSpaceError extends Error {
  constructor(message, pointer) {
    super(pointer ? `${message} (${pointer})` : message);
    this.name = 'PoseSpaceError';
    this.pointer = pointer;
  }
}

// ------------------------------------------------------------------------------------------------ kernels
// name -> [psi(r, sigma), shaped (sigma matters), definiteness sign: smoothing adds sign·λ to the diagonal]
const KERNELS = {
  gaussian: [(r, s) => Math.exp(-(r * r) / (2 * s * s)), true, 1],
  linear: [(r) => r, false, -1],
  cubic: [(r) => r * r * r, false, 1],
  thin_plate: [(r) => (r > 0 ? r * r * Math.log(r) : 0), false, 1],
  multiquadric: [(r, s) => Math.sqrt(r * r + s * s), true, -1],
  inverse_multiquadric: [(r, s) => 1 / Math.sqrt(r * r + s * s), true, 1],
};

// ------------------------------------------------------------------------------------------------ small math
function distance(a, b) {
  let s = 0;
  for (let i = 0; i < a.length; i++) s += (a[i] - b[i]) * (a[i] - b[i]);
  return Math.sqrt(s);
}

function polynomialBasis(u, degree) {
  if (degree < 0) return [];
  return degree === 0 ? [1] : [1, ...u];
}

/** The inverse of a square matrix (array of rows), Gauss-Jordan with partial pivoting, float64. */
function invert(a, pointer) {
  const n = a.length;
  const m = a.map((row, i) => [...row, ...Array.from({ length: n }, (_, j) => (i === j ? 1 : 0))]);
  for (let c = 0; c < n; c++) {
    let p = c;
    for (let r = c + 1; r < n; r++) if (Math.abs(m[r][c]) > Math.abs(m[p][c])) p = r;
    if (!(Math.abs(m[p][c]) > 0)) throw new PoseSpaceError('the pose-space system is singular: two examples at one pose, or too few examples for the polynomial', pointer);
    [m[c], m[p]] = [m[p], m[c]];
    const d = m[c][c];
    for (let j = 0; j < 2 * n; j++) m[c][j] /= d;
    for (let r = 0; r < n; r++) {
      if (r === c || m[r][c] === 0) continue;
      const f = m[r][c];
      for (let j = 0; j < 2 * n; j++) m[r][j] -= f * m[c][j];
    }
  }
  return m.map((row) => row.slice(n));
}

function normalised(v, pointer) {
  const n = Math.hypot(v[0], v[1], v[2]);
  if (!(n > 1e-12)) throw new PoseSpaceError('expected a nonzero direction', pointer);
  return [v[0] / n, v[1] / n, v[2] / n];
}

/** Twist angle (radians, in (-π, π]) of `q` about the unit `axis` (docs/rig-format.md, viewer.core.transforms). */
function twistAngle(q, axis) {
  let proj = q.x * axis[0] + q.y * axis[1] + q.z * axis[2];
  let w = q.w;
  if (w < 0) { proj = -proj; w = -w; }
  const angle = 2 * Math.atan2(proj, w);
  return angle <= -Math.PI ? angle + 2 * Math.PI : angle;
}

/** `q = swing ⊗ twist` with the twist about the unit `axis`: [swing, twist] (the identity twist at a 180° swing). */
function swingTwist(q, axis) {
  const proj = q.x * axis[0] + q.y * axis[1] + q.z * axis[2];
  const twist = new Quaternion(proj * axis[0], proj * axis[1], proj * axis[2], q.w);
  const n = Math.hypot(twist.x, twist.y, twist.z, twist.w);
  if (n > QUAT_ZERO_NORM) twist.set(twist.x / n, twist.y / n, twist.z / n, twist.w / n);
  else twist.set(0, 0, 0, 1);
  const swing = q.clone().multiply(twist.clone().conjugate());
  return [swing, twist];
}

function quatFromAxisAngle(axis, angle) {
  const s = Math.sin(angle / 2);
  return new Quaternion(axis[0] * s, axis[1] * s, axis[2] * s, Math.cos(angle / 2));
}

function quatToRotvec(q) {
  let { x, y, z, w } = q;
  if (w < 0) { x = -x; y = -y; z = -z; w = -w; }
  const s = Math.hypot(x, y, z);
  const angle = 2 * Math.atan2(s, w);
  const f = s > 1e-12 ? angle / s : 2 / Math.max(w, 1e-300);
  return [x * f, y * f, z * f];
}

function quatFromRotvec(v) {
  const angle = Math.hypot(v[0], v[1], v[2]);
  const k = angle > 1e-12 ? Math.sin(angle / 2) / angle : 0.5;
  return new Quaternion(v[0] * k, v[1] * k, v[2] * k, Math.cos(angle / 2));
}

/** (t, b1, b2) of a swing axis: b1 the first of local X, Y, Z least aligned with t, made ⊥ t; b2 = t × b1. */
function swingBasis(twistAxis) {
  const t = twistAxis;
  let best = 0;
  for (let i = 1; i < 3; i++) if (Math.abs(t[i]) + i * 1e-12 < Math.abs(t[best]) + best * 1e-12) best = i;
  const e = [0, 0, 0];
  e[best] = 1;
  const d = e[0] * t[0] + e[1] * t[1] + e[2] * t[2];
  const b1 = normalised([e[0] - d * t[0], e[1] - d * t[1], e[2] - d * t[2]]);
  const b2 = [t[1] * b1[2] - t[2] * b1[1], t[2] * b1[0] - t[0] * b1[2], t[0] * b1[1] - t[1] * b1[0]];
  return [t, b1, b2];
}

const DEG = Math.PI / 180;

// ------------------------------------------------------------------------------------------------ reading the file
function finiteNumber(value, fallback, pointer) {
  if (value === undefined) return fallback;
  if (typeof value !== 'number' || !Number.isFinite(value)) throw new PoseSpaceError(`expected a finite number, got ${JSON.stringify(value)}`, pointer);
  return value;
}

function vector3(value, fallback, pointer) {
  if (value === undefined) return fallback;
  if (!Array.isArray(value) || value.length !== 3 || !value.every((x) => typeof x === 'number' && Number.isFinite(x))) {
    throw new PoseSpaceError(`expected 3 finite numbers, got ${JSON.stringify(value)}`, pointer);
  }
  return normalised(value, pointer);
}

/** The first skinned or morphed mesh node, else the first mesh node (docs/rig-format.md's default). */
function defaultMeshNode(json) {
  const nodes = json.nodes || [];
  const meshNodes = nodes.map((n, i) => [n, i]).filter(([n]) => n.mesh !== undefined);
  for (const [n, i] of meshNodes) {
    const mesh = (json.meshes || [])[n.mesh] || {};
    if (n.skin !== undefined || (mesh.primitives || []).some((p) => (p.targets || []).length)) return i;
  }
  return meshNodes.length ? meshNodes[0][1] : undefined;
}

/** The version-1 pose space as version 2 (docs/rig-format.md's table); pointers keep the version-1 paths. */
function asVersion2(psd) {
  if ((psd.version ?? 1) !== 1) return { psd, pointers: (p) => p };
  const meshNode = psd.mesh_node;
  const v2 = {
    version: 1,
    meshes: meshNode === undefined ? undefined : [{ node: meshNode }],
    drivers: [{
      name: 'pose',
      axes: psd.axes || [],
      examples: (psd.examples || []).map((e) => ({ ...e, targets: [{ mesh: 0, target: e.target }] })),
      solver: psd.solver,
    }],
  };
  // /extras/psd/drivers/0/axes/1 reads /extras/psd/axes/1 in a version-1 file
  const pointers = (p) => p.replace('/drivers/0/', '/').replace(/\/targets\/0\/target$/, '/target');
  return { psd: v2, pointers };
}

/**
 * The pose space of a three.js glTF (a `GLTFLoader` result) played live: its axes are set (`set`) or read from the
 * joints, and `update()` writes the cardinal weights of every driver to the morph targets of its meshes.
 */
export class PoseSpaceDeformer {
  /**
   * @param {object} gltf what `GLTFLoader` gives (`gltf.parser.json` is read for `extras.psd`, `gltf.parser.associations`
   *   maps the scene's objects to glTF node indices)
   * @throws {PoseSpaceError} for a file without `extras.psd`, another version, weighted PSD (per-vertex weights no
   *   morph target can carry), `sigma: "auto"` on a shaped kernel (psd resolves it; write the number), or a field
   *   that is not what docs/rig-format.md says
   */
  constructor(gltf) {
    const json = gltf && gltf.parser && gltf.parser.json;
    if (!json) throw new PoseSpaceError('expected a GLTFLoader result (gltf.parser.json is missing)');
    let root = '/extras/psd';
    let psd = json.extras && json.extras.psd;
    if (psd === undefined) {
      const scene = json.scene ?? 0;
      psd = json.scenes && json.scenes[scene] && json.scenes[scene].extras && json.scenes[scene].extras.psd;
      root = `/scenes/${scene}/extras/psd`;
    }
    if (psd === undefined || psd === null) throw new PoseSpaceError('this glTF has no pose space (extras.psd): it is not a psd rig', '/extras/psd');
    if (typeof psd !== 'object' || Array.isArray(psd)) throw new PoseSpaceError('expected extras.psd to be an object', root);
    const version = psd.version ?? 1;
    if (!SUPPORTED_VERSIONS.includes(version)) {
      throw new PoseSpaceError(`rig format version ${JSON.stringify(version)}; this runtime reads versions ${SUPPORTED_VERSIONS.join(' and ')}`, `${root}/version`);
    }
    this.version = version;
    this.json = json;
    const { psd: spec, pointers } = asVersion2(psd);
    const at = (p) => root + pointers(p);

    // glTF node index -> three.js object
    this.nodes = new Map();
    const scenes = gltf.scenes && gltf.scenes.length ? gltf.scenes : [gltf.scene];
    for (const scene of scenes) {
      scene.traverse((object) => {
        const a = gltf.parser.associations.get(object);
        if (a && a.nodes !== undefined && !this.nodes.has(a.nodes)) this.nodes.set(a.nodes, object);
      });
    }
    const node = (index, name, pointer) => this._node(index, name, pointer);

    // the deformed meshes: each a list of three.js meshes (one per primitive), sharing the morph target indices
    const meshSpecs = spec.meshes ?? [{ node: defaultMeshNode(json) }];
    this.meshes = meshSpecs.map((m, i) => {
      const object = node(m.node, m.name, at(`/meshes/${i}/node`));
      const found = [];
      object.traverse((o) => {
        const a = gltf.parser.associations.get(o);
        if (o.isMesh && o.morphTargetInfluences && (o === object || (a && a.nodes === undefined && o.parent === object))) found.push(o);
      });
      return found;
    });

    // drivers
    const drivers = spec.drivers || [];
    if (!Array.isArray(drivers)) throw new PoseSpaceError('expected an array of drivers', at('/drivers'));
    this._axes = new Map();
    this._drivers = drivers.map((d, di) => this._driver(d, di, at, node));
    this.weights = new Map(); // example name -> its cardinal weight at the last update()
  }

  _node(index, name, pointer) {
    const nodes = this.json.nodes || [];
    if (Number.isInteger(index) && name !== undefined && nodes[index] && nodes[index].name !== name) {
      const again = nodes.findIndex((n) => n.name === name);
      if (again >= 0) {
        console.warn(`psd: node ${index} is not named ${JSON.stringify(name)}: found it again as node ${again} (the file's nodes were renumbered) (${pointer})`);
        index = again;
      }
    } else if (!Number.isInteger(index) && name !== undefined) {
      index = nodes.findIndex((n) => n.name === name);
    }
    const object = this.nodes.get(index);
    if (!Number.isInteger(index) || !object) throw new PoseSpaceError(`expected a node index of this file's scene, got ${JSON.stringify(index)}`, pointer);
    return object;
  }

  _driver(d, di, at, node) {
    const where = `/drivers/${di}`;
    const solver = d.solver || {};
    const method = solver.method ?? 'rbf';
    const kernel = solver.kernel ?? 'gaussian';
    if (!['rbf', 'shepard'].includes(method)) throw new PoseSpaceError(`unknown method ${JSON.stringify(method)}, expected rbf or shepard`, at(`${where}/solver/method`));
    if (method === 'rbf' && !KERNELS[kernel]) throw new PoseSpaceError(`unknown kernel ${JSON.stringify(kernel)}, expected one of ${Object.keys(KERNELS).join(', ')}`, at(`${where}/solver/kernel`));
    if (solver.weighted && method === 'rbf') {
      throw new PoseSpaceError('weighted PSD gives every vertex its own weights, which morph targets cannot carry; this runtime plays plain PSD (solver.weighted false)', at(`${where}/solver/weighted`));
    }
    let sigma = solver.sigma ?? 0.35;
    const shaped = method === 'rbf' && KERNELS[kernel][1];
    if (sigma === 'auto') {
      if (shaped) throw new PoseSpaceError('sigma "auto" is chosen by psd when it loads the rig (leave-one-out); write the chosen number into the file (psd info shows it)', at(`${where}/solver/sigma`));
      sigma = 1;
    }
    sigma = finiteNumber(sigma, 0.35, at(`${where}/solver/sigma`));
    const smoothing = finiteNumber(solver.smoothing, 0, at(`${where}/solver/smoothing`));
    const polynomial = finiteNumber(solver.polynomial, -1, at(`${where}/solver/polynomial`));
    const power = finiteNumber(solver.power, 2, at(`${where}/solver/power`));

    const axes = (d.axes || []).map((a, i) => {
      const p = (f) => at(`${where}/axes/${i}${f}`);
      if (typeof a.name !== 'string' || !a.name) throw new PoseSpaceError('expected an axis name', p('/name'));
      if (this._axes.has(a.name)) throw new PoseSpaceError(`axis name ${JSON.stringify(a.name)} is used twice`, p('/name'));
      const min = finiteNumber(a.min, -1, p('/min'));
      const max = finiteNumber(a.max, 1, p('/max'));
      if (!(max > min)) throw new PoseSpaceError(`expected max > min, got [${min}, ${max}]`, p('/max'));
      const def = finiteNumber(a.default, min <= 0 && 0 <= max ? 0 : min, p('/default'));
      const axis = { name: a.name, min, max, default: def, value: def, driver: di, kind: 'abstract' };
      if (a.joint !== undefined && a.joint !== null) {
        axis.joint = node(a.joint, a.joint_name, p('/joint'));
        axis.jointIndex = a.joint;
        const jointDef = (this.json.nodes || [])[a.joint] || {};
        axis.rest = jointDef.rotation ? new Quaternion().fromArray(jointDef.rotation) : axis.joint.quaternion.clone();
        if (a.swing !== undefined) {
          if (a.swing !== 'x' && a.swing !== 'y') throw new PoseSpaceError(`expected swing "x" or "y", got ${JSON.stringify(a.swing)}`, p('/swing'));
          axis.kind = 'swing';
          axis.swing = a.swing;
          axis.twistAxis = vector3(a.twist_axis, this._childDirection(a.joint), p('/twist_axis'));
          axis.basis = swingBasis(axis.twistAxis);
        } else {
          axis.kind = 'twist';
          axis.rotationAxis = vector3(a.rotation_axis, [0, 0, 1], p('/rotation_axis'));
        }
      }
      this._axes.set(a.name, axis);
      return axis;
    });
    const u = (pose, pointer) => axes.map((a) => {
      const v = pose[a.name] === undefined ? a.default : finiteNumber(pose[a.name], a.default, `${pointer}/${a.name}`);
      return (v - a.default) / (a.max - a.min);
    });
    const examples = (d.examples || []).map((e, k) => {
      const p = (f) => at(`${where}/examples/${k}${f}`);
      for (const name of Object.keys(e.pose || {})) {
        if (!axes.some((a) => a.name === name)) throw new PoseSpaceError(`example pose names ${JSON.stringify(name)}, not an axis of its driver`, p(`/pose/${name}`));
      }
      const targets = (e.targets || []).map((t, j) => {
        const mesh = this.meshes[t.mesh ?? 0];
        if (!mesh) throw new PoseSpaceError(`expected a mesh index 0..${this.meshes.length - 1}`, p(`/targets/${j}/mesh`));
        const count = mesh.length ? mesh[0].morphTargetInfluences.length : 0;
        if (!Number.isInteger(t.target) || t.target < 0 || t.target >= count) throw new PoseSpaceError(`expected a morph target 0..${count - 1}`, p(`/targets/${j}/target`));
        return [t.mesh ?? 0, t.target];
      });
      const helpers = (e.helpers || []).map((h, j) => {
        const q = h.rotation ?? [0, 0, 0, 1];
        const rotation = new Quaternion(q[0], q[1], q[2], q[3]).normalize();
        if (rotation.w < 0) rotation.set(-rotation.x, -rotation.y, -rotation.z, -rotation.w);
        const t = h.translation ?? [0, 0, 0];
        return { joint: node(h.joint, h.joint_name, p(`/helpers/${j}/joint`)), rotation, translation: new Vector3(t[0], t[1], t[2]) };
      });
      return { name: e.name ?? `example_${k}`, center: u(e.pose || {}, p('/pose')), targets, helpers };
    });

    // the basis: the examples, and the default pose as an implicit zero example unless one sits there
    const centers = examples.map((e) => e.center);
    const basis = [...examples];
    if (!centers.length || Math.min(...centers.map((c) => Math.hypot(...c))) > IMPLICIT_DEFAULT_TOLERANCE) {
      basis.unshift({ name: '(default pose)', center: axes.map(() => 0), targets: [], helpers: [] });
    }
    const driver = { name: d.name ?? `driver_${di}`, axes, basis, method, kernel, sigma, smoothing, polynomial, power };
    if (method === 'rbf') {
      const n = basis.length;
      const psi = KERNELS[kernel][0];
      const sign = KERNELS[kernel][2];
      const poly = polynomialBasis(axes.map(() => 0), polynomial).length;
      if (n < poly) throw new PoseSpaceError(`${n} examples cannot fit a degree-${polynomial} polynomial`, at(`${where}/solver/polynomial`));
      const a = Array.from({ length: n + poly }, () => new Array(n + poly).fill(0));
      for (let i = 0; i < n; i++) {
        for (let j = 0; j < n; j++) a[i][j] = psi(distance(basis[i].center, basis[j].center), sigma);
        a[i][i] += sign * smoothing;
        const p = polynomialBasis(basis[i].center, polynomial);
        for (let j = 0; j < poly; j++) { a[i][n + j] = p[j]; a[n + j][i] = p[j]; }
      }
      const inverse = invert(a, at(`${where}/examples`));
      driver.inverse = inverse.map((row) => row.slice(0, n)); // (N+P) x N: ℓ = a(u)ᵀ A⁻¹[:, :N], A symmetric
    }
    return driver;
  }

  /** The local direction to a joint's first child, else +Y: a swing axis's default twist axis. */
  _childDirection(index) {
    const def = (this.json.nodes || [])[index] || {};
    const child = (def.children || [])[0];
    const c = child === undefined ? undefined : (this.json.nodes || [])[child];
    let t = c && c.translation;
    if (c && !t && c.matrix) t = [c.matrix[12], c.matrix[13], c.matrix[14]];
    if (t && Math.hypot(t[0], t[1], t[2]) > 1e-12) return normalised(t);
    return [0, 1, 0];
  }

  /** Every axis: `{name, min, max, default, value, kind ('twist', 'swing', 'abstract'), driver, joint}`. */
  get axes() {
    return [...this._axes.values()].map((a) => ({
      name: a.name, min: a.min, max: a.max, default: a.default, value: a.kind === 'abstract' ? a.value : this.read(a.name),
      kind: a.kind, driver: this._drivers[a.driver].name, joint: a.joint ? a.joint.name : undefined,
    }));
  }

  _axis(name) {
    const a = this._axes.get(name);
    if (!a) throw new PoseSpaceError(`unknown axis ${JSON.stringify(name)}; the rig has ${[...this._axes.keys()].join(', ') || 'none'}`);
    return a;
  }

  /** The joint's rotation relative to its rest rotation, `q_rest⁻¹ · q_local`. */
  _relative(a) {
    return a.rest.clone().conjugate().multiply(a.joint.quaternion);
  }

  /** An axis's value now: abstract axes as set, joint axes read from their joint's local rotation (degrees). */
  read(name) {
    const a = this._axis(name);
    if (a.kind === 'abstract') return a.value;
    const q = this._relative(a);
    if (a.kind === 'twist') return twistAngle(q, a.rotationAxis) / DEG;
    const [t, b1, b2] = a.basis;
    const s = quatToRotvec(swingTwist(q, t)[0]);
    const along = a.swing === 'x' ? b1 : b2;
    return (s[0] * along[0] + s[1] * along[1] + s[2] * along[2]) / DEG;
  }

  /**
   * Set an axis: an abstract one to `value`; a joint axis turns its joint to that value as `psd pose --pose` does:
   * a twist axis `q_local = q_rest · swing · q(rotation_axis, value)` keeping the joint's swing, a swing component
   * `q_local = q_rest · swing(x b₁ + y b₂) · twist` keeping the other component and the twist.
   */
  set(name, value) {
    const a = this._axis(name);
    if (typeof value !== 'number' || !Number.isFinite(value)) throw new PoseSpaceError(`axis ${JSON.stringify(name)}: expected a finite number, got ${value}`);
    if (a.kind === 'abstract') {
      a.value = value;
      return this;
    }
    const q = this._relative(a);
    let local;
    if (a.kind === 'twist') {
      const [swing] = swingTwist(q, a.rotationAxis);
      local = a.rest.clone().multiply(swing).multiply(quatFromAxisAngle(a.rotationAxis, value * DEG));
    } else {
      const [t, b1, b2] = a.basis;
      const [swing, twist] = swingTwist(q, t);
      const s = quatToRotvec(swing);
      let x = (s[0] * b1[0] + s[1] * b1[1] + s[2] * b1[2]) / DEG;
      let y = (s[0] * b2[0] + s[1] * b2[1] + s[2] * b2[2]) / DEG;
      if (a.swing === 'x') x = value; else y = value;
      const v = [0, 1, 2].map((i) => (x * b1[i] + y * b2[i]) * DEG);
      local = a.rest.clone().multiply(quatFromRotvec(v)).multiply(twist);
    }
    a.joint.quaternion.copy(local);
    return this;
  }

  /** Each basis function's cardinal weight at a driver's pose `u` (normalised): RBF's ℓ(u), or Shepard's weights. */
  _cardinal(d, u) {
    const n = d.basis.length;
    if (d.method === 'shepard') {
      if (!u.length) return d.basis.map(() => 1 / n);
      const diff = d.basis.map((b) => b.center.map((c, i) => u[i] - c));
      const scale = Math.max(...diff.map((r) => Math.max(...r.map(Math.abs))));
      const r = diff.map((row) => Math.hypot(...row.map((x) => (scale > 0 ? x / scale : 0))));
      const rMin = Math.min(...r);
      const w = rMin === 0 ? r.map((x) => (x === 0 ? 1 : 0)) : r.map((x) => (rMin / x) ** d.power);
      const total = w.reduce((s, x) => s + x, 0);
      return w.map((x) => x / total);
    }
    const psi = KERNELS[d.kernel][0];
    const a = [...d.basis.map((b) => psi(distance(u, b.center), d.sigma)), ...polynomialBasis(u, d.polynomial)];
    const out = new Array(n).fill(0);
    for (let i = 0; i < a.length; i++) {
      if (a[i] === 0) continue;
      const row = d.inverse[i];
      for (let k = 0; k < n; k++) out[k] += a[i] * row[k];
    }
    return out;
  }

  /**
   * Read the joints, compute every driver's cardinal weights and write them to the morph targets of its examples
   * (targets no example names, the file's own blend shapes, are left as they are), then give helper joints their
   * offsets. Call it each frame after the joints moved (an `AnimationMixer`, IK, `set`) and before rendering.
   * @returns {PoseSpaceDeformer} this
   */
  update() {
    const influences = new Map(); // "mesh/target" -> summed weight
    const helpers = new Map(); // joint -> {q: [x,y,z,w] sum, t: Vector3 sum, total}
    for (const d of this._drivers) {
      const u = d.axes.map((a) => (this.read(a.name) - a.default) / (a.max - a.min));
      const w = this._cardinal(d, u);
      d.basis.forEach((b, k) => {
        if (b.targets.length || b.helpers.length || b.name !== '(default pose)') this.weights.set(b.name, w[k]);
        for (const [m, t] of b.targets) influences.set(`${m}/${t}`, (influences.get(`${m}/${t}`) || 0) + w[k]);
        for (const h of b.helpers) {
          const acc = helpers.get(h.joint) || { q: [0, 0, 0, 0], t: new Vector3(), total: 0 };
          acc.q[0] += w[k] * h.rotation.x; acc.q[1] += w[k] * h.rotation.y;
          acc.q[2] += w[k] * h.rotation.z; acc.q[3] += w[k] * h.rotation.w;
          acc.t.addScaledVector(h.translation, w[k]);
          acc.total += w[k];
          helpers.set(h.joint, acc);
        }
      });
    }
    for (const [key, value] of influences) {
      const [m, t] = key.split('/').map(Number);
      for (const mesh of this.meshes[m]) mesh.morphTargetInfluences[t] = value;
    }
    this._applyHelpers(helpers);
    return this;
  }

  /** Helper offsets on top of each helper's own transform (what the app or an animation gave it since the last
   * update; the rest transform at first): `R · q_offset`, `T + t_offset` (docs/rig-format.md). */
  _applyHelpers(sums) {
    this._helperState = this._helperState || new Map();
    for (const [joint, acc] of sums) {
      const q = acc.q;
      q[3] += 1 - acc.total;
      const n = Math.hypot(...q);
      const offset = n > QUAT_ZERO_NORM ? new Quaternion(q[0] / n, q[1] / n, q[2] / n, q[3] / n) : new Quaternion();
      let state = this._helperState.get(joint);
      const moved = !state || !state.writtenQ.equals(joint.quaternion) || !state.writtenT.equals(joint.position);
      if (moved) state = { baseQ: joint.quaternion.clone(), baseT: joint.position.clone() };
      joint.quaternion.copy(state.baseQ).multiply(offset);
      joint.position.copy(state.baseT).add(acc.t);
      state.writtenQ = joint.quaternion.clone();
      state.writtenT = joint.position.clone();
      this._helperState.set(joint, state);
    }
  }
}
