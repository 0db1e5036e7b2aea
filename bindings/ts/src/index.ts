/**
 * stretchskin: decoder for `.ssk` archives (format-spec/spec.md, specification 1.4: files of every
 * 1.x version, with or without a residual layer, packed residual planes and particle groups).
 *
 * ```ts
 * import { openArchive } from "stretchskin";
 * const a = await openArchive(bytes);
 * a.frameCount; a.rig; a.motion(i).matrices; a.positions(i);
 * a.maxError;            // the bound of every coordinate (residual layer), or null
 * a.skinPositions(i);    // the skinned motion alone; a.residual(i): what the residual adds
 * a.groups;              // particle groups (1.3): the surface first, then one per PGRP
 * a.groupPositions("liquid", i);   // float32 [G * 3]; a.groupFrames(g, start, stop)
 *
 * const r = await openArchiveUrl(url);   // range requests: the part before block 0 now,
 * await r.load(i); r.positions(i);       // a block when one of its frames is loaded
 * ```
 */
export * from "./errors.js";
export { HARD_LIMITS, type Limits } from "./layout.js";
export { Archive, openArchive, type FrameMotion, type OpenOptions, type Rig } from "./archive.js";
export { StreamingArchive, openArchiveStream, type ByteSource, type StreamOptions } from "./streaming.js";
export {
  RemoteArchive, RemoteSourceError, openArchiveUrl, type RemoteFailure, type RemoteOptions,
} from "./remote.js";
export { loadDraco, type DracoOptions } from "./bindpose.js";
export { type Metadata, sourceIds } from "./meta.js";
export { type StreamHeader } from "./stream.js";
export { type BlockResidual } from "./residual.js";
export { type ParticleGroup } from "./groups.js";
export { Skinner } from "./skinning.js";
