#!/usr/bin/env node
/**
 * ssk-decode IN.ssk OUT.f32 [--frames A:B] [--group NAME]: the command-line decoder, with the arguments and
 * exit status of the C `ssk-decode` (bindings/c/tools/ssk-decode.c); see {@link HELP}.
 *
 * Takes an archive file; gives the decoded vertex positions of frames A..B-1 as raw
 * little-endian float32 [frames][N][3] (with a residual layer, the corrected positions). Every failure is one line on stderr and an exit status,
 * never a stack trace.
 */
import { createReadStream, openSync } from "node:fs";
import type { Archive } from "../archive.js";
import { openArchiveStream } from "../streaming.js";
import { StretchSkinError } from "../errors.js";
import { EXIT_IO, EXIT_SOFTWARE, EXIT_USAGE, Failure, ioFailure, writeAtomically, writeFrames } from "./output.js";

const USAGE = "usage: ssk-decode IN.ssk OUT.f32 [--frames A:B] [--group NAME]";
const HELP = `${USAGE}

Decodes a stretchskin archive (.ssk) to raw little-endian float32 vertex positions,
[frames][N][3], frame-major, in the input's vertex order. OUT.f32 may be "-" for
standard output. An archive with a residual layer (format 1.1) gives the corrected
positions (skinned prediction + residual), each coordinate within its Max_Error.

  --frames A:B   frames A..B-1, a half-open range; either end may be left out
                 ("5:", ":10"); default: all frames
  --group NAME   the frames of the particle group NAME (format 1.3) instead of the
                 surface: [frames][G][3] in the group's order; an unknown NAME is a
                 usage error that lists the file's groups
  -h, --help     this text

OUT is written to a temporary file beside it and renamed at the end: when decoding
fails, no partial output is left and an existing OUT is untouched.

Exit status: 0 on success; 1-10, the stretchskin error code (format spec section 13:
1 NOT_ARCHIVE ... 10 BIND_POSE), when the archive does not decode, the message on
stderr naming the code; ${EXIT_USAGE} for a usage error; ${EXIT_IO} when IN cannot be read or OUT
cannot be written; ${EXIT_SOFTWARE} for an internal error.`;

const usage = (why: string) => new Failure(EXIT_USAGE, `${why}\n${USAGE}`);

interface Args { input: string; output: string; frames?: string; group?: string; help?: boolean }

function parseArgs(argv: string[]): Args {
  const pos: string[] = [];
  let frames: string | undefined, group: string | undefined;
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    if (arg === "-h" || arg === "--help") return { input: "", output: "", help: true };
    if (arg === "--frames") {
      if (i + 1 >= argv.length) throw usage("--frames needs A:B");
      frames = argv[++i];
    } else if (arg.startsWith("--frames=")) {
      frames = arg.slice("--frames=".length);
    } else if (arg === "--group") {
      if (i + 1 >= argv.length) throw usage("--group needs NAME");
      group = argv[++i];
    } else if (arg.startsWith("--group=")) {
      group = arg.slice("--group=".length);
    } else if (arg.startsWith("-") && arg !== "-") {
      throw usage(`unknown option ${arg}`);
    } else {
      pos.push(arg);
    }
  }
  if (pos.length > 2) throw usage("too many arguments");
  if (pos.length < 2) throw usage("expected IN.ssk and OUT.f32");
  return { input: pos[0], output: pos[1], frames, group };
}

/** A:B (either end optional) within 0:count. */
function parseRange(s: string, count: number): [number, number] {
  const m = /^(\d*):(\d*)$/.exec(s);
  if (!m) throw usage(`--frames expects A:B, got '${s}'`);
  const a = m[1] ? Number(m[1]) : 0, b = m[2] ? Number(m[2]) : count;
  if (!(a <= b && b <= count)) throw usage(`--frames ${s} is not a range within 0:${count}`);
  return [a, b];
}

/** Bytes read from the file at a time. */
const READ_SIZE = 1 << 16;

/**
 * The archive at `path`, read through the streaming reader (a large ancillary chunk is read
 * through, not kept) and wholly arrived, so that its chunks are checked before a frame is
 * decoded, as openArchive checks them.
 */
async function readArchive(path: string): Promise<Archive> {
  let fd: number;
  try {
    fd = openSync(path, "r");
  } catch (e) {
    throw ioFailure("read", path, e);
  }
  try {
    const a = await openArchiveStream(createReadStream("", { fd, highWaterMark: READ_SIZE }));
    await a.complete;
    return a;
  } catch (e) {
    // a system error while reading (a directory: EISDIR) rather than a decoding error
    if (typeof (e as NodeJS.ErrnoException)?.syscall === "string") throw ioFailure("read", path, e);
    throw e;
  }
}

async function run(args: Args): Promise<void> {
  if (args.help) {
    process.stdout.write(HELP + "\n");
    return;
  }
  const a = await readArchive(args.input);
  const range = args.frames !== undefined ? parseRange(args.frames, a.frameCount) : [0, a.frameCount] as [number, number];
  const group = args.group === undefined ? 0 : a.groups.findIndex((g) => g.name === args.group);
  if (group < 0) {
    throw usage(`no group named '${args.group}'; the file's groups: ${a.groups.map((g) => `'${g.name}'`).join(", ")}`);
  }
  if (args.output === "-") writeFrames(a, range, process.stdout.fd, "standard output", group);
  else writeAtomically(args.output, (fd) => writeFrames(a, range, fd, args.output, group));
}

/** Run the command; resolves to its exit status. */
async function main(argv: string[]): Promise<number> {
  let args: Args | undefined;
  try {
    args = parseArgs(argv);
    await run(args);
    return 0;
  } catch (e) {
    if (e instanceof StretchSkinError) {
      process.stderr.write(`ssk-decode: ${args?.input}: ${e.message}\n`);
      return e.code;
    }
    if (e instanceof Failure) {
      process.stderr.write(`ssk-decode: ${e.message}\n`);
      return e.status;
    }
    process.stderr.write(`ssk-decode: internal error: ${e instanceof Error ? e.message : String(e)}\n`);
    return EXIT_SOFTWARE;
  }
}

main(process.argv.slice(2)).then((code) => { process.exitCode = code; });
