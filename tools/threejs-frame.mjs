#!/usr/bin/env node
// What three.js shows of a morph-animated glb at given frames, read back as vertex positions.
//
// Usage: node tools/threejs-frame.mjs FILE.glb FRAME [FRAME...]
//
// Loads FILE.glb with three's GLTFLoader inside headless Chromium (/usr/bin/chromium, driven by
// playwright-core), plays the file's first animation clip with an AnimationMixer to the key time
// of each FRAME, and prints one JSON document on stdout:
//   {"file", "three": REVISION, "clip": name, "mesh": name, "vertexCount": V,
//    "morphTargets": N, "morphTargetsRelative": bool, "keyCount": K,
//    "frames": [{"frame": f, "time": t, "influences": [[i, w], ...nonzero],
//                "positions": [x0, y0, z0, x1, ...]}]}
//
// How the positions are obtained: the clip's key times are those of its morph-weights track (the
// track named `<node>.morphTargetInfluences`); FRAME f is the f-th key time t. The action plays
// once and clamps at the end (so the last key is not wrapped to 0 by looping), and
// `mixer.setTime(t)` evaluates the track at t and writes mesh.morphTargetInfluences. The positions
// are then `mesh.getVertexPosition(v)`, three's own CPU copy of its morph vertex shader: the base
// POSITION plus Σ_i morphTargetInfluences[i] · morphAttributes.position[i][v] (glTF targets are
// deltas, morphTargetsRelative = true), in double precision, in the mesh's local space (no node
// transform), in the order of the glTF accessor (three keeps the vertex order of indexed
// primitives). The animated mesh is the first Mesh of the scene whose geometry has position morph
// attributes. Positions are printed as JS numbers, which round-trip exactly.
//
// Only loopback traffic: the page is served by a Node `http` server on 127.0.0.1 (a free port),
// three is served from tools/node_modules through an import map, and every other request is
// aborted. Exit status: 0 success, 1 failure (message on stderr), 2 usage error.
import { createServer } from 'node:http';
import { readFile, mkdtemp, rm, stat } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const threeRoot = path.join(here, 'node_modules', 'three');
const CHROMIUM = process.env.CODDYAC_CHROMIUM || '/usr/bin/chromium';

const args = process.argv.slice(2);
if (args.length < 2 || args.slice(1).some((a) => !/^\d+$/.test(a))) {
  process.stderr.write('usage: node tools/threejs-frame.mjs FILE.glb FRAME [FRAME...]\n');
  process.exit(2);
}
const file = path.resolve(args[0]);
const frames = args.slice(1).map(Number);

const PAGE = `<!doctype html>
<html><head><meta charset="utf-8">
<script type="importmap">
{"imports": {"three": "/three/build/three.module.js", "three/addons/": "/three/examples/jsm/"}}
</script>
<script type="module">
import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

// Runs in the page: load, pose at each requested frame, read back positions.
window.readFrames = async (frames) => {
  const gltf = await new GLTFLoader().loadAsync('/model.glb');
  if (gltf.animations.length === 0) throw new Error('the file has no animation clip');
  const clip = gltf.animations[0];
  let mesh = null;
  gltf.scene.traverse((o) => {
    if (!mesh && o.isMesh && o.geometry.morphAttributes.position) mesh = o;
  });
  if (!mesh) throw new Error('no mesh with position morph targets');
  const track = clip.tracks.find((t) => t.name.endsWith('.morphTargetInfluences'));
  if (!track) throw new Error('clip ' + clip.name + ' has no morph weights track');
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(clip);
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
  action.play();
  const pos = mesh.geometry.attributes.position;
  const v = new THREE.Vector3();
  const out = [];
  for (const f of frames) {
    if (f >= track.times.length) {
      throw new Error('frame ' + f + ' out of range: the clip has ' + track.times.length + ' keys');
    }
    const t = track.times[f];
    mixer.setTime(t);
    const positions = new Array(pos.count * 3);
    for (let i = 0; i < pos.count; i++) {
      mesh.getVertexPosition(i, v);
      positions[3 * i] = v.x;
      positions[3 * i + 1] = v.y;
      positions[3 * i + 2] = v.z;
    }
    const influences = [];
    mesh.morphTargetInfluences.forEach((w, i) => { if (w !== 0) influences.push([i, w]); });
    out.push({ frame: f, time: t, influences, positions });
  }
  return {
    three: THREE.REVISION,
    clip: clip.name,
    mesh: mesh.name,
    vertexCount: pos.count,
    morphTargets: mesh.geometry.morphAttributes.position.length,
    morphTargetsRelative: mesh.geometry.morphTargetsRelative,
    keyCount: track.times.length,
    frames: out,
  };
};
window.pageReady = true;
</script></head><body></body></html>`;

function serve() {
  const server = createServer(async (req, res) => {
    try {
      const url = new URL(req.url, 'http://127.0.0.1');
      let body;
      let type = 'application/octet-stream';
      if (url.pathname === '/' || url.pathname === '/index.html') {
        body = PAGE;
        type = 'text/html; charset=utf-8';
      } else if (url.pathname === '/model.glb') {
        body = await readFile(file);
        type = 'model/gltf-binary';
      } else if (url.pathname.startsWith('/three/')) {
        // Only files inside node_modules/three, no escaping upwards.
        const p = path.normalize(path.join(threeRoot, decodeURIComponent(url.pathname.slice(7))));
        if (!p.startsWith(threeRoot + path.sep)) throw Object.assign(new Error('outside'), { code: 'ENOENT' });
        body = await readFile(p);
        if (p.endsWith('.js')) type = 'text/javascript';
      } else {
        res.writeHead(404).end();
        return;
      }
      res.writeHead(200, { 'content-type': type, 'cache-control': 'no-store' }).end(body);
    } catch (e) {
      res.writeHead(e.code === 'ENOENT' ? 404 : 500).end(String(e.message));
    }
  });
  return new Promise((resolve, reject) => {
    server.once('error', reject);
    server.listen(0, '127.0.0.1', () => resolve(server)); // port 0: a free port
  });
}

async function main() {
  await stat(file).catch(() => { throw new Error(`cannot read ${file}`); });
  await stat(path.join(threeRoot, 'package.json')).catch(() => {
    throw new Error(`${threeRoot} missing: run bash setup.sh --with-browser`);
  });
  await stat(CHROMIUM).catch(() => {
    throw new Error(`${CHROMIUM} missing: run bash setup.sh --with-browser`);
  });
  const { chromium } = await import('playwright-core');
  const server = await serve();
  const origin = `http://127.0.0.1:${server.address().port}`;
  const userDataDir = await mkdtemp(path.join(tmpdir(), 'coddyac-chromium-'));
  let context;
  try {
    context = await chromium.launchPersistentContext(userDataDir, {
      executablePath: CHROMIUM,
      headless: true,
      args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
        '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    });
    // No network but our loopback server.
    await context.route('**/*', (route) =>
      route.request().url().startsWith(origin + '/') ? route.continue() : route.abort());
    const page = context.pages()[0] || (await context.newPage());
    const errors = [];
    page.on('pageerror', (e) => errors.push(e.message));
    await page.goto(origin + '/');
    await page.waitForFunction(() => window.pageReady === true, null, { timeout: 20000 })
      .catch(() => { throw new Error(`page did not start: ${errors.join('; ') || 'timeout'}`); });
    const result = await page.evaluate((f) => window.readFrames(f), frames);
    process.stdout.write(JSON.stringify({ file: args[0], ...result }) + '\n');
  } finally {
    if (context) await context.close().catch(() => {});
    server.close();
    await rm(userDataDir, { recursive: true, force: true }).catch(() => {});
  }
}

main().then(
  () => process.exit(0),
  (e) => {
    process.stderr.write(`threejs-frame: ${e.message}\n`);
    process.exit(1);
  },
);
