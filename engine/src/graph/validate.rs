//! Turns a graph file into a [`Graph`], or into every mistake it holds, each as
//! `FILE:LINE:COL: message`. Nothing is spawned before this has passed.
//!
//! The file:
//! ```toml
//! [graph]
//! name = "demo"
//! transport = "ipc"                 # or "inproc"
//!
//! [stages.detect]
//! kind = "detect"
//! inputs.frames = "capture.frames"  # or { from = "capture.frames", queue = "latest"|"all", depth = 4 }
//! restart = "on-failure"            # or "never" (the default)
//! max_restarts = 3
//! host = "post"                     # a graph over several machines: see [hosts.NAME]
//! board = "4x5"                     # everything else is a parameter of the kind
//!
//! [hosts.post]                      # the first host is where a stage without `host` runs
//! listen = ["tcp/0.0.0.0:7447"]     # zenoh endpoints; with neither, multicast scouting
//! connect = ["tcp/10.0.0.2:7447"]
//! log_records = 4096                # kept per port for hosts that have not taken them
//! rt_priority = 10                  # the link's threads' SCHED_FIFO priority (0: normal)
//! tls = { ca = "ca.pem", cert = "post.pem", key = "post.key" }  # mutual TLS (tls/ endpoints)
//! ```

use std::borrow::Cow;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::graph::diag::{did_you_mean, Diagnostic, SourceMap};
use crate::graph::{Graph, HostDecl, InputDecl, Override, Restart, RestartMode, StageDecl, TlsFiles, Transport};
use crate::message::MAX_HOPS;
use crate::stage::params::{path_params, Fault, ParamFault, Params};
use crate::stage::ports::PortSpec;
use crate::stage::spec::{KindSpec, Registry};
use crate::transport::queue::{Queue, QueuePolicy};

impl Graph {
    /// The graph in file `path`, validated against the kinds of `registry`, with `overrides`
    /// (`--set stage.param=value`) in place of what the file says.
    pub fn load(path: &Path, registry: &Registry, overrides: &[Override]) -> Result<Graph, Vec<Diagnostic>> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            vec![Diagnostic {
                file: path.display().to_string(),
                line: 1,
                col: 1,
                message: format!("cannot read graph file: {e}"),
            }]
        })?;
        validate(path, &text, registry, overrides)
    }
}

/// Keys of a stage table that belong to the engine, not to the stage kind.
const ENGINE_KEYS: &[&str] = &["kind", "inputs", "restart", "max_restarts", "host"];
pub(crate) const DEFAULT_DEPTH: usize = 4;
pub(crate) const DEFAULT_MAX_RESTARTS: u32 = 3;

type Key<'i> = Spanned<Cow<'i, str>>;
type Val<'i> = Spanned<DeValue<'i>>;

struct Checker<'a> {
    map: SourceMap<'a>,
    base_dir: &'a Path,
    errors: Vec<Diagnostic>,
}

/// A stage as read, before its inputs are resolved against the other stages.
struct RawStage<'i> {
    name: Key<'i>,
    kind: KindSpec,
    params: Params,
    inputs: Vec<RawInput>,
    restart: Restart,
    host: usize,
}

struct RawInput {
    port: usize,
    /// The span of the `stage.port` text, for errors about it.
    from: Spanned<String>,
    queue: Queue,
    link_hz: Option<f64>,
}

pub fn validate(
    path: &Path,
    text: &str,
    registry: &Registry,
    overrides: &[Override],
) -> Result<Graph, Vec<Diagnostic>> {
    let file = path.display().to_string();
    let base_dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let mut c = Checker { map: SourceMap::new(&file, text), base_dir, errors: Vec::new() };
    let root = match DeTable::parse(text) {
        Ok(root) => root.into_inner(),
        Err(e) => {
            let offset = e.span().map_or(0, |s| s.start);
            return Err(vec![c.map.at(offset, format!("TOML syntax: {}", e.message().trim()))]);
        }
    };
    let (name, transport, watchdog_s, sync_s) = c.graph_section(&root);
    let hosts = c.hosts(&root);
    // The same text as plain TOML values, which the kinds' parameter structs are decoded from;
    // `root` keeps the spans that errors point at.
    let values: toml::Table = toml::from_str(text).unwrap_or_default();
    let raw = c.stages(&root, &values, registry, overrides, &hosts);
    let stages = c.resolve_inputs(&raw);
    if let Some(stages) = &stages {
        if c.check_cycles(&raw, stages) {
            c.check_depth(&raw, stages);
        }
    }
    match (c.errors.is_empty(), stages) {
        (true, Some(stages)) => {
            let graph =
                Graph { file: path.to_path_buf(), name, transport, watchdog_s, sync_s, stages, hosts, part_of: None };
            // Each host's part must be one that can run: what crosses a host's edge, can.
            let faults: Vec<Diagnostic> = graph
                .hosts
                .iter()
                .filter(|_| graph.hosts.len() > 1)
                .filter_map(|h| graph.part(&h.name).err())
                .map(|e| c.map.at(blamed_at(&raw, e.blame), e.message))
                .collect();
            if faults.is_empty() {
                Ok(graph)
            } else {
                Err(faults)
            }
        }
        _ => Err(c.errors),
    }
}

/// Where in the file a host's part went wrong: the input's `from`, or the stage's name.
fn blamed_at(raw: &[RawStage], blame: Option<crate::graph::plan::Blame>) -> usize {
    use crate::graph::plan::Blame;
    match blame {
        Some(Blame::Input { stage, port }) => {
            raw.get(stage).and_then(|s| s.inputs.iter().find(|i| i.port == port)).map_or(0, |i| i.from.span().start)
        }
        Some(Blame::Stage(stage)) => raw.get(stage).map_or(0, |s| s.name.span().start),
        None => 0,
    }
}

impl<'a> Checker<'a> {
    fn err(&mut self, offset: usize, message: impl Into<String>) {
        let d = self.map.at(offset, message);
        self.errors.push(d);
    }

    fn graph_section(&mut self, root: &DeTable) -> (String, Transport, f64, f64) {
        let mut name = self.base_dir.join("graph").display().to_string();
        let mut transport = Transport::Ipc;
        let mut watchdog_s = crate::graph::DEFAULT_WATCHDOG_S;
        let mut sync_s = crate::os::durable::DEFAULT_SYNC_S;
        for (key, value) in root {
            match key.get_ref().as_ref() {
                "graph" => {}
                "stages" | "hosts" => continue,
                other => {
                    let hint = did_you_mean(other, ["graph", "stages", "hosts"])
                        .map(|s| format!("; did you mean `{s}`?"))
                        .unwrap_or_default();
                    self.err(
                        key.span().start,
                        format!(
                            "unknown top-level key `{other}`: expected [graph], [stages.NAME] or [hosts.NAME]{hint}"
                        ),
                    );
                    continue;
                }
            }
            let Some(table) = self.table(value, "[graph]") else { continue };
            for (k, v) in table {
                match k.get_ref().as_ref() {
                    "name" => {
                        if let Some(s) = self.string(v, "graph.name") {
                            name = s;
                        }
                    }
                    "transport" => match self.string(v, "graph.transport").as_deref() {
                        Some("ipc") => transport = Transport::Ipc,
                        Some("inproc") => transport = Transport::Inproc,
                        Some(other) => self.err(v.span().start, format!("graph.transport is `{other}`: expected \"ipc\" or \"inproc\"")),
                        None => {}
                    },
                    "watchdog_s" => match number(v.get_ref()) {
                        Some(s) if s >= 0.0 => watchdog_s = s,
                        _ => self.err(v.span().start, "graph.watchdog_s: expected a number of seconds, 0 or more (0 turns the watchdog off)"),
                    },
                    "sync_s" => match number(v.get_ref()) {
                        Some(s) if (0.01..=3600.0).contains(&s) => sync_s = s,
                        _ => self.err(v.span().start, "graph.sync_s: expected a number of seconds, 0.01 to 3600 (how often output files are synced to the disk)"),
                    },
                    other => self.err(k.span().start, format!("unknown key `{other}` in [graph]: expected name, transport, watchdog_s or sync_s")),
                }
            }
        }
        (name, transport, watchdog_s, sync_s)
    }

    /// `[hosts.NAME]` tables, in the file's order; one host named `local` if there are none.
    fn hosts(&mut self, root: &DeTable) -> Vec<HostDecl> {
        let Some((_, hosts)) = root.iter().find(|(k, _)| k.get_ref() == "hosts") else {
            return vec![HostDecl::new(crate::graph::LOCAL_HOST)];
        };
        let Some(hosts) = self.table(hosts, "[hosts]") else { return Vec::new() };
        let mut out = Vec::new();
        for (name, value) in hosts {
            if !valid_stage_name(name.get_ref()) {
                self.err(
                    name.span().start,
                    format!("host name `{}`: use letters, digits, `-` and `_` only", name.get_ref()),
                );
                continue;
            }
            let Some(table) = self.table(value, &format!("host `{}`", name.get_ref())) else { continue };
            let mut host = HostDecl::new(name.get_ref());
            let (mut tls_at, mut tls_given) = (name.span().start, false);
            for (k, v) in table {
                let what = format!("hosts.{}.{}", host.name, k.get_ref());
                match k.get_ref().as_ref() {
                    "listen" => host.listen = self.endpoints(v, &what),
                    "connect" => host.connect = self.endpoints(v, &what),
                    "log_records" => {
                        if let Some(n) = self.whole(v, &what, 1..=1_000_000, "a whole number of messages from 1 to 1000000") {
                            host.log_records = n as usize;
                        }
                    }
                    "rt_priority" => {
                        if let Some(n) = self.whole(v, &what, 0..=99, "a real-time priority from 1 to 99, or 0 for normal priority") {
                            host.rt_priority = n as i32;
                        }
                    }
                    "tls" => {
                        (tls_at, tls_given) = (k.span().start, true);
                        host.tls = self.tls(v, &what, &host.name);
                    }
                    other => self.err(k.span().start, format!("unknown key `{other}` in [hosts.{}]: expected listen, connect, log_records, rt_priority or tls", host.name)),
                }
            }
            // A `tls` that was given but refused has said why; its endpoints are not blamed too.
            if host.tls.is_some() || !tls_given {
                self.check_protocols(&host, tls_at);
            }
            out.push(host);
        }
        if out.is_empty() {
            self.err(0, "[hosts] declares no host: expected at least one [hosts.NAME] table, or none at all");
        }
        out
    }

    /// `tls = { ca = "ca.pem", cert = "post.pem", key = "post.key" }`: each a PEM file that
    /// is there, relative to the graph file's folder.
    fn tls(&mut self, value: &Val, what: &str, host: &str) -> Option<TlsFiles> {
        let expected = "expected { ca = \"ca.pem\", cert = \"HOST.pem\", key = \"HOST.key\" } (PEM files; docs/field-guide.md, \"Over several machines\", says how to make them)";
        let DeValue::Table(table) = value.get_ref() else {
            self.err(value.span().start, format!("{what} is {}: {expected}", value.get_ref().type_str()));
            return None;
        };
        let (mut files, mut faults) = ([None, None, None], 0);
        for (k, v) in table {
            faults += 1;
            let Some(slot) = ["ca", "cert", "key"].iter().position(|n| *n == k.get_ref()) else {
                self.err(k.span().start, format!("{what}: unknown key `{}`: {expected}", k.get_ref()));
                continue;
            };
            let Some(file) = self.string(v, &format!("{what}.{}", k.get_ref())) else { continue };
            let path = self.base_dir.join(&file);
            match std::fs::read(&path) {
                Ok(bytes) if bytes.starts_with(b"-----BEGIN ") => {
                    files[slot] = Some((path, bytes));
                    faults -= 1;
                }
                Ok(_) => self.err(
                    v.span().start,
                    format!(
                        "{what}.{}: {}: not a PEM file (it does not start with -----BEGIN)",
                        k.get_ref(),
                        path.display()
                    ),
                ),
                Err(e) => self.err(v.span().start, format!("{what}.{}: {}: {e}", k.get_ref(), path.display())),
            }
        }
        match files {
            [Some(ca), Some(cert), Some(key)] => {
                fn pem(f: &(PathBuf, Vec<u8>)) -> crate::graph::certificate::Pem<'_> {
                    crate::graph::certificate::Pem { path: &f.0, bytes: &f.1 }
                }
                match crate::graph::certificate::check_certificate(pem(&ca), pem(&cert), pem(&key), host) {
                    Ok(()) => Some(TlsFiles { ca: ca.0, cert: cert.0, key: key.0 }),
                    Err(e) => {
                        self.err(value.span().start, format!("{what}: {e}"));
                        None
                    }
                }
            }
            _ if faults == 0 => {
                self.err(value.span().start, format!("{what}: ca, cert and key are each needed: {expected}"));
                None
            }
            _ => None,
        }
    }

    /// A host with TLS has only `tls/` endpoints, and one without has none: a `tcp/` endpoint
    /// beside TLS would be a way in without a certificate.
    fn check_protocols(&mut self, host: &HostDecl, at: usize) {
        for e in host.listen.iter().chain(&host.connect) {
            match (&host.tls, e.starts_with("tls/")) {
                (Some(_), false) => self.err(at, format!("[hosts.{}]: endpoint `{e}` is not TLS, but the host has `tls`: write it tls/ADDRESS, so that no peer joins without a certificate", host.name)),
                (None, true) => self.err(at, format!("[hosts.{}]: endpoint `{e}` is TLS: give the host its files, tls = {{ ca = \"ca.pem\", cert = \"{}.pem\", key = \"{}.key\" }}", host.name, host.name, host.name)),
                _ => {}
            }
        }
    }

    /// A list of zenoh endpoints, each `PROTOCOL/ADDRESS` (`tcp/192.168.1.10:7447`).
    fn endpoints(&mut self, value: &Val, what: &str) -> Vec<String> {
        let DeValue::Array(items) = value.get_ref() else {
            self.err(
                value.span().start,
                format!(
                    "{what} is {}: expected a list of endpoints such as [\"tcp/0.0.0.0:7447\"]",
                    value.get_ref().type_str()
                ),
            );
            return Vec::new();
        };
        let mut out = Vec::new();
        for item in items {
            match self.string(item, what) {
                Some(e) if e.split_once('/').is_some_and(|(proto, addr)| !proto.is_empty() && !addr.is_empty()) => out.push(e),
                Some(e) => self.err(item.span().start, format!("{what}: `{e}` is not an endpoint: expected PROTOCOL/ADDRESS, such as \"tcp/192.168.1.10:7447\"")),
                None => {}
            }
        }
        out
    }

    fn stages<'i>(
        &mut self,
        root: &DeTable<'i>,
        values: &toml::Table,
        registry: &Registry,
        overrides: &[Override],
        hosts: &[HostDecl],
    ) -> Vec<RawStage<'i>> {
        let Some((_, stages)) = root.iter().find(|(k, _)| k.get_ref() == "stages") else {
            self.err(0, "the graph has no stages: expected at least one [stages.NAME] table");
            return Vec::new();
        };
        let Some(stages) = self.table(stages, "[stages]") else { return Vec::new() };
        for o in overrides {
            if !stages.iter().any(|(k, _)| k.get_ref() == o.stage.as_str()) {
                let names: Vec<&str> = stages.iter().map(|(k, _)| k.get_ref().as_ref()).collect();
                self.errors
                    .push(override_diag(o, format!("no stage named `{}` (stages: {})", o.stage, names.join(", "))));
            }
        }
        let mut out = Vec::new();
        for (name, value) in stages {
            if !valid_stage_name(name.get_ref()) {
                self.err(
                    name.span().start,
                    format!("stage name `{}`: use letters, digits, `-` and `_` only", name.get_ref()),
                );
                continue;
            }
            let Some(table) = self.table(value, &format!("stage `{}`", name.get_ref())) else { continue };
            let given = values
                .get("stages")
                .and_then(|s| s.get(name.get_ref().as_ref()))
                .and_then(|s| s.as_table())
                .cloned()
                .unwrap_or_default();
            if let Some(stage) = self.stage(name, table, given, registry, overrides, hosts) {
                out.push(stage);
            }
        }
        out
    }

    fn stage<'i>(
        &mut self,
        name: &Key<'i>,
        table: &DeTable<'i>,
        given: toml::Table,
        registry: &Registry,
        overrides: &[Override],
        hosts: &[HostDecl],
    ) -> Option<RawStage<'i>> {
        let stage = name.get_ref().as_ref();
        let kind = self.kind_of(name, table, registry)?;
        let mut inputs = Vec::new();
        let mut restart = Restart { mode: RestartMode::Never, max_restarts: DEFAULT_MAX_RESTARTS };
        let mut host = 0;
        for (key, value) in table {
            match key.get_ref().as_ref() {
                "kind" => {}
                "host" => host = self.host_of(stage, value, hosts).unwrap_or(host),
                "inputs" => inputs = self.inputs(stage, &kind, value),
                "restart" => match self.string(value, &format!("{stage}.restart")).as_deref() {
                    Some("never") => restart.mode = RestartMode::Never,
                    Some("on-failure") => restart.mode = RestartMode::OnFailure,
                    Some(other) => self.err(
                        value.span().start,
                        format!("{stage}.restart is `{other}`: expected \"never\" or \"on-failure\""),
                    ),
                    None => {}
                },
                "max_restarts" => {
                    if let Some(n) = self.whole(
                        value,
                        &format!("{stage}.max_restarts"),
                        0..=u32::MAX as u64,
                        &format!("a whole number from 0 to {}", u32::MAX),
                    ) {
                        restart.max_restarts = n as u32;
                    }
                }
                _ => {}
            }
        }
        let params = self.params(name, table, &kind, given, overrides);
        Some(RawStage { name: name.clone(), kind, params, inputs, restart, host })
    }

    /// The kind a stage's table names, refused where it is missing or unknown.
    fn kind_of<'i>(&mut self, name: &Key<'i>, table: &DeTable<'i>, registry: &Registry) -> Option<KindSpec> {
        let stage = name.get_ref().as_ref();
        let Some((_, kind_value)) = table.iter().find(|(k, _)| k.get_ref() == "kind") else {
            self.err(
                name.span().start,
                format!(
                    "stage `{stage}` has no `kind`: expected one of {}",
                    registry.names().collect::<Vec<_>>().join(", ")
                ),
            );
            return None;
        };
        let kind_name = self.string(kind_value, &format!("{stage}.kind"))?;
        let kind = registry.get(&kind_name).copied();
        if kind.is_none() {
            let hint =
                did_you_mean(&kind_name, registry.names()).map(|s| format!("did you mean `{s}`? ")).unwrap_or_default();
            self.err(
                kind_value.span().start,
                format!(
                    "unknown stage kind `{kind_name}`: {hint}known kinds are {}",
                    registry.names().collect::<Vec<_>>().join(", ")
                ),
            );
        }
        kind
    }

    /// The host a stage's `host` names, refused where the graph declares no such host.
    fn host_of(&mut self, stage: &str, value: &Val, hosts: &[HostDecl]) -> Option<usize> {
        let h = self.string(value, &format!("{stage}.host"))?;
        let found = hosts.iter().position(|x| x.name == h);
        if found.is_none() {
            let names: Vec<&str> = hosts.iter().map(|x| x.name.as_str()).collect();
            let hint =
                did_you_mean(&h, names.iter().copied()).map(|s| format!("did you mean `{s}`? ")).unwrap_or_default();
            let declared = if hosts.iter().all(|x| x.name == crate::graph::LOCAL_HOST) {
                "the graph declares no [hosts.NAME]".to_string()
            } else {
                format!("hosts are {}", names.join(", "))
            };
            self.err(value.span().start, format!("{stage}.host is `{h}`: {hint}{declared}"));
        }
        found
    }

    /// The stage's parameters: its table less the engine's keys, paths resolved against the
    /// graph's folder, `--set` applied; then decoded into the kind's struct and put through
    /// its check, each fault reported where it was written.
    fn params(
        &mut self,
        name: &Key,
        table: &DeTable,
        kind: &KindSpec,
        mut given: toml::Table,
        overrides: &[Override],
    ) -> Params {
        let stage = name.get_ref().as_ref();
        given.retain(|k, _| !ENGINE_KEYS.contains(&k));
        let schema = (kind.schema)();
        let paths = path_params(&schema);
        let resolve = |v: &mut toml::Value, base: Option<&Path>| match v {
            toml::Value::String(s) if !s.is_empty() => {
                if let Some(base) = base {
                    *s = base.join(&*s).display().to_string();
                }
                true
            }
            // An empty path is no path.
            toml::Value::String(_) => false,
            _ => true,
        };
        given.retain(|k, v| !paths.iter().any(|p| p == k) || resolve(v, Some(self.base_dir)));
        let mine: Vec<&Override> = overrides.iter().filter(|o| o.stage == stage).collect();
        for o in &mine {
            let mut v = o.value.clone();
            // A path given on the command line is relative to where the user stands, not to the graph.
            match !paths.contains(&o.param) || resolve(&mut v, None) {
                true => given.insert(o.param.clone(), v),
                false => given.remove(&o.param),
            };
        }
        let params = Params::new(given);
        for fault in (kind.check)(&params).err().unwrap_or_default() {
            let why = self.explain(stage, kind, &schema, &fault);
            match mine.iter().find(|o| o.param == fault.param) {
                Some(o) => self.errors.push(override_diag(o, why)),
                None => {
                    let written = table.iter().find(|(k, _)| k.get_ref() == fault.param.as_str());
                    let at = written.map_or(name.span().start, |(k, v)| {
                        if fault.fault == Fault::Unknown {
                            k.span().start
                        } else {
                            v.span().start
                        }
                    });
                    self.err(at, why);
                }
            }
        }
        params
    }

    /// A parameter fault in the words of the graph file, with the parameter's description
    /// from the schema, or a suggestion for a misspelt one.
    fn explain(&self, stage: &str, kind: &KindSpec, schema: &serde_json::Value, fault: &ParamFault) -> String {
        let props = schema.get("properties").and_then(|p| p.as_object());
        let names: Vec<&str> = props.map(|p| p.keys().map(|k| k.as_str()).collect()).unwrap_or_default();
        let doc = |param: &str| {
            props
                .and_then(|p| p.get(param)?.get("description")?.as_str())
                .map(|d| format!(" ({d})"))
                .unwrap_or_default()
        };
        match fault.fault {
            Fault::Unknown => {
                let hint = did_you_mean(&fault.param, names.iter().copied().chain(ENGINE_KEYS.iter().copied()))
                    .map(|s| format!("did you mean `{s}`? "))
                    .unwrap_or_default();
                format!(
                    "unknown parameter `{}` for stage `{stage}` (kind {}): {hint}its parameters are {}",
                    fault.param,
                    kind.name,
                    names.join(", ")
                )
            }
            Fault::Missing => format!(
                "stage `{stage}` (kind {}) is missing parameter `{}`{}",
                kind.name,
                fault.param,
                doc(&fault.param)
            ),
            Fault::Invalid => format!("{stage}.{}: {}{}", fault.param, fault.message, doc(&fault.param)),
            Fault::Check => format!("{stage}.{}: {}", fault.param, fault.message),
        }
    }

    fn inputs(&mut self, stage: &str, kind: &KindSpec, value: &Val) -> Vec<RawInput> {
        let Some(table) = self.table(value, &format!("{stage}.inputs")) else { return Vec::new() };
        let mut out = Vec::new();
        for (key, v) in table {
            let pname = key.get_ref().as_ref();
            let Some((port, spec)) = kind.input(pname) else {
                let known: Vec<&str> = kind.inputs.iter().map(|p| p.name).collect();
                let what = if known.is_empty() {
                    "it is a source and has no inputs".to_string()
                } else {
                    format!("its inputs are {}", known.join(", "))
                };
                self.err(
                    key.span().start,
                    format!("stage `{stage}` (kind {}) has no input `{pname}`: {what}", kind.name),
                );
                continue;
            };
            let policy = if spec.viewer { QueuePolicy::Latest } else { QueuePolicy::All };
            let mut queue = Queue { policy, depth: DEFAULT_DEPTH };
            let mut link_hz = None;
            let from = match v.get_ref() {
                DeValue::String(s) => Spanned::new(v.span(), s.to_string()),
                DeValue::Table(t) => {
                    let mut from = None;
                    for (k, fv) in t {
                        match k.get_ref().as_ref() {
                            "from" => from = self.string(fv, &format!("{stage}.inputs.{pname}.from")).map(|s| Spanned::new(fv.span(), s)),
                            "queue" => match self.string(fv, &format!("{stage}.inputs.{pname}.queue")).as_deref() {
                                Some("latest") => queue.policy = QueuePolicy::Latest,
                                Some("ring") => queue.policy = QueuePolicy::Ring,
                                Some("all") if spec.viewer => self.err(fv.span().start, format!("input `{stage}.{pname}` is a viewer's: its queue must be \"latest\" or \"ring\", so that it never holds back its producer")),
                                Some("all") => queue.policy = QueuePolicy::All,
                                Some(other) => self.err(fv.span().start, format!("queue policy `{other}`: expected \"latest\", \"ring\" or \"all\"")),
                                None => {}
                            },
                            "depth" => {
                                if let Some(d) = self.whole(fv, "queue depth", 1..=1024, "a whole number from 1 to 1024") {
                                    queue.depth = d as usize;
                                }
                            }
                            "link_hz" => match number(fv.get_ref()) {
                                Some(hz) if hz > 0.0 && hz.is_finite() => link_hz = Some(hz),
                                _ => self.err(fv.span().start, "link_hz: expected a rate above 0, messages a second over the link from another host"),
                            },
                            other => self.err(k.span().start, format!("unknown key `{other}` in input `{pname}`: expected from, queue, depth or link_hz")),
                        }
                    }
                    match from {
                        Some(f) => f,
                        None => {
                            self.err(v.span().start, format!("input `{stage}.{pname}` has no `from = \"stage.port\"`"));
                            continue;
                        }
                    }
                }
                other => {
                    self.err(
                        v.span().start,
                        format!(
                            "input `{stage}.{pname}` is {}: expected \"stage.port\" or a table with `from`",
                            other.type_str()
                        ),
                    );
                    continue;
                }
            };
            out.push(RawInput { port, from, queue, link_hz });
        }
        out
    }

    /// The output an input names (`stage.port`): its stage, its port and the port's spec,
    /// refused where either does not exist.
    fn source_of<'r>(
        &mut self,
        raw: &'r [RawStage],
        names: &[&str],
        text: &str,
        at: usize,
    ) -> Option<(usize, usize, &'r PortSpec)> {
        let Some((from_stage, from_port)) = text.split_once('.') else {
            self.err(at, format!("input `{text}`: expected \"stage.port\""));
            return None;
        };
        let Some(src) = names.iter().position(|n| *n == from_stage) else {
            let hint = did_you_mean(from_stage, names.iter().copied())
                .map(|s| format!("did you mean `{s}`? "))
                .unwrap_or_default();
            self.err(
                at,
                format!("input `{text}`: no stage named `{from_stage}`; {hint}stages are {}", names.join(", ")),
            );
            return None;
        };
        let src_kind = &raw[src].kind;
        let Some((port_idx, out_port)) = src_kind.output(from_port) else {
            let known: Vec<&str> = src_kind.outputs.iter().map(|p| p.name).collect();
            let what = if known.is_empty() {
                "it has no outputs".to_string()
            } else {
                format!("its outputs are {}", known.join(", "))
            };
            self.err(
                at,
                format!(
                    "input `{text}`: stage `{from_stage}` (kind {}) has no output `{from_port}`; {what}",
                    src_kind.name
                ),
            );
            return None;
        };
        Some((src, port_idx, out_port))
    }

    /// Resolves every `stage.port` against the stages read, checks message types, and that every
    /// input port of every kind is connected exactly once.
    fn resolve_inputs(&mut self, raw: &[RawStage]) -> Option<Vec<StageDecl>> {
        let names: Vec<&str> = raw.iter().map(|s| s.name.get_ref().as_ref()).collect();
        let mut stages = Vec::new();
        for s in raw {
            let stage = s.name.get_ref().as_ref();
            let mut inputs = Vec::new();
            let mut seen = HashSet::new();
            for inp in &s.inputs {
                let at = inp.from.span().start;
                let text = inp.from.get_ref();
                let Some((src, port_idx, out_port)) = self.source_of(raw, &names, text, at) else { continue };
                let in_port = &s.kind.inputs[inp.port];
                if out_port.msg != in_port.msg {
                    self.err(
                        at,
                        format!(
                            "input `{stage}.{}` takes {} messages, but `{text}` sends {}",
                            in_port.name, in_port.msg.name, out_port.msg.name
                        ),
                    );
                    continue;
                }
                if !seen.insert(inp.port) {
                    self.err(at, format!("input `{stage}.{}` is connected twice", in_port.name));
                    continue;
                }
                inputs.push(InputDecl {
                    port: inp.port,
                    from_stage: src,
                    from_port: port_idx,
                    queue: inp.queue,
                    link_hz: inp.link_hz,
                });
            }
            for (i, p) in s.kind.inputs.iter().enumerate() {
                if !s.inputs.iter().any(|inp| inp.port == i) {
                    self.err(s.name.span().start, format!("stage `{stage}` (kind {}) has input `{}` ({} messages) connected to nothing: add inputs.{} = \"stage.port\"", s.kind.name, p.name, p.msg.name, p.name));
                }
            }
            inputs.sort_by_key(|i| i.port);
            stages.push(StageDecl {
                name: stage.to_string(),
                kind: s.kind,
                params: s.params.clone(),
                inputs,
                restart: s.restart,
                host: s.host,
                here: true,
            });
        }
        self.errors.is_empty().then_some(stages)
    }

    /// Whether the graph is free of cycles (else one is reported).
    fn check_cycles(&mut self, raw: &[RawStage], stages: &[StageDecl]) -> bool {
        // Depth-first search; a back edge closes a cycle, reported at the input that closes it.
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            New,
            Open,
            Done,
        }
        fn visit(
            i: usize,
            stages: &[StageDecl],
            marks: &mut [Mark],
            path: &mut Vec<usize>,
        ) -> Option<(usize, usize, Vec<usize>)> {
            marks[i] = Mark::Open;
            path.push(i);
            for (k, inp) in stages[i].inputs.iter().enumerate() {
                match marks[inp.from_stage] {
                    Mark::Open => {
                        let start = path.iter().position(|&p| p == inp.from_stage).unwrap_or(0);
                        return Some((i, k, path[start..].to_vec()));
                    }
                    Mark::New => {
                        if let Some(c) = visit(inp.from_stage, stages, marks, path) {
                            return Some(c);
                        }
                    }
                    Mark::Done => {}
                }
            }
            path.pop();
            marks[i] = Mark::Done;
            None
        }
        let mut marks = vec![Mark::New; stages.len()];
        for i in 0..stages.len() {
            if marks[i] == Mark::New {
                if let Some((stage, input, cycle)) = visit(i, stages, &mut marks, &mut Vec::new()) {
                    let port = stages[stage].inputs[input].port;
                    let at = raw[stage].inputs.iter().find(|r| r.port == port).map_or(0, |r| r.from.span().start);
                    let mut names: Vec<&str> = cycle.iter().rev().map(|&s| stages[s].name.as_str()).collect();
                    names.push(names[0]);
                    self.err(at, format!("the graph has a cycle: {}", names.join(" → ")));
                    return false;
                }
            }
        }
        true
    }

    /// A message carries the times of at most [`MAX_HOPS`] stages: on a longer path the
    /// latest stages' times would be dropped, and latency under-reported without a word.
    /// So the longest path must fit (an acyclic graph's, reported at its deepest input).
    fn check_depth(&mut self, raw: &[RawStage], stages: &[StageDecl]) {
        // The longest chain of stages ending at each stage, found through its inputs.
        fn chain(i: usize, stages: &[StageDecl], memo: &mut [Option<Vec<usize>>]) -> Vec<usize> {
            if let Some(c) = &memo[i] {
                return c.clone();
            }
            let mut best: Vec<usize> = Vec::new();
            for inp in &stages[i].inputs {
                let c = chain(inp.from_stage, stages, memo);
                if c.len() > best.len() {
                    best = c;
                }
            }
            best.push(i);
            memo[i] = Some(best.clone());
            best
        }
        let mut memo = vec![None; stages.len()];
        let Some(deepest) = (0..stages.len()).map(|i| chain(i, stages, &mut memo)).max_by_key(|c| c.len()) else {
            return;
        };
        // Every stage on the chain but the last sends the message on, adding its hop.
        if deepest.len() - 1 > MAX_HOPS {
            let (last, before) = (deepest[deepest.len() - 1], deepest[deepest.len() - 2]);
            let at = stages[last]
                .inputs
                .iter()
                .find(|inp| inp.from_stage == before)
                .and_then(|inp| raw[last].inputs.iter().find(|r| r.port == inp.port))
                .map_or(0, |r| r.from.span().start);
            let names: Vec<&str> = deepest.iter().map(|&s| stages[s].name.as_str()).collect();
            self.err(at, format!("the graph is {} stages deep ({}): a message carries the times of at most {MAX_HOPS} stages, so latency past them would go uncounted; split the graph or shorten the path", deepest.len(), names.join(" → ")));
        }
    }

    fn table<'v, 'i>(&mut self, value: &'v Val<'i>, what: &str) -> Option<&'v DeTable<'i>> {
        match value.get_ref() {
            DeValue::Table(t) => Some(t),
            other => {
                self.err(value.span().start, format!("{what} is {}: expected a table", other.type_str()));
                None
            }
        }
    }

    /// An integer in `range`, or None and an error at it: "WHAT: expected EXPECTED" for a
    /// number outside it, "WHAT is a TYPE: expected an integer" for anything else. TOML's
    /// `_` between digits is allowed, as TOML allows it.
    fn whole(&mut self, value: &Val, what: &str, range: std::ops::RangeInclusive<u64>, expected: &str) -> Option<u64> {
        match value.get_ref() {
            DeValue::Integer(i) => match i.as_str().replace('_', "").parse::<u64>() {
                Ok(n) if range.contains(&n) => Some(n),
                _ => {
                    self.err(value.span().start, format!("{what}: expected {expected}"));
                    None
                }
            },
            other => {
                self.err(value.span().start, format!("{what} is {}: expected an integer", other.type_str()));
                None
            }
        }
    }

    fn string(&mut self, value: &Val, what: &str) -> Option<String> {
        match value.get_ref() {
            DeValue::String(s) => Some(s.to_string()),
            other => {
                self.err(value.span().start, format!("{what} is {}: expected a string", other.type_str()));
                None
            }
        }
    }
}

/// A TOML number as f64, integers included.
fn number(v: &DeValue) -> Option<f64> {
    match v {
        DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix()).ok().map(|i| i as f64),
        DeValue::Float(f) => f.as_str().replace('_', "").parse().ok(),
        _ => None,
    }
}

fn override_diag(o: &Override, message: String) -> Diagnostic {
    Diagnostic { file: format!("--set {}.{}", o.stage, o.param), line: 1, col: 1, message }
}

fn valid_stage_name(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stage::params::FilePath;
    use crate::stage::ports::{Message, MsgType, PortSpec};
    use crate::stage::spec::{BuildContext, KindSpec, StageKind};
    use crate::stage::StageImpl;

    /// Two message types of the same size: validation tells them apart by type, not size.
    #[repr(C)]
    #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
    struct MsgA(u64);
    impl Message for MsgA {
        const NAME: &'static str = "a";
    }

    #[repr(C)]
    #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
    struct MsgB(u64);
    impl Message for MsgB {
        const NAME: &'static str = "b";
    }

    const A: MsgType = MsgType::of::<MsgA>();
    const B: MsgType = MsgType::of::<MsgB>();

    #[derive(serde::Deserialize, schemars::JsonSchema)]
    #[serde(deny_unknown_fields)]
    struct SrcParams {
        /// frames a second
        #[serde(default = "thirty")]
        rate: f64,
        /// input file
        path: FilePath,
    }

    fn thirty() -> f64 {
        30.0
    }

    #[derive(serde::Deserialize, schemars::JsonSchema)]
    #[serde(deny_unknown_fields)]
    struct NoParams {}

    struct Src;
    impl StageKind for Src {
        const NAME: &'static str = "src";
        const DOC: &'static str = "";
        const INPUTS: &'static [PortSpec] = &[];
        const OUTPUTS: &'static [PortSpec] = &[PortSpec { name: "out", msg: A, viewer: false }];
        type Params = SrcParams;
        fn check(p: &SrcParams) -> Result<(), (&'static str, String)> {
            if p.rate > 0.0 {
                Ok(())
            } else {
                Err(("rate", "expected a positive rate".into()))
            }
        }
        fn build(_: &BuildContext, _: SrcParams) -> Result<StageImpl, crate::error::StageError> {
            Err("not built in these tests".into())
        }
    }

    struct Relay;
    impl StageKind for Relay {
        const NAME: &'static str = "relay";
        const DOC: &'static str = "";
        const INPUTS: &'static [PortSpec] = &[PortSpec { name: "in", msg: A, viewer: false }];
        const OUTPUTS: &'static [PortSpec] = &[PortSpec { name: "out", msg: A, viewer: false }];
        type Params = NoParams;
        fn build(_: &BuildContext, _: NoParams) -> Result<StageImpl, crate::error::StageError> {
            Err("not built in these tests".into())
        }
    }

    struct TakesB;
    impl StageKind for TakesB {
        const NAME: &'static str = "takes_b";
        const DOC: &'static str = "";
        const INPUTS: &'static [PortSpec] = &[PortSpec { name: "in", msg: B, viewer: false }];
        const OUTPUTS: &'static [PortSpec] = &[];
        type Params = NoParams;
        fn build(_: &BuildContext, _: NoParams) -> Result<StageImpl, crate::error::StageError> {
            Err("not built in these tests".into())
        }
    }

    /// A variable-size message (a frame, say) that knows how to cross hosts, and a kind
    /// sending it.
    #[repr(C)]
    #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
    struct MsgV(u64);
    impl Message for MsgV {
        const NAME: &'static str = "v";
        const VARIABLE: bool = true;
        fn link_codec() -> Option<Box<dyn crate::transport::codec::Codec>> {
            struct Same;
            impl crate::transport::codec::Codec for Same {
                fn encode(&mut self, payload: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
                    out.extend_from_slice(payload);
                    Ok(())
                }
                fn decoded_len(&mut self, wire: &[u8]) -> Result<usize, String> {
                    Ok(wire.len())
                }
                fn decode(&mut self, wire: &[u8], payload: &mut [u8]) -> Result<(), String> {
                    payload.copy_from_slice(wire);
                    Ok(())
                }
            }
            Some(Box::new(Same))
        }
    }

    struct SrcV;
    impl StageKind for SrcV {
        const NAME: &'static str = "src_v";
        const DOC: &'static str = "";
        const INPUTS: &'static [PortSpec] = &[];
        const OUTPUTS: &'static [PortSpec] = &[PortSpec { name: "out", msg: MsgType::of::<MsgV>(), viewer: false }];
        type Params = NoParams;
        fn build(_: &BuildContext, _: NoParams) -> Result<StageImpl, crate::error::StageError> {
            Err("not built in these tests".into())
        }
    }

    struct TakesV;
    impl StageKind for TakesV {
        const NAME: &'static str = "takes_v";
        const DOC: &'static str = "";
        const INPUTS: &'static [PortSpec] = &[PortSpec { name: "in", msg: MsgType::of::<MsgV>(), viewer: false }];
        const OUTPUTS: &'static [PortSpec] = &[];
        type Params = NoParams;
        fn build(_: &BuildContext, _: NoParams) -> Result<StageImpl, crate::error::StageError> {
            Err("not built in these tests".into())
        }
    }

    fn registry() -> Registry {
        Registry::new(vec![
            KindSpec::of::<Src>(),
            KindSpec::of::<Relay>(),
            KindSpec::of::<TakesB>(),
            KindSpec::of::<SrcV>(),
            KindSpec::of::<TakesV>(),
        ])
    }

    const HOSTS: &str = "[hosts.a]\nlisten = [\"tcp/127.0.0.1:7447\"]\n[hosts.b]\nconnect = [\"tcp/127.0.0.1:7447\"]\n";

    /// A graph over hosts a and b: s on a, r on b, t on a by default. Each host's part keeps
    /// every stage in its place; a's runs s and t, and its link reads s.out for b (keeping
    /// every message, as r does); b's runs r, and its link publishes s.out there, where only
    /// r is its consumer.
    #[test]
    fn a_graph_over_hosts_parts_into_what_each_runs() {
        let g = check(&format!("{HOSTS}[stages.s]\nkind = \"src\"\npath = \"in.bin\"\nhost = \"a\"\n[stages.r]\nkind = \"relay\"\ninputs.in = \"s.out\"\nhost = \"b\"\n[stages.t]\nkind = \"relay\"\ninputs.in = \"s.out\"\n")).unwrap();
        assert_eq!(
            g.hosts
                .iter()
                .map(|h| (h.name.as_str(), h.listen.len(), h.connect.len(), h.rt_priority))
                .collect::<Vec<_>>(),
            [("a", 1, 0, 10), ("b", 0, 1, 10)]
        );
        assert_eq!(g.stages.iter().map(|s| s.host).collect::<Vec<_>>(), [0, 1, 0]);
        assert_eq!(g.reading_hosts(0, 0), ["b"]);
        let a = g.part("a").unwrap();
        let link = a.link_index().expect("a sends s.out");
        assert_eq!(a.stages.len(), 4);
        assert_eq!((0..4).filter(|&k| a.runs(k)).map(|k| a.stages[k].name.as_str()).collect::<Vec<_>>(), ["s", "t"]);
        assert_eq!(
            a.stages[link].inputs.iter().map(|i| (i.from_stage, i.queue.policy)).collect::<Vec<_>>(),
            [(0, QueuePolicy::All)]
        );
        assert_eq!(a.consumers(0, 0).iter().map(|c| c.stage).collect::<Vec<_>>(), [2, link]);
        assert!(crate::graph::plan::ingress(&a, 0).is_empty());
        let b = g.part("b").unwrap();
        assert_eq!(
            (0..b.stages.len()).filter(|&k| b.runs(k)).map(|k| b.stages[k].name.as_str()).collect::<Vec<_>>(),
            ["r"]
        );
        assert_eq!(b.consumers(0, 0).iter().map(|c| c.stage).collect::<Vec<_>>(), [1]);
        assert_eq!(crate::graph::plan::ingress(&b, 1), [crate::graph::plan::Ingress { stage: 0, port: 0 }]);
        assert!(g.part("c").err().expect("no host c").message.contains("no host `c`: hosts are a, b"));
    }

    /// A host that is not declared, an endpoint that is not one, a priority that is not one,
    /// and a variable-size message read across hosts without `link_hz` are each refused,
    /// saying what to write.
    #[test]
    fn what_crosses_hosts_is_checked() {
        let e = error("[hosts.a]\nrt_priority = 100\n[stages.s]\nkind = \"src\"\npath = \"x\"\n");
        assert!(
            e.starts_with(
                "2:15: hosts.a.rt_priority: expected a real-time priority from 1 to 99, or 0 for normal priority"
            ),
            "{e}"
        );
        let g = check("[hosts.a]\nrt_priority = 0\n[stages.s]\nkind = \"src\"\npath = \"x\"\n").unwrap();
        assert_eq!(g.hosts[0].rt_priority, 0);
        let e = error(&format!("{HOSTS}[stages.s]\nkind = \"src\"\npath = \"x\"\nhost = \"bb\"\n"));
        assert!(e.starts_with("8:8: s.host is `bb`: did you mean `b`? hosts are a, b"), "{e}");
        let e = error("[hosts.a]\nlisten = [\"7447\"]\n[stages.s]\nkind = \"src\"\npath = \"x\"\n");
        assert!(e.contains("`7447` is not an endpoint: expected PROTOCOL/ADDRESS"), "{e}");
        let e = error("[stages.s]\nkind = \"src\"\npath = \"x\"\nhost = \"a\"\n");
        assert!(e.contains("s.host is `a`: the graph declares no [hosts.NAME]"), "{e}");
        let frames =
            format!("{HOSTS}[stages.v]\nkind = \"src_v\"\n[stages.w]\nkind = \"takes_v\"\nhost = \"b\"\ninputs.in = ");
        // At the input, line 10, where the `from` is.
        let e = error(&format!("{frames}\"v.out\"\n"));
        assert!(
            e.starts_with("10:13: ")
                && e.contains("input `w.in` reads `v.out` from another host: v messages cross hosts only when asked")
                && e.contains("add link_hz = 2"),
            "{e}"
        );
        let g = check(&format!("{frames}{{ from = \"v.out\", link_hz = 2.0 }}\n")).unwrap();
        let a = g.part("a").unwrap();
        assert_eq!(a.stages[a.link_index().unwrap()].inputs[0].link_hz, Some(2.0));
    }

    fn src(g: &Graph) -> SrcParams {
        g.stages[0].params.decode().unwrap()
    }

    fn check(text: &str) -> Result<Graph, Vec<Diagnostic>> {
        validate(Path::new("dir/g.toml"), text, &registry(), &[])
    }

    /// The one error a graph has, as `line:col: message`.
    fn error(text: &str) -> String {
        let errors = check(text).err().expect("the graph should be refused");
        assert_eq!(errors.len(), 1, "{errors:?}");
        let e = &errors[0];
        assert_eq!(e.file, "dir/g.toml");
        format!("{}:{}: {}", e.line, e.col, e.message)
    }

    const GOOD: &str =
        "[stages.s]\nkind = \"src\"\npath = \"in.bin\"\n\n[stages.r]\nkind = \"relay\"\ninputs.in = \"s.out\"\n";

    #[test]
    fn a_good_graph_resolves_inputs_defaults_and_paths() {
        let g = check(GOOD).unwrap();
        assert_eq!(g.stages.len(), 2);
        assert_eq!(src(&g).rate, 30.0);
        assert_eq!(src(&g).path.as_path(), Path::new("dir/in.bin"));
        assert_eq!(g.stages[1].inputs[0].from_stage, 0);
        assert_eq!(g.topological_order(), vec![0, 1]);
    }

    /// The watchdog is on at 3 s unless the graph says otherwise; a negative time is named.
    #[test]
    fn the_watchdog_is_a_graph_setting() {
        assert_eq!(check(GOOD).unwrap().watchdog_s, crate::graph::DEFAULT_WATCHDOG_S);
        let off = format!("[graph]\nwatchdog_s = 0\n{GOOD}");
        assert_eq!(check(&off).unwrap().watchdog_s, 0.0);
        assert_eq!(check(GOOD).unwrap().sync_s, crate::os::durable::DEFAULT_SYNC_S);
        assert_eq!(check(&format!("[graph]\nsync_s = 0.25\n{GOOD}")).unwrap().sync_s, 0.25);
        let e = error(&format!("[graph]\nsync_s = 0\n{GOOD}"));
        assert!(e.starts_with("2:10: graph.sync_s: expected a number of seconds, 0.01 to 3600"), "{e}");
        let e = error(&format!("[graph]\nwatchdog_s = -1.5\n{GOOD}"));
        assert!(e.starts_with("2:14: graph.watchdog_s: expected a number of seconds"), "{e}");
    }

    #[test]
    fn syntax_errors_point_at_the_line() {
        let e = error("[stages.s]\nkind = \"src\"\npath = \n");
        assert!(e.starts_with("3:") && e.contains("TOML syntax"), "{e}");
    }

    #[test]
    fn unknown_kind_is_named_with_a_suggestion() {
        let e = error("[stages.s]\nkind = \"srcc\"\n");
        assert!(e.starts_with("2:8: unknown stage kind `srcc`: did you mean `src`?"), "{e}");
    }

    #[test]
    fn unknown_and_mistyped_parameters() {
        let e = error("[stages.s]\nkind = \"src\"\npath = \"x\"\nrat = 3.0\n");
        assert!(e.starts_with("4:1: unknown parameter `rat`") && e.contains("did you mean `rate`"), "{e}");
        let e = error("[stages.s]\nkind = \"src\"\npath = \"x\"\nrate = \"fast\"\n");
        assert!(
            e.starts_with("4:8: s.rate: invalid type: string \"fast\", expected a number (frames a second)"),
            "{e}"
        );
    }

    /// serde stops at the first fault; check reports every one, each where it is written,
    /// and a required parameter with a wrong value is not reported missing as well.
    #[test]
    fn every_parameter_fault_is_reported_once() {
        let errors = check("[stages.s]\nkind = \"src\"\nrat = 1\npath = 3\n").err().unwrap();
        let lines: Vec<String> = errors.iter().map(|e| format!("{}:{}: {}", e.line, e.col, e.message)).collect();
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert!(lines[0].starts_with("3:1: unknown parameter `rat`"), "{lines:?}");
        assert!(lines[1].starts_with("4:8: s.path: invalid type: integer `3`, expected"), "{lines:?}");
    }

    /// A path in the file is relative to the file's folder; one given with --set is relative to
    /// where the user stands; an empty one is no path, so a required one is then missing.
    #[test]
    fn paths_resolve_where_they_were_written() {
        let set = |t: &str| Override::parse(t).unwrap();
        let g = validate(Path::new("dir/g.toml"), GOOD, &registry(), &[set("s.path=here/in.bin")]).unwrap();
        assert_eq!(src(&g).path.as_path(), Path::new("here/in.bin"));
        let e = error("[stages.s]\nkind = \"src\"\npath = \"\"\n");
        assert!(e.contains("missing parameter `path`"), "{e}");
    }

    #[test]
    fn missing_parameter_names_it() {
        let e = error("[stages.s]\nkind = \"src\"\n");
        assert!(e.starts_with("1:9:") && e.contains("missing parameter `path`"), "{e}");
    }

    #[test]
    fn a_kinds_own_check_points_at_the_value() {
        let bad = GOOD.replace("path = \"in.bin\"", "path = \"in.bin\"\nrate = -1.0");
        assert!(error(&bad).starts_with("4:8: s.rate: expected a positive rate"), "{}", error(&bad));
        let Err(by_override) =
            validate(Path::new("dir/graph.toml"), GOOD, &registry(), &[Override::parse("s.rate=0.0").unwrap()])
        else {
            panic!("rate 0 passed")
        };
        assert!(by_override[0].to_string().contains("s.rate: expected a positive rate"), "{}", by_override[0]);
    }

    #[test]
    fn inputs_must_name_a_stage_and_a_port() {
        let bad_stage = GOOD.replace("\"s.out\"", "\"t.out\"");
        assert!(error(&bad_stage).starts_with("7:13: input `t.out`: no stage named `t`"), "{}", error(&bad_stage));
        let bad_port = GOOD.replace("\"s.out\"", "\"s.frames\"");
        assert!(error(&bad_port).contains("has no output `frames`; its outputs are out"), "{}", error(&bad_port));
        // A misnamed input is two mistakes: the name, and the real input left unconnected.
        let errors = check(&GOOD.replace("inputs.in", "inputs.frames")).err().unwrap();
        assert_eq!(
            errors[0].to_string(),
            "dir/g.toml:7:8: stage `r` (kind relay) has no input `frames`: its inputs are in"
        );
        assert!(errors[1].message.contains("input `in` (a messages) connected to nothing"));
    }

    #[test]
    fn message_types_must_agree() {
        let e =
            error("[stages.s]\nkind = \"src\"\npath = \"x\"\n[stages.b]\nkind = \"takes_b\"\ninputs.in = \"s.out\"\n");
        assert!(e.starts_with("6:13: input `b.in` takes b messages, but `s.out` sends a"), "{e}");
    }

    /// A message type is its Rust type: one of the same name and size is another type.
    #[test]
    fn message_types_are_told_apart_by_type() {
        #[repr(C)]
        #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
        struct LooksLikeA(u64);
        impl Message for LooksLikeA {
            const NAME: &'static str = "a";
        }
        assert_eq!(A, MsgType::of::<MsgA>());
        assert!(MsgType::of::<LooksLikeA>() != A);
    }

    #[test]
    fn unconnected_inputs_are_refused() {
        let e = error("[stages.r]\nkind = \"relay\"\n");
        assert!(e.contains("has input `in` (a messages) connected to nothing"), "{e}");
    }

    #[test]
    fn cycles_are_refused_where_they_close() {
        let e = error("[stages.a]\nkind = \"relay\"\ninputs.in = \"b.out\"\n[stages.b]\nkind = \"relay\"\ninputs.in = \"a.out\"\n");
        assert!(e.contains("the graph has a cycle") && e.contains("a → b → a") || e.contains("b → a → b"), "{e}");
    }

    /// A chain one stage longer than a message's hops can time is refused, at its last input;
    /// the longest that fits passes.
    #[test]
    fn paths_longer_than_a_message_can_time_are_refused() {
        let chain = |relays: usize| {
            let mut text = String::from("[stages.s]\nkind = \"src\"\npath = \"in.bin\"\n");
            for k in 0..relays {
                let from = if k == 0 { "s".to_string() } else { format!("r{}", k - 1) };
                text += &format!("[stages.r{k}]\nkind = \"relay\"\ninputs.in = \"{from}.out\"\n");
            }
            text
        };
        // The source and MAX_HOPS - 1 relays send; the last relay's messages carry MAX_HOPS + 1.
        assert!(check(&chain(MAX_HOPS)).is_ok(), "{:?}", check(&chain(MAX_HOPS)).err());
        let e = error(&chain(MAX_HOPS + 1));
        assert!(
            e.contains(&format!("the graph is {} stages deep (s → r0", MAX_HOPS + 2))
                && e.contains(&format!("at most {MAX_HOPS} stages")),
            "{e}"
        );
        assert!(e.starts_with(&format!("{}:", 3 * (MAX_HOPS + 1) + 3)), "reported at the last relay's input: {e}");
    }

    #[test]
    fn queue_policies_and_restart() {
        let g = check(&GOOD.replace("inputs.in = \"s.out\"", "inputs.in = { from = \"s.out\", queue = \"latest\", depth = 2 }\nrestart = \"on-failure\"\nmax_restarts = 5")).unwrap();
        assert_eq!(g.stages[1].inputs[0].queue, Queue { policy: QueuePolicy::Latest, depth: 2 });
        assert_eq!(g.stages[1].restart, Restart { mode: RestartMode::OnFailure, max_restarts: 5 });
        let e = error(&GOOD.replace("inputs.in = \"s.out\"", "inputs.in = { from = \"s.out\", queue = \"newest\" }"));
        assert!(e.contains("queue policy `newest`"), "{e}");
    }

    #[test]
    fn overrides_replace_parameters_and_are_checked() {
        let set = |t: &str| Override::parse(t).unwrap();
        let g = validate(Path::new("g.toml"), GOOD, &registry(), &[set("s.rate=12.5")]).unwrap();
        assert_eq!(src(&g).rate, 12.5);
        let errors = validate(Path::new("g.toml"), GOOD, &registry(), &[set("s.rte=1")]).err().unwrap();
        assert!(
            errors[0]
                .to_string()
                .starts_with("--set s.rte:1:1: unknown parameter `rte` for stage `s` (kind src): did you mean `rate`?"),
            "{}",
            errors[0]
        );
        let errors = validate(Path::new("g.toml"), GOOD, &registry(), &[set("x.rate=1")]).err().unwrap();
        assert!(errors[0].message.contains("no stage named `x`"));
    }
}
