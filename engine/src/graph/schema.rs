//! The JSON Schema of a graph file, built from the registered kinds' parameter structs, so
//! that an editor that checks TOML against a schema (taplo, Even Better TOML) flags a
//! mistyped parameter as it is typed. `posewatch check` stays the authority: a schema cannot
//! say that an input names a stage that exists, or that a board is not symmetric.

use serde_json::{json, Map, Value};

use crate::stage::spec::{KindSpec, Registry};

/// The schema of a whole graph file: `[graph]`, and `[stages.NAME]` tables each of one kind.
pub fn graph_schema(registry: &Registry) -> Value {
    let mut defs = Map::new();
    let kinds: Vec<Value> = registry.kinds().iter().map(|k| stage_schema(k, &mut defs)).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "posewatch graph",
        "description": "A posewatch graph file: `posewatch check FILE` validates it, `posewatch run FILE` runs it.",
        "type": "object",
        "properties": {
            "graph": {
                "type": "object",
                "properties": {
                    "name": { "type": "string", "description": "the graph's name, for reports" },
                    "transport": { "enum": ["ipc", "inproc"], "default": "ipc", "description": "ipc: a process per stage over iceoryx2 shared memory; inproc: a thread per stage" },
                    "watchdog_s": { "type": "number", "minimum": 0, "default": crate::graph::DEFAULT_WATCHDOG_S, "description": "a stage that holds input but makes no progress for this long is killed (0: never)" },
                    "sync_s": { "type": "number", "minimum": 0.01, "maximum": 3600, "default": crate::os::durable::DEFAULT_SYNC_S, "description": "how often each stage's output files are synced to the disk: a power cut loses at most this much of them" }
                },
                "additionalProperties": false
            },
            "hosts": {
                "type": "object",
                "description": "A graph over several machines: each host's zenoh endpoints (with neither, multicast scouting); the first is where a stage without `host` runs. `posewatch run FILE --host NAME` runs one host's part.",
                "propertyNames": { "pattern": "^[A-Za-z0-9_-]+$" },
                "additionalProperties": {
                    "type": "object",
                    "properties": {
                        "listen": { "type": "array", "items": { "type": "string", "pattern": "^[a-z]+/.+$" }, "description": "endpoints to listen on, such as \"tcp/0.0.0.0:7447\"" },
                        "connect": { "type": "array", "items": { "type": "string", "pattern": "^[a-z]+/.+$" }, "description": "endpoints of other hosts to connect to, such as \"tcp/192.168.1.10:7447\"" },
                        "log_records": { "type": "integer", "minimum": 1, "maximum": 1000000, "default": crate::graph::LOG_RECORDS, "description": "messages its link keeps per port for hosts that have not taken them yet; older ones are lost, and counted" },
                        "rt_priority": { "type": "integer", "minimum": 0, "maximum": 99, "default": crate::graph::DEFAULT_RT_PRIORITY, "description": "the real-time priority (SCHED_FIFO) of the host's link threads and zenoh's, so that a message crosses the moment it comes whatever the stages load the cores with; 0 leaves them at normal priority. Without the right to it (CAP_SYS_NICE or RLIMIT_RTPRIO), the link says so and runs at normal priority" },
                        "tls": {
                            "type": "object",
                            "description": "the host's link over TLS with mutual authentication (its endpoints are then tls/ADDRESS): PEM files, relative to the graph file's folder. Only peers with a certificate of this authority that names another host of the graph are heard, and only on the graph's keys",
                            "properties": {
                                "ca": { "type": "string", "format": "path", "description": "the certificate authority that signed every host's certificate" },
                                "cert": { "type": "string", "format": "path", "description": "this host's certificate, whose common name is the host's name" },
                                "key": { "type": "string", "format": "path", "description": "this host's private key" }
                            },
                            "required": ["ca", "cert", "key"],
                            "additionalProperties": false
                        }
                    },
                    "additionalProperties": false
                }
            },
            "stages": {
                "type": "object",
                "description": "The stages, by name; each names its kind.",
                "propertyNames": { "pattern": "^[A-Za-z0-9_-]+$" },
                "additionalProperties": { "oneOf": kinds }
            }
        },
        "required": ["stages"],
        "additionalProperties": false,
        "$defs": defs
    })
}

/// One kind's stage table: the engine's keys, then the kind's parameters; its definitions go
/// into `defs`, shared by every kind.
fn stage_schema(kind: &KindSpec, defs: &mut Map<String, Value>) -> Value {
    let params = (kind.schema)();
    if let Some(d) = params.get("$defs").and_then(|d| d.as_object()) {
        defs.extend(d.clone());
    }
    let mut properties = Map::new();
    properties.insert("kind".into(), json!({ "const": kind.name, "description": kind.doc }));
    if !kind.inputs.is_empty() {
        let ports: Map<String, Value> = kind.inputs.iter().map(|p| (p.name.to_string(), input_schema(p))).collect();
        let names: Vec<&str> = kind.inputs.iter().map(|p| p.name).collect();
        properties.insert("inputs".into(), json!({ "type": "object", "description": "where each input port reads from: PORT = \"stage.port\"", "properties": ports, "required": names, "additionalProperties": false }));
    }
    properties.insert("restart".into(), json!({ "enum": ["never", "on-failure"], "default": "never", "description": "restart the stage if it fails; a restart carries on the run" }));
    properties.insert("host".into(), json!({ "type": "string", "description": "in a graph of several hosts: the [hosts.NAME] it runs on (default: the first)" }));
    properties.insert("max_restarts".into(), json!({ "type": "integer", "minimum": 0, "default": crate::graph::validate::DEFAULT_MAX_RESTARTS, "description": "restarts before the run gives up on the stage" }));
    if let Some(p) = params.get("properties").and_then(|p| p.as_object()) {
        properties.extend(p.clone());
    }
    let mut required = vec![Value::from("kind")];
    required.extend(params.get("required").and_then(|r| r.as_array()).cloned().unwrap_or_default());
    json!({ "type": "object", "title": kind.name, "description": kind.doc, "properties": properties, "required": required, "additionalProperties": false })
}

fn input_schema(port: &crate::stage::ports::PortSpec) -> Value {
    let message = port.msg.name;
    let queue = match port.viewer {
        true => {
            json!({ "enum": ["latest", "ring"], "default": "latest", "description": "a viewer's input, which never holds back its producer: latest: only the newest; ring: the newest `depth`, each in turn, the oldest dropped when full" })
        }
        false => {
            json!({ "enum": ["all", "latest", "ring"], "default": "all", "description": "all: every message, the producer waits when the queue is full; latest: only the newest; ring: the newest `depth`, each in turn, the oldest dropped when full" })
        }
    };
    let from = json!({ "type": "string", "pattern": "^[A-Za-z0-9_-]+\\.[A-Za-z0-9_-]+$", "description": format!("stage.port sending {message} messages") });
    json!({
        "oneOf": [
            from,
            {
                "type": "object",
                "properties": {
                    "from": from,
                    "queue": queue,
                    "depth": { "type": "integer", "minimum": 1, "maximum": 1024, "default": crate::graph::validate::DEFAULT_DEPTH },
                    "link_hz": { "type": "number", "exclusiveMinimum": 0, "description": "from another host: at most this many messages a second over the link (frames cross only so, as JPEG)" }
                },
                "required": ["from"],
                "additionalProperties": false
            }
        ]
    })
}
