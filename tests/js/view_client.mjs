// A real Foxglove WebSocket client (@foxglove/ws-protocol's FoxgloveClient over `ws`) for the
// delta view's tests and benchmark, driven by JSON lines on stdin, reporting JSON lines on stdout.
//
//   node view_client.mjs ws://127.0.0.1:8765
//
// stdin, one JSON object per line:
//   {"op": "subscribe", "topics": ["/delta/joint_states", ...], "every_ms": 20}   ("*" = every channel;
//                                                         every_ms applies to these topics, default 20)
//   {"op": "unsubscribe", "topics": ["/delta/joint_states", ...]}
//   {"op": "topics"}                                      (the advertised channels' topics)
//   {"op": "publish", "topic": "/delta/target", "schemaName": "geometry_msgs/msg/Point",
//    "definition": "<ros2msg text>", "msg": {"x": 0.05, "y": "NaN", "z": -0.7}}     (CDR; "NaN"/"Infinity" strings -> numbers)
//   {"op": "call", "service": "/delta/view/home"}        (std_srvs/Trigger, CDR)
//   {"op": "fetch", "uri": "package://..."}
//   {"op": "counts"}                                      (messages received per topic so far)
//   {"op": "close"}
// stdout events: serverInfo, advertise, msg (decoded: ros2msg channels by @foxglove/rosmsg2-serialization,
// protobuf channels by protobufjs from the advertised FileDescriptorSet; at most one per topic every
// `every_ms`), status, removeStatus, serviceResponse, serviceFailure, asset, counts, topics, unsubscribed,
// error, closed.
import { parse as parseMessageDefinition } from "@foxglove/rosmsg";
import { MessageReader, MessageWriter } from "@foxglove/rosmsg2-serialization";
import wsProtocol from "@foxglove/ws-protocol";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";
import readline from "node:readline";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const url = process.argv[2] ?? "ws://127.0.0.1:8765";

function emit(obj) {
  process.stdout.write(
    JSON.stringify(obj, (_k, v) =>
      typeof v === "bigint" ? Number(v) : v instanceof Uint8Array ? `<${v.length} bytes>` : ArrayBuffer.isView(v) ? Array.from(v) : v,
    ) + "\n",
  );
}

// The SDK server speaks the "foxglove.sdk.v1" subprotocol (the client library names "foxglove.websocket.v1").
const ws = new WebSocket(url, ["foxglove.sdk.v1"]);
const client = new FoxgloveClient({ ws });
const channels = new Map(); // id -> {topic, decode}
const byTopic = new Map(); // topic -> channel
const subs = new Map(); // subscription id -> {topic, decode, every, last}
const counts = {};
const services = new Map(); // name -> service
const wanted = new Map(); // topic or "*" -> every_ms
const published = new Map(); // topic -> {id, writer}
let callId = 1;

function decoderFor(ch) {
  if (ch.encoding === "cdr" && (ch.schemaEncoding ?? "ros2msg") === "ros2msg") {
    const reader = new MessageReader(parseMessageDefinition(ch.schema, { ros2: true }));
    return (view) => reader.readMessage(new Uint8Array(view.buffer, view.byteOffset, view.byteLength));
  }
  if (ch.encoding === "protobuf") {
    const bytes = Buffer.from(ch.schema, "base64");
    const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(bytes));
    const type = root.lookupType(ch.schemaName);
    return (view) =>
      type.toObject(type.decode(new Uint8Array(view.buffer, view.byteOffset, view.byteLength)), {
        longs: Number,
        enums: String,
        defaults: true,
      });
  }
  return () => ({ undecoded: ch.encoding });
}

function subscribeWanted() {
  for (const ch of channels.values()) {
    if (ch.subscribed) continue;
    const every = wanted.get(ch.topic) ?? wanted.get("*");
    if (every === undefined) continue;
    ch.subscribed = true;
    const id = client.subscribe(ch.id);
    subs.set(id, { topic: ch.topic, decode: ch.decode, every, last: -Infinity });
  }
}

client.on("serverInfo", (info) => emit({ ev: "serverInfo", name: info.name, capabilities: info.capabilities, supportedEncodings: info.supportedEncodings }));
client.on("advertise", (chs) => {
  for (const ch of chs) {
    let decode;
    try {
      decode = decoderFor(ch);
    } catch (err) {
      emit({ ev: "error", where: `schema of ${ch.topic}`, message: String(err) });
      decode = () => ({ undecodable: true });
    }
    const entry = { id: ch.id, topic: ch.topic, decode, subscribed: false };
    channels.set(ch.id, entry);
    byTopic.set(ch.topic, entry);
  }
  emit({ ev: "advertise", topics: chs.map((c) => ({ topic: c.topic, encoding: c.encoding, schemaName: c.schemaName, schemaEncoding: c.schemaEncoding })) });
  subscribeWanted();
});
client.on("unadvertise", (ids) => {
  for (const id of ids) {
    const ch = channels.get(id);
    if (ch) byTopic.delete(ch.topic);
    channels.delete(id);
  }
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const s = subs.get(subscriptionId);
  if (!s) return;
  counts[s.topic] = (counts[s.topic] ?? 0) + 1;
  const now = Date.now();
  if (now - s.last < s.every) return;
  s.last = now;
  let msg;
  try {
    msg = s.decode(data);
  } catch (err) {
    emit({ ev: "error", where: `decoding ${s.topic}`, message: String(err) });
    return;
  }
  emit({ ev: "msg", topic: s.topic, t: timestamp, bytes: data.byteLength, msg });
});
client.on("status", (st) => emit({ ev: "status", level: st.level, message: st.message, id: st.id }));
client.on("removeStatus", (ev) => emit({ ev: "removeStatus", ids: ev.statusIds }));
client.on("advertiseServices", (svcs) => {
  for (const s of svcs) services.set(s.name, s);
  emit({ ev: "services", names: svcs.map((s) => s.name) });
});
client.on("serviceCallResponse", (r) => {
  const bytes = new Uint8Array(r.data.buffer, r.data.byteOffset, r.data.byteLength);
  const reader = new MessageReader(parseMessageDefinition("bool success\nstring message", { ros2: true }));
  emit({ ev: "serviceResponse", callId: r.callId, response: reader.readMessage(bytes) });
});
client.on("serviceCallFailure", (f) => emit({ ev: "serviceFailure", message: f.message }));
client.on("fetchAssetResponse", (r) =>
  emit({ ev: "asset", requestId: r.requestId, status: r.status, bytes: r.data?.byteLength ?? 0, text: r.data ? Buffer.from(r.data.buffer, r.data.byteOffset, r.data.byteLength).toString("utf8").slice(0, 200) : r.error }),
);
client.on("error", (err) => emit({ ev: "error", where: "client", message: String(err?.message ?? err) }));
client.on("close", () => {
  emit({ ev: "closed" });
  process.exit(0);
});

function numbers(obj) {
  if (typeof obj === "string" && ["NaN", "Infinity", "-Infinity"].includes(obj)) return Number(obj);
  if (obj && typeof obj === "object") return Object.fromEntries(Object.entries(obj).map(([k, v]) => [k, numbers(v)]));
  return obj;
}

const rl = readline.createInterface({ input: process.stdin });
rl.on("line", (line) => {
  if (!line.trim()) return;
  const cmd = JSON.parse(line);
  if (cmd.op === "subscribe") {
    for (const t of cmd.topics) wanted.set(t, cmd.every_ms ?? 20);
    subscribeWanted();
  } else if (cmd.op === "unsubscribe") {
    for (const t of cmd.topics) wanted.delete(t);
    for (const [id, s] of subs) {
      if (!cmd.topics.includes(s.topic)) continue;
      client.unsubscribe(id);
      subs.delete(id);
      const ch = byTopic.get(s.topic);
      if (ch) ch.subscribed = false;
    }
    emit({ ev: "unsubscribed", topics: cmd.topics });
  } else if (cmd.op === "topics") {
    emit({ ev: "topics", topics: [...byTopic.keys()].sort() });
  } else if (cmd.op === "publish") {
    let p = published.get(cmd.topic);
    if (!p) {
      const id = client.advertise({ topic: cmd.topic, encoding: "cdr", schemaName: cmd.schemaName, schema: cmd.definition, schemaEncoding: "ros2msg" });
      p = { id, writer: new MessageWriter(parseMessageDefinition(cmd.definition, { ros2: true })) };
      published.set(cmd.topic, p);
    }
    client.sendMessage(p.id, p.writer.writeMessage(numbers(cmd.msg)));
    emit({ ev: "published", topic: cmd.topic });
  } else if (cmd.op === "call") {
    const svc = services.get(cmd.service);
    if (!svc) {
      emit({ ev: "error", where: "call", message: `no service ${cmd.service}` });
      return;
    }
    client.sendServiceCallRequest({ serviceId: svc.id, callId: callId++, encoding: "cdr", data: new Uint8Array([0, 1, 0, 0]) });
  } else if (cmd.op === "fetch") {
    client.fetchAsset(cmd.uri, callId++);
  } else if (cmd.op === "counts") {
    emit({ ev: "counts", counts });
  } else if (cmd.op === "close") {
    emit({ ev: "counts", counts });
    client.close();
    setTimeout(() => process.exit(0), 200);
  }
});
rl.on("close", () => {
  client.close();
  setTimeout(() => process.exit(0), 200);
});
