// The house rules that a test can hold: no function of src/ grows past 80 lines (long ones are
// split along their own section comments; tools/function-lengths.mjs lists the longest).
import { test } from "node:test";
import assert from "node:assert/strict";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { functionLengths } from "../tools/function-lengths.mjs";

const SRC = join(dirname(fileURLToPath(import.meta.url)), "..", "src");

test("no function in src/ is longer than 80 lines", () => {
  const rows = functionLengths(SRC);
  assert.ok(rows.length > 50, `found ${rows.length} functions`);
  assert.deepEqual(rows.filter((r) => r.lines > 80).map((r) => `${r.name} (${r.where}): ${r.lines} lines`), []);
});
