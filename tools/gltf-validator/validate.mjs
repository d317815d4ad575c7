#!/usr/bin/env node
// Runs the Khronos glTF Validator (npm package `gltf-validator`, pinned in package.json) on
// one or more .glb / .gltf files.
//
//   node tools/gltf-validator/validate.mjs [--full] [--infos] FILE.glb [FILE2.glb ...]
//
// Set up once (from the crate root):  npm ci --prefix tools/gltf-validator
//
// For every file it prints ONE line of JSON on stdout:
//   {"file": "...", "validatorVersion": "...", "numErrors": 0, "numWarnings": 0,
//    "numInfos": 0, "numHints": 0, "truncated": false,
//    "messages": [{"code": "...", "message": "...", "severity": 0, "pointer": "..."}, ...]}
// `messages` holds the errors (severity 0) and warnings (severity 1); with --infos also the
// infos (2) and hints (3). With --full the validator's whole report is added as "report".
// A file that cannot be read or parsed at all gives {"file": ..., "ioError": "..."}.
//
// Exit status: 0 = no file has errors, 1 = at least one file has validation errors,
//              2 = usage error, missing validator module, or a file that could not be read.
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));

function usage(msg) {
  if (msg) process.stderr.write(`validate.mjs: ${msg}\n`);
  process.stderr.write(
    'usage: node tools/gltf-validator/validate.mjs [--full] [--infos] FILE.glb [FILE...]\n');
  process.exit(2);
}

const files = [];
let full = false;
let infos = false;
for (const arg of process.argv.slice(2)) {
  if (arg === '--full') full = true;
  else if (arg === '--infos') infos = true;
  else if (arg === '-h' || arg === '--help') usage();
  else if (arg === '--') continue;
  else if (arg.startsWith('--')) usage(`unknown option ${arg}`);
  else files.push(arg);
}
if (files.length === 0) usage('no input files');

let validator;
try {
  validator = await import('gltf-validator');
} catch (e) {
  process.stderr.write(
    `validate.mjs: cannot load the npm module 'gltf-validator' (${e && e.message}).\n` +
    `Install it with:  npm ci --prefix ${path.relative(process.cwd(), here) || '.'}\n`);
  process.exit(2);
}

let anyErrors = false;
let anyIo = false;
for (const file of files) {
  let bytes;
  try {
    bytes = new Uint8Array(await readFile(file));
  } catch (e) {
    anyIo = true;
    console.log(JSON.stringify({ file, ioError: String(e && e.message || e) }));
    continue;
  }
  const fullPath = path.resolve(file);
  let report;
  try {
    report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 0, // unlimited
      writeTimestamp: false,
      // Resolves external buffers/images of a .gltf relative to the file (a .glb has none).
      externalResourceFunction: (uri) =>
        readFile(path.resolve(path.dirname(fullPath), decodeURIComponent(uri)))
          .then((b) => new Uint8Array(b)),
    });
  } catch (e) {
    // The validator rejects only when it cannot even detect the format.
    anyIo = true;
    console.log(JSON.stringify({ file, ioError: String(e && e.message || e) }));
    continue;
  }
  const issues = report.issues || {};
  const maxSeverity = infos ? 3 : 1;
  const messages = (issues.messages || [])
    .filter((m) => m.severity <= maxSeverity)
    .map((m) => {
      const out = { code: m.code, message: m.message, severity: m.severity };
      if (m.pointer !== undefined) out.pointer = m.pointer;
      if (m.offset !== undefined) out.offset = m.offset;
      return out;
    });
  const summary = {
    file,
    validatorVersion: report.validatorVersion,
    numErrors: issues.numErrors ?? 0,
    numWarnings: issues.numWarnings ?? 0,
    numInfos: issues.numInfos ?? 0,
    numHints: issues.numHints ?? 0,
    truncated: issues.truncated ?? false,
    messages,
  };
  if (full) summary.report = report;
  if (summary.numErrors > 0) anyErrors = true;
  console.log(JSON.stringify(summary));
}
process.exit(anyIo ? 2 : anyErrors ? 1 : 0);
