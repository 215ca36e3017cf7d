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
pub fn open(host: &HostDecl) -> Result<zenoh::Session, String> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| config.insert_json5(key, &value).map_err(|e| format!("host `{}`: zenoh setting {key} = {value}: {e}", host.name));
    set(&mut config, "mode", "\"peer\"".into())?;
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

fn json(endpoints: &[String]) -> String {
    serde_json::to_string(endpoints).expect("strings")
}

/// The answer timeout of a question: long enough for the longest hold and a slow link.
pub const ASK_TIMEOUT: Duration = Duration::from_secs(3);
