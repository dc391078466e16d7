// Test harness of the browser tests: starts the real service on a free loopback port, launches
// Debian's Chromium through playwright-core, runs named tests and prints `N passed, N failed`.

import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

export const ROOT = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
export const ARTIFACTS = path.join(ROOT, 'tests/artifacts');
export const CHROMIUM = process.env.CHROMIUM ?? '/usr/bin/chromium';

// Flags known to work on these machines (see the rust machine notes): no sandbox as root, no GPU,
// nothing that phones home (the network is closed and Chromium would retry for ever). WebGL then
// runs on SwiftShader (ANGLE, CPU): Chromium 156 gives it with --disable-gpu already; newer ones
// want --enable-unsafe-swiftshader for it, so it is named (the 3-D face tests fail without WebGL).
const CHROMIUM_FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--enable-unsafe-swiftshader', '--disable-quic',
  '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'];

/** Port `port` on 127.0.0.1 if it is free (0: any free one), else null. */
function tryPort(port) {
  return new Promise((resolve) => {
    const srv = net.createServer();
    srv.once('error', () => resolve(null));
    srv.listen(port, '127.0.0.1', () => {
      const got = srv.address().port;
      srv.close(() => resolve(got));
    });
  });
}

/**
 * A free TCP port on 127.0.0.1; with FACEDIT_PORTS=LO-HI one in that range (machines where the
 * tests may only use some ports).
 */
export async function freePort() {
  const range = process.env.FACEDIT_PORTS?.match(/^(\d+)-(\d+)$/);
  if (!range) {
    const port = await tryPort(0);
    if (port === null) throw new Error('no free port');
    return port;
  }
  for (let p = Number(range[1]); p <= Number(range[2]); p++) {
    if (freePort.taken.has(p)) continue;
    if (await tryPort(p) !== null) {
      freePort.taken.add(p); // a service given this port may not listen yet when the next is asked
      return p;
    }
  }
  throw new Error(`no free port in FACEDIT_PORTS=${process.env.FACEDIT_PORTS}`);
}
freePort.taken = new Set();

/**
 * The service process: `cargo run --release -p facedit-service --bin facedit-service -- --bind … --bundle …
 * [flags]` (`flags`: more options, e.g. `--rig-dir`); `bin` runs that binary instead of cargo.
 */
export class Service {
  constructor({ port, bundle = path.join(ROOT, 'models/default'), log = path.join(ARTIFACTS, 'service.log'), flags = [], bin = null }) {
    this.port = port;
    this.bundle = bundle;
    this.flags = flags;
    this.bin = bin;
    this.logPath = log;
    this.url = `http://127.0.0.1:${port}`;
  }

  /** Starts it and waits for /readyz; through cargo allow for its build lock (other cargo jobs). */
  async start(timeoutMs = this.started || this.bin || process.env.FACEDIT_SERVICE_BIN ? 120000 : 900000) {
    const flags = ['--bind', `127.0.0.1:${this.port}`, '--bundle', this.bundle, ...this.flags];
    // The first start goes through cargo; a restart (the reconnect test) runs the binary cargo built,
    // since cargo would wait for the build lock of any other cargo job on the machine.
    // FACEDIT_SERVICE_BIN runs a prebuilt binary from the start.
    const bin = this.bin ?? process.env.FACEDIT_SERVICE_BIN ?? (this.started ? path.join(ROOT, 'target/release/facedit-service') : null);
    const [cmd, args] = bin
      ? [bin, flags]
      : ['cargo', ['run', '--quiet', '--release', '-p', 'facedit-service', '--bin', 'facedit-service', '--', ...flags]];
    this.started = true;
    const log = fs.openSync(this.logPath, 'a');
    // Own process group, so that stopping it stops cargo's child (the service) too.
    this.proc = spawn(cmd, args, { cwd: ROOT, stdio: ['ignore', log, log], detached: true });
    this.exited = new Promise((resolve) => this.proc.once('exit', (code, sig) => resolve({ code, sig })));
    const t0 = Date.now();
    while (Date.now() - t0 < timeoutMs) {
      const done = await Promise.race([this.exited, sleep(250).then(() => null)]);
      if (done) throw new Error(`service exited (${done.code ?? done.sig}) before it was ready; see ${this.logPath}`);
      try {
        const res = await fetch(`${this.url}/readyz`);
        if (res.ok) return;
      } catch {
        /* not listening yet */
      }
    }
    throw new Error(`service not ready after ${timeoutMs} ms; see ${this.logPath}`);
  }

  /** SIGTERM to the process group, then SIGKILL after `graceMs`. */
  async stop(graceMs = 15000) {
    if (!this.proc || this.proc.exitCode !== null) return;
    try {
      process.kill(-this.proc.pid, 'SIGTERM');
    } catch {
      return;
    }
    const done = await Promise.race([this.exited, sleep(graceMs).then(() => null)]);
    if (!done) {
      try {
        process.kill(-this.proc.pid, 'SIGKILL');
      } catch {
        /* gone */
      }
      await this.exited;
    }
  }
}

/** Launches Chromium with a fresh profile directory. */
export async function launch() {
  const profile = fs.mkdtempSync(path.join(os.tmpdir(), 'facedit-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    // Pages fulfilled by route interception (STATIC_FROM_DISK) have no address space of their own, so
    // Chromium's local-network checks would block their WebSocket to 127.0.0.1.
    args: process.env.STATIC_FROM_DISK ? [...CHROMIUM_FLAGS, '--disable-features=LocalNetworkAccessChecks'] : CHROMIUM_FLAGS,
    viewport: { width: 1440, height: 960 },
    acceptDownloads: true,
  });
  const close = async () => {
    await context.close();
    fs.rmSync(profile, { recursive: true, force: true });
  };
  return { context, close };
}

/** Opens a page that records console errors and uncaught exceptions. */
export async function newPage(context, url) {
  const page = await context.newPage();
  page.errors = [];
  page.on('pageerror', (e) => page.errors.push(`pageerror: ${e.stack ?? e.message}`));
  page.on('console', (m) => {
    if (m.type() === 'error') page.errors.push(`console: ${m.text()}`);
  });
  if (process.env.STATIC_FROM_DISK) await serveStaticFromDisk(page);
  await page.goto(url);
  return page;
}

const TYPES = { '.html': 'text/html', '.js': 'text/javascript', '.css': 'text/css', '.json': 'application/json', '.svg': 'image/svg+xml' };

/**
 * Development aid (STATIC_FROM_DISK=1): answers the page's own files from service/static instead of
 * the service, for a service build that does not serve them yet. API routes still go to the service.
 */
async function serveStaticFromDisk(page) {
  const root = path.join(ROOT, 'service/static');
  await page.route(/^http:\/\/127\.0\.0\.1:\d+\/(?!v1\/|healthz|readyz|metrics)/, async (route) => {
    let rel = decodeURIComponent(new URL(route.request().url()).pathname);
    if (rel.endsWith('/')) rel += 'index.html';
    const file = path.join(root, path.normalize(rel));
    if (!file.startsWith(root) || !fs.existsSync(file)) return route.fulfill({ status: 404, body: 'not found' });
    return route.fulfill({ status: 200, contentType: TYPES[path.extname(file)] ?? 'application/octet-stream', body: fs.readFileSync(file) });
  });
}

export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export class AssertionError extends Error {}
export function check(cond, message) {
  if (!cond) throw new AssertionError(message);
}

/** Runs tests in order; each is `{name, fn}`; prints one line per test and the summary. */
export async function runTests(tests, ctx) {
  let passed = 0, failed = 0;
  const only = process.env.ONLY ? new RegExp(process.env.ONLY) : null;
  for (const { name, fn, skip } of tests) {
    if (only && !only.test(name)) continue;
    if (skip) {
      console.log(`SKIP ${name}: ${skip}`);
      continue;
    }
    const t0 = Date.now();
    try {
      await fn(ctx);
      passed++;
      console.log(`PASS ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
    } catch (e) {
      failed++;
      console.log(`FAIL ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s): ${e.stack ?? e}`);
    }
  }
  return { passed, failed };
}
