// A bag read the way Foxglove reads it: @mcap/core's McapIndexedReader (summary, chunk and message
// indexes, CRCs checked), each channel's ros2msg schema parsed by @foxglove/rosmsg and every message
// decoded by @foxglove/rosmsg2-serialization's MessageReader. For the bag tests (run with node):
//
//   node read_bag.mjs FILE.mcap [TOPIC ...]
//
// prints one JSON object: {"profile", "statistics": {"messages", "chunks"}, "metadata": [names],
// "topics": {topic: {"type", "encoding", "count", "decoded"}}, "errors": [first few decode errors],
// "messages": {topic: [{"log_time", "msg"}, ...]}} with every decoded message of the TOPICs given
// (64-bit integers, such as the log times in ns, as decimal strings). Exit code 1 when the file does
// not open or a message does not decode. Chunks must be uncompressed (the recorder's default): no decompression handler.
import { McapIndexedReader } from "@mcap/core";
import { parse as parseMessageDefinition } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";
import { open } from "node:fs/promises";

const [file, ...dump] = process.argv.slice(2);
const handle = await open(file, "r");
const readable = {
  size: async () => BigInt((await handle.stat()).size),
  read: async (offset, size) => {
    const buf = new Uint8Array(Number(size));
    const { bytesRead } = await handle.read(buf, 0, buf.length, Number(offset));
    return buf.subarray(0, bytesRead);
  },
};

const out = { topics: {}, errors: [], messages: {}, metadata: [] };
let failed = false;
try {
  const reader = await McapIndexedReader.Initialize({ readable });
  out.profile = reader.header.profile;
  out.statistics = { messages: Number(reader.statistics?.messageCount ?? -1), chunks: reader.chunkIndexes.length };
  out.metadata = [...reader.metadataIndexes.map((m) => m.name)];
  const decoders = new Map();
  for (const [id, ch] of reader.channelsById) {
    const schema = reader.schemasById.get(ch.schemaId);
    out.topics[ch.topic] = { type: schema?.name, encoding: ch.messageEncoding, count: 0, decoded: 0 };
    if (schema?.encoding === "ros2msg" && ch.messageEncoding === "cdr") {
      const defs = parseMessageDefinition(new TextDecoder().decode(schema.data), { ros2: true });
      decoders.set(id, new MessageReader(defs));
    }
  }
  for (const t of dump) out.messages[t] = [];
  for await (const m of reader.readMessages()) {
    const ch = reader.channelsById.get(m.channelId);
    const info = out.topics[ch.topic];
    info.count += 1;
    try {
      const dec = decoders.get(m.channelId);
      if (dec === undefined) throw new Error(`no ros2msg/cdr decoder for ${ch.topic}`);
      const msg = dec.readMessage(m.data);
      info.decoded += 1;
      if (out.messages[ch.topic] !== undefined) out.messages[ch.topic].push({ log_time: m.logTime, msg });
    } catch (err) {
      failed = true;
      if (out.errors.length < 5) out.errors.push(`${ch.topic} at ${m.logTime}: ${err}`);
    }
  }
} catch (err) {
  failed = true;
  out.errors.push(`open: ${err}`);
} finally {
  await handle.close();
}
process.stdout.write(
  JSON.stringify(out, (_k, v) =>
    typeof v === "bigint" ? v.toString() : ArrayBuffer.isView(v) ? Array.from(v) : v,
  ) + "\n",
);
process.exitCode = failed ? 1 : 0; // not process.exit(): stdout (a pipe) is flushed first
