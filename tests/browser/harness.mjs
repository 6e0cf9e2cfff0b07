// What the browser checks share: the installed npm packages, a local HTTP server for the page's files, and
// Debian's Chromium, headless with software WebGL, driven by puppeteer-core (no browser download).

import fs from 'node:fs';
import http from 'node:http';
import { createRequire } from 'node:module';
import path from 'node:path';
import { pathToFileURL } from 'node:url';

export function fail(script, message) {
  process.stderr.write(`${script}: ${message}\n`);
  process.exit(2);
}

// The tools folder `cargo xtask setup` fills (LIFELIKE_BROWSER_TOOLS) and the Chromium binary.
export function tools(script) {
  const dir = process.env.LIFELIKE_BROWSER_TOOLS;
  if (!dir) fail(script, 'LIFELIKE_BROWSER_TOOLS is not set (target/tools/browser); run `cargo xtask setup`');
  const chromium = process.env.LIFELIKE_CHROMIUM || '/usr/bin/chromium';
  if (!fs.existsSync(chromium)) fail(script, `no Chromium at ${chromium}; run \`cargo xtask setup\``);
  return { dir, chromium, modules: (pkg) => path.join(dir, pkg, 'node_modules') };
}

const TYPES = { '.js': 'text/javascript', '.mjs': 'text/javascript', '.json': 'application/json', '.glb': 'model/gltf-binary', '.vrma': 'model/gltf-binary', '.vrm': 'model/gltf-binary' };

// Serves `pages` ({url: [body, content type]}) and the files under `roots` ({url prefix: folder}) on 127.0.0.1.
export async function serve(pages, roots) {
  const server = http.createServer((req, res) => {
    const url = decodeURIComponent(new URL(req.url, 'http://localhost').pathname);
    const send = (body, type) => { res.writeHead(200, { 'content-type': type }); res.end(body); };
    if (pages[url]) return send(...pages[url]);
    if (url === '/favicon.ico') { res.writeHead(204); return res.end(); }
    for (const [prefix, root] of Object.entries(roots)) {
      if (url.startsWith(prefix)) {
        const file = path.join(root, url.slice(prefix.length));
        if (file.startsWith(root) && fs.existsSync(file) && fs.statSync(file).isFile()) {
          return send(fs.readFileSync(file), TYPES[path.extname(file)] || 'application/octet-stream');
        }
      }
    }
    res.writeHead(404); res.end();
  });
  await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
  return { base: `http://127.0.0.1:${server.address().port}`, close: () => server.close() };
}

// Chromium with a throw-away profile under `outDir`, flags that keep it off the network this machine does not
// have, and SwiftShader's WebGL.
export async function launch(t, outDir) {
  const modules = t.modules('three');
  const puppeteer = (await import(pathToFileURL(createRequire(path.join(modules, 'entry.js')).resolve('puppeteer-core')))).default;
  fs.mkdirSync(outDir, { recursive: true });
  const userData = fs.mkdtempSync(path.join(outDir, 'chromium-profile-'));
  const browser = await puppeteer.launch({
    executablePath: t.chromium,
    headless: true,
    userDataDir: userData,
    args: ['--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
           '--disable-quic', '--no-first-run', '--disable-background-networking', '--disable-component-update',
           '--disable-sync', '--disable-dev-shm-usage'],
  });
  return { browser, close: async () => { await browser.close(); fs.rmSync(userData, { recursive: true, force: true }); } };
}

// Opens `url` in a new page and waits for the page's `window.__report`; page errors and console errors travel
// with it.
export async function report(browser, url) {
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  await page.goto(url);
  await page.waitForFunction('window.__report !== undefined', { timeout: 120000 });
  const out = await page.evaluate('window.__report');
  out.consoleErrors = errors;
  return out;
}

// A check of one page: serves `pages` and `roots`, opens `url` (a path on the server) in Chromium, and returns
// its report (or the error that stopped it), with the browser and the server closed again.
export async function reportOfPage(t, outDir, pages, roots, url) {
  const server = await serve(pages, roots);
  const { browser, close } = await launch(t, outDir);
  try {
    return await report(browser, `${server.base}${url}`);
  } catch (e) {
    return { error: String(e && e.stack || e) };
  } finally {
    await close();
    server.close();
  }
}
