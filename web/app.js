// The page: a new-job form (upload with progress, parameters), the job list (polled with
// If-None-Match), and a job's page (live progress from its event stream, cancel and delete,
// the mesh in 3D, the report's numbers, figure and warnings, downloads, snapshot playback).
// Routes are URL fragments: `#/` and `#/jobs/<id>`.

import * as api from './api.js';
import { Viewer, cloudPoints, fmt } from './viewer.js';

const $ = (id) => document.getElementById(id);
const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);
const LIST_POLL_MS = 2000;

/** Cloud files uploaded from this tab, by cloud id: their points, for the distance colouring. */
const clouds = new Map();

let viewer = null;
let view = { stop() {} }; // what the current route runs (timers, event streams)
let pendingNotice = ''; // shown by the next route (a deleted job's message)

function notice(text, isError = false) {
  const n = $('notice');
  n.textContent = text;
  n.hidden = !text;
  n.classList.toggle('error', isError);
}

function needsKey() {
  return api.authRequired && !api.apiKey();
}

function describe(e) {
  if (e instanceof api.ApiError && e.status === 401) return 'The API key was refused (401): enter a valid key above.';
  return e && e.message ? e.message : String(e);
}

// ---------------------------------------------------------------- routing

function route() {
  view.stop();
  notice(pendingNotice);
  pendingNotice = '';
  const m = location.hash.match(/^#\/jobs\/([0-9a-zA-Z-]+)$/);
  $('home').hidden = !!m;
  $('job').hidden = !m;
  if (needsKey()) {
    notice('This server needs an API key: enter it above.');
    view = { stop() {} };
    return;
  }
  view = m ? jobPage(m[1]) : homePage();
}

// ---------------------------------------------------------------- the home page

function homePage() {
  const poll = api.poller('/v1/jobs?limit=50');
  let timer = null;
  let stopped = false;
  const tick = async () => {
    try {
      const list = await poll();
      if (stopped) return;
      if (list) renderList(list.items);
    } catch (e) {
      if (stopped) return;
      notice(describe(e), true);
      if (e instanceof api.ApiError && e.status === 401) return;
    }
    if (!stopped) timer = setTimeout(tick, LIST_POLL_MS);
  };
  tick();
  return { stop() { stopped = true; clearTimeout(timer); } };
}

function renderList(items) {
  const body = $('jobs').tBodies[0];
  body.replaceChildren();
  $('jobs-empty').hidden = items.length > 0;
  for (const j of items) {
    const tr = document.createElement('tr');
    tr.dataset.id = j.id;
    const link = document.createElement('a');
    link.href = `#/jobs/${j.id}`;
    link.textContent = j.id.slice(0, 8) + '…' + j.id.slice(-4);
    link.title = j.id;
    const bar = document.createElement('progress');
    bar.max = 100;
    bar.value = percent(j);
    bar.setAttribute('aria-label', `progress of job ${j.id}`);
    const f = j.params && j.params.frequency;
    const cells = [link, j.state, bar, f ? String(10 * f * f + 2) : '–', new Date(j.timings.created_at).toLocaleString()];
    for (const c of cells) {
      const td = document.createElement('td');
      td.append(c);
      tr.append(td);
    }
    tr.children[1].className = `state state-${j.state}`;
    body.append(tr);
  }
}

function percent(j) {
  if (j.state === 'succeeded') return 100;
  const p = j.progress;
  if (!p || p.fraction === undefined) return 0;
  return Math.round(p.fraction * 1000) / 10;
}

function readParams() {
  const num = (id) => {
    const v = $(id).value.trim();
    return v === '' ? undefined : Number(v);
  };
  const p = { method: $('method').value, preset: $('preset').value };
  if ($('size-frequency').checked) p.frequency = num('frequency');
  else p.target_vertices = num('target-vertices');
  const pairs = [['alpha', 'alpha0', 'alpha1', 'α'], ['sigma', 'sigma0', 'sigma1', 'σ']];
  for (const [key, a, b, name] of pairs) {
    const [x, y] = [num(a), num(b)];
    if ((x === undefined) !== (y === undefined)) throw new Error(`give both ends of ${name}, or neither`);
    if (x !== undefined) p[key] = [x, y];
  }
  for (const [key, id] of [['epochs', 'epochs'], ['refine_iterations', 'refine'], ['snapshot_every', 'snapshot-every'], ['seed', 'seed']]) {
    const v = num(id);
    if (v !== undefined) p[key] = v;
  }
  if ($('mapping').value) p.mapping = $('mapping').value;
  for (const [k, v] of Object.entries(p)) {
    if (typeof v === 'number' && !Number.isFinite(v)) throw new Error(`${k} is not a number`);
  }
  return p;
}

async function submitJob(e) {
  e.preventDefault();
  const file = $('file').files[0];
  if (!file) {
    notice('Choose a file first (or drop one on the form).', true);
    $('file').focus();
    return;
  }
  if (needsKey()) {
    notice('This server needs an API key: enter it above.', true);
    $('api-key').focus();
    return;
  }
  let params;
  try {
    params = readParams();
  } catch (err) {
    notice(err.message, true);
    return;
  }
  const bar = $('upload-progress');
  const status = $('upload-status');
  $('start').disabled = true;
  bar.value = 0;
  status.textContent = `uploading ${file.name}…`;
  try {
    const cloud = await api.uploadCloud(file, (f) => {
      bar.value = Math.round(f * 100);
      status.textContent = `uploading ${file.name}: ${Math.round(f * 100)}%`;
    });
    if (!clouds.has(cloud.id)) clouds.set(cloud.id, cloudPoints(file).catch(() => null));
    status.textContent = `uploaded: ${cloud.points} points; starting the job…`;
    const job = await api.postJson('/v1/jobs', { cloud_id: cloud.id, ...params });
    status.textContent = `job ${job.id} queued`;
    location.hash = `#/jobs/${job.id}`;
  } catch (err) {
    status.textContent = '';
    notice(describe(err), true);
  } finally {
    $('start').disabled = false;
  }
}

// ---------------------------------------------------------------- a job's page

function jobPage(id) {
  let stopped = false;
  let stream = null;
  let dropped = false; // the event stream failed and is being reopened
  const frames = []; // {epoch, label, positions}
  let finalShown = false;
  let snapshotChain = Promise.resolve();

  $('job-title').textContent = `Job ${id}`;
  $('job').dataset.id = id;
  for (const el of ['numbers', 'warnings', 'downloads', 'snapshots']) $(el).replaceChildren();
  $('snapshots').innerHTML = '<li class="help">none yet</li>';
  $('warnings').innerHTML = '<li class="help">–</li>';
  $('downloads').innerHTML = '<li class="help">when the job has succeeded</li>';
  $('figure').hidden = true;
  $('job-error').hidden = true;
  $('viewer').dataset.state = 'empty';
  setProgress(0);
  setText('job-stage', '–'); setText('job-epoch', '–'); setText('job-eta', '–'); setText('job-state', '…');
  setPlayback(frames);
  $('cancel').disabled = true;
  $('delete').disabled = true;
  if (!viewer) viewer = new Viewer($('viewer'), $('legend'));
  viewer.setCloud(null);

  const fail = (e) => { if (!stopped) notice(describe(e), true); };

  const setState = (state) => {
    setText('job-state', state);
    $('job-state').className = `state state-${state}`;
    $('cancel').disabled = TERMINAL.has(state);
    $('delete').disabled = !TERMINAL.has(state);
  };

  const onProgress = (p) => {
    setText('job-stage', p.stage + (p.refine ? ` (${p.refine.iteration}/${p.refine.iterations})` : ''));
    if (p.epoch !== undefined) setText('job-epoch', `${p.epoch} / ${p.epochs}`);
    if (p.eta_s !== undefined) setText('job-eta', p.eta_s === null ? 'estimating…' : `${Math.ceil(p.eta_s)} s`);
    if (p.fraction !== undefined) setProgress(p.fraction * 100);
  };

  const addSnapshot = (epoch, url) => {
    const list = $('snapshots');
    if (list.querySelector('.help')) list.replaceChildren();
    const li = document.createElement('li');
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'link';
    b.textContent = `epoch ${epoch}`;
    b.addEventListener('click', () => api.download(url, `${id}-snapshot-${epoch}.glb`).catch(fail));
    li.append(b);
    list.append(li);
    snapshotChain = snapshotChain.then(async () => {
      if (stopped) return;
      const buf = await (await api.call(url)).arrayBuffer();
      const g = await viewer.parse(buf);
      if (stopped) return;
      frames.push({ epoch, label: `epoch ${epoch}`, positions: g.attributes.position.array.slice() });
      frames.sort((a, b2) => a.epoch - b2.epoch);
      if (!finalShown) viewer.show(g, frames.length > 1);
      setPlayback(frames);
    }).catch(fail);
  };

  const finished = async () => {
    const j = await api.getJson(`/v1/jobs/${id}`);
    if (stopped) return;
    renderJob(j);
    if (j.state !== 'succeeded') return;
    setProgress(100);
    setText('job-stage', 'done');
    setText('job-eta', '–');
    const points = clouds.get(j.cloud_id);
    await snapshotChain;
    const [glb, report] = await Promise.all([
      api.call(`/v1/jobs/${id}/mesh.glb`).then((r) => r.arrayBuffer()),
      api.getJson(`/v1/jobs/${id}/report.json`),
    ]);
    if (stopped) return;
    const g = await viewer.parse(glb);
    if (stopped) return;
    finalShown = true;
    frames.push({ epoch: Infinity, label: 'final mesh', positions: g.attributes.position.array.slice() });
    viewer.show(g, frames.length > 1);
    setPlayback(frames, frames.length - 1);
    renderReport(j, report);
    const figure = await api.call(`/v1/jobs/${id}/report.svg`).then((r) => r.blob());
    if (stopped) return;
    $('figure').src = URL.createObjectURL(figure);
    $('figure').hidden = false;
    if (points) {
      const pts = await points;
      if (!stopped && pts) viewer.setCloud(pts);
    }
  };

  const start = async () => {
    try {
      const j = await api.getJson(`/v1/jobs/${id}`);
      if (stopped) return;
      renderJob(j);
      if (j.progress) onProgress(j.progress);
      stream = api.followEvents(id, (name, data) => {
        if (stopped) return;
        if (dropped) {
          dropped = false;
          notice('');
        }
        if (name === 'state') {
          setState(data.state);
          if (data.state === 'running') $('job-error').hidden = true;
          if (TERMINAL.has(data.state)) finished().catch(fail);
        } else if (name === 'progress') {
          onProgress(data);
        } else if (name === 'snapshot') {
          addSnapshot(data.epoch, data.url);
        } else if (name === 'resumed') {
          setText('job-stage', `resumed from epoch ${data.epoch}`);
        }
      }, (e) => {
        if (stopped) return;
        if (e instanceof api.ApiError && e.status >= 400 && e.status < 500) {
          fail(e);
        } else {
          dropped = true;
          notice('The connection to the server dropped; reconnecting (the stream resumes after the last event seen)…');
        }
      });
    } catch (e) {
      fail(e);
    }
  };

  const renderJob = (j) => {
    setState(j.state);
    if (j.error) {
      $('job-error').textContent = `Failed: ${j.error.title}: ${j.error.detail}`;
      $('job-error').hidden = false;
    }
    if (j.state === 'cancelled') setText('job-stage', 'cancelled');
  };

  $('cancel').onclick = async () => {
    $('cancel').disabled = true;
    try {
      await api.call(`/v1/jobs/${id}/cancel`, { method: 'POST' });
      notice('Cancel requested.');
    } catch (e) {
      fail(e);
    }
  };
  $('delete').onclick = async () => {
    if (!window.confirm(`Delete job ${id} and its files?`)) return;
    $('delete').disabled = true;
    try {
      stopped = true;
      if (stream) stream.stop();
      await api.call(`/v1/jobs/${id}`, { method: 'DELETE' });
      pendingNotice = `Job ${id} deleted.`;
      location.hash = '#/';
    } catch (e) {
      stopped = false;
      fail(e);
    }
  };

  start();
  return {
    stop() {
      stopped = true;
      if (stream) stream.stop();
      stopPlayback();
    },
  };
}

function setText(id, t) { $(id).textContent = t; }

function setProgress(pct) {
  const v = Math.max(0, Math.min(100, pct));
  $('job-progress').value = v;
  $('job-percent').textContent = `${Math.round(v)}%`;
}

// ---------------------------------------------------------------- the report

/** The figures shown: [label, key, value]; keys are paths into the job's result or report. */
function reportRows(j, report) {
  const r = j.result;
  const rows = [
    ['Vertices', 'report.topology.vertices', report.topology.vertices],
    ['Triangles', 'report.topology.faces', report.topology.faces],
    ['Q (total)', 'result.Q_total', r.Q_total],
    ['K (total)', 'result.K_total', r.K_total],
    ['E (total)', 'result.E_total', r.E_total],
    ['Mean quasi-conformal distortion s1/s2', 'result.quasi_conformal_mean', r.quasi_conformal_mean],
    ['Angles below 30°', 'result.angles_below_30_share', r.angles_below_30_share],
    ['Mean |θ − 60°| (deg)', 'result.mean_abs_dev_from_60_deg', r.mean_abs_dev_from_60_deg],
    ['Fit, two-sided mean / diagonal', 'result.fit_two_sided_mean_rel', r.fit_two_sided_mean_rel],
    ['Mesh → data, mean distance', 'report.fit.mesh_to_cloud.mean', report.fit.mesh_to_cloud.mean],
    ['Area far from the data', 'result.fit_far_area_share', r.fit_far_area_share],
    ['Closed', 'result.closed', r.closed],
    ['Genus (mesh)', 'result.genus', r.genus],
    ['Genus (cloud, estimated)', 'result.cloud_genus', r.cloud_genus],
    ['Self-intersecting pairs', 'result.self_intersecting_pairs', r.self_intersecting_pairs],
  ];
  if (r.conformal_map) {
    rows.push(['Conformal map: mean s1/s2', 'result.conformal_map.quasi_conformal_mean', r.conformal_map.quasi_conformal_mean]);
    rows.push(['Conformal map: flipped triangles', 'result.conformal_map.flipped_triangles', r.conformal_map.flipped_triangles]);
  }
  rows.push(['Total time (s)', 'result.timing.total_s', r.timing.total_s]);
  return rows;
}

function renderReport(j, report) {
  const dl = $('numbers');
  dl.replaceChildren();
  for (const [label, key, value] of reportRows(j, report)) {
    const dt = document.createElement('dt');
    dt.textContent = label;
    const dd = document.createElement('dd');
    dd.dataset.key = key;
    dd.textContent = typeof value === 'boolean' ? (value ? 'yes' : 'no') : fmt(value);
    dl.append(dt, dd);
  }
  const w = $('warnings');
  w.replaceChildren();
  const warnings = j.result.warnings || [];
  if (!warnings.length) w.innerHTML = '<li>none</li>';
  for (const x of warnings) {
    const li = document.createElement('li');
    li.dataset.code = x.code;
    li.textContent = `${x.code}: ${x.message}`;
    w.append(li);
  }
  const d = $('downloads');
  d.replaceChildren();
  for (const [name, a] of Object.entries(j.artifacts).sort()) {
    const li = document.createElement('li');
    const b = document.createElement('button');
    b.type = 'button';
    b.className = 'link';
    b.dataset.url = a.url;
    b.textContent = name;
    b.addEventListener('click', () => api.download(a.url, `${j.id}-${name.replace('/', '-')}`).catch((e) => notice(describe(e), true)));
    li.append(b, ` (${a.bytes.toLocaleString()} bytes)`);
    d.append(li);
  }
}

// ---------------------------------------------------------------- snapshot playback

let playTimer = null;
let playFrames = [];

function stopPlayback() {
  clearInterval(playTimer);
  playTimer = null;
  $('play').textContent = 'Play snapshots';
  $('play').setAttribute('aria-pressed', 'false');
}

function setPlayback(frames, at) {
  playFrames = frames;
  const r = $('frame');
  r.max = String(Math.max(0, frames.length - 1));
  if (at !== undefined) r.value = String(at);
  $('frame').disabled = frames.length < 2;
  $('play').disabled = frames.length < 2;
  $('frame-label').textContent = frames.length ? frames[Number(r.value)].label : '–';
}

function showFrame(i) {
  const f = playFrames[i];
  if (!f || !viewer) return;
  $('frame').value = String(i);
  $('frame-label').textContent = f.label;
  viewer.setPositions(f.positions);
}

// ---------------------------------------------------------------- wiring

function init() {
  $('api-key').value = api.apiKey();
  $('key-form').addEventListener('submit', (e) => {
    e.preventDefault();
    api.setApiKey($('api-key').value.trim());
    route();
  });
  $('job-form').addEventListener('submit', submitJob);
  for (const id of ['size-frequency', 'size-target']) {
    $(id).addEventListener('change', () => {
      $('frequency').disabled = !$('size-frequency').checked;
      $('target-vertices').disabled = $('size-frequency').checked;
    });
  }
  $('file').addEventListener('change', () => {
    const f = $('file').files[0];
    $('file-name').textContent = f ? `${f.name}, ${f.size.toLocaleString()} bytes` : '';
  });
  const drop = $('drop');
  drop.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
  drop.addEventListener('dragleave', () => drop.classList.remove('over'));
  drop.addEventListener('drop', (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    if (e.dataTransfer.files.length) {
      $('file').files = e.dataTransfer.files;
      $('file').dispatchEvent(new Event('change'));
    }
  });
  $('colour').addEventListener('change', () => viewer && viewer.setMode($('colour').value));
  $('wireframe').addEventListener('change', () => viewer && viewer.setWireframe($('wireframe').checked));
  $('reset-view').addEventListener('click', () => viewer && viewer.mesh && viewer.frame());
  $('frame').addEventListener('input', () => { stopPlayback(); showFrame(Number($('frame').value)); });
  $('play').addEventListener('click', () => {
    if (playTimer) { stopPlayback(); return; }
    let i = 0;
    showFrame(i);
    $('play').textContent = 'Stop';
    $('play').setAttribute('aria-pressed', 'true');
    playTimer = setInterval(() => {
      i += 1;
      if (i >= playFrames.length) { stopPlayback(); return; }
      showFrame(i);
    }, 400);
  });
  window.addEventListener('hashchange', route);
  route();
}

init();
