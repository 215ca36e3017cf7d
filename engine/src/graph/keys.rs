//! zenoh's keys for a graph's ports and for the questions hosts ask about them.

/// A key of zenoh's for a port of the graph: `posewatch/GRAPH/STAGE/PORT`. The graph's name
/// keeps two graphs on one network apart; characters zenoh reserves become `_`.
pub fn key(graph: &str, stage: &str, port: &str) -> String {
    format!("{}/{}/{}", graph_key(graph), clean(stage), clean(port))
}

/// The key every port of the graph is under: `posewatch/GRAPH`.
pub fn graph_key(graph: &str) -> String {
    format!("posewatch/{}", clean(graph))
}

/// The key host `host` asks on for a port's records: `KEY/log/HOST`. The asker is in the key,
/// not in the question's parameters, so that each host's access control can let another
/// host ask, and acknowledge, only for itself.
pub fn question_key(port_key: &str, host: &str) -> String {
    format!("{port_key}/log/{}", clean(host))
}

/// Every host's questions for a port: what its producer's host answers on.
pub fn questions_of(port_key: &str) -> String {
    format!("{port_key}/log/*")
}

/// Whether a question on key `asked` comes from host `host` (see [`question_key`]).
pub fn asked_by(asked: &str, host: &str) -> bool {
    asked.rsplit_once('/').is_some_and(|(_, last)| last == clean(host))
}

fn clean(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect()
}
