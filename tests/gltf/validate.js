// Validate glTF files with the Khronos glTF-Validator; used by tests/test_gltf.py.
//
//   node tests/gltf/validate.js FILE.glb [FILE.glb ...]
//
// Prints one JSON object per file on its own line: {"file", "errors", "warnings", "infos",
// "hints", "messages": [{code, severity, message, pointer}], "truncated"}; severity is 0 error,
// 1 warning, 2 info, 3 hint (the validator's own numbering). Exit status: 0 when no file has an
// error, 1 when one has, 2 when the validator could not run (missing package: run ci.sh).
"use strict";
const fs = require("fs");
const path = require("path");

let validator;
try {
  validator = require("gltf-validator");
} catch (e) {
  console.error("validate.js: the npm package gltf-validator is not installed; run tests/gltf/ci.sh (npm ci)");
  process.exit(2);
}

async function main(files) {
  if (files.length === 0) {
    console.error("usage: node tests/gltf/validate.js FILE.glb [FILE.glb ...]");
    return 2;
  }
  let failed = false;
  for (const file of files) {
    const bytes = new Uint8Array(fs.readFileSync(file));
    const report = await validator.validateBytes(bytes, {
      uri: path.basename(file),
      maxIssues: 0,                       // report every issue
      externalResourceFunction: () => Promise.reject(new Error("external resources are not allowed")),
    });
    const i = report.issues;
    console.log(JSON.stringify({
      file,
      validatorVersion: report.validatorVersion,
      errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos, hints: i.numHints,
      truncated: i.truncated,
      messages: i.messages.map((m) => ({ code: m.code, severity: m.severity, message: m.message, pointer: m.pointer })),
    }));
    if (i.numErrors > 0) failed = true;
  }
  return failed ? 1 : 0;
}

main(process.argv.slice(2)).then((rc) => process.exit(rc), (e) => {
  console.error(`validate.js: ${e && e.stack ? e.stack : e}`);
  process.exit(2);
});
