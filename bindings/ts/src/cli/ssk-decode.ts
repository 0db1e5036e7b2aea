#!/usr/bin/env node
/**
 * ssk-decode IN.ssk OUT.f32 [--frames A:B]
 *
 * Writes the decoded vertex positions of frames A..B-1 (all frames by default) as raw
 * little-endian float32, [frames, N, 3] frame-major, input vertex order. A:B is half-open
 * (A and B optional: "A:", ":B"). The output is written to a temporary file renamed into place at
 * the end, so a failure leaves no partial OUT. Exit status: 0; the error's stable code (spec
 * section 13) when the archive does not decode, with the message (it names the code) on stderr;
 * 64 for bad usage.
 */
import { closeSync, openSync, readFileSync, renameSync, unlinkSync, writeSync } from "node:fs";
import { openArchive } from "../archive.js";
import { StretchSkinError } from "../errors.js";

const USAGE = "usage: ssk-decode IN.ssk OUT.f32 [--frames A:B]";

function parseRange(s: string, count: number): [number, number] {
  const m = /^(\d*):(\d*)$/.exec(s);
  if (!m) throw new Error(`--frames expects A:B, got ${s}`);
  const a = m[1] ? Number(m[1]) : 0, b = m[2] ? Number(m[2]) : count;
  if (!(a <= b && b <= count)) throw new Error(`--frames ${s} is outside 0:${count}`);
  return [a, b];
}

async function main(argv: string[]): Promise<number> {
  const pos: string[] = [];
  let frames: string | undefined;
  for (let i = 0; i < argv.length; i++) {
    if (argv[i] === "--frames") frames = argv[++i];
    else if (argv[i].startsWith("--frames=")) frames = argv[i].slice(9);
    else if (argv[i] === "-h" || argv[i] === "--help") { process.stdout.write(USAGE + "\n"); return 0; }
    else pos.push(argv[i]);
  }
  if (pos.length !== 2 || (frames !== undefined && !frames)) {
    process.stderr.write(USAGE + "\n");
    return 64;
  }
  let a;
  try {
    a = await openArchive(readFileSync(pos[0]));
  } catch (e) {
    if (e instanceof StretchSkinError) {
      process.stderr.write(`ssk-decode: ${pos[0]}: ${e.message}\n`);
      return e.code;
    }
    throw e;
  }
  let range: [number, number];
  try {
    range = frames ? parseRange(frames, a.frameCount) : [0, a.frameCount];
  } catch (e) {
    process.stderr.write(`ssk-decode: ${(e as Error).message}\n${USAGE}\n`);
    return 64;
  }
  const tmp = `${pos[1]}.tmp-${process.pid}`;
  const fd = openSync(tmp, "w");
  let ok = false;
  try {
    const frame = new Float32Array(a.rig.vertexCount * 3);
    const le = new Uint8Array(frame.buffer);
    const bigEndian = new Uint8Array(new Uint16Array([1]).buffer)[0] === 0;
    for (let f = range[0]; f < range[1]; f++) {
      a.positions(f, frame);
      if (bigEndian) {
        const dv = new DataView(frame.buffer);
        for (let i = 0; i < frame.length; i++) dv.setFloat32(4 * i, frame[i], true);
      }
      writeSync(fd, le);
    }
    ok = true;
  } catch (e) {
    if (e instanceof StretchSkinError) {
      process.stderr.write(`ssk-decode: ${pos[0]}: ${e.message}\n`);
      return e.code;
    }
    throw e;
  } finally {
    closeSync(fd);
    if (ok) renameSync(tmp, pos[1]);
    else unlinkSync(tmp);
  }
  return 0;
}

main(process.argv.slice(2)).then((code) => { process.exitCode = code; });
