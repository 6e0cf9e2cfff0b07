#!/usr/bin/env node
// A Mixamo-convention walk retargeted onto the avatar with three.js's `SkeletonUtils.retargetClip`, in Debian's
// Chromium: the page builds a character of its own the way Mixamo characters are made (joint names
// `mixamorig:*` as GLTFLoader and FBXLoader name them, a T-pose rest, each bone's +Y towards its child and +Z
// forward, the leaf joints), authors an in-place walk on it whose standing foot is flat on the floor, retargets
// that walk onto the avatar with the documented options (`hip`, `scale`, `fps`, `getBoneName`) and measures the avatar as it
// plays the result. One JSON object on stdout; the Rust test (tests/tests/avatar_retarget.rs) judges it.
//
// usage: LIFELIKE_BROWSER_TOOLS=/abs/target/tools/browser node retarget.mjs AVATAR.glb OUT_DIR

import fs from 'node:fs';
import path from 'node:path';
import { fail, reportOfPage, tools as findTools } from './harness.mjs';

const [glbPath, outDir] = process.argv.slice(2);
if (!glbPath || !outDir) fail('retarget.mjs', 'usage: retarget.mjs AVATAR.glb OUT_DIR');
const tools = findTools('retarget.mjs');
const glb = fs.readFileSync(glbPath);

const PAGE = `<!doctype html><html><body>
<script type="importmap">{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}</script>
<script type="module" src="/retarget-check.js"></script></body></html>`;

const CHECK = String.raw`
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import * as SkeletonUtils from 'three/addons/utils/SkeletonUtils.js';
const report = { warnings: [] };
const warn = console.warn;
console.warn = (...a) => { report.warnings.push(a.join(' ')); warn(...a); };
const V = (x, y, z) => new THREE.Vector3(x, y, z);
const deg = Math.PI / 180;

// The character: a 1.83 m adult in the T-pose, joints in world metres (its left on +X, facing +Z), parents first.
// Proportions are its own (longer legs and arms than most guests), so the retarget has to scale.
function joints() {
  const j = [['Hips', null, V(0, 1.02, 0)], ['Spine', 'Hips', V(0, 1.12, 0.005)], ['Spine1', 'Spine', V(0, 1.24, 0.01)],
    ['Spine2', 'Spine1', V(0, 1.37, 0.01)], ['Neck', 'Spine2', V(0, 1.56, 0)], ['Head', 'Neck', V(0, 1.65, 0.02)],
    ['HeadTop_End', 'Head', V(0, 1.83, 0.02)]];
  for (const [side, s] of [['Left', 1], ['Right', -1]]) {
    j.push([side + 'Shoulder', 'Spine2', V(s * 0.06, 1.50, 0)], [side + 'Arm', side + 'Shoulder', V(s * 0.19, 1.50, -0.01)],
      [side + 'ForeArm', side + 'Arm', V(s * 0.48, 1.50, -0.01)], [side + 'Hand', side + 'ForeArm', V(s * 0.75, 1.50, 0)]);
    for (const [finger, z, l] of [['Index', 0.03, 0.030], ['Middle', 0.01, 0.033], ['Ring', -0.01, 0.031], ['Pinky', -0.03, 0.025]]) {
      let prev = side + 'Hand';
      for (let k = 1; k <= 4; k++) {
        const name = side + 'Hand' + finger + k;
        j.push([name, prev, V(s * (0.84 + (k - 1) * l), 1.50, z)]);
        prev = name;
      }
    }
    let prev = side + 'Hand';
    for (let k = 1; k <= 4; k++) {
      const name = side + 'HandThumb' + k;
      j.push([name, prev, V(s * (0.77 + 0.022 * k), 1.485 - 0.005 * k, 0.025 + 0.025 * k)]);
      prev = name;
    }
    j.push([side + 'UpLeg', 'Hips', V(s * 0.095, 0.96, 0)], [side + 'Leg', side + 'UpLeg', V(s * 0.095, 0.52, 0.005)],
      // The foot bone runs from the ankle to the ball of the foot, 18 degrees down, as a human foot's does.
      [side + 'Foot', side + 'Leg', V(s * 0.095, 0.085, -0.02)], [side + 'ToeBase', side + 'Foot', V(s * 0.1, 0.035, 0.13)],
      [side + 'Toe_End', side + 'ToeBase', V(s * 0.1, 0.03, 0.2)]);
  }
  return j;
}
const ANKLE = 0.085; // the ankle joint's height when the foot stands flat

// Mixamo's frame for a bone pointing along dir: +Y along it, +X as near the chain's reference as the bone allows
// (the body's left for the spine and head, its right for the legs, down for the left arm, up for the right one).
function mixamoFrame(name, dir, isRoot) {
  if (isRoot) return new THREE.Quaternion();
  const ref = /Leg|Foot|Toe/.test(name) ? V(-1, 0, 0) : /Shoulder|Arm|Hand/.test(name) ? (name.startsWith('Left') ? V(0, -1, 0) : V(0, 1, 0)) : V(1, 0, 0);
  const y = dir.clone().normalize();
  const x = ref.clone().addScaledVector(y, -ref.dot(y)).normalize();
  const z = x.clone().cross(y);
  return new THREE.Quaternion().setFromRotationMatrix(new THREE.Matrix4().makeBasis(x, y, z));
}

function character() {
  const list = joints();
  const byName = new Map(list.map((j) => [j[0], j]));
  // The child a bone points at: the first listed, the middle finger for a hand.
  const firstChild = (name) => list.find((j) => j[1] === name && (!name.endsWith('Hand') || j[0].endsWith('Middle1')));
  const world = new Map();
  const bones = [];
  for (const [name, parent, pos] of list) {
    const child = name === 'Hips' ? null : firstChild(name);
    // A leaf keeps its parent's frame, as Mixamo's *_End joints do.
    const q = child ? mixamoFrame(name, child[2].clone().sub(pos), false) : name === 'Hips' ? new THREE.Quaternion() : world.get(parent).clone();
    world.set(name, q);
    const bone = new THREE.Bone();
    bone.name = 'mixamorig' + name;
    if (parent) {
      const pq = world.get(parent);
      bone.position.copy(pos.clone().sub(byName.get(parent)[2]).applyQuaternion(pq.clone().invert()));
      bone.quaternion.copy(pq.clone().invert().multiply(q));
      bones.find((b) => b.name === 'mixamorig' + parent).add(bone);
    } else {
      bone.position.copy(pos);
      bone.quaternion.copy(q);
    }
    bones.push(bone);
  }
  // One weightless-enough triangle on the hips: retargetClip wants a skinned mesh with a skeleton.
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute([0, 1, 0, 0.1, 1, 0, 0, 1.1, 0], 3));
  geometry.setAttribute('skinIndex', new THREE.Uint16BufferAttribute([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0], 4));
  geometry.setAttribute('skinWeight', new THREE.Float32BufferAttribute([1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0], 4));
  const mesh = new THREE.SkinnedMesh(geometry, new THREE.MeshBasicMaterial());
  mesh.add(bones[0]);
  mesh.bind(new THREE.Skeleton(bones));
  return { mesh, bones, world };
}

// The walk: 1 s a cycle at 30 frames/s, in place. Each bone turns relative to its parent by a rotation given in
// the rest's world axes (thighs and shins pitch about X, the arms hang and swing, the pelvis and chest counter-
// turn); each foot stays level, and the hips' height puts the lower ankle at its standing height, so the
// standing foot is flat on the floor in every frame.
function walk(source) {
  const { mesh, bones, world } = source;
  const bone = (n) => bones.find((b) => b.name === 'mixamorig' + n);
  const rest = new Map(bones.map((b) => [b, b.quaternion.clone()]));
  const hips = bone('Hips');
  const hipsRest = hips.position.clone();
  const frames = 30;
  const times = [], tracks = new Map(), hipsY = [];
  const turn = (n, axis, angle) => {
    const b = bone(n), w = world.get(n);
    const inRest = w.clone().invert().multiply(new THREE.Quaternion().setFromAxisAngle(axis, angle)).multiply(w);
    b.quaternion.copy(rest.get(b)).multiply(inRest);
  };
  const X = V(1, 0, 0), Y = V(0, 1, 0), Z = V(0, 0, 1);
  for (let f = 0; f <= frames; f++) {
    const p = (f % frames) / frames;
    for (const b of bones) b.quaternion.copy(rest.get(b));
    hips.position.copy(hipsRest);
    turn('Hips', Y, 5 * deg * Math.sin(2 * Math.PI * p));
    turn('Spine1', Y, -4 * deg * Math.sin(2 * Math.PI * p));
    turn('Spine2', Y, -4 * deg * Math.sin(2 * Math.PI * p));
    for (const [side, s, shift] of [['Left', 1, 0], ['Right', -1, 0.5]]) {
      const q = (p + shift) % 1;
      // Stance for the first 60% of the cycle: the thigh sweeps back; then the swing brings it forward.
      const thigh = q < 0.6 ? 22 - 44 * (q / 0.6) : -22 + 44 * ((q - 0.6) / 0.4);
      const knee = q < 0.6 ? 6 * Math.sin(Math.PI * q / 0.6) : 55 * Math.sin(Math.PI * (q - 0.6) / 0.4);
      turn(side + 'UpLeg', X, -thigh * deg);
      turn(side + 'Leg', X, knee * deg);
      turn(side + 'Foot', X, (thigh - knee) * deg);
      // The arm hangs (about Z) and swings against its leg (about X), both in the rest's world axes.
      const arm = bone(side + 'Arm'), w = world.get(side + 'Arm');
      const hang = new THREE.Quaternion().setFromAxisAngle(Z, -s * 72 * deg);
      const swing = new THREE.Quaternion().setFromAxisAngle(X, -0.8 * thigh * deg);
      arm.quaternion.copy(rest.get(arm)).multiply(w.clone().invert().multiply(swing.multiply(hang)).multiply(w));
      turn(side + 'ForeArm', Y, -s * 18 * deg);
    }
    mesh.updateMatrixWorld(true);
    const ankle = (side) => bone(side + 'Foot').getWorldPosition(V(0, 0, 0)).y;
    hips.position.y = hipsRest.y + ANKLE - Math.min(ankle('Left'), ankle('Right'));
    mesh.updateMatrixWorld(true);
    times.push(f / frames);
    hipsY.push(hips.position.y);
    for (const b of bones) {
      if (!tracks.has(b.name)) tracks.set(b.name, []);
      tracks.get(b.name).push(...b.quaternion.toArray());
    }
    if (!tracks.has('hips.position')) tracks.set('hips.position', []);
    tracks.get('hips.position').push(...hips.position.toArray());
  }
  for (const b of bones) b.quaternion.copy(rest.get(b));
  hips.position.copy(hipsRest);
  mesh.updateMatrixWorld(true);
  const out = [];
  for (const [name, values] of tracks) {
    if (name === 'hips.position') out.push(new THREE.VectorKeyframeTrack('mixamorigHips.position', times, values));
    else out.push(new THREE.QuaternionKeyframeTrack(name + '.quaternion', times, values));
  }
  return new THREE.AnimationClip('mixamo_walk', 1, out);
}

try {
  const source = character();
  const clip = walk(source);
  const gltf = await new GLTFLoader().loadAsync('/avatar.glb');
  const scene = gltf.scene;
  let target = null;
  scene.traverse((o) => { if (o.isSkinnedMesh) target = o; });
  scene.updateMatrixWorld(true);
  const tBone = (n) => target.skeleton.bones.find((b) => b.name === 'mixamorig' + n);
  const sBone = (n) => source.bones.find((b) => b.name === 'mixamorig' + n);
  const y = (b) => b.getWorldPosition(V(0, 0, 0)).y;
  const targetHips = y(tBone('Hips'));
  const sourceHips = y(sBone('Hips'));
  report.targetHipsRest = targetHips;
  report.sourceHipsRest = sourceHips;
  report.targetJoints = target.skeleton.bones.length;
  report.sourceJoints = source.bones.length;
  report.unmatched = target.skeleton.bones.map((b) => b.name).filter((n) => !source.bones.some((b) => b.name === n));
  // Vertices each foot moves most: the foot and toe bones' own.
  const sk = target.geometry.attributes.skinIndex, sw = target.geometry.attributes.skinWeight;
  const feet = { Left: [], Right: [] };
  for (const side of ['Left', 'Right']) {
    const ids = [side + 'Foot', side + 'ToeBase'].map((n) => target.skeleton.bones.indexOf(tBone(n)));
    for (let i = 0; i < sk.count; i++) {
      let best = 0;
      for (let k = 1; k < 4; k++) if (sw.getComponent(i, k) > sw.getComponent(i, best)) best = k;
      if (ids.includes(sk.getComponent(i, best))) feet[side].push(i);
    }
  }
  report.footVertices = [feet.Left.length, feet.Right.length];
  const v = V(0, 0, 0);
  const lowest = (ids) => {
    let low = Infinity;
    for (const i of ids) { target.getVertexPosition(i, v); v.applyMatrix4(target.matrixWorld); low = Math.min(low, v.y); }
    return low;
  };
  target.skeleton.update();
  report.restFeet = [lowest(feet.Left), lowest(feet.Right)];
  // retargetClip copies each bone's world rotation, so every bone's frame must agree with its namesake's in the
  // two rests up to the bones' own directions: the twist about the bone between the avatar's rest frame and the
  // character's is what would wring the avatar's limbs (the skin follows the frame).
  const q = new THREE.Quaternion(), qs = new THREE.Quaternion();
  report.twists = {};
  for (const b of target.skeleton.bones) {
    const s = source.bones.find((x) => x.name === b.name);
    if (!s) continue;
    b.getWorldQuaternion(q);
    s.getWorldQuaternion(qs);
    const d = q.invert().multiply(qs);
    let twist = Math.abs(2 * Math.atan2(d.y, d.w)) / deg;
    if (twist > 180) twist = 360 - twist;
    report.twists[b.name] = twist;
  }
  const scale = targetHips / sourceHips;
  // The avatar as it stands (the node tree's rest), before the retarget poses it.
  const legJoints = (bone) => ['Hips', 'LeftUpLeg', 'LeftLeg', 'LeftFoot', 'LeftToeBase', 'LeftToe_End'].map((n) => bone(n).getWorldPosition(V(0, 0, 0)).toArray());
  report.targetLeg = legJoints(tBone);
  report.sourceLeg = legJoints(sBone);
  // Both rigs use Mixamo's names: each bone maps to its namesake (retarget() looks names up only through
  // \`names\` or \`getBoneName\`).
  const options = { hip: 'mixamorigHips', scale, fps: 30, getBoneName: (bone) => bone.name };
  const retargeted = SkeletonUtils.retargetClip(target, source.mesh, clip, options);
  report.tracks = retargeted.tracks.length;
  report.duration = retargeted.duration;

  // The avatar as it plays the retargeted walk, at the clip's keys.
  const mixer = new THREE.AnimationMixer(target);
  mixer.clipAction(retargeted).play();
  const sourceMixer = new THREE.AnimationMixer(source.mesh);
  sourceMixer.clipAction(clip).play();
  const times = retargeted.tracks[0].times;
  report.frames = [];
  let finite = true;
  for (const t of times) {
    mixer.setTime(t);
    sourceMixer.setTime(t);
    scene.updateMatrixWorld(true);
    target.skeleton.update();
    source.mesh.updateMatrixWorld(true);
    const hips = tBone('Hips').getWorldPosition(V(0, 0, 0));
    const sFoot = (side) => y(sBone(side + 'Foot'));
    const toes = tBone('LeftToe_End').getWorldPosition(V(0, 0, 0)), heel = tBone('LeftFoot').getWorldPosition(V(0, 0, 0));
    const frame = {
      time: t, hips: hips.toArray(), expectedHipsY: scale * y(sBone('Hips')),
      feet: [lowest(feet.Left), lowest(feet.Right)],
      // The source's ankles above their standing height: 0 (within the sampling) where that foot is planted.
      sourceAnkles: [sFoot('Left') - ANKLE, sFoot('Right') - ANKLE],
      leftUpLegX: tBone('LeftUpLeg').getWorldPosition(V(0, 0, 0)).x, leftToesAhead: toes.z - heel.z,
    };
    for (const n of [...frame.hips, ...frame.feet]) if (!Number.isFinite(n)) finite = false;
    report.frames.push(frame);
  }
  report.finite = finite;
  report.ok = true;
} catch (e) {
  report.ok = false;
  report.error = String(e && e.stack || e);
}
window.__report = report;
`;

const result = await reportOfPage(tools, outDir,
  { '/retarget.html': [PAGE, 'text/html'], '/retarget-check.js': [CHECK, 'text/javascript'], '/avatar.glb': [glb, 'model/gltf-binary'] },
  { '/three/': path.join(tools.modules('three'), 'three') }, '/retarget.html');
process.stdout.write(JSON.stringify(result) + '\n');
