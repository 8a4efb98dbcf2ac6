// Reads an MCAP file with @mcap/core, the TypeScript library Foxglove's app reads MCAP with,
// both ways it does: indexed (footer, summary, chunk and message indexes) and streaming
// (front to back), and decodes the protobuf messages with protobufjs from the schema's
// FileDescriptorSet, as the app does. Prints one JSON object: what each reader found.
// Usage: node mcap_check.cjs FILE
"use strict";
const fs = require("node:fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { loadDecompressHandlers } = require("@mcap/support");
const protobuf = require("protobufjs");
const descriptor = require("protobufjs/ext/descriptor");

// CDR messages are decoded with Foxglove's own ROS 2 parser and deserializer when they are installed.
function cdrReader(schema) {
  try {
    const { parse } = require("@foxglove/rosmsg");
    const { MessageReader } = require("@foxglove/rosmsg2-serialization");
    return new MessageReader(parse(new TextDecoder().decode(schema.data), { ros2: true }));
  } catch (err) {
    if (err.code === "MODULE_NOT_FOUND") return null;
    throw err;
  }
}

function plain(msg) {  // typed arrays as arrays, so JSON.stringify keeps them
  const out = {};
  for (const [k, v] of Object.entries(msg)) out[k] = ArrayBuffer.isView(v) ? Array.from(v) : v;
  return out;
}

function protobufType(schema) {
  const root = protobuf.Root.fromDescriptor(descriptor.FileDescriptorSet.decode(schema.data));
  return root.lookupType(schema.name);
}

class FileReadable {
  constructor(fd) { this.fd = fd; }
  async size() { return BigInt(fs.fstatSync(this.fd).size); }
  async read(offset, length) {
    const buf = Buffer.alloc(Number(length));
    fs.readSync(this.fd, buf, 0, Number(length), Number(offset));
    return new Uint8Array(buf.buffer, buf.byteOffset, buf.byteLength);
  }
}

async function indexed(path, decompressHandlers) {
  const fd = fs.openSync(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileReadable(fd), decompressHandlers });
    const topics = {}, types = {}, cdr = {};
    for (const ch of reader.channelsById.values()) {
      const schema = reader.schemasById.get(ch.schemaId);
      topics[ch.topic] = { messages: 0, encoding: ch.messageEncoding, schema: schema ? schema.name : "", frames: [] };
      if (ch.messageEncoding === "protobuf") types[ch.id] = protobufType(schema);
      if (ch.messageEncoding === "cdr") cdr[ch.id] = cdrReader(schema);
    }
    let last = -1n, backwards = 0, n = 0;
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const topic = topics[reader.channelsById.get(m.channelId).topic];
      if (types[m.channelId] && topic.messages === 0) {  // decoded as the app decodes it
        const msg = types[m.channelId].toObject(types[m.channelId].decode(m.data), { defaults: true });
        topic.frames = (msg.transforms || msg.entities || []).map((x) => x.child_frame_id ?? x.frame_id ?? x.childFrameId ?? x.frameId);
      }
      if (cdr[m.channelId]) {  // every message decoded; the first and the last kept
        const msg = plain(cdr[m.channelId].readMessage(m.data));
        if (topic.messages === 0) topic.first = msg;
        topic.last = msg;
      }
      topic.messages += 1;
      if (m.logTime < last) backwards += 1;
      last = m.logTime;
      n += 1;
    }
    const metadata = [];
    for await (const rec of reader.readMetadata()) metadata.push(rec.name);
    return { ok: true, messages: n, backwards, topics, metadata, chunks: reader.chunkIndexes.length };
  } catch (err) {
    return { ok: false, error: String(err) };
  } finally {
    fs.closeSync(fd);
  }
}

function streamed(path, decompressHandlers) {
  const reader = new McapStreamReader({ validateCrcs: true, decompressHandlers });
  reader.append(new Uint8Array(fs.readFileSync(path)));
  let last = -1n, backwards = 0, n = 0, footer = false;
  try {
    for (let rec; (rec = reader.nextRecord()); ) {
      if (rec.type === "Message") {
        if (rec.logTime < last) backwards += 1;
        last = rec.logTime;
        n += 1;
      } else if (rec.type === "Footer") {
        footer = true;
      }
    }
    return { ok: reader.done(), messages: n, backwards, footer };
  } catch (err) {
    return { ok: false, messages: n, backwards, footer, error: String(err) };
  }
}

(async () => {
  const handlers = await loadDecompressHandlers();
  const path = process.argv[2];
  console.log(JSON.stringify({ indexed: await indexed(path, handlers), streamed: streamed(path, handlers) }));
})();
