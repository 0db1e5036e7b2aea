// Untrusted input: random damage to the valid vectors, with every chunk's CRC recomputed so
// that the damage reaches the payload parsers (META, Draco, zstd, FBLK, RSDL, RBLK, PGRP, PBLK), must give a
// StretchSkinError or a clean decode, never another exception. Deterministic (seeded).
import { test } from "node:test";
import assert from "node:assert/strict";
import { openArchive, loadDraco, StretchSkinError } from "../dist/src/index.js";
import { crc32 } from "../dist/src/layout.js";
import { manifest, readVector } from "./vectors.mjs";

const draco = await loadDraco();
const ROUNDS = Number(process.env.SSK_FUZZ_ROUNDS ?? 150);

function rng(seed) {
  let s = seed >>> 0;
  return () => ((s = (Math.imul(s, 1664525) + 1013904223) >>> 0) / 2 ** 32);
}

/** Recompute the CRC of every chunk whose header is intact. */
function fixCrcs(b) {
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  let o = 12;
  while (o + 8 <= b.length) {
    const len = dv.getUint32(o + 4, true);
    if (o + 12 + len > b.length) break;
    dv.setUint32(o + 8 + len, crc32(b.subarray(o + 8, o + 8 + len), crc32(b.subarray(o, o + 4))), true);
    o += 12 + len;
  }
}

/** Payload byte ranges [start, end) of the chunks. */
function payloads(b) {
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  const out = [];
  for (let o = 12; o + 8 <= b.length; o += 12 + dv.getUint32(o + 4, true)) {
    const len = dv.getUint32(o + 4, true);
    if (len) out.push([o + 8, o + 8 + len]);
  }
  return out;
}

for (const row of manifest().filter((r) => r.expect === "ok")) {
  test(`damaged ${row.path}: only StretchSkinErrors`, async () => {
    const good = readVector(row);
    const ranges = payloads(good);
    const rand = rng(0x5eed ^ good.length);
    const codes = new Map();
    for (let round = 0; round < ROUNDS; round++) {
      const b = good.slice();
      const [lo, hi] = ranges[Math.floor(rand() * ranges.length)];
      const hits = 1 + Math.floor(rand() * 4);
      for (let h = 0; h < hits; h++) {
        const at = lo + Math.floor(rand() * (hi - lo));
        b[at] = rand() < 0.5 ? b[at] ^ (1 << Math.floor(rand() * 8)) : Math.floor(rand() * 256);
      }
      fixCrcs(b);
      try {
        const a = await openArchive(b, { dracoModule: draco });
        for (let f = 0; f < a.frameCount; f++) {
          for (let g = 0; g < a.groups.length; g++) {
            const p = a.groupPositions(g, f);
            for (let i = 0; i < p.length; i++) assert.ok(Number.isFinite(p[i]), `frame ${f} group ${g}: non-finite position`);
          }
        }
        codes.set(0, (codes.get(0) ?? 0) + 1);
      } catch (e) {
        if (!(e instanceof StretchSkinError)) {
          assert.fail(`round ${round}: ${e && e.stack}`);
        }
        codes.set(e.codeName, (codes.get(e.codeName) ?? 0) + 1);
      }
    }
    console.log(`# ${row.path}: ${[...codes].map(([k, v]) => `${k === 0 ? "ok" : k} ${v}`).join(", ")}`);
  });
}
