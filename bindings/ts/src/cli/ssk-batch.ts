#!/usr/bin/env node
/**
 * ssk-batch [--tag TAG] [--stream]: the batch decoder of the differential fuzz harness
 * (tools/difffuzz.py); see {@link HELP}.
 *
 * Reads archive paths from standard input, one a line, until its end. For each it opens the
 * archive with the fuzz limits, decodes every frame block by block in file order (with the
 * residual when there is one, in the input's vertex order), writes them as raw little-endian
 * float32 [F][N][3] to `PATH.TAG.f32`, followed, for an archive with particle groups (spec
 * section 16), by the frames [F][G][3] of each group after the surface in list order, when
 * everything succeeded (a file that appears only then),
 * and prints one line `CODE PATH`: 0, the spec's error code (section 13), or 99 for anything
 * else (a file that cannot be read, a caught exception that is not a decoder error). It never
 * stops on bad input and exits 0 at the end of its input.
 */
import { readFileSync, rmSync, writeSync } from "node:fs";
import { createInterface } from "node:readline";
import { Archive, openArchive } from "../archive.js";
import { DracoDecoderModule, loadDraco } from "../bindpose.js";
import { StretchSkinError } from "../errors.js";
import { Limits } from "../layout.js";
import { openArchiveStream } from "../streaming.js";
import { EXIT_USAGE, writeAtomically, writeFrames } from "./output.js";

/** The fuzz limits of the batch protocol (the harness's, lower than the format's); the others are
 * the spec's hard limits. */
const FUZZ_LIMITS: Partial<Limits> = {
  maxVertices: 1 << 16, maxFaces: 1 << 17, maxFrames: 1 << 12, maxBlockFrames: 1 << 10, maxDecompressed: 1 << 24,
};
/** The code printed for a failure that is not a decoder error. */
const OTHER_FAILURE = 99;
/** Bytes per piece fed to the streaming reader with --stream (a prime, so pieces cut structures anywhere). */
const STREAM_PIECE = 4093;

const USAGE = "usage: ssk-batch [--tag TAG] [--stream] < PATHS";
const HELP = `${USAGE}

Decodes each archive named on standard input (one path a line) with the fuzz limits
(N <= 2^16, M <= 2^17, F <= 2^12, frames per block <= 2^10, a zstd frame <= 2^24 bytes),
every frame, block by block. On success writes PATH.TAG.f32 (raw little-endian float32
[F][N][3], then [F][G][3] for each particle group after the surface). Prints one line "CODE PATH" per input line: 0, the stretchskin error code
(1-10), or ${OTHER_FAILURE} for any other failure. Exits 0 at the end of the input.

  --tag TAG   the output's tag (default "ts", or "ts-stream" with --stream)
  --stream    read each archive through the streaming reader (openArchiveStream),
              fed in pieces of ${STREAM_PIECE} bytes, then decode it once it has arrived
  -h, --help  this text`;

interface Args { tag: string; stream: boolean }

function parseArgs(argv: string[]): Args | "help" {
  let tag: string | undefined, stream = false;
  for (let i = 0; i < argv.length; i++) {
    const arg = argv[i];
    if (arg === "-h" || arg === "--help") return "help";
    if (arg === "--stream") stream = true;
    else if (arg === "--tag" && i + 1 < argv.length) tag = argv[++i];
    else if (arg.startsWith("--tag=")) tag = arg.slice("--tag=".length);
    else throw new Error(`unknown or incomplete argument ${arg}`);
  }
  if (tag === "" || tag?.includes("/")) throw new Error(`--tag must be a non-empty name, got '${tag}'`);
  return { tag: tag ?? (stream ? "ts-stream" : "ts"), stream };
}

/** `bytes` in pieces of STREAM_PIECE bytes. */
async function* pieces(bytes: Uint8Array): AsyncGenerator<Uint8Array> {
  for (let at = 0; at < bytes.length; at += STREAM_PIECE) yield bytes.subarray(at, at + STREAM_PIECE);
}

/** The archive at `path`, opened as `args` says, wholly arrived. */
async function open(path: string, args: Args, dracoModule: DracoDecoderModule): Promise<Archive> {
  const bytes = readFileSync(path);
  const opts = { limits: FUZZ_LIMITS, dracoModule };
  if (!args.stream) return openArchive(bytes, opts);
  const a = await openArchiveStream(pieces(bytes), opts);
  await a.complete;
  return a;
}

/** Decode one archive; its line's code. Frames come group by group (the surface first), each in
 * frame order, so block by block: the order in which the reference's batch decodes and the
 * first fault it meets (tools/difffuzz.py), among faults in different blocks that a decoder may
 * report in any order (spec section 3). A failure leaves no output (an earlier run's is removed). */
async function decodeOne(path: string, args: Args, draco: DracoDecoderModule): Promise<number> {
  const out = `${path}.${args.tag}.f32`;
  try {
    const a = await open(path, args, draco);
    writeAtomically(out, (fd) => {
      for (let g = 0; g < a.groups.length; g++) writeFrames(a, [0, a.frameCount], fd, out, g);
    });
    return 0;
  } catch (e) {
    rmSync(out, { force: true });
    return e instanceof StretchSkinError ? e.code : OTHER_FAILURE;
  }
}

async function main(argv: string[]): Promise<number> {
  let args: Args | "help";
  try {
    args = parseArgs(argv);
  } catch (e) {
    process.stderr.write(`ssk-batch: ${(e as Error).message}\n${USAGE}\n`);
    return EXIT_USAGE;
  }
  if (args === "help") {
    process.stdout.write(HELP + "\n");
    return 0;
  }
  const draco = await loadDraco();
  for await (const path of createInterface({ input: process.stdin, crlfDelay: Infinity })) {
    const code = await decodeOne(path, args, draco);
    writeSync(process.stdout.fd, `${code} ${path}\n`);      // synchronous: flushed before the next path is read
  }
  return 0;
}

main(process.argv.slice(2)).then((code) => { process.exitCode = code; });
