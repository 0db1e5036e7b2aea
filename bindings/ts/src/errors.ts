/**
 * Typed errors with stable codes (format-spec/spec.md section 13).
 *
 * Every error thrown while decoding derives from {@link StretchSkinError} and carries the
 * stable integer `code` of the spec (the Python and C decoders use the same numbers; C negates
 * them), its `codeName` (`"TRUNCATED"`, ...), and where the fault is: the file `offset` of the
 * structure at fault, and the `frame` / `bone` / `vertex` when they are known.
 */

export const ErrorCode = {
  NOT_ARCHIVE: 1,
  UNSUPPORTED_VERSION: 2,
  RESERVED: 3,
  TRUNCATED: 4,
  CHECKSUM: 5,
  CORRUPT: 6,
  LIMIT: 7,
  UNKNOWN_CRITICAL: 8,
  CHUNK_ORDER: 9,
  BIND_POSE: 10,
} as const;

export type ErrorCodeName = keyof typeof ErrorCode;

export interface Where {
  offset?: number;
  frame?: number;
  bone?: number;
  /** Position in the storage order sigma of spec section 5 (RBLK's vertex-major planes). */
  vertex?: number;
}

export class StretchSkinError extends Error {
  /** Stable code of spec section 13. */
  readonly code: number;
  /** Name of the code, e.g. `"TRUNCATED"`. */
  readonly codeName: ErrorCodeName;
  /** The message without the code and location. */
  readonly detail: string;
  readonly offset?: number;
  readonly frame?: number;
  readonly bone?: number;
  /** Storage position of the vertex at fault (RBLK). */
  readonly vertex?: number;

  constructor(codeName: ErrorCodeName, message: string, where: Where = {}) {
    const at: string[] = [];
    if (where.offset !== undefined) at.push(`byte offset ${where.offset}`);
    if (where.frame !== undefined) at.push(`frame ${where.frame}`);
    if (where.bone !== undefined) at.push(`bone ${where.bone}`);
    if (where.vertex !== undefined) at.push(`vertex ${where.vertex}`);
    super(`[${codeName}] ${message}${at.length ? ` (at ${at.join(", ")})` : ""}`);
    this.name = new.target.name;
    this.code = ErrorCode[codeName];
    this.codeName = codeName;
    this.detail = message;
    this.offset = where.offset;
    this.frame = where.frame;
    this.bone = where.bone;
    this.vertex = where.vertex;
  }
}

/** The input does not start with the stretchskin signature. */
export class NotAnArchiveError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("NOT_ARCHIVE", m, w); }
}
/** The major format version is not 1. */
export class UnsupportedVersionError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("UNSUPPORTED_VERSION", m, w); }
}
/** A reserved field is not zero, or an enumerated field has an unassigned value. */
export class ReservedValueError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("RESERVED", m, w); }
}
/** The input ends before a structure or before SEND. */
export class TruncatedError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("TRUNCATED", m, w); }
}
/** A chunk's CRC-32 does not match its type and payload. */
export class ChecksumError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("CHECKSUM", m, w); }
}
/** A value violates a constraint of the format. */
export class CorruptError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("CORRUPT", m, w); }
}
/** A count or length exceeds a hard limit or a limit set by the caller (spec section 12). */
export class LimitError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("LIMIT", m, w); }
}
/** A critical chunk of a type this decoder does not know. */
export class UnknownCriticalChunkError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("UNKNOWN_CRITICAL", m, w); }
}
/** A critical chunk is missing, repeated or out of order. */
export class ChunkOrderError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("CHUNK_ORDER", m, w); }
}
/** The Draco bind pose cannot be decoded or fails spec section 5. */
export class BindPoseError extends StretchSkinError {
  constructor(m: string, w?: Where) { super("BIND_POSE", m, w); }
}
