// Runs the Khronos glTF Validator (npm gltf-validator) on GLB files and prints one JSON
// line per file: {"file", "errors", "warnings", "infos", "hints", "messages": [...]}
// (messages: every issue's code, severity 0-3, pointer and text).
//
// Usage: node gltf_validate.mjs FILE.glb [FILE.glb ...]
import { readFileSync } from 'node:fs';
import { basename } from 'node:path';
import validator from 'gltf-validator';

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node gltf_validate.mjs FILE.glb [FILE.glb ...]');
  process.exit(2);
}

for (const file of files) {
  const bytes = new Uint8Array(readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: basename(file),
    maxIssues: 0, // no limit
    // a GLB of ours refers to nothing outside itself
    externalResourceFunction: (uri) => Promise.reject(new Error('external resource ' + uri)),
  });
  const is = report.issues;
  process.stdout.write(
    JSON.stringify({
      file,
      validator: report.validatorVersion,
      errors: is.numErrors,
      warnings: is.numWarnings,
      infos: is.numInfos,
      hints: is.numHints,
      messages: is.messages.map((m) => ({
        code: m.code,
        severity: m.severity,
        pointer: m.pointer,
        message: m.message,
      })),
    }) + '\n',
  );
}
