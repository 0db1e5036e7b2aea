/**
 * Which frames of a block are decoded at once (spec sections 9 and 15 define a block; how much
 * of it a decoder holds is its own choice).
 *
 * A block whose decoding holds little (its decompressed bytes, twice: libzstd's heap and the
 * copy, and the decoded values of all its frames) is decoded whole, at its first use, and
 * sequential playback decodes it once. A larger one is decoded by streaming its zstd frame
 * (zstd.ts FrameStream), every value checked, keeping the values of a window of frames from the
 * one asked for: memory is then bounded by the window, whatever the block's size. The bounds
 * are a decoder's resource choice, not limits of the format: nothing legal is refused.
 */

export interface WindowPolicy {
  /** A block whose decoding holds more bytes than this is streamed (default 16 MiB). */
  streamAbove: number;
  /** A streamed block keeps the values of as many frames as fit in this many bytes (at least one). */
  windowBytes: number;
}

/**
 * The defaults: with them one frame of a streamed block takes under 64 MB beyond the rest state
 * (spec 1.2's bound): up to 5 zstd contexts of an 8 MiB window (RBLK's byte planes, or a packed
 * plane's fields and the 4 byte planes of its escape list: about 44 MB in the wasm heap), and
 * the FBLK's and RBLK's kept frames, 4 MiB each.
 */
export const DEFAULT_WINDOW_POLICY: Readonly<WindowPolicy> = Object.freeze({ streamAbove: 16 << 20, windowBytes: 4 << 20 });

/** Frames `lo..hi-1` of a block (indices within it), and whether they are streamed. */
export interface FrameWindow {
  lo: number;
  hi: number;
  streamed: boolean;
}

/**
 * The frames to decode for frame `i` of a block of `n` frames whose zstd frame decompresses to
 * `decompressed` bytes and whose decoded values take `perFrame` bytes a frame.
 */
export function frameWindow(n: number, i: number, perFrame: number, decompressed: number, p: WindowPolicy): FrameWindow {
  if (n * perFrame + 2 * decompressed <= p.streamAbove) return { lo: 0, hi: n, streamed: false };
  const k = Math.max(1, Math.floor(p.windowBytes / perFrame));
  return { lo: i, hi: Math.min(n, i + k), streamed: true };
}
