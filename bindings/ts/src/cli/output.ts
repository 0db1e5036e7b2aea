/**
 * What the command-line tools share: exit statuses, one-line messages for system errors, and
 * frames written as raw little-endian float32 to a file that appears only when all of it was
 * written.
 */
import { closeSync, openSync, renameSync, unlinkSync, writeSync } from "node:fs";
import { basename, dirname, join } from "node:path";
import type { Archive } from "../archive.js";

/** Exit status of a failure that is not a decoding error (BSD sysexits, as the C CLI). */
export const EXIT_USAGE = 64;
export const EXIT_IO = 74;
export const EXIT_SOFTWARE = 70;

/** A failure with its exit status and one-line message. */
export class Failure extends Error {
  constructor(readonly status: number, message: string) { super(message); }
}

const REASONS: Record<string, string> = {
  ENOENT: "no such file or directory", EISDIR: "is a directory", ENOTDIR: "not a directory",
  EACCES: "permission denied", EPERM: "operation not permitted", ENOSPC: "no space left on device",
  EROFS: "read-only file system", EEXIST: "a temporary file of that name exists", EPIPE: "broken pipe",
};

/** "cannot read X: no such file or directory" from a Node system error. */
export function ioFailure(what: string, path: string, e: unknown): Failure {
  const code = (e as NodeJS.ErrnoException)?.code ?? "";
  const m = e instanceof Error ? e.message : String(e);
  // Node's message is "ENOENT: no such file or directory, open '...'"
  const reason = REASONS[code] ?? /^[A-Z]+: ([^,]+)/.exec(m)?.[1] ?? m;
  return new Failure(EXIT_IO, `cannot ${what} ${path}: ${reason}`);
}

/** Frames a..b-1 of group `group` (an index into `a.groups`; 0, the surface: `a.positions`) to
 * the open file `fd`, little-endian whatever the host. */
export function writeFrames(a: Archive, [start, stop]: [number, number], fd: number, path: string, group = 0): void {
  const frame = new Float32Array(a.groups[group].count * 3);
  const bytes = new Uint8Array(frame.buffer);
  const bigEndian = new Uint8Array(new Uint16Array([1]).buffer)[0] === 0;
  for (let f = start; f < stop; f++) {
    a.groupPositions(group, f, frame);
    if (bigEndian) {
      const dv = new DataView(frame.buffer);
      for (let i = 0; i < frame.length; i++) dv.setFloat32(4 * i, frame[i], true);
    }
    try {
      for (let at = 0; at < bytes.length;) at += writeSync(fd, bytes, at);
    } catch (e) {
      throw ioFailure("write", path, e);
    }
  }
}

/** Write to a temporary file beside `path`, renamed onto it only when everything succeeded. */
export function writeAtomically(path: string, write: (fd: number) => void): void {
  const tmp = join(dirname(path), `.${basename(path)}.${process.pid}.tmp`);
  let fd: number;
  try {
    fd = openSync(tmp, "wx");
  } catch (e) {
    throw ioFailure("write", path, e);
  }
  let done = false;
  try {
    try {
      write(fd);
    } finally {
      closeSync(fd);
    }
    try {
      renameSync(tmp, path);
    } catch (e) {
      throw ioFailure("write", path, e);
    }
    done = true;
  } finally {
    if (!done) unlinkSync(tmp);
  }
}
