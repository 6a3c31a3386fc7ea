// Validate a glTF 2.0 file (.gltf or .glb) with the Khronos glTF-Validator (npm `gltf-validator`).
// Usage: node validate.mjs FILE  -> prints the validator's JSON report on stdout; exit 0.
// External resources (.bin, images of a .gltf) are read from the file's folder.
import { readFile } from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

const file = process.argv[2];
if (!file) {
  console.error("usage: node validate.mjs FILE.gltf|FILE.glb");
  process.exit(2);
}
const bytes = new Uint8Array(await readFile(file));
const dir = path.dirname(file);
const report = await validator.validateBytes(bytes, {
  uri: path.basename(file),
  maxIssues: 1000,
  externalResourceFunction: (uri) =>
    readFile(path.join(dir, decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
});
process.stdout.write(JSON.stringify(report, null, 1));
