// Test helper: residual archives (spec section 15) made from a 1.0 vector, with integers the
// test chooses, so that the decoder's planes, zigzag, spatial sum, prediction and storage order
// can be checked against known values, and single faults placed. Not an encoder: the skin part
// is the vector's, q is given. The zstd frames hold raw blocks (RFC 8878 3.1.1.2), which every
// zstd decoder reads.
import { crc32 } from "../dist/src/layout.js";

const enc = new TextEncoder();
const dec = new TextDecoder();

/** The chunks of an archive: [{ type, payload }] (payloads copied), and its header bytes. */
export function chunksOf(bytes) {
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = [];
  for (let o = 12; o < bytes.length;) {
    const type = dec.decode(bytes.subarray(o, o + 4)), len = dv.getUint32(o + 4, true);
    out.push({ type, payload: bytes.slice(o + 8, o + 8 + len) });
    o += 12 + len;
  }
  return { header: bytes.slice(0, 12), chunks: out };
}

/** One zstd frame of raw blocks holding `data` (Single_Segment, 8-byte Frame_Content_Size), with
 * the content checksum (required from Version_Minor 2 on) when `checksum`. */
export function rawZstd(data, checksum = false) {
  const parts = [Uint8Array.of(0x28, 0xb5, 0x2f, 0xfd, checksum ? 0xe4 : 0xe0)];
  const fcs = new Uint8Array(8);
  new DataView(fcs.buffer).setBigUint64(0, BigInt(data.length), true);
  parts.push(fcs);
  const MAX = 1 << 17;
  let at = 0;
  do {
    const size = Math.min(MAX, data.length - at), last = at + size >= data.length ? 1 : 0;
    const h = last | (size << 3);
    parts.push(Uint8Array.of(h & 0xff, (h >> 8) & 0xff, (h >> 16) & 0xff), data.subarray(at, at + size));
    at += size;
  } while (at < data.length);
  if (checksum) {
    const c = new Uint8Array(4);
    new DataView(c.buffer).setUint32(0, Number(xxh64(data) & 0xffffffffn), true);
    parts.push(c);
  }
  return concat(parts);
}

const M64 = (1n << 64n) - 1n;
const P1 = 11400714785074694791n, P2 = 14029467366897019727n, P3 = 1609587929392839161n;
const P4 = 9650029242287828579n, P5 = 2870177450012600261n;
const rotl = (x, r) => ((x << BigInt(r)) | (x >> BigInt(64 - r))) & M64;
const round = (acc, lane) => (rotl((acc + lane * P2) & M64, 31) * P1) & M64;
const merge = (h, v) => ((h ^ round(0n, v)) * P1 + P4) & M64;

/** XXH64 of `b` with seed 0 (the zstd content checksum is its low 32 bits). */
export function xxh64(b) {
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength), len = b.length;
  const lane = (i) => dv.getBigUint64(i, true);
  let i = 0, h;
  if (len >= 32) {
    let v1 = (P1 + P2) & M64, v2 = P2, v3 = 0n, v4 = (M64 + 1n - P1) & M64;
    for (; i + 32 <= len; i += 32) {
      v1 = round(v1, lane(i)); v2 = round(v2, lane(i + 8)); v3 = round(v3, lane(i + 16)); v4 = round(v4, lane(i + 24));
    }
    h = (rotl(v1, 1) + rotl(v2, 7) + rotl(v3, 12) + rotl(v4, 18)) & M64;
    h = merge(merge(merge(merge(h, v1), v2), v3), v4);
  } else {
    h = P5;
  }
  h = (h + BigInt(len)) & M64;
  for (; i + 8 <= len; i += 8) h = (rotl(h ^ round(0n, lane(i)), 27) * P1 + P4) & M64;
  if (i + 4 <= len) { h = (rotl(h ^ ((BigInt(dv.getUint32(i, true)) * P1) & M64), 23) * P2 + P3) & M64; i += 4; }
  for (; i < len; i++) h = (rotl(h ^ ((BigInt(b[i]) * P5) & M64), 11) * P1) & M64;
  h ^= h >> 33n; h = (h * P2) & M64; h ^= h >> 29n; h = (h * P3) & M64; h ^= h >> 32n;
  return h;
}

export function concat(parts) {
  const out = new Uint8Array(parts.reduce((a, p) => a + p.length, 0));
  let at = 0;
  for (const p of parts) { out.set(p, at); at += p.length; }
  return out;
}

/** RSDL payload: f64 Max_Error, 8 reserved bytes. */
export function rsdl(maxError, reserved = 0) {
  const p = new Uint8Array(16);
  new DataView(p.buffer).setFloat64(0, maxError, true);
  p[8] = reserved;
  return p;
}

const zigzag = (x) => (x >= 0 ? 2 * x : -2 * x - 1);

/** Temporal residuals of q[0..n-1] (the inverse of the table of spec section 9). */
function temporal(q, predictor) {
  return q.map((v, f) => (predictor === 0 || f === 0 ? v : predictor === 1 || f === 1 ? v - q[f - 1]
    : v - 2 * q[f - 1] + q[f - 2]));
}

/** Bytes per value for the largest of `us` (0 when all are 0). */
const widthOf = (us) => {
  const m = us.reduce((a, v) => (v > a ? v : a), 0);
  return m === 0 ? 0 : m < 256 ? 1 : m < 65536 ? 2 : 4;
};

/** spec 15.2's byte planes of `us`, `w` bytes a value: byte plane k holding byte k of every element. */
export function bytePlanes(us, w) {
  const out = new Uint8Array(us.length * w);
  for (let k = 0; k < w; k++) us.forEach((v, e) => { out[k * us.length + e] = Math.floor(v / 256 ** k) % 256; });
  return out;
}

/** spec 15.2's b-bit fields of `s` (each below 2^b), LSB-first: ceil(b len / 8) bytes, padding 0. */
export function packFields(s, b) {
  const out = new Uint8Array(Math.ceil((b * s.length) / 8));
  s.forEach((v, k) => { out[(b * k) >> 3] |= v << ((b * k) & 7); });
  return out;
}

/**
 * A packed plane of `us` (spec 15.2, version 1.4): b-bit fields, u >= cap escaped to the list of
 * x = u - cap; `w` the escape list's width (from its largest x when not given). Gives { main (the
 * fields), list (the escape list's byte planes), m, w }.
 */
export function packedPlane(us, b, w) {
  const cap = 2 ** b - 1, xs = us.filter((v) => v >= cap).map((v) => v - cap);
  const width = w ?? widthOf(xs);
  return { main: packFields(us.map((v) => Math.min(v, cap)), b), list: bytePlanes(xs, width), m: xs.length, w: width };
}

/**
 * RBLK payload of a block: `q(c, e, f)` gives the integer of coordinate c, storage position e,
 * frame f; `head` overrides header fields ({ first, n, step, predictor, spatial, widths,
 * packing }); `packing` [b0, b1, b2] stores plane c in b_c-bit fields with escapes (b_c 0: byte
 * planes), Escapes then written after the head (`escapes` overrides its values); `u` overrides
 * one stored value: { c, e, f, value } (after the coding); `data` replaces the decompressed bytes.
 */
export function rblk({ first, n, vertexCount, step, predictor = 0, spatial = 0, q, widths, packing = [0, 0, 0], escapes,
  u, data, checksum = false }) {
  const planes = [];
  for (let c = 0; c < 3; c++) {
    const t = [];
    for (let e = 0; e < vertexCount; e++) t.push(temporal(Array.from({ length: n }, (_, f) => q(c, e, f)), predictor));
    const y = t.map((row, e) => (spatial === 1 && e > 0 ? row.map((v, f) => v - t[e - 1][f]) : row));
    const us = y.flat().map(zigzag);
    if (u && u.c === c) us[u.e * n + u.f] = u.value;
    planes.push(us);
  }
  // a valid packing (1, 2 or 4) packs; any other value is written as given, with byte planes
  const packs = (c) => [1, 2, 4].includes(packing[c]);
  const coded = planes.map((us, c) => (packs(c) ? packedPlane(us, packing[c], widths?.[c])
    : { w: widths?.[c] ?? widthOf(us), m: 0 }));
  coded.forEach((p, c) => { if (!packs(c)) Object.assign(p, { main: bytePlanes(planes[c], p.w), list: new Uint8Array(0) }); });
  // spec 15.2: Data holds the planes' main parts in order c = 0, 1, 2, then the packed planes' escape lists
  const bytes = data ?? concat([...coded.map((p) => p.main), ...coded.map((p) => p.list)]);
  const packed = packing.some((b) => b !== 0);
  const head = new Uint8Array(packed ? 36 : 24);
  const hv = new DataView(head.buffer);
  hv.setUint32(0, first, true);
  hv.setUint32(4, n, true);
  hv.setFloat64(8, step, true);
  head[16] = predictor;
  head[17] = spatial;
  head.set(coded.map((p) => p.w), 18);
  head.set(packing, 21);
  if (packed) (escapes ?? coded.map((p) => p.m)).forEach((m, c) => hv.setUint32(24 + 4 * c, m, true));
  return concat([head, rawZstd(bytes, checksum)]);
}

/** The FBLK header's First_Frame and Block_Frames. */
export function blockFrames(fblk) {
  const dv = new DataView(fblk.buffer, fblk.byteOffset, fblk.byteLength);
  return { first: dv.getUint32(0, true), n: dv.getUint32(4, true) };
}

/**
 * A residual archive from a 1.0 archive: RSDL after STRM, an RBLK after each FBLK, made by
 * `block(b, first, n)` (returning rblk()'s options), Version_Minor 1 (with `checksum`, zstd
 * frames with their checksum and Version_Minor 2, for a 1.2 archive; `minor` to set it).
 */
export function withResidual(bytes, { maxError, vertexCount, block, checksum = false, minor }) {
  const { header, chunks } = chunksOf(bytes);
  const out = [];
  let b = 0;
  for (const ch of chunks) {
    out.push(ch);
    if (ch.type === "STRM") out.push({ type: "RSDL", payload: rsdl(maxError) });
    if (ch.type === "FBLK") {
      const { first, n } = blockFrames(ch.payload);
      out.push({ type: "RBLK", payload: rblk({ first, n, vertexCount, checksum, ...block(b++, first, n) }) });
    }
  }
  header[9] = minor ?? (checksum ? 2 : 1);
  return assemble(header, out);
}

/** Chunks to a file: STRM's Block_Offset entries set to where the FBLK chunks land, CRCs computed. */
export function assemble(header, chunks) {
  let at = 12;
  const fblkAt = [];
  for (const ch of chunks) {
    if (ch.type === "FBLK") fblkAt.push(at);
    at += 12 + ch.payload.length;
  }
  const parts = [header];
  for (const ch of chunks) {
    let payload = ch.payload;
    if (ch.type === "STRM") {
      payload = payload.slice();
      const dv = new DataView(payload.buffer);
      const count = dv.getUint32(4, true);
      for (let b = 0; b < count && b < fblkAt.length; b++) dv.setBigUint64(36 + 16 * b, BigInt(fblkAt[b]), true);
    }
    const head = new Uint8Array(8);
    head.set(enc.encode(ch.type));
    new DataView(head.buffer).setUint32(4, payload.length, true);
    const crc = new Uint8Array(4);
    new DataView(crc.buffer).setUint32(0, crc32(payload, crc32(head.subarray(0, 4))), true);
    parts.push(head, payload, crc);
  }
  return concat(parts);
}
