// Deform a glTF with three.js itself, for the Python tests: `node deform.mjs JOB.json`.
//
// The job names a rig file, the mesh nodes whose vertices to write (glTF node indices, in order; each node's
// primitives in file order, as `psd pose --vertices` writes them) and the frames:
//   {"rig": "...", "meshes": [3], "out": "OUT.f32", "live": true, "frames": [{"set": {"elbow": 90}, "joints": {"2": [x, y, z, w]}}]}
//     every frame starts from the rest pose; `joints` sets local rotations (as IK or physics would), then
//     `set` sets axes through PoseSpaceDeformer.set, then PoseSpaceDeformer.update() reads the joints;
//   {"rig": "...", "meshes": [3], "out": "OUT.f32", "clip": "Walk", "times": [0, 0.5]}
//     plays the clip with three.js's AnimationMixer at each time (the baked morph weights and the joints).
// Each vertex is three.js's own CPU path: Mesh.getVertexPosition (the morph targets at morphTargetInfluences),
// SkinnedMesh.applyBoneTransform for skinned meshes (inside getVertexPosition), then the object's matrixWorld.
// Writes float32 (frames x vertices x 3) to `out` and one JSON line on stdout: {"vertices": V, "frames": F,
// "axes": [...], "weights": [[...]]}.
import { readFileSync, writeFileSync } from 'node:fs';
import * as THREE from '../../runtimes/three/node_modules/three/build/three.module.js';
import { GLTFLoader } from '../../runtimes/three/node_modules/three/examples/jsm/loaders/GLTFLoader.js';
import { PoseSpaceDeformer } from '../../runtimes/three/psd.js';

const job = JSON.parse(readFileSync(process.argv[2], 'utf8'));
const bytes = readFileSync(job.rig);
const gltf = await new Promise((resolve, reject) => {
  new GLTFLoader().parse(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength), '', resolve, reject);
});

const nodes = new Map();
gltf.scene.traverse((o) => {
  const a = gltf.parser.associations.get(o);
  if (a && a.nodes !== undefined && !nodes.has(a.nodes)) nodes.set(a.nodes, o);
});
const meshes = job.meshes.flatMap((index) => {
  const object = nodes.get(index);
  if (!object) throw new Error(`node ${index} is not in the scene`);
  if (object.isMesh) return [object];
  return object.children.filter((c) => c.isMesh && gltf.parser.associations.get(c)?.nodes === undefined);
});
const rest = new Map();
gltf.scene.traverse((o) => rest.set(o, [o.position.clone(), o.quaternion.clone(), o.scale.clone()]));
const toRest = () => { for (const [o, [p, q, s]] of rest) { o.position.copy(p); o.quaternion.copy(q); o.scale.copy(s); } };

const total = meshes.reduce((n, m) => n + m.geometry.attributes.position.count, 0);
const frames = job.live ? job.frames : job.times;
const out = new Float32Array(frames.length * total * 3);
const v = new THREE.Vector3();
let deformer = null;
let mixer = null;
let action = null;
let clip = null;
if (job.live) deformer = new PoseSpaceDeformer(gltf);
if (job.clip !== undefined) {
  clip = gltf.animations.find((c) => c.name === job.clip);
  if (!clip) throw new Error(`no clip ${job.clip}; the file has ${gltf.animations.map((c) => c.name).join(', ')}`);
  mixer = new THREE.AnimationMixer(gltf.scene);
  action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1); // a clip's last key is its last pose, as psd clamps (LoopRepeat shows the first)
  action.clampWhenFinished = true;
  action.play();
}
const weights = [];
frames.forEach((frame, f) => {
  toRest();
  if (job.live) {
    for (const [index, q] of Object.entries(frame.joints || {})) nodes.get(Number(index)).quaternion.fromArray(q);
    for (const [name, value] of Object.entries(frame.set || {})) deformer.set(name, value);
    deformer.update();
    weights.push(Object.fromEntries(deformer.weights));
  } else {
    // A new mixer for every frame: an AnimationMixer evaluated once carries state into the next evaluation (its
    // property mixers' saved originals), and RobotExpressive's Walking at 0.5 s came out 0.83 apart the second
    // time; a player that starts a clip fresh is what psd pose --animation --time is.
    mixer.stopAllAction();
    mixer.uncacheRoot(gltf.scene);
    mixer = new THREE.AnimationMixer(gltf.scene);
    action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    mixer.setTime(frame);
    weights.push(meshes.map((m) => Array.from(m.morphTargetInfluences || [])));
  }
  gltf.scene.updateMatrixWorld(true);
  let k = f * total * 3;
  for (const mesh of meshes) {
    const count = mesh.geometry.attributes.position.count;
    for (let i = 0; i < count; i++) {
      mesh.getVertexPosition(i, v);
      v.applyMatrix4(mesh.matrixWorld);
      out[k++] = v.x; out[k++] = v.y; out[k++] = v.z;
    }
  }
});
writeFileSync(job.out, Buffer.from(out.buffer));
console.log(JSON.stringify({ vertices: total, frames: frames.length, axes: deformer ? deformer.axes : [], weights }));
