/**
 * stretchskin: decoder for `.ssk` archives (format-spec/spec.md, format version 1).
 *
 * ```ts
 * import { openArchive } from "stretchskin";
 * const a = await openArchive(bytes);
 * a.frameCount; a.rig; a.motion(i).matrices; a.positions(i);
 * ```
 */
export * from "./errors.js";
export { HARD_LIMITS, type Limits } from "./layout.js";
export { Archive, openArchive, type FrameMotion, type OpenOptions, type Rig } from "./archive.js";
export { StreamingArchive, openArchiveStream, type ByteSource, type StreamOptions } from "./streaming.js";
export { loadDraco, type DracoOptions } from "./bindpose.js";
export { type Metadata, sourceIds } from "./meta.js";
export { type StreamHeader } from "./stream.js";
export { Skinner } from "./skinning.js";
