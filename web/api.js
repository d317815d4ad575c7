// The page's client of the /v1 API: the API key (session storage, sent as
// `Authorization: Bearer`), JSON calls, uploads with progress, and a server-sent events reader
// on fetch (EventSource cannot send the Authorization header) that reconnects with
// `Last-Event-ID`.

const KEY = 'cssm.apiKey';

/** Whether the server wants a key (the page says so on its <html>). */
export const authRequired = document.documentElement.dataset.auth === 'required';

export function apiKey() {
  return sessionStorage.getItem(KEY) || '';
}

export function setApiKey(k) {
  if (k) sessionStorage.setItem(KEY, k);
  else sessionStorage.removeItem(KEY);
}

/** Headers for a /v1 request (the key, when there is one). */
export function authHeaders(extra = {}) {
  const h = { ...extra };
  const k = apiKey();
  if (k) h.Authorization = `Bearer ${k}`;
  return h;
}

/** An answer that is not 2xx or 304: the problem document's detail, its status. */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem && problem.detail ? problem.detail : `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function fail(r) {
  let problem = null;
  try { problem = await r.json(); } catch { /* not JSON */ }
  throw new ApiError(r.status, problem);
}

/** `fetch` with the key; throws ApiError unless 2xx or 304. */
export async function call(path, init = {}) {
  const r = await fetch(path, { ...init, headers: authHeaders(init.headers || {}) });
  if (!r.ok && r.status !== 304) await fail(r);
  return r;
}

export async function getJson(path) {
  return (await call(path)).json();
}

export async function postJson(path, body) {
  const r = await call(path, {
    method: 'POST',
    headers: { 'Content-Type': 'application/json' },
    body: JSON.stringify(body),
  });
  return r.json();
}

/** Polls a JSON resource with `If-None-Match`: `null` when unchanged (304). */
export function poller(path) {
  let etag = null;
  return async () => {
    const headers = etag ? { 'If-None-Match': etag } : {};
    const r = await call(path, { headers, cache: 'no-store' });
    if (r.status === 304) return null;
    etag = r.headers.get('ETag');
    return r.json();
  };
}

/** Uploads a file as the raw body of POST /v1/clouds; `onProgress(fraction)`. */
export function uploadCloud(file, onProgress) {
  return new Promise((resolve, reject) => {
    const x = new XMLHttpRequest();
    x.open('POST', '/v1/clouds');
    const h = authHeaders({ 'Content-Type': 'application/octet-stream' });
    for (const [k, v] of Object.entries(h)) x.setRequestHeader(k, v);
    x.upload.onprogress = (e) => { if (e.lengthComputable) onProgress(e.loaded / e.total); };
    x.onload = () => {
      let body = null;
      try { body = JSON.parse(x.responseText); } catch { /* not JSON */ }
      if (x.status === 200 || x.status === 201) {
        onProgress(1);
        resolve(body);
      } else {
        reject(new ApiError(x.status, body));
      }
    };
    x.onerror = () => reject(new ApiError(0, { detail: 'the upload failed (network)' }));
    x.send(file);
  });
}

/**
 * Follows a job's events: `onEvent(name, data, id)` for each, until the terminal `state`
 * event or `stop()`. A dropped stream is reopened after a pause with the last id seen in
 * `Last-Event-ID`, so nothing is lost or repeated.
 */
export function followEvents(jobId, onEvent, onTrouble = () => {}) {
  const ctl = { stopped: false, abort: null, lastId: null };
  const terminal = new Set(['succeeded', 'failed', 'cancelled']);
  const run = async () => {
    let pause = 500;
    while (!ctl.stopped) {
      const abort = new AbortController();
      ctl.abort = abort;
      let done = false;
      try {
        const headers = authHeaders({ Accept: 'text/event-stream' });
        if (ctl.lastId !== null) headers['Last-Event-ID'] = ctl.lastId;
        const r = await fetch(`/v1/jobs/${jobId}/events`, { headers, signal: abort.signal, cache: 'no-store' });
        if (!r.ok) await fail(r);
        pause = 500;
        done = await readStream(r.body, (ev) => {
          if (ev.id !== null) ctl.lastId = ev.id;
          let data = null;
          try { data = JSON.parse(ev.data); } catch { return false; }
          onEvent(ev.event, data, ev.id);
          return ev.event === 'state' && terminal.has(data.state);
        });
      } catch (e) {
        if (ctl.stopped) return;
        if (e instanceof ApiError && e.status >= 400 && e.status < 500) {
          onTrouble(e);
          return; // 401, 404: reconnecting will not help
        }
        onTrouble(e);
      }
      if (done || ctl.stopped) return;
      await new Promise((res) => setTimeout(res, pause));
      pause = Math.min(pause * 2, 8000);
    }
  };
  run();
  return { stop() { ctl.stopped = true; if (ctl.abort) ctl.abort.abort(); } };
}

/** Parses an SSE byte stream; `onEvent` returns true to stop. Returns whether it stopped. */
async function readStream(body, onEvent) {
  const reader = body.pipeThrough(new TextDecoderStream()).getReader();
  let buf = '';
  let ev = { id: null, event: 'message', data: [] };
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return false;
    buf += value;
    let nl;
    while ((nl = buf.search(/\r\n|\r|\n/)) >= 0) {
      const line = buf.slice(0, nl);
      buf = buf.slice(nl + (buf.startsWith('\r\n', nl) ? 2 : 1));
      if (line === '') {
        if (ev.data.length) {
          if (onEvent({ id: ev.id, event: ev.event, data: ev.data.join('\n') })) {
            reader.cancel().catch(() => {});
            return true;
          }
        }
        ev = { id: null, event: 'message', data: [] };
        continue;
      }
      if (line.startsWith(':')) continue;
      const i = line.indexOf(':');
      const field = i < 0 ? line : line.slice(0, i);
      let v = i < 0 ? '' : line.slice(i + 1);
      if (v.startsWith(' ')) v = v.slice(1);
      if (field === 'data') ev.data.push(v);
      else if (field === 'event') ev.event = v;
      else if (field === 'id') ev.id = v;
    }
  }
}

/** Downloads an artifact with the key and saves it under `name`. */
export async function download(url, name) {
  const blob = await (await call(url)).blob();
  const a = document.createElement('a');
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}
