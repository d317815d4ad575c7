// Drives the web page in Debian's chromium (playwright-core, pinned in package-lock.json)
// against a running cssm server, as a user would, and prints what it saw as one JSON line.
//
//   node tools/playwright/drive.mjs '{"base": "http://127.0.0.1:8080", "file": "../shared/data/igea-50k.ply",
//     "out": "/tmp/web", "key": "…", "job": {"frequency": 4, "epochs": 4}, "second": {"frequency": 32}}'
//
// Fields: base (server), file (uploaded through the file input), out (folder for the
// screenshot), key (typed into the API key field; optional), job (the form's fields for the
// first job: frequency, epochs, snapshot_every, refine_iterations), second (parameters of a
// second job to start, cancel and delete through the page; optional), screenshot (file name,
// default web-app.png), full_page (default true; false: the viewport only), viewport
// (default {"width": 1280, "height": 1000}), chromium (default /usr/bin/chromium).
//
// Exit 0 with the JSON when every step worked, 1 with {"error": …} otherwise. Console errors
// and page errors are collected into `console_errors` (the caller asserts there are none).

import { chromium } from 'playwright-core';
import fs from 'node:fs';
import path from 'node:path';

const args = JSON.parse(process.argv[2] || '{}');
const out = { console_errors: [], steps: [] };
const step = (s) => { out.steps.push(s); if (process.env.DRIVE_VERBOSE) console.error(`step: ${s}`); };
const profile = fs.mkdtempSync(path.join(args.out, 'chromium-profile-'));

let browser;
let context;
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: args.chromium || '/usr/bin/chromium',
    headless: true,
    viewport: args.viewport || { width: 1280, height: 1000 },
    args: [
      '--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync',
      // WebGL without a GPU: ANGLE on SwiftShader (software).
      '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
    ],
  });
  browser = context;
  const page = context.pages()[0] || await context.newPage();
  page.setDefaultTimeout(60000);
  page.on('console', (m) => { if (m.type() === 'error') out.console_errors.push(`console: ${m.text()} at ${JSON.stringify(m.location())}`); });
  page.on('pageerror', (e) => out.console_errors.push(`page error: ${e.message}`));
  page.on('dialog', (d) => d.accept());

  step('open');
  await page.goto(`${args.base}/`);
  await page.waitForSelector('#job-form');
  if (args.key) {
    step('key');
    await page.fill('#api-key', args.key);
    await page.press('#api-key', 'Enter');
    out.key_in_session_storage = await page.evaluate(() => sessionStorage.getItem('cssm.apiKey'));
  }
  // Every control has a label (or an aria-label).
  out.unlabelled = await page.evaluate(() => [...document.querySelectorAll('input, select, button, progress, canvas')]
    .filter((el) => !(el.labels && el.labels.length) && !el.getAttribute('aria-label') && !(el.tagName === 'BUTTON' && el.textContent.trim()))
    .map((el) => el.id || el.outerHTML.slice(0, 60)));

  const startJob = async (p) => {
    await page.goto(`${args.base}/#/`);
    await page.waitForSelector('#job-form');
    await page.setInputFiles('#file', args.file);
    if (p.frequency !== undefined) await page.fill('#frequency', String(p.frequency));
    if (!await page.$eval('#advanced', (d) => d.open)) await page.click('#advanced summary');
    for (const [field, id] of [['epochs', '#epochs'], ['snapshot_every', '#snapshot-every'], ['refine_iterations', '#refine']]) {
      await page.fill(id, p[field] === undefined ? '' : String(p[field]));
    }
    await page.click('#start');
    await page.waitForURL(/#\/jobs\/[0-9a-f-]+$/);
    out.upload_progress = await page.$eval('#upload-progress', (e) => e.value);
    return page.url().split('/').pop();
  };

  step('first job');
  const job = await startJob(args.job || {});
  out.job = job;
  step('progress to 100%');
  await page.waitForFunction(() => document.getElementById('job-state').textContent === 'succeeded'
    && document.getElementById('job-progress').value === 100, null, { timeout: 120000 });
  out.progress = await page.$eval('#job-progress', (e) => e.value);
  out.percent_text = await page.$eval('#job-percent', (e) => e.textContent);
  await page.waitForSelector('#numbers dd[data-key]');
  await page.waitForFunction(() => document.getElementById('viewer').dataset.state === 'drawn'
    && !document.getElementById('figure').hidden);
  out.snapshots_listed = await page.$$eval('#snapshots button', (b) => b.length);
  out.frames = await page.$eval('#frame', (e) => Number(e.max) + 1);

  // The canvas: pixels other than the background.
  const drawn = () => page.evaluate(() => {
    const c = document.getElementById('viewer');
    const img = new Image();
    return new Promise((resolve) => {
      img.onload = () => {
        const t = document.createElement('canvas');
        t.width = c.width; t.height = c.height;
        const x = t.getContext('2d');
        x.drawImage(img, 0, 0);
        const d = x.getImageData(0, 0, t.width, t.height).data;
        const bg = [0xf4, 0xf4, 0xf0];
        let other = 0; const colours = new Set();
        for (let i = 0; i < d.length; i += 4) {
          if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1]) + Math.abs(d[i + 2] - bg[2]) > 24) other++;
          if (i % 64 === 0) colours.add((d[i] >> 4) << 8 | (d[i + 1] >> 4) << 4 | (d[i + 2] >> 4));
        }
        resolve({ pixels: d.length / 4, other, colours: colours.size });
      };
      img.src = c.toDataURL('image/png');
    });
  });
  out.canvas = {};
  for (const mode of ['qc', 'logm', 'shade', 'distance']) {
    await page.selectOption('#colour', mode);
    await page.waitForFunction((m) => document.getElementById('legend').dataset.mode === m, mode);
    out.canvas[mode] = await drawn();
    out.canvas[mode].legend = await page.$eval('#legend', (e) => ({ text: e.textContent, mean: e.dataset.mean ? Number(e.dataset.mean) : null }));
  }
  await page.check('#wireframe');
  out.canvas.wireframe = await drawn();
  await page.uncheck('#wireframe');
  await page.selectOption('#colour', 'qc');
  // Keyboard: focus the canvas and orbit with Shift+arrows, zoom with '-'.
  await page.focus('#viewer');
  await page.keyboard.press('Shift+ArrowLeft');
  await page.keyboard.press('-');

  step('report numbers');
  out.numbers = await page.$$eval('#numbers dd[data-key]', (dds) => Object.fromEntries(dds.map((d) => [d.dataset.key, d.textContent])));
  out.warnings = await page.$$eval('#warnings li', (l) => l.map((x) => x.textContent));
  out.downloads = await page.$$eval('#downloads button', (b) => b.map((x) => x.dataset.url));
  step('download');
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('#downloads button[data-url$="report.json"]')]);
  out.downloaded_report_bytes = fs.statSync(await dl.path()).size;
  if (out.frames > 1) {
    step('playback');
    await page.click('#play');
    await page.waitForFunction(() => document.getElementById('play').getAttribute('aria-pressed') === 'false', null, { timeout: 30000 });
    out.played_to = await page.$eval('#frame-label', (e) => e.textContent);
  }
  await page.evaluate(() => window.scrollTo(0, 0));
  const shot = path.join(args.out, args.screenshot || 'web-app.png');
  await page.screenshot({ path: shot, fullPage: args.full_page !== false });
  out.screenshot = shot;

  step('job list');
  await page.click('a[href="#/"]');
  await page.waitForSelector(`#jobs tr[data-id="${job}"]`);
  out.list_state = await page.$eval(`#jobs tr[data-id="${job}"] td:nth-child(2)`, (e) => e.textContent);

  if (args.second) {
    step('second job');
    const second = await startJob(args.second);
    out.second = second;
    await page.waitForFunction(() => document.getElementById('job-state').textContent === 'running'
      && document.getElementById('job-progress').value > 0, null, { timeout: 60000 });
    out.second_progress_seen = await page.$eval('#job-progress', (e) => e.value);
    out.second_eta = await page.$eval('#job-eta', (e) => e.textContent);
    step('cancel');
    await page.click('#cancel');
    await page.waitForFunction(() => document.getElementById('job-state').textContent === 'cancelled');
    await page.waitForFunction(() => !document.getElementById('delete').disabled);
    step('delete');
    await page.click('#delete');
    await page.waitForURL(/#\/$/);
    await page.waitForFunction((id) => !document.querySelector(`#jobs tr[data-id="${id}"]`)
      && document.querySelector('#jobs tbody tr'), second);
    out.second_deleted_from_list = true;
  }
  // Let any late request finish before the console is judged.
  await page.waitForTimeout(500);
  await context.close();
  console.log(JSON.stringify(out));
  process.exit(0);
} catch (e) {
  out.error = String(e && e.stack ? e.stack : e);
  try {
    const page = context && context.pages()[0];
    if (page) await page.screenshot({ path: path.join(args.out, 'failure.png'), fullPage: true });
  } catch { /* nothing more to save */ }
  if (browser) await browser.close().catch(() => {});
  console.log(JSON.stringify(out));
  process.exit(1);
}
