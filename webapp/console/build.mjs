// Bundles the console (src/main.ts and its CSS) into the webapp's static folder.
// No CDN, no network at run time: everything the page loads comes from here.
import { build } from "esbuild";
import { fileURLToPath } from "node:url";
import path from "node:path";

const here = path.dirname(fileURLToPath(import.meta.url));
const out = path.resolve(here, "../src/rehap_webapp/static/console");

await build({
  entryPoints: { console: path.join(here, "src/main.ts") },
  outdir: out,
  bundle: true,
  format: "esm",
  target: ["es2020"],
  minify: true,
  legalComments: "eof",
  logLevel: "warning",
});
console.log(`console: bundled into ${path.relative(process.cwd(), out)}`);
