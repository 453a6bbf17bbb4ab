#!/usr/bin/env node
// Validate glTF / GLB files with the Khronos glTF-Validator (npm gltf-validator, pinned in package.json).
//
//   node tools/gltf_validator/validate.mjs FILE [FILE...]
//
// Prints one JSON object per file, one per line:
//   {"file", "validatorVersion", "numErrors", "numWarnings", "numInfos", "numHints",
//    "errors": [{"code", "pointer", "message"}...], "warnings": [...]}
// (or {"file", "failure": "..."} when the validator could not read the file at all). External resources (.bin
// buffers, images) named by a .gltf are read relative to that file. Exit status: 0 when no file has errors, 1 when
// one has (or could not be validated), 2 on bad usage. Install with: npm ci --prefix tools/gltf_validator
// (scripts/setup.sh does it).

import { readFile } from "node:fs/promises";
import path from "node:path";
import * as validator from "gltf-validator";

const issueList = (messages, severity) =>
  (messages || [])
    .filter((m) => m.severity === severity)
    .map((m) => ({ code: m.code, pointer: m.pointer ?? null, message: m.message }));

async function validateFile(file) {
  const full = path.resolve(file);
  const data = new Uint8Array(await readFile(full));
  const report = await validator.validateBytes(data, {
    uri: path.basename(full),
    maxIssues: 0,
    writeTimestamp: false,
    externalResourceFunction: async (uri) => {
      const target = path.resolve(path.dirname(full), decodeURIComponent(uri));
      return new Uint8Array(await readFile(target));
    },
  });
  const issues = report.issues || {};
  return {
    file,
    validatorVersion: report.validatorVersion ?? validator.version(),
    numErrors: issues.numErrors ?? 0,
    numWarnings: issues.numWarnings ?? 0,
    numInfos: issues.numInfos ?? 0,
    numHints: issues.numHints ?? 0,
    errors: issueList(issues.messages, 0),
    warnings: issueList(issues.messages, 1),
    infos: issueList(issues.messages, 2),
    hints: issueList(issues.messages, 3),
  };
}

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node validate.mjs FILE [FILE...]");
  process.exitCode = 2;
} else {
  let failed = false;
  for (const file of files) {
    let summary;
    try {
      summary = await validateFile(file);
      if (summary.numErrors > 0) failed = true;
    } catch (e) {
      summary = { file, failure: String(e && e.message ? e.message : e) };
      failed = true;
    }
    console.log(JSON.stringify(summary));
  }
  // exitCode, not process.exit(): exiting at once would cut stdout short when it is a pipe (reports over 64 KiB)
  process.exitCode = failed ? 1 : 0;
}
