// node tests/recogniser_node.mjs STATIC_DIR INPUT.json OUTPUT.json: tests/recogniser_replay.js in Node,
// the page's modules imported from STATIC_DIR, `fetch` of file: URLs answered from the disk.
import { readFile, writeFile } from "node:fs/promises";
import { fileURLToPath, pathToFileURL } from "node:url";

const [staticDir, inputPath, outputPath] = process.argv.slice(2);
globalThis.location = { href: pathToFileURL(`${staticDir.replace(/\/$/, "")}/`).href };
const webFetch = globalThis.fetch;
globalThis.fetch = async (url) => {
  const u = new URL(url);
  if (u.protocol !== "file:") return webFetch(url);
  try {
    return new Response(await readFile(fileURLToPath(u)));
  } catch (e) {
    return new Response(e.message, { status: 404 });
  }
};
const replay = (0, eval)(await readFile(new URL("./recogniser_replay.js", import.meta.url), "utf-8"));
const input = JSON.parse(await readFile(inputPath, "utf-8"));
await writeFile(outputPath, JSON.stringify(await replay(input)));
