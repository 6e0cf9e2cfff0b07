#!/usr/bin/env node
// Loads an avatar GLB in the two web viewers a guest is most likely to open it in, three.js (GLTFLoader) and
// Google's <model-viewer>, inside Debian's Chromium (headless, software WebGL), and reports what they saw as one
// JSON object on stdout. The Rust test (tests/tests/avatar_in_viewers.rs) judges it.
//
// usage: LIFELIKE_BROWSER_TOOLS=/abs/target/tools/browser node viewers.mjs AVATAR.glb SPEC.json OUT_DIR
//   (three/node_modules: three + puppeteer-core; model-viewer/node_modules: @google/model-viewer, whose
//   self-contained bundle carries the three.js it was built for)
//   SPEC.json: {"size": N, "camera": {"eye": [x,y,z], "target": [x,y,z], "fovY": deg},
//               "shots": [{"name": "...", "clip": "walk" | null, "time": seconds}, ...]}
//   OUT_DIR receives three-NAME.png per shot (unlit albedo, the same camera as the project's own render)
//   and model-viewer.png.
//
// Exit status 0 whenever the browser ran, whatever it found; non-zero only when it could not run.

import fs from 'node:fs';
import path from 'node:path';
import { fail as failWith, launch, report, serve, tools as findTools } from './harness.mjs';

const fail = (message) => failWith('viewers.mjs', message);
const [glbPath, specPath, outDir] = process.argv.slice(2);
if (!glbPath || !specPath || !outDir) fail('usage: viewers.mjs AVATAR.glb SPEC.json OUT_DIR');
const tools = findTools('viewers.mjs');
const modules = tools.modules('three');
const viewerModules = tools.modules('model-viewer');
const spec = JSON.parse(fs.readFileSync(specPath, 'utf8'));
const glb = fs.readFileSync(glbPath);

// The page's files: the two libraries from node_modules, the avatar, and the pages themselves.
const THREE_PAGE = `<!doctype html><html><body style="margin:0;background:#000">
<script type="importmap">{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}</script>
<script type="module" src="/three-check.js"></script></body></html>`;
const MODEL_VIEWER_PAGE = `<!doctype html><html><body style="margin:0;background:#fff">
<script type="module" src="/model-viewer/dist/model-viewer.min.js"></script>
<model-viewer id="mv" src="/avatar.glb" camera-orbit="0deg 90deg auto" interaction-prompt="none"
  style="width:${spec.size}px;height:${spec.size}px;background:#fff"></model-viewer></body></html>`;

// Runs in the page: everything a viewer does with the file, with numbers to check.
const THREE_CHECK = `
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
const spec = ${JSON.stringify(spec)};
const report = { clips: [], warnings: [] };
const warn = console.warn;
console.warn = (...a) => { report.warnings.push(a.join(' ')); warn(...a); };
try {
  const gltf = await new GLTFLoader().loadAsync('/avatar.glb');
  const scene = gltf.scene;
  const meshes = [];
  scene.traverse((o) => { if (o.isSkinnedMesh) meshes.push(o); });
  report.skinnedMeshes = meshes.length;
  const mesh = meshes[0];
  report.bones = mesh.skeleton.bones.length;
  report.boneNames = mesh.skeleton.bones.map((b) => b.name);
  report.asset = gltf.asset;
  const v = new THREE.Vector3();
  // Skinned vertex positions as the viewer draws them (CPU skinning with the file's skin).
  const skinned = () => {
    scene.updateMatrixWorld(true);
    mesh.skeleton.update();
    const n = mesh.geometry.attributes.position.count;
    const min = [Infinity, Infinity, Infinity], max = [-Infinity, -Infinity, -Infinity];
    let finite = true;
    for (let i = 0; i < n; i += 7) {
      mesh.getVertexPosition(i, v);
      v.applyMatrix4(mesh.matrixWorld);
      const p = [v.x, v.y, v.z];
      for (let k = 0; k < 3; k++) {
        if (!Number.isFinite(p[k])) finite = false;
        min[k] = Math.min(min[k], p[k]); max[k] = Math.max(max[k], p[k]);
      }
    }
    return { min, max, finite };
  };
  const boneWorld = (name) => {
    const b = mesh.skeleton.bones.find((x) => x.name === name || x.name === 'mixamorig' + name.replace(/^mixamorig:?/, ''));
    if (!b) return null;
    b.getWorldPosition(v);
    return [v.x, v.y, v.z];
  };
  report.rest = skinned();
  report.restLeftHand = boneWorld('mixamorig:LeftHand');
  report.restRightHand = boneWorld('mixamorig:RightHand');
  report.restHead = boneWorld('mixamorig:Head');
  report.restHips = boneWorld('mixamorig:Hips');

  const mixer = new THREE.AnimationMixer(scene);
  const rest = mesh.skeleton.bones.map((b) => b.quaternion.clone());
  for (const clip of gltf.animations) {
    mixer.stopAllAction();
    const action = mixer.clipAction(clip);
    action.play();
    const entry = { name: clip.name, duration: clip.duration, tracks: clip.tracks.length, samples: [] };
    for (const f of [0, 0.25, 0.5, 0.75]) {
      mixer.setTime(f * clip.duration);
      let moved = 0;
      mesh.skeleton.bones.forEach((b, i) => { if (b.quaternion.angleTo(rest[i]) > 0.02) moved++; });
      const s = skinned();
      entry.samples.push({ phase: f, bonesTurned: moved, min: s.min, max: s.max, finite: s.finite,
                           hips: boneWorld('mixamorig:Hips') });
    }
    action.stop();
    report.clips.push(entry);
  }
  mixer.stopAllAction();
  mixer.update(0);
  mesh.skeleton.bones.forEach((b, i) => b.quaternion.copy(rest[i]));

  // Unlit albedo pictures with the project's camera: the texture's own colours, as the project renders them.
  const size = spec.size;
  const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(size, size);
  renderer.setClearColor(0x000000, 1);
  document.body.appendChild(renderer.domElement);
  mesh.material = new THREE.MeshBasicMaterial({ map: mesh.material.map, side: THREE.FrontSide });
  mesh.frustumCulled = false;
  const c = spec.camera;
  const camera = new THREE.PerspectiveCamera(c.fovY, 1, 0.05, 50);
  camera.position.set(...c.eye);
  camera.up.set(0, 1, 0);
  camera.lookAt(new THREE.Vector3(...c.target));
  report.shots = {};
  for (const shot of spec.shots) {
    mixer.stopAllAction();
    mesh.skeleton.bones.forEach((b, i) => b.quaternion.copy(rest[i]));
    if (shot.clip) {
      const clip = gltf.animations.find((a) => a.name === shot.clip);
      const action = mixer.clipAction(clip);
      action.play();
      mixer.setTime(shot.time);
    }
    scene.updateMatrixWorld(true);
    renderer.render(scene, camera);
    report.shots[shot.name] = renderer.domElement.toDataURL('image/png');
  }
  report.ok = true;
} catch (e) {
  report.ok = false;
  report.error = String(e && e.stack || e);
}
window.__report = report;
`;

const server = await serve(
  { '/three.html': [THREE_PAGE, 'text/html'], '/model-viewer.html': [MODEL_VIEWER_PAGE, 'text/html'],
    '/three-check.js': [THREE_CHECK, 'text/javascript'], '/avatar.glb': [glb, 'model/gltf-binary'] },
  { '/three/': path.join(modules, 'three'), '/model-viewer/': path.join(viewerModules, '@google', 'model-viewer') });
const base = server.base;
const { browser, close } = await launch(tools, outDir);
const result = {};
try {
  const three = await report(browser, `${base}/three.html`);
  for (const [name, url] of Object.entries(three.shots || {})) {
    fs.writeFileSync(path.join(outDir, `three-${name}.png`), Buffer.from(url.split(',')[1], 'base64'));
  }
  delete three.shots;
  result.three = three;

  // <model-viewer>: loads, lists the clips, plays each one (time advances), frames the model.
  const mv = await browser.newPage();
  const mvErrors = [];
  mv.on('pageerror', (e) => mvErrors.push(String(e)));
  await mv.setViewport({ width: spec.size, height: spec.size });
  await mv.goto(`${base}/model-viewer.html`);
  result.modelViewer = await mv.evaluate(async () => {
    const el = document.getElementById('mv');
    await customElements.whenDefined('model-viewer');
    if (!el.loaded) {
      await new Promise((ok, bad) => {
        el.addEventListener('load', ok, { once: true });
        el.addEventListener('error', (e) => bad(new Error('model-viewer error: ' + JSON.stringify(e.detail))), { once: true });
        setTimeout(() => bad(new Error('model-viewer did not load in 90 s')), 90000);
      });
    }
    const out = { loaded: el.loaded, animations: el.availableAnimations.slice(), played: [] };
    const d = el.getDimensions();
    out.dimensions = [d.x, d.y, d.z];
    for (const name of out.animations) {
      el.animationName = name;
      el.currentTime = 0;
      el.play();
      const t0 = performance.now();
      await new Promise((ok) => setTimeout(ok, 400));
      out.played.push({ name, currentTime: el.currentTime, wall: (performance.now() - t0) / 1000, paused: el.paused });
      el.pause();
    }
    el.animationName = out.animations[0];
    el.currentTime = 0;
    await new Promise((ok) => setTimeout(ok, 200));
    return out;
  });
  // What a person sees of the element (its own toDataURL draws at the renderer's internal size).
  await (await mv.$('#mv')).screenshot({ path: path.join(outDir, 'model-viewer.png') });
  result.modelViewer.pageErrors = mvErrors;
} catch (e) {
  result.error = String(e && e.stack || e);
} finally {
  await close();
  server.close();
}
process.stdout.write(JSON.stringify(result) + '\n');
