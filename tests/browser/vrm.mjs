#!/usr/bin/env node
// The VRM in pixiv's three-vrm (the loader VTuber apps and VRM web tools are built on), in Debian's Chromium:
// load it, list its humanoid bones and meta, then play a VRM Animation (VRMC_vrm_animation) that the page writes
// itself (a glTF of its own with a world-aligned T-pose rig, a bent left knee, a lowered right arm and raised
// hips) through @pixiv/three-vrm-animation, and measure where the avatar's joints went. One JSON object on
// stdout; the Rust test (tests/tests/avatar_vrm.rs) judges it.
//
// usage: LIFELIKE_BROWSER_TOOLS=/abs/target/tools/browser node vrm.mjs AVATAR.vrm OUT_DIR

import fs from 'node:fs';
import path from 'node:path';
import { fail, reportOfPage, tools as findTools } from './harness.mjs';

const [vrmPath, outDir] = process.argv.slice(2);
if (!vrmPath || !outDir) fail('vrm.mjs', 'usage: vrm.mjs AVATAR.vrm OUT_DIR');
const tools = findTools('vrm.mjs');
const modules = tools.modules('three');

const PAGE = `<!doctype html><html><body>
<script type="importmap">{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/",
  "@pixiv/three-vrm": "/pixiv/three-vrm/lib/three-vrm.module.js",
  "@pixiv/three-vrm-animation": "/pixiv/three-vrm-animation/lib/three-vrm-animation.module.js"}}</script>
<script type="module" src="/vrm-check.js"></script></body></html>`;

const CHECK = String.raw`
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { VRMLoaderPlugin, VRMHumanBoneList } from '@pixiv/three-vrm';
import { VRMAnimationLoaderPlugin, VRMLookAtQuaternionProxy, createVRMAnimationClip } from '@pixiv/three-vrm-animation';
const report = { warnings: [] };
const warn = console.warn;
console.warn = (...a) => { report.warnings.push(a.join(' ')); warn(...a); };

// A VRM Animation: nodes named as VRM bones, in a T-pose with identity rotations (a world-aligned rest),
// keyed at 0 and 1 s: at 1 s the left knee bent 90 degrees, the right arm hanging down, the hips 5 cm up.
function vrmAnimation() {
  const rig = [['hips', null, [0, 1.0, 0]], ['spine', 'hips', [0, 0.1, 0]], ['chest', 'spine', [0, 0.12, 0]],
    ['upperChest', 'chest', [0, 0.12, 0]], ['neck', 'upperChest', [0, 0.16, 0]], ['head', 'neck', [0, 0.1, 0]],
    ['leftUpperLeg', 'hips', [0.09, -0.05, 0]], ['leftLowerLeg', 'leftUpperLeg', [0, -0.43, 0]], ['leftFoot', 'leftLowerLeg', [0, -0.43, 0]],
    ['rightUpperLeg', 'hips', [-0.09, -0.05, 0]], ['rightLowerLeg', 'rightUpperLeg', [0, -0.43, 0]], ['rightFoot', 'rightLowerLeg', [0, -0.43, 0]],
    ['leftShoulder', 'upperChest', [0.05, 0.12, 0]], ['leftUpperArm', 'leftShoulder', [0.12, 0, 0]], ['leftLowerArm', 'leftUpperArm', [0.28, 0, 0]], ['leftHand', 'leftLowerArm', [0.26, 0, 0]],
    ['rightShoulder', 'upperChest', [-0.05, 0.12, 0]], ['rightUpperArm', 'rightShoulder', [-0.12, 0, 0]], ['rightLowerArm', 'rightUpperArm', [-0.28, 0, 0]], ['rightHand', 'rightLowerArm', [-0.26, 0, 0]]];
  const nodes = rig.map(([name, , t]) => ({ name, translation: t }));
  rig.forEach(([, parent], i) => { if (parent) { const p = nodes[rig.findIndex((r) => r[0] === parent)]; (p.children ||= []).push(i); } });
  const s = Math.SQRT1_2;
  const floats = [0, 1,                       // times
    0, 1.0, 0, 0, 1.05, 0,                    // hips translation
    0, 0, 0, 1, s, 0, 0, s,                   // left knee: +90 degrees about X (the shin swings back)
    0, 0, 0, 1, 0, 0, s, s];                  // right upper arm: +90 degrees about Z (down from the T-pose)
  const bytes = new Uint8Array(new Float32Array(floats).buffer);
  const uri = 'data:application/octet-stream;base64,' + btoa(String.fromCharCode(...bytes));
  const view = (offset, count, type) => ({ bufferView: 0, byteOffset: offset * 4, componentType: 5126, count, type });
  const accessors = [{ ...view(0, 2, 'SCALAR'), min: [0], max: [1] }, view(2, 2, 'VEC3'), view(8, 2, 'VEC4'), view(16, 2, 'VEC4')];
  const index = (name) => rig.findIndex((r) => r[0] === name);
  return {
    asset: { version: '2.0', generator: 'lifelike vrm.mjs' },
    extensionsUsed: ['VRMC_vrm_animation'],
    extensions: { VRMC_vrm_animation: { specVersion: '1.0', humanoid: { humanBones: Object.fromEntries(rig.map(([n], i) => [n, { node: i }])) } } },
    scene: 0, scenes: [{ nodes: [0] }], nodes,
    buffers: [{ byteLength: bytes.length, uri }], bufferViews: [{ buffer: 0, byteLength: bytes.length }], accessors,
    animations: [{ name: 'test', samplers: [1, 2, 3].map((o) => ({ input: 0, output: o, interpolation: 'LINEAR' })),
      channels: [{ sampler: 0, target: { node: index('hips'), path: 'translation' } },
                 { sampler: 1, target: { node: index('leftLowerLeg'), path: 'rotation' } },
                 { sampler: 2, target: { node: index('rightUpperArm'), path: 'rotation' } }] }],
  };
}

try {
  const loader = new GLTFLoader();
  loader.register((parser) => new VRMLoaderPlugin(parser));
  loader.register((parser) => new VRMAnimationLoaderPlugin(parser));
  const gltf = await loader.loadAsync('/avatar.vrm');
  const vrm = gltf.userData.vrm;
  report.metaVersion = vrm.meta.metaVersion;
  report.meta = vrm.meta;
  report.bones = VRMHumanBoneList.filter((b) => vrm.humanoid.getRawBoneNode(b) != null);
  report.boneNodes = Object.fromEntries(report.bones.map((b) => [b, vrm.humanoid.getRawBoneNode(b).name]));
  report.lookAt = vrm.lookAt ? { applier: vrm.lookAt.applier && vrm.lookAt.applier.constructor.type, offset: vrm.lookAt.offsetFromHeadBone.toArray() } : null;
  vrm.update(0);
  vrm.scene.updateMatrixWorld(true);
  const at = (b) => vrm.humanoid.getRawBoneNode(b).getWorldPosition(new THREE.Vector3()).toArray();
  const joints = ['hips', 'leftUpperLeg', 'leftLowerLeg', 'leftFoot', 'rightUpperArm', 'rightLowerArm', 'rightHand'];
  report.rest = Object.fromEntries(joints.map((b) => [b, at(b)]));

  // Look-at: the eyes turn towards a point to the avatar's left.
  const leftEye = vrm.humanoid.getRawBoneNode('leftEye');
  const eyeRest = leftEye.quaternion.clone();
  const target = new THREE.Object3D();
  target.position.set(2, 1.5, 2);
  vrm.scene.add(target);
  vrm.lookAt.target = target;
  vrm.update(0.016);
  report.eyeTurn = leftEye.quaternion.angleTo(eyeRest);
  vrm.lookAt.target = null;
  vrm.lookAt.reset();

  const animGltf = await loader.parseAsync(JSON.stringify(vrmAnimation()), '');
  const animation = animGltf.userData.vrmAnimations[0];
  // The proxy VRM Animation's look-at track drives, made as three-vrm-animation's README shows.
  const proxy = new VRMLookAtQuaternionProxy(vrm.lookAt);
  proxy.name = 'lookAtQuaternionProxy';
  vrm.scene.add(proxy);
  const clip = createVRMAnimationClip(animation, vrm);
  report.clipTracks = clip.tracks.map((t) => t.name);
  const mixer = new THREE.AnimationMixer(vrm.scene);
  // Once and held at its last key (a repeating clip would wrap 1 s round to 0 s).
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce);
  action.clampWhenFinished = true;
  action.play();
  mixer.setTime(1.0);
  vrm.update(0);
  vrm.scene.updateMatrixWorld(true);
  report.posed = Object.fromEntries(joints.map((b) => [b, at(b)]));
  report.ok = true;
} catch (e) {
  report.ok = false;
  report.error = String(e && e.stack || e);
}
window.__report = report;
`;

const result = await reportOfPage(tools, outDir,
  { '/vrm.html': [PAGE, 'text/html'], '/vrm-check.js': [CHECK, 'text/javascript'], '/avatar.vrm': [fs.readFileSync(vrmPath), 'model/gltf-binary'] },
  { '/three/': path.join(modules, 'three'), '/pixiv/': path.join(modules, '@pixiv') }, '/vrm.html');
process.stdout.write(JSON.stringify(result) + '\n');
