//! The zenoh session of a host: its endpoints from `[hosts.NAME]`, peer to peer.

use std::time::Duration;

use zenoh::Wait;

use crate::graph::plan::Crossing;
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
/// authority, and zenoh's access control lets each other host (known by its certificate's
/// common name) do exactly what the graph's `crossings` give it ([`access_control`]): a peer
/// without a certificate of the authority cannot connect, and one whose certificate names
/// no host that shares a port with this one is given nothing and can put nothing here.
pub fn open(host: &HostDecl, crossings: &[Crossing]) -> Result<zenoh::Session, String> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config
            .insert_json5(key, &value)
            .map_err(|e| format!("host `{}`: zenoh setting {key} = {value}: {e}", host.name))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    if let Some(tls) = &host.tls {
        let path = |p: &std::path::Path| serde_json::to_string(&p.display().to_string()).expect("a string");
        for (key, file) in [
            ("root_ca_certificate", &tls.ca),
            ("listen_certificate", &tls.cert),
            ("listen_private_key", &tls.key),
            ("connect_certificate", &tls.cert),
            ("connect_private_key", &tls.key),
        ] {
            set(&mut config, &format!("transport/link/tls/{key}"), path(file))?;
        }
        set(&mut config, "transport/link/tls/enable_mtls", "true".into())?;
        // Hosts are reached by address, which a certificate naming a host does not carry;
        // the authority's signature and the name the access control reads stand for it.
        set(&mut config, "transport/link/tls/verify_name_on_connect", "false".into())?;
        set(&mut config, "access_control", access_control(&host.name, crossings))?;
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
    set(
        &mut config,
        "connect/retry",
        "{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }".into(),
    )?;
    zenoh::open(config).wait().map_err(|e| {
        format!(
            "host `{}`: cannot open its zenoh session (listen {:?}, connect {:?}): {e}",
            host.name, host.listen, host.connect
        )
    })
}

/// What each other host may do with this one, from the ports that cross between them, and
/// nothing for anyone else (zenoh's default is then to deny). For a port this host produces
/// and host H reads, H may ask for it on its own question key only (so it acknowledges only
/// for itself, [`crate::graph::keys::question_key`]) and is answered there; for a port H produces and this
/// host reads, H offers it and answers this host's questions, and nobody else may.
fn access_control(here: &str, crossings: &[Crossing]) -> String {
    // Only the hosts this one shares a port with: a crossing between two others gives neither
    // anything here.
    let mut others: Vec<&str> = crossings
        .iter()
        .filter(|c| c.from == here || c.to == here)
        .flat_map(|c| [c.from.as_str(), c.to.as_str()])
        .filter(|h| *h != here)
        .collect();
    others.sort();
    others.dedup();
    let (mut rules, mut subjects, mut policies) = (Vec::new(), Vec::new(), Vec::new());
    for other in others {
        let sent: Vec<&Crossing> = crossings.iter().filter(|c| c.from == here && c.to == other).collect();
        let got: Vec<&Crossing> = crossings.iter().filter(|c| c.from == other && c.to == here).collect();
        let mut rule = |what: &str, messages: &[&str], flow: &str, keys: Vec<String>| {
            if !keys.is_empty() {
                let id = format!("{other}:{what}");
                rules.push(serde_json::json!({ "id": id, "messages": messages, "flows": [flow], "permission": "allow", "key_exprs": keys }));
                id
            } else {
                String::new()
            }
        };
        let ids = [
            rule(
                "asks",
                &["query"],
                "ingress",
                sent.iter().map(|c| crate::graph::keys::question_key(&c.key, other)).collect(),
            ),
            rule(
                "is-answered",
                &["reply"],
                "egress",
                sent.iter().map(|c| crate::graph::keys::question_key(&c.key, other)).collect(),
            ),
            rule(
                "is-offered",
                &["declare_queryable"],
                "egress",
                sent.iter().map(|c| crate::graph::keys::questions_of(&c.key)).collect(),
            ),
            rule(
                "is-asked",
                &["query"],
                "egress",
                got.iter().map(|c| crate::graph::keys::question_key(&c.key, here)).collect(),
            ),
            rule(
                "answers",
                &["reply"],
                "ingress",
                got.iter().map(|c| crate::graph::keys::question_key(&c.key, here)).collect(),
            ),
            rule(
                "offers",
                &["declare_queryable"],
                "ingress",
                got.iter().map(|c| crate::graph::keys::questions_of(&c.key)).collect(),
            ),
        ];
        subjects.push(serde_json::json!({ "id": other, "cert_common_names": [other] }));
        policies.push(serde_json::json!({ "rules": ids.iter().filter(|i| !i.is_empty()).collect::<Vec<_>>(), "subjects": [other] }));
    }
    serde_json::json!({ "enabled": true, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies }).to_string()
}

fn json(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).expect("strings")
}

/// The answer timeout of a question: long enough for the longest hold and a slow link.
pub const ASK_TIMEOUT: Duration = Duration::from_secs(3);

#[cfg(test)]
mod tests {
    use super::*;

    fn crossing(key: &str, from: &str, to: &str) -> Crossing {
        Crossing { key: key.into(), from: from.into(), to: to.into() }
    }

    /// Two posts each send their poses to the ground. A post's list names the ground only
    /// (the other post shares nothing with it), and lets it ask on its own name only; the
    /// ground's list lets each post offer and answer its own port, not the other's.
    #[test]
    fn each_host_may_do_what_its_crossings_give_it_and_no_more() {
        let crossings = [
            crossing("posewatch/g/pose-a/poses", "post-a", "ground"),
            crossing("posewatch/g/pose-b/poses", "post-b", "ground"),
        ];
        let of = |host: &str| -> serde_json::Value { serde_json::from_str(&access_control(host, &crossings)).unwrap() };
        let rule = |acl: &serde_json::Value, id: &str| {
            acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| r["id"] == id)
                .map(|r| (r["flows"][0].clone(), r["key_exprs"].clone()))
        };
        let a = of("post-a");
        assert_eq!(a["default_permission"], "deny");
        assert_eq!(a["subjects"], serde_json::json!([{ "id": "ground", "cert_common_names": ["ground"] }]));
        assert_eq!(
            rule(&a, "ground:asks"),
            Some((serde_json::json!("ingress"), serde_json::json!(["posewatch/g/pose-a/poses/log/ground"])))
        );
        assert_eq!(rule(&a, "ground:answers"), None, "the ground produces nothing post-a reads");
        let g = of("ground");
        assert_eq!(
            rule(&g, "post-a:answers"),
            Some((serde_json::json!("ingress"), serde_json::json!(["posewatch/g/pose-a/poses/log/ground"])))
        );
        assert_eq!(
            rule(&g, "post-b:offers"),
            Some((serde_json::json!("ingress"), serde_json::json!(["posewatch/g/pose-b/poses/log/*"])))
        );
        assert_eq!(rule(&g, "post-a:asks"), None, "post-a reads nothing of the ground's");
        let policies = g["policies"].as_array().unwrap();
        assert_eq!(policies.len(), 2);
        assert!(
            policies.iter().all(|p| p["rules"]
                .as_array()
                .unwrap()
                .iter()
                .all(|r| r.as_str().unwrap().starts_with(&format!("{}:", p["subjects"][0].as_str().unwrap())))),
            "{policies:?}"
        );
    }
}
