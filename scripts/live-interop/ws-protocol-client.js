// One-off interoperability check: the @foxglove/ws-protocol client library against halc's live view.
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const url = process.argv[2];
const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const counts = {}; const topicOf = {}; let lastCycle = {}; let gaps = 0; let params = null; let setReply = null;
client.on("serverInfo", (i) => console.log("serverInfo", i.name, JSON.stringify(i.capabilities)));
client.on("advertise", (chs) => {
  for (const c of chs) { const id = client.subscribe(c.id); topicOf[id] = c.topic; counts[c.topic] = 0; }
  console.log("advertised", chs.map((c) => `${c.topic} (${c.schemaName}, ${c.encoding})`).join(", "));
  client.getParameters([], "get-1");
  client.subscribeParameterUpdates(["controller.k"]);
  setTimeout(() => client.setParameters([{ name: "controller.k", value: [3.5, 3.5], type: "float64_array" }], "set-1"), 1500);
  setTimeout(() => client.setParameters([{ name: "controller.k_l", value: [9.0, 9.0], type: "float64_array" }], "set-2"), 2500);
});
client.on("message", ({ subscriptionId, data }) => { counts[topicOf[subscriptionId]]++; });
client.on("parameterValues", (p) => { console.log("parameterValues", p.id ?? "(update)", JSON.stringify(p.parameters.filter((x) => x.name.startsWith("controller.k")))); });
client.on("status", (s) => { if (s.level >= 1) console.log("status", s.level, s.message.slice(0, 160)); });
client.on("close", () => { console.log("closed; messages per topic", JSON.stringify(counts)); process.exit(0); });
client.on("error", (e) => { console.log("error", e.message); });
