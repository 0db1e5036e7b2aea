// Test helper: a fetch over bytes in memory that answers range requests as tools/range-server.mjs
// does (206 with Content-Range, 416, 200 without a Range header), so that the remote reader's
// checks can run over many archives without a socket; `log` gets [start, end) of each answer.
import { parseRange } from "../tools/range-server.mjs";

export function memoryFetch(bytes, log = []) {
  return async (_url, init = {}) => {
    const header = new Headers(init.headers).get("range");
    const range = parseRange(header, bytes.length);
    if (range === "unsatisfiable") {
      return new Response(null, { status: 416, headers: { "content-range": `bytes */${bytes.length}` } });
    }
    if (!range) return new Response(bytes.slice(), { status: 200 });
    const [start, end] = range;
    log.push([start, end]);
    return new Response(bytes.slice(start, end), {
      status: 206,
      headers: { "content-range": `bytes ${start}-${end - 1}/${bytes.length}`, "content-length": String(end - start) },
    });
  };
}
