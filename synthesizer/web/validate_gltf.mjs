// The Khronos glTF validator on one file: prints its JSON report (node validate_gltf.mjs FILE.glb).
// Exit status 0 when the report has no errors, 1 when it has, 2 when the file cannot be read.
import { readFile } from 'node:fs/promises';
import validator from 'gltf-validator';

const path = process.argv[2];
let data;
try {
  data = new Uint8Array(await readFile(path));
} catch (error) {
  console.error(`cannot read ${path}: ${error.message}`);
  process.exit(2);
}
const report = await validator.validateBytes(data, { uri: path, maxIssues: 200 });
console.log(JSON.stringify(report, null, 1));
process.exit(report.issues.numErrors ? 1 : 0);
