// node tools/function-lengths.mjs [DIR] [N]: the N longest functions of the .ts files under DIR
// (default src, 10), in lines from the first line of the declaration to its closing brace.
// Parsed with the TypeScript compiler (a devDependency).
import ts from "typescript";
import { readFileSync, readdirSync, statSync } from "node:fs";
import { join, relative, resolve } from "node:path";
import { fileURLToPath } from "node:url";

/** [{ lines, where, name }] of every function, method, constructor and accessor, longest first. */
export function functionLengths(dir) {
  const files = [];
  const walk = (d) => readdirSync(d).forEach((f) => {
    const p = join(d, f);
    if (statSync(p).isDirectory()) walk(p);
    else if (p.endsWith(".ts") && !p.endsWith(".d.ts")) files.push(p);
  });
  walk(dir);
  const rows = [];
  for (const file of files) {
    const sf = ts.createSourceFile(file, readFileSync(file, "utf8"), ts.ScriptTarget.ES2022, true);
    const line = (pos) => sf.getLineAndCharacterOfPosition(pos).line;
    const visit = (node, owner) => {
      if (ts.isFunctionLike(node) && node.body) {
        let name = node.name?.getText(sf) ?? (ts.isConstructorDeclaration(node) ? "constructor" : "");
        if (!name && ts.isVariableDeclaration(node.parent)) name = node.parent.name.getText(sf);
        rows.push({ lines: line(node.end) - line(node.getStart(sf)) + 1, where: `${relative(dir, file)}:${line(node.getStart(sf)) + 1}`,
          name: (owner ? owner + "." : "") + (name || "<anonymous>") });
      }
      ts.forEachChild(node, (c) => visit(c, ts.isClassDeclaration(node) ? node.name?.getText(sf) : owner));
    };
    visit(sf, undefined);
  }
  return rows.sort((a, b) => b.lines - a.lines);
}

if (process.argv[1] && resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  const dir = resolve(process.argv[2] ?? "src"), n = Number(process.argv[3] ?? 10);
  for (const r of functionLengths(dir).slice(0, n)) console.log(`${String(r.lines).padStart(4)}  ${r.name}  (${r.where})`);
}
