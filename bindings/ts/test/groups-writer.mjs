// Test helper: archives with particle groups (spec section 16) made from a residual archive
// (residual-writer.mjs), with ids, attributes, rest positions, weights and PBLK integers the test
// chooses, so that the decoder's groups can be checked against known values and single faults
// placed. Not an encoder.
import { assemble, blockFrames, chunksOf, concat, rawZstd, rblk } from "./residual-writer.mjs";

const enc = new TextEncoder();

const u32 = (v) => { const b = new Uint8Array(4); new DataView(b.buffer).setUint32(0, v, true); return b; };
const field = (bytes) => concat([u32(bytes.length), bytes]);
const u32s = (a) => { const b = new Uint8Array(4 * a.length); const dv = new DataView(b.buffer); a.forEach((v, i) => dv.setUint32(4 * i, v, true)); return b; };
const f32s = (a) => new Uint8Array(Float32Array.from(a).buffer);

/** SKIN payload for `count` points, one influence each: bone `bone(e)`, weight 255. */
export function skin1(count, bone) {
  const idx = Uint8Array.from({ length: count }, (_, e) => bone(e)), w = new Uint8Array(count).fill(255);
  return concat([Uint8Array.of(1, 1, 1, 0), rawZstd(concat([idx, w]), true)]);
}

/**
 * PGRP payload. `g` = { kind, name, count, maxError, ids: number[], attribute: number[] | null,
 * step, rest(c, e) (the integers of Positions), packing (Positions' Packing, rblk()'s option),
 * bone(e) (the weights), head: overrides of the fixed
 * fields { nameSize, reserved }, raw: overrides of whole fields { ids, attribute, positions,
 * weights } (bytes), tail: bytes after the fourth field }.
 */
export function pgrp(g) {
  const name = typeof g.name === "string" ? enc.encode(g.name) : g.name;
  const head = new Uint8Array(16);
  const dv = new DataView(head.buffer);
  head[0] = g.kind;
  head[1] = g.head?.nameSize ?? name.length;
  head[2] = g.head?.reserved ?? 0;
  dv.setUint32(4, g.count, true);
  dv.setFloat64(8, g.maxError, true);
  const moving = g.kind === 1 || g.kind === 2, surface = g.kind === 0;
  const raw = g.raw ?? {};
  // the Ids field holds differences (spec 16.1): id[e] - id[e - 1] modulo 2^32
  const ids = raw.ids ?? (surface ? new Uint8Array(0) : rawZstd(u32s(g.ids.map((v, e) => (v - (e ? g.ids[e - 1] : 0)) >>> 0)), true));
  const attribute = raw.attribute ?? (g.attribute ? rawZstd(f32s(g.attribute), true) : new Uint8Array(0));
  const positions = raw.positions ?? (surface ? new Uint8Array(0)
    : rblk({ first: 0, n: 1, vertexCount: g.count, step: g.step, q: (c, e) => g.rest(c, e), packing: g.packing, checksum: true }));
  const weights = raw.weights ?? (moving ? skin1(g.count, g.bone) : new Uint8Array(0));
  return concat([head, name, field(ids), field(attribute), field(positions), field(weights), g.tail ?? new Uint8Array(0)]);
}

/** PBLK payload: u32 Group, then an RBLK payload (rblk()'s options). */
export function pblk(group, opts) {
  return concat([u32(group), rblk({ ...opts, checksum: true })]);
}

/**
 * An archive with groups from a residual archive (1.2: its zstd frames with their checksums): the PGRP payloads of `groups` (pgrp()'s
 * options, in file order) after RSDL, and after each RBLK a PBLK per group of Kind 1 or 2 with the
 * integers `motion(g, c, e, f)` (g: its group index), Step `step(g)` and rblk()'s `packing(g)`;
 * Version_Minor 3 (`minor` to change it). `edit` may change the list of chunks before it is assembled.
 */
export function withGroups(residualBytes, { groups, motion, step = () => 1e-4, packing = () => undefined, minor = 3, edit }) {
  const { header, chunks } = chunksOf(residualBytes);
  const out = [];
  for (const ch of chunks) {
    out.push(ch);
    if (ch.type === "RSDL") groups.forEach((g) => out.push({ type: "PGRP", payload: pgrp(g) }));
    if (ch.type === "RBLK") {
      const { first, n } = blockFrames(ch.payload);
      groups.forEach((g, i) => {
        if (g.kind !== 1 && g.kind !== 2) return;
        out.push({ type: "PBLK", payload: pblk(i, { first, n, vertexCount: g.count, step: step(i), packing: packing(i),
          q: (c, e, f) => motion(i, c, e, f) }) });
      });
    }
  }
  header[9] = minor;
  return assemble(header, edit ? edit(out) : out);
}

export { assemble, chunksOf };
