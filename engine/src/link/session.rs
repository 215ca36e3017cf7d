//! The zenoh session of a host: its endpoints from `[hosts.NAME]`, peer to peer.

use std::time::Duration;

use zenoh::Wait;

use crate::graph::HostDecl;

/// The other side is taken as down once nothing has come from it for this long: twice the
/// longest an answer is held, and more.
pub const SILENT: Duration = Duration::from_millis(1500);

/// Opens the host's session. With endpoints given, scouting is off, so that two graphs on
/// one network (or two tests on one machine) never find each other; with none, hosts find
/// each other by multicast scouting. Connecting is retried in the background: a host may
/// start before the one it connects to, and a link that drops is connected again.
///
/// With `tls`, every link is TLS with mutual authentication against the graph's certificate
/// authority, and zenoh's access control lets through only the peers whose certificate
/// names one of the graph's `others` hosts, and only on the graph's own keys
/// (`posewatch/GRAPH/**`): a peer without a certificate of the authority cannot connect,
/// and one with a certificate of another name is given nothing and can put nothing here.
pub fn open(host: &HostDecl, graph: &str, others: &[&str]) -> Result<zenoh::Session, String> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| config.insert_json5(key, &value).map_err(|e| format!("host `{}`: zenoh setting {key} = {value}: {e}", host.name));
    set(&mut config, "mode", "\"peer\"".into())?;
    if let Some(tls) = &host.tls {
        let path = |p: &std::path::Path| serde_json::to_string(&p.display().to_string()).expect("a string");
        for (key, file) in [("root_ca_certificate", &tls.ca), ("listen_certificate", &tls.cert), ("listen_private_key", &tls.key), ("connect_certificate", &tls.cert), ("connect_private_key", &tls.key)] {
            set(&mut config, &format!("transport/link/tls/{key}"), path(file))?;
        }
        set(&mut config, "transport/link/tls/enable_mtls", "true".into())?;
        // Hosts are reached by address, which a certificate naming a host does not carry;
        // the authority's signature and the name the access control reads stand for it.
        set(&mut config, "transport/link/tls/verify_name_on_connect", "false".into())?;
        set(&mut config, "access_control", access_control(graph, others))?;
    }
    if !host.listen.is_empty() {
        set(&mut config, "listen/endpoints", json(&host.listen))?;
    }
    if !host.connect.is_empty() {
        set(&mut config, "connect/endpoints", json(&host.connect))?;
    }
    if !host.listen.is_empty() || !host.connect.is_empty() {
        // Exactly the links the graph names: no scouting, and no gossip that would have a
        // peer connect straight to an address it heard of, past the one it was given.
        set(&mut config, "scouting/multicast/enabled", "false".into())?;
        set(&mut config, "scouting/gossip/enabled", "false".into())?;
    }
    // A peer's connecting goes on in the background, never waiting at start-up for the other
    // host, and starts again when a link drops; a second apart at most.
    set(&mut config, "connect/exit_on_failure", "false".into())?;
    set(&mut config, "connect/retry", "{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }".into())?;
    zenoh::open(config).wait().map_err(|e| format!("host `{}`: cannot open its zenoh session (listen {:?}, connect {:?}): {e}", host.name, host.listen, host.connect))
}

/// A host's certificate must name the host (the other hosts' access control knows it by
/// that name) and be issued by the graph's authority (or no host would take it).
pub fn check_certificate(ca: &std::path::Path, cert: &std::path::Path, host: &str) -> Result<(), String> {
    let pem = |p: &std::path::Path| -> Result<x509_parser::pem::Pem, String> {
        let bytes = std::fs::read(p).map_err(|e| format!("{}: {e}", p.display()))?;
        x509_parser::pem::parse_x509_pem(&bytes).map(|(_, pem)| pem).map_err(|e| format!("{}: not a PEM certificate: {e}", p.display()))
    };
    let (ca_pem, cert_pem) = (pem(ca)?, pem(cert)?);
    let not_x509 = |p: &std::path::Path, e: x509_parser::nom::Err<x509_parser::error::X509Error>| format!("{}: not an X.509 certificate: {e}", p.display());
    let authority = ca_pem.parse_x509().map_err(|e| not_x509(ca, e))?;
    let c = cert_pem.parse_x509().map_err(|e| not_x509(cert, e))?;
    let name = c.subject().iter_common_name().next().and_then(|cn| cn.as_str().ok()).unwrap_or("");
    if name != host {
        return Err(format!("{}: the certificate names `{name}`, but it is host `{host}`'s: make it with the common name {host} (CN={host})", cert.display()));
    }
    if c.issuer().as_raw() != authority.subject().as_raw() {
        return Err(format!("{}: issued by {}, not by the authority {} ({}): sign it with that authority's key", cert.display(), c.issuer(), authority.subject(), ca.display()));
    }
    Ok(())
}

/// Every message on the graph's keys, both ways, for the other hosts' certificates; nothing
/// for anyone else (zenoh's default is then to deny).
fn access_control(graph: &str, others: &[&str]) -> String {
    let keys = format!("{}/**", super::graph_key(graph));
    serde_json::json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": [{
            "id": "graph",
            "messages": ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
            "flows": ["egress", "ingress"],
            "permission": "allow",
            "key_exprs": [keys],
        }],
        "subjects": [{ "id": "hosts", "cert_common_names": others }],
        "policies": [{ "rules": ["graph"], "subjects": ["hosts"] }],
    })
    .to_string()
}

fn json(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).expect("strings")
}

/// The answer timeout of a question: long enough for the longest hold and a slow link.
pub const ASK_TIMEOUT: Duration = Duration::from_secs(3);
