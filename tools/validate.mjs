#!/usr/bin/env node
// Khronos glTF-Validator over one or more .gltf/.glb files.
//
// Usage: node tools/validate.mjs FILE...
//
// Prints one JSON line per file, in argument order:
//   {"file": "...", "errors": N, "warnings": N, "infos": N, "hints": N, "truncated": bool,
//    "issues": [{"code", "message", "pointer", "severity"}, ...]}
// severity is the validator's number: 0 error, 1 warning, 2 info, 3 hint.
// A file that could not be read or parsed at all gets "fatal": "<message>" and errors >= 1.
//
// Exit status: 0 when no file has errors, 1 when some file has errors (or was fatal),
// 2 on usage errors. The Rust test helper reads the JSON, not the status, for 0/1.
import { readFile } from 'node:fs/promises';
import path from 'node:path';
import validator from 'gltf-validator';

const files = process.argv.slice(2);
if (files.length === 0) {
  process.stderr.write('usage: node tools/validate.mjs FILE...\n');
  process.exit(2);
}

async function validateOne(file) {
  const full = path.resolve(file);
  let bytes;
  try {
    bytes = new Uint8Array(await readFile(full));
  } catch (e) {
    return fatal(file, `cannot read file: ${e.message}`);
  }
  let report;
  try {
    report = await validator.validateBytes(bytes, {
      uri: path.basename(full),
      maxIssues: 0, // 0 = no limit: tests look for specific codes
      // Buffers and images are resolved relative to the document, as a loader would.
      externalResourceFunction: async (uri) => {
        const target = path.resolve(path.dirname(full), decodeURIComponent(uri));
        return new Uint8Array(await readFile(target));
      },
    });
  } catch (e) {
    // The validator rejects (rather than reports) when it cannot even detect the format.
    return fatal(file, String(e && e.message ? e.message : e));
  }
  const iss = report.issues;
  return {
    file,
    errors: iss.numErrors,
    warnings: iss.numWarnings,
    infos: iss.numInfos,
    hints: iss.numHints,
    truncated: Boolean(iss.truncated),
    issues: iss.messages.map((m) => ({
      code: m.code,
      message: m.message,
      pointer: m.pointer ?? null,
      severity: m.severity,
    })),
  };
}

function fatal(file, message) {
  return {
    file,
    errors: 1,
    warnings: 0,
    infos: 0,
    hints: 0,
    truncated: false,
    fatal: message,
    issues: [{ code: 'FATAL', message, pointer: null, severity: 0 }],
  };
}

let anyErrors = false;
for (const file of files) {
  const result = await validateOne(file);
  if (result.errors > 0) anyErrors = true;
  process.stdout.write(JSON.stringify(result) + '\n');
}
process.exit(anyErrors ? 1 : 0);
