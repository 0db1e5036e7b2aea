// Conformance: every vector of tests/vectors/manifest.tsv (spec sections 10, 13, 15 and 16).
// Valid vectors decode (all frames) to the expected positions: within tau_f (the manifest's `tau`
// column) without a residual layer; with one (the float64 prediction plus Step q, rounded once), within 1 float32 ulp of
// the reference decoder's, and so within the file's Max_Error of what it promises. A vector with
// particle groups has sidecars (NAME.groups.json, NAME.groups.f32): every group's name, kind,
// count, max_error, ids and attribute, and its listed frames within tau. Invalid ones give exactly
// their code (open, then decode every frame of every group); every proper prefix of every valid
// vector gives TRUNCATED. The valid vectors of every archived format version still decode.
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, StretchSkinError, loadDraco } from "../dist/src/index.js";
import { RBLK_FIELD, RBLK_PLANES, VERSION_MINOR, VERSION_MINOR_CHECKSUM, VERSION_MINOR_PACKED } from "../dist/src/layout.js";
import { chunksOf } from "./residual-writer.mjs";
import {
  archivedManifests, bboxDiagonal, frameError, largestTranslation, manifest, readExpected, readGroups, readVector,
  ulpDistance,
} from "./vectors.mjs";

const rows = manifest();
const draco = await loadDraco();

async function decodeAll(bytes) {
  const a = await openArchive(bytes, { dracoModule: draco });
  const frames = [];
  for (let f = 0; f < a.frameCount; f++) {
    frames.push(a.positions(f));
    for (let g = 1; g < a.groups.length; g++) a.groupPositions(g, f);
  }
  return { a, frames };
}

test("the manifest lists valid and invalid vectors", () => {
  assert.ok(rows.filter((r) => r.expect === "ok").length >= 1);
  assert.ok(rows.filter((r) => r.expect === "error").length >= 1);
});

/** Decode every frame of a valid vector; its listed frames match the expected positions: within
 * 1 float32 ulp with a residual layer, else within the manifest's tau (or tau_f's formula). */
async function checkValid(row) {
  const bytes = readVector(row);
  const { a, frames } = await decodeAll(bytes);
  const expected = readExpected(row);
  const per = a.rig.vertexCount * 3;
  assert.equal(expected.length, row.frames.length * per, "expected.f32 size");
  if (row.tau) assert.equal(row.tau.length, row.frames.length, "a tau for each listed frame");
  const D = bboxDiagonal(a.rig.vertices);
  row.frames.forEach((f, k) => {
    const want = expected.subarray(k * per, (k + 1) * per);
    if (a.hasResidual) {
      const { ulps, at } = ulpDistance(frames[f], want);
      assert.ok(ulps <= 1, `frame ${f}: ${ulps} float32 ulps from the expected at ${at} (${frames[f][at]} vs ${want[at]})`);
    } else {
      const { err, tau } = frameError(frames[f], want, D, largestTranslation(a.boneMatrices(f)));
      const bound = row.tau ? row.tau[k] : tau;
      assert.ok(err <= bound, `frame ${f}: max error ${err} > tau ${bound}`);
    }
  });
  checkGroups(row, a);
  return a;
}

/** The groups of a vector with sidecars: each one's fields, and its listed frames within tau. */
function checkGroups(row, a) {
  const side = readGroups(row);
  if (!side) {
    assert.equal(a.groups.length, 1, "a vector with groups has sidecars");
    return;
  }
  assert.equal(a.groups.length, side.groups.length, "groups");
  side.groups.forEach((want, g) => {
    const got = a.groups[g], at = `group ${g} '${want.name}'`;
    assert.deepEqual([got.name, got.kind, got.count, got.maxError], [want.name, want.kind, want.count, want.max_error], at);
    assert.deepEqual([...got.ids], want.ids, `${at}: ids`);
    assert.deepEqual(got.attribute && [...got.attribute], want.attribute && want.attribute.map(Math.fround), `${at}: attribute`);
  });
  const per = side.groups.slice(1).reduce((n, g) => n + 3 * g.count, 0);
  assert.equal(side.frames.length, row.frames.length * per, "groups.f32 size");
  let at = 0;
  row.frames.forEach((f, k) => {
    for (let g = 1; g < a.groups.length; g++) {
      const n = 3 * a.groups[g].count, want = side.frames.subarray(at, at + n), got = a.groupPositions(g, f);
      at += n;
      let err = 0;
      for (let i = 0; i < n; i++) err = Math.max(err, Math.abs(got[i] - want[i]));
      assert.ok(err <= row.tau[k], `group ${g} frame ${f}: max error ${err} > tau ${row.tau[k]}`);
    }
  });
}

for (const row of rows.filter((r) => r.expect === "ok")) {
  test(`valid ${row.path}: ${row.description}`, async () => {
    const a = await checkValid(row);
    assert.equal(a.hasResidual, /^valid\/(residual|groups)-?/.test(row.path), "residual vectors are named residual-* or groups*");
    assert.ok(row.tau, "the manifest gives tau for valid vectors");
  });
}

for (const { version, rows: archived } of archivedManifests()) {
  test(`the valid vectors of format ${version} still decode`, async () => {
    const valid = archived.filter((r) => r.expect === "ok");
    assert.ok(valid.length >= 1);
    const archivedMinor = Number(version.split(".")[1]);
    for (const row of valid) {
      const minor = readVector(row)[9];
      if (minor >= VERSION_MINOR_CHECKSUM && archivedMinor < VERSION_MINOR_CHECKSUM) {
        // a vector from before 1.2 that claims a later minor version without zstd checksums
        // (minor-version.ssk): CORRUPT since 1.2 requires the checksum from that version on
        await assert.rejects(decodeAll(readVector(row)),
          (e) => e instanceof StretchSkinError && e.codeName === "CORRUPT" && /required from specification 1\.2/.test(e.message));
        continue;
      }
      await checkValid(row);
    }
  });
}

/** Whether some RBLK or PBLK of the file has a packed plane (a Packing byte not 0: spec 15.2, 1.4). */
function hasPackedPlane(bytes) {
  return chunksOf(bytes).chunks.some(({ type, payload }) => {
    const at = type === "RBLK" ? 0 : type === "PBLK" ? 4 : -1;
    if (at < 0) return false;
    return payload.subarray(at + RBLK_FIELD.packing, at + RBLK_FIELD.packing + RBLK_PLANES).some((b) => b !== 0);
  });
}

test("the manifest has residual vectors (format 1.1 and later), each decoding to more than its skin", async () => {
  const residual = rows.filter((r) => r.expect === "ok" && r.path.startsWith("valid/residual-"));
  assert.ok(residual.length >= 3, `${residual.length} residual vectors`);
  for (const row of residual) {
    const bytes = readVector(row), a = await openArchive(bytes, { dracoModule: draco });
    // "a writer writes 4 for a file with a packed residual plane (section 15.2), else ... 2"
    assert.equal(a.version[1], hasPackedPlane(bytes) ? VERSION_MINOR_PACKED : VERSION_MINOR, `${row.path}: Version_Minor`);
    assert.ok(a.maxError > 0, `${row.path}: maxError ${a.maxError}`);
    let moved = 0;
    for (let f = 0; f < a.frameCount; f++) {
      const p = a.positions(f), s = a.skinPositions(f), r = a.residual(f);
      for (let i = 0; i < p.length; i++) moved = Math.max(moved, Math.abs(p[i] - s[i]), Math.abs(r[i]));
    }
    assert.ok(moved > a.maxError, `${row.path}: the residual moves a coordinate by ${moved} (Max_Error ${a.maxError})`);
  }
});

for (const row of rows.filter((r) => r.expect === "error")) {
  test(`invalid ${row.path} -> ${row.error} (${row.code}): ${row.description}`, async () => {
    const bytes = readVector(row);
    await assert.rejects(decodeAll(bytes), (e) => {
      assert.ok(e instanceof StretchSkinError, `expected a StretchSkinError, got ${e && e.stack}`);
      assert.equal(e.code, row.code, `expected ${row.error}, got ${e.message}`);
      assert.equal(e.codeName, row.error);
      assert.ok(e.offset === undefined || (e.offset >= 0 && e.offset <= bytes.length), `offset ${e.offset}`);
      return true;
    });
  });
}

for (const row of rows.filter((r) => r.expect === "ok")) {
  test(`every proper prefix of ${row.path} is TRUNCATED`, async () => {
    const bytes = readVector(row);
    for (let n = 0; n < bytes.length; n++) {
      let err;
      try {
        await decodeAll(bytes.subarray(0, n));
      } catch (e) {
        err = e;
      }
      assert.ok(err instanceof StretchSkinError && err.code === 4,
        `prefix of ${n} bytes: expected TRUNCATED, got ${err ? err.message : "no error"}`);
    }
  });
}
