// The avatar: the synthesizer's face as glTF (synthesizer/gltf_export.py), driven by wire frames.
// FAP values (a layered frame's laid over the expression model's, residual.js) -> the tables'
// amplitudes (residual.js's interpret) -> one weight per column of the deformation matrix B (the glTF's morph targets), and
// the face is neutral + B f exactly as synthesizer/deformation.py computes it; the pose turns the
// "head" node; normals are recomputed from the deformed face (area-weighted, as the synthesizer's).
// The weighted sum runs here, on the CPU, over each target's moved vertices only (about 0.5 ms),
// rather than in three.js's morph-target vertex shader: that loops over all 77 targets for every
// vertex, which on a software GL (a headless browser, a machine without a GPU) is most of a frame.
// A part whose weights are those it was last posed with (the eyes without gaze, the jaw at rest)
// is neither rebuilt nor uploaded again.

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { vertexNormals } from './normals.js';
import { applyResidual, interpret } from './residual.js';
import { Synthesis } from './synthesis.js';

const FORMAT = 'ninebyte-avatar/1';
const DEG = Math.PI / 180;
const clamp = (v, lo, hi) => Math.min(Math.max(v, lo), hi);

/** One mesh's morph targets as (moved vertex rows, their deltas), taken out of three.js's morph path. */
function takeTargets(mesh, column) {
  const geometry = mesh.geometry;
  const morphs = geometry.morphAttributes.position ?? [];
  const names = Object.entries(mesh.morphTargetDictionary ?? {});
  const targets = names.map(([name, i]) => {
    const delta = morphs[i].array;
    const rows = [];
    for (let r = 0; 3 * r < delta.length; r++) {
      if (delta[3 * r] || delta[3 * r + 1] || delta[3 * r + 2]) rows.push(r);
    }
    const values = new Float32Array(3 * rows.length);
    rows.forEach((r, j) => values.set(delta.subarray(3 * r, 3 * r + 3), 3 * j));
    return { column: column.get(name), rows: Int32Array.from(rows), values };
  });
  geometry.morphAttributes = {};
  mesh.morphTargetInfluences = undefined;
  mesh.morphTargetDictionary = undefined;
  const position = geometry.attributes.position;
  position.setUsage(THREE.DynamicDrawUsage);
  geometry.attributes.normal.setUsage(THREE.DynamicDrawUsage);
  return { mesh, targets, base: Float32Array.from(position.array), index: geometry.index.array, posedWith: null };
}

export async function loadAvatar(url) {
  const gltf = await new GLTFLoader().loadAsync(url);
  return new Avatar(gltf.scene);
}

export class Avatar {
  constructor(scene) {
    const description = scene.userData.ninebyte;
    if (!description || description.format !== FORMAT) throw new Error(`${FORMAT} description missing from the glTF`);
    this.scene = scene;
    this.description = description;
    this.synthesis = new Synthesis(description.synthesis);
    this.head = scene.getObjectByName(description.pose.node);
    this.pieces = description.pieces.map((p) => {
      const lo = p.lo ?? -Infinity;
      const hi = p.hi ?? Infinity;
      return { fap: p.fap, lo, hi, base: clamp(0, lo, hi), scale: p.scale };
    });
    const column = new Map(description.pieces.map((p, k) => [p.target, k]));
    this.meshes = [];
    scene.traverse((o) => { if (o.isMesh) this.meshes.push(o); });
    this.parts = this.meshes.map((mesh) => takeTargets(mesh, column));
  }

  /** f of deformation.FaceRig.piece_vector, divided by each target's scale: the morph weights by column. */
  weights(fapValues) {
    return this.pieces.map((p) => (clamp(fapValues.get(p.fap) ?? 0, p.lo, p.hi) - p.base) / p.scale);
  }

  /** Pose the avatar for one decoded frame; returns the FAP values it was posed with (a layered
   * frame's channels laid over the expression model's, read as the analyzer measures them). */
  show(frame) {
    let fapValues = this.synthesis.fapValues(frame.probabilities);
    if (frame.residual) {
      fapValues = applyResidual(fapValues, frame.residual.codes, frame.residual.layout, this.description.residual);
    }
    const w = this.weights(interpret(fapValues, this.description.interpretation));
    this.parts.forEach((part) => this.posePart(part, w));
    // R = Ry(yaw) Rx(pitch) Rz(roll), protocol/pose_convention.py: three.js's Euler order 'YXZ'
    this.head.rotation.set(frame.pitch * DEG, frame.yaw * DEG, frame.roll * DEG, 'YXZ');
    return fapValues;
  }

  /** neutral + B f for one part, and its normals; nothing when its weights are those it shows. */
  posePart(part, w) {
    const { mesh, targets, base } = part;
    const weights = targets.map((t) => w[t.column]);
    if (part.posedWith && weights.every((v, k) => v === part.posedWith[k])) return;
    part.posedWith = weights;
    const { position, normal } = mesh.geometry.attributes;
    const out = position.array;
    out.set(base);
    targets.forEach(({ rows, values }, k) => {
      const weight = weights[k];
      if (weight === 0) return;
      for (let j = 0; j < rows.length; j++) {
        const o = 3 * rows[j];
        out[o] += weight * values[3 * j];
        out[o + 1] += weight * values[3 * j + 1];
        out[o + 2] += weight * values[3 * j + 2];
      }
    });
    vertexNormals(part.index, out, normal.array);
    position.needsUpdate = true;
    normal.needsUpdate = true;
  }

  /** {mesh name: Float64Array of world positions in cm}: the drawn vertex buffer through each node's matrix. */
  posedVertices() {
    this.scene.updateMatrixWorld(true);
    const out = {};
    const v = new THREE.Vector3();
    for (const mesh of this.meshes) {
      const position = mesh.geometry.attributes.position;
      const positions = new Float64Array(3 * position.count);
      for (let i = 0; i < position.count; i++) {
        v.fromBufferAttribute(position, i).applyMatrix4(mesh.matrixWorld);
        positions.set([v.x * 100, v.y * 100, v.z * 100], 3 * i);
      }
      out[mesh.name] = positions;
    }
    return out;
  }
}
