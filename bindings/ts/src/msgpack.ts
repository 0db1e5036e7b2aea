/**
 * The msgpack reader of the META chunk (spec section 4).
 *
 * Takes the META payload; gives its one msgpack object, a map, as a plain object, and for each
 * top-level key the msgpack type of its value (and of each element when it is an array), since a
 * JavaScript number does not say whether msgpack stored an integer or a float ("int means a
 * msgpack integer (not a boolean, not a float)"). It reads iteratively (no recursion on hostile
 * input) and enforces what section 4 asks of the encoding: "exactly one msgpack object", "a map
 * with string keys"; "a payload that holds bytes after the object, a nesting depth above 32, or
 * a string, binary or array longer than the payload, is CORRUPT"; "Every msgpack string (keys
 * included) MUST be valid UTF-8"; "Map keys at every depth MUST be strings, integers or nil (not
 * arrays or maps), and an extension value of type -1 (timestamp) MUST be well formed".
 *
 * Values: nil is `null`; a bool, a float, a str as in JavaScript; an int is a number (the nearest
 * float64 beyond 2^53, the exact value kept beside it for top-level arrays, see
 * {@link TopValue.big}); a bin is a Uint8Array; a timestamp a Date; another extension
 * `{ type, data }`; a map a plain object, whose integer and nil keys become the property names
 * `String(key)` and `"null"` ("If a key ... repeats, the last value counts"; a `__proto__` key is an
 * own property like any other).
 */

/** msgpack types, by their type bytes. */
export const MsgType = { nil: 0, bool: 1, int: 2, float: 3, str: 4, bin: 5, array: 6, map: 7, ext: 8 } as const;
export type MsgType = (typeof MsgType)[keyof typeof MsgType];
export const MSG_TYPE_NAMES = ["nil", "bool", "int", "float", "str", "bin", "array", "map", "ext"] as const;

/** The value of one top-level key. */
export interface TopValue {
  type: MsgType;
  value: unknown;
  /** Offset of the value in the payload. */
  at: number;
  /** For an integer beyond 2^53: its exact value (`value` is the nearest float64). */
  exact?: bigint;
  /** For an array: the msgpack type of each element. */
  elements?: Uint8Array;
  /** For an array: the exact value of each integer element beyond 2^53, by index. */
  big?: Map<number, bigint>;
}

export interface DecodedMap {
  map: Record<string, unknown>;
  entries: Map<string, TopValue>;
}

/** A broken encoding at payload offset `at`; `limit` when only the caller's depth limit is exceeded. */
export class MsgpackError extends Error {
  constructor(message: string, readonly at: number, readonly limit = false) { super(message); }
}

/** The timestamp extension type. */
const TIMESTAMP = -1;
const UTF8 = new TextDecoder("utf-8", { fatal: true });

interface Frame {
  map: boolean;
  /** Objects still to read (keys and values for a map). */
  left: number;
  out: unknown[] | Record<string, unknown>;
  index: number;
  /** A map's next object is a key. */
  expectKey: boolean;
  key: string;
  /** Offset of the container. */
  at: number;
  /** Set for an array that is a top-level value. */
  elements?: Uint8Array;
  big?: Map<number, bigint>;
}

/** One scalar, or the head of a container (`count` objects inside). */
interface Item { type: MsgType; value: unknown; big?: bigint; count?: number }

/** Reads the objects of one payload. */
class Reader {
  readonly dv: DataView;
  p = 0;

  constructor(readonly d: Uint8Array) {
    this.dv = new DataView(d.buffer, d.byteOffset, d.byteLength);
  }

  fail(message: string, at = this.p): never {
    throw new MsgpackError(message, at);
  }

  /** `k` more bytes, or CORRUPT. */
  need(k: number, what: string): number {
    if (k > this.d.length - this.p) this.fail(`${what} runs past the end of the payload`);
    const at = this.p;
    this.p += k;
    return at;
  }

  uint(bytes: 1 | 2 | 4): number {
    const at = this.need(bytes, "a msgpack header");
    return bytes === 1 ? this.d[at] : bytes === 2 ? this.dv.getUint16(at) : this.dv.getUint32(at);
  }

  /** A 64-bit integer: the number, and the bigint when it is beyond 2^53. */
  int64(signed: boolean): Item {
    const at = this.need(8, "a msgpack integer");
    const v = signed ? this.dv.getBigInt64(at) : this.dv.getBigUint64(at);
    const safe = v <= BigInt(Number.MAX_SAFE_INTEGER) && v >= BigInt(Number.MIN_SAFE_INTEGER);
    return { type: MsgType.int, value: Number(v), big: safe ? undefined : v };
  }

  str(len: number): Item {
    const at = this.need(len, `a string of ${len} bytes`);
    try {
      return { type: MsgType.str, value: UTF8.decode(this.d.subarray(at, at + len)) };
    } catch {
      return this.fail("a msgpack string is not valid UTF-8", at);
    }
  }

  bin(len: number): Item {
    const at = this.need(len, `a binary of ${len} bytes`);
    return { type: MsgType.bin, value: this.d.slice(at, at + len) };
  }

  ext(len: number): Item {
    const head = this.p;
    const type = this.dv.getInt8(this.need(1, "an extension header"));
    const at = this.need(len, `an extension of ${len} bytes`);
    const data = this.d.slice(at, at + len);
    return { type: MsgType.ext, value: type === TIMESTAMP ? this.timestamp(data, head) : { type, data } };
  }

  /** "an extension value of type -1 (timestamp) MUST be well formed": 4, 8 or 12 bytes, ns < 1e9. */
  timestamp(data: Uint8Array, at: number): Date {
    const dv = new DataView(data.buffer, data.byteOffset, data.byteLength);
    let sec: number, ns: number;
    if (data.length === 4) {
      sec = dv.getUint32(0);
      ns = 0;
    } else if (data.length === 8) {
      const v = dv.getBigUint64(0);
      ns = Number(v >> 34n);                         // the upper 30 bits
      sec = Number(v & ((1n << 34n) - 1n));          // the lower 34 bits
    } else if (data.length === 12) {
      ns = dv.getUint32(0);
      sec = Number(dv.getBigInt64(4));
    } else {
      return this.fail(`a timestamp extension of ${data.length} bytes (expected 4, 8 or 12)`, at);
    }
    if (ns > 999_999_999) this.fail(`a timestamp with ${ns} nanoseconds (at most 999999999)`, at);
    return new Date(sec * 1000 + Math.floor(ns / 1e6));       // Date keeps milliseconds
  }

  /** The object at `p`: a scalar, or a container's head (its objects follow). */
  item(): Item {
    const b = this.d[this.need(1, "a msgpack object")];
    if (b <= 0x7f) return { type: MsgType.int, value: b };
    if (b >= 0xe0) return { type: MsgType.int, value: b - 0x100 };
    if (b <= 0x8f) return { type: MsgType.map, value: undefined, count: b & 0x0f };
    if (b <= 0x9f) return { type: MsgType.array, value: undefined, count: b & 0x0f };
    if (b <= 0xbf) return this.str(b & 0x1f);
    const dv = this.dv;
    switch (b) {
      case 0xc0: return { type: MsgType.nil, value: null };
      case 0xc2: return { type: MsgType.bool, value: false };
      case 0xc3: return { type: MsgType.bool, value: true };
      case 0xc4: return this.bin(this.uint(1));
      case 0xc5: return this.bin(this.uint(2));
      case 0xc6: return this.bin(this.uint(4));
      case 0xc7: return this.ext(this.uint(1));
      case 0xc8: return this.ext(this.uint(2));
      case 0xc9: return this.ext(this.uint(4));
      case 0xca: return { type: MsgType.float, value: dv.getFloat32(this.need(4, "a float")) };
      case 0xcb: return { type: MsgType.float, value: dv.getFloat64(this.need(8, "a float")) };
      case 0xcc: return { type: MsgType.int, value: this.uint(1) };
      case 0xcd: return { type: MsgType.int, value: this.uint(2) };
      case 0xce: return { type: MsgType.int, value: this.uint(4) };
      case 0xcf: return this.int64(false);
      case 0xd0: return { type: MsgType.int, value: dv.getInt8(this.need(1, "an integer")) };
      case 0xd1: return { type: MsgType.int, value: dv.getInt16(this.need(2, "an integer")) };
      case 0xd2: return { type: MsgType.int, value: dv.getInt32(this.need(4, "an integer")) };
      case 0xd3: return this.int64(true);
      case 0xd4: return this.ext(1);
      case 0xd5: return this.ext(2);
      case 0xd6: return this.ext(4);
      case 0xd7: return this.ext(8);
      case 0xd8: return this.ext(16);
      case 0xd9: return this.str(this.uint(1));
      case 0xda: return this.str(this.uint(2));
      case 0xdb: return this.str(this.uint(4));
      case 0xdc: return { type: MsgType.array, value: undefined, count: this.uint(2) };
      case 0xdd: return { type: MsgType.array, value: undefined, count: this.uint(4) };
      case 0xde: return { type: MsgType.map, value: undefined, count: this.uint(2) };
      case 0xdf: return { type: MsgType.map, value: undefined, count: this.uint(4) };
      default: return this.fail("byte 0xc1 is not msgpack", this.p - 1);
    }
  }
}

/** A map key as a property name; "Map keys at every depth MUST be strings, integers or nil". */
function keyName(item: Item, topLevel: boolean, r: Reader, at: number): string {
  if (item.type === MsgType.str) return item.value as string;
  if (topLevel) r.fail(`expected string keys, found a${item.type === MsgType.int ? "n" : ""} ${MSG_TYPE_NAMES[item.type]} key`, at);
  if (item.type === MsgType.int) return item.big !== undefined ? item.big.toString() : String(item.value);
  if (item.type === MsgType.nil) return "null";
  const what = item.type === MsgType.array || item.type === MsgType.map ? "an array or a map" : `a ${MSG_TYPE_NAMES[item.type]}`;
  return r.fail(`a map key is ${what} (keys are strings, integers or nil)`, at);
}

const define = (o: Record<string, unknown>, key: string, value: unknown) =>
  Object.defineProperty(o, key, { value, writable: true, enumerable: true, configurable: true });

/**
 * Decode the payload: one msgpack map filling it. `depthLimit` is the caller's limit (a depth
 * above it, but not above `hardDepth`, is a limit error).
 */
export function decodeMap(d: Uint8Array, hardDepth: number, depthLimit: number): DecodedMap {
  const r = new Reader(d);
  const stack: Frame[] = [];
  const entries = new Map<string, TopValue>();
  let root: Record<string, unknown> | undefined;
  while (root === undefined) {
    const at = r.p;
    // "The nesting depth counts the top-level map as 1 and every value (a scalar too) one deeper
    // than its container."
    if (stack.length + 1 > hardDepth) r.fail(`nesting deeper than ${hardDepth}`, at);
    if (stack.length + 1 > depthLimit) throw new MsgpackError(`nesting deeper than the limit ${depthLimit}`, at, true);
    const item = r.item();
    const parent = stack[stack.length - 1];
    if (!parent && item.type !== MsgType.map) r.fail(`expected a msgpack map, found ${MSG_TYPE_NAMES[item.type]}`, at);
    let key: string | undefined;
    if (parent?.map && parent.expectKey) key = keyName(item, stack.length === 1, r, at);
    if (item.count !== undefined) {
      const isMap = item.type === MsgType.map;
      const objects = isMap ? 2 * item.count : item.count;
      if (objects > d.length - r.p) r.fail(`a container of ${item.count} entries is longer than the payload`, at);
      const topArray = !isMap && stack.length === 1;
      const frame: Frame = {
        map: isMap, left: objects, out: isMap ? {} : new Array(item.count), index: 0, expectKey: true, key: "", at,
        elements: topArray ? new Uint8Array(item.count) : undefined, big: topArray ? new Map() : undefined,
      };
      if (objects > 0) {
        stack.push(frame);
        continue;
      }
      root = complete(stack, entries, frame.out, item.type, undefined, at, frame);
    } else {
      root = complete(stack, entries, item.value, item.type, item.big, at, undefined, key);
    }
  }
  if (r.p !== d.length) r.fail(`${d.length - r.p} bytes follow the msgpack map`);
  return { map: root, entries };
}

/**
 * Store a finished object in its container, and every container it finishes in turn; gives the
 * top-level map once it is finished.
 */
function complete(stack: Frame[], entries: Map<string, TopValue>, value: unknown, type: MsgType, big: bigint | undefined,
                  at: number, done: Frame | undefined, key?: string): Record<string, unknown> | undefined {
  for (;;) {
    const f = stack[stack.length - 1];
    if (!f) return value as Record<string, unknown>;
    if (f.map && f.expectKey) {
      f.key = key!;
      f.expectKey = false;
    } else if (f.map) {
      define(f.out as Record<string, unknown>, f.key, value);
      if (stack.length === 1) {
        const elements = done?.elements ?? (type === MsgType.array ? new Uint8Array(0) : undefined);
        entries.set(f.key, { type, value, at, exact: big, elements, big: done?.big });
      }
      f.expectKey = true;
    } else {
      (f.out as unknown[])[f.index] = value;
      if (f.elements) {
        f.elements[f.index] = type;
        if (big !== undefined) f.big!.set(f.index, big);
      }
      f.index++;
    }
    if (--f.left > 0) return undefined;
    stack.pop();
    value = f.out;
    type = f.map ? MsgType.map : MsgType.array;
    big = undefined;
    at = f.at;
    done = f;
  }
}
