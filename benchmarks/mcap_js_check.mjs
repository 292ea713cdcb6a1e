// Second-implementation check of a run log: read it with the TypeScript MCAP library that
// Foxglove uses (@mcap/core), parse every message with the browser's strict JSON.parse, and
// open the summary with the indexed reader.
//
// Usage: MCAP_JS_DIR=<dir with node_modules/@mcap/core> node mcap_js_check.mjs run.mcap
// Prints one JSON object: message counts per topic, statistics, and whether the file is done.
import { readFile } from "node:fs/promises";
import { join } from "node:path";
import { pathToFileURL } from "node:url";

const dir = process.env.MCAP_JS_DIR ?? ".";
const core = await import(
  pathToFileURL(join(dir, "node_modules", "@mcap", "core", "dist", "esm", "index.js")).href
);
const bytes = new Uint8Array(await readFile(process.argv[2]));

const reader = new core.McapStreamReader({ validateCrcs: true });
reader.append(bytes);
const channels = new Map();
const schemas = new Map();
const counts = {};
for (let record; (record = reader.nextRecord()); ) {
  if (record.type === "Schema") schemas.set(record.id, record);
  if (record.type === "Channel") channels.set(record.id, record);
  if (record.type === "Message") {
    const channel = channels.get(record.channelId);
    const schema = schemas.get(channel.schemaId);
    if (channel.messageEncoding !== "json" || schema.encoding !== "jsonschema") {
      throw new Error(`${channel.topic}: unexpected encodings`);
    }
    JSON.parse(new TextDecoder().decode(schema.data));
    JSON.parse(new TextDecoder().decode(record.data)); // throws on Infinity / NaN
    counts[channel.topic] = (counts[channel.topic] ?? 0) + 1;
  }
}

const readable = {
  size: async () => BigInt(bytes.length),
  read: async (offset, length) => bytes.subarray(Number(offset), Number(offset + length)),
};
const indexed = await core.McapIndexedReader.Initialize({ readable });
const stats = indexed.statistics;
console.log(
  JSON.stringify({
    done: reader.done(),
    counts,
    statistics_messages: stats ? Number(stats.messageCount) : null,
    statistics_channels: stats ? stats.channelCount : null,
    chunks: indexed.chunkIndexes.length,
  }),
);
