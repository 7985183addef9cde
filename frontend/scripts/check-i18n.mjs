// Lists the user-facing text literals written in the dashboard's .tsx sources instead of
// the i18n catalogue (src/i18n/en.json): JSX text with letters, string literals with
// letters inside JSX children, and literal title / aria-label / placeholder / alt
// attributes. Prints a JSON array of {file, line, text}; tests/e2e/test_i18n_catalogue.py
// runs it. Uses the TypeScript compiler's parser (no regular expressions over JSX).
import fs from "node:fs";
import path from "node:path";
import ts from "typescript";

const SRC = path.resolve(path.dirname(new URL(import.meta.url).pathname), "../src");
const ATTRS = new Set(["title", "aria-label", "placeholder", "alt", "aria-description", "ariaLabel", "xLabel", "yLabel", "seriesLabel", "caption", "legend"]);
const LETTERS = /\p{L}{2,}/u;

function files(dir) {
  return fs.readdirSync(dir, { withFileTypes: true }).flatMap((e) => {
    const p = path.join(dir, e.name);
    if (e.isDirectory()) return files(p);
    return e.name.endsWith(".tsx") ? [p] : [];
  });
}

/** String literals that are the value of an expression placed as JSX content. */
function literalsIn(expr) {
  const out = [];
  const visit = (n) => {
    if (ts.isStringLiteral(n) || ts.isNoSubstitutionTemplateLiteral(n)) out.push([n, n.text]);
    else if (ts.isTemplateExpression(n)) {
      out.push([n, [n.head.text, ...n.templateSpans.map((s) => s.literal.text)].join(" ")]);
    } else if (ts.isConditionalExpression(n)) {
      visit(n.whenTrue);
      visit(n.whenFalse);
    } else if (ts.isBinaryExpression(n)) {
      // `cond && "text"` shows only its right side; `a ?? "text"`, `a || "text"` and
      // `"a" + b` show either; a comparison (`role === "admin"`) shows neither.
      const op = n.operatorToken.kind;
      const K = ts.SyntaxKind;
      if (op === K.AmpersandAmpersandToken) visit(n.right);
      else if ([K.BarBarToken, K.QuestionQuestionToken, K.PlusToken].includes(op)) {
        visit(n.left);
        visit(n.right);
      }
    } else if (ts.isParenthesizedExpression(n)) visit(n.expression);
  };
  visit(expr);
  return out;
}

const found = [];
for (const file of files(SRC)) {
  const text = fs.readFileSync(file, "utf8");
  const sf = ts.createSourceFile(file, text, ts.ScriptTarget.Latest, true, ts.ScriptKind.TSX);
  const rel = path.relative(SRC, file);
  const add = (node, value) => {
    const v = value.replace(/\s+/g, " ").trim();
    if (!LETTERS.test(v)) return;
    const line = sf.getLineAndCharacterOfPosition(node.getStart(sf)).line + 1;
    found.push({ file: rel, line, text: v });
  };
  const walk = (node) => {
    if (ts.isJsxText(node)) add(node, node.text);
    else if (ts.isJsxExpression(node) && node.expression && !ts.isJsxAttribute(node.parent)) {
      for (const [n, v] of literalsIn(node.expression)) add(n, v);
    } else if (ts.isJsxAttribute(node) && node.initializer) {
      const name = node.name.getText(sf);
      if (ATTRS.has(name)) {
        const init = node.initializer;
        if (ts.isStringLiteral(init)) add(init, init.text);
        else if (ts.isJsxExpression(init) && init.expression) {
          for (const [n, v] of literalsIn(init.expression)) add(n, v);
        }
      }
    }
    ts.forEachChild(node, walk);
  };
  walk(sf);
}
process.stdout.write(JSON.stringify(found, null, 1) + "\n");
