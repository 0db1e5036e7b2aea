// The npm package: its license (the repository's LICENSE, MIT) and what the tarball holds.
import { test } from "node:test";
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { existsSync, readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const PKG = join(dirname(fileURLToPath(import.meta.url)), "..");
const npm = (...args) => {
  const r = spawnSync("npm", args, { cwd: PKG, encoding: "utf8" });
  assert.equal(r.status, 0, `npm ${args.join(" ")}: ${r.stderr}`);
  return r.stdout;
};

test("the license field is the repository's license (MIT)", () => {
  const pkg = JSON.parse(readFileSync(join(PKG, "package.json"), "utf8"));
  assert.equal(pkg.license, "MIT");
  assert.match(readFileSync(join(PKG, "..", "..", "LICENSE"), "utf8"), /^MIT License/);
  const lock = JSON.parse(readFileSync(join(PKG, "package-lock.json"), "utf8"));
  assert.equal(lock.packages[""].license, "MIT");
});

test("npm pack puts the repository's LICENSE in the tarball, and removes its copy after", () => {
  // The lifecycle of `npm pack` is prepack, prepare (the build), postpack. The build is left out
  // here (--ignore-scripts, prepack and postpack run by name) so that it does not rewrite dist/
  // under the other test files running at the same time.
  let files;
  try {
    npm("run", "--silent", "prepack");
    assert.equal(readFileSync(join(PKG, "LICENSE"), "utf8"), readFileSync(join(PKG, "..", "..", "LICENSE"), "utf8"));
    const [info] = JSON.parse(npm("pack", "--dry-run", "--json", "--ignore-scripts"));
    files = info.files.map((f) => f.path);
  } finally {
    npm("run", "--silent", "postpack");
  }
  assert.ok(!existsSync(join(PKG, "LICENSE")), "postpack removes the copy");
  for (const f of ["LICENSE", "README.md", "package.json", "dist/src/index.js", "dist/src/index.d.ts",
    "dist/three/index.js", "dist/src/cli/ssk-decode.js"]) {
    assert.ok(files.includes(f), `${f} is in the tarball (files: ${files.join(", ")})`);
  }
  assert.deepEqual(files.filter((f) => !/^(LICENSE|README\.md|package\.json|dist\/(src|three)\/.*)$/.test(f)), [],
    "nothing else is in the tarball");
});

test("npm ci and npm test build dist/ themselves (prepare, pretest, pretest:browser)", () => {
  const { scripts } = JSON.parse(readFileSync(join(PKG, "package.json"), "utf8"));
  assert.equal(scripts.build, "tsc -p tsconfig.json");
  for (const s of ["prepare", "pretest", "pretest:browser"]) assert.equal(scripts[s], "npm run build", s);
  // the CLI the package installs is among the build's outputs
  const { bin } = JSON.parse(readFileSync(join(PKG, "package.json"), "utf8"));
  assert.ok(existsSync(join(PKG, bin["ssk-decode"])), "dist/src/cli/ssk-decode.js is built");
});
