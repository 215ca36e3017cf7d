//! The channels a graph's ports become in shared memory: one per queue policy among a port's
//! consumers, with their names, their readers and the room each message needs. The
//! supervisor opens them; a host's link opens the same ones in the place of remote stages.

use crate::graph::{Consumer, Graph};
use crate::stage::StageImpl;
use crate::transport::ipc::{bell_name, channel_name, ChannelSpec};
use crate::transport::queue::QueuePolicy;

/// The most a message on `port` of a stage of variable-size output takes, as the stage says.
pub fn capacity_of(imp: &StageImpl, port: usize) -> usize {
    match imp {
        StageImpl::Source(s) => s.capacity(port),
        StageImpl::Worker(w) => w.capacity(port),
    }
}

/// The channels of an output port: one per queue policy among its consumers (see
/// [`crate::transport::ipc::Out`]), the first for the policy its first consumer reads with; a port nobody
/// reads has one all the same, with nobody on it.
pub fn channel_specs(graph: &Graph, stage: usize, port: usize) -> Vec<ChannelSpec> {
    let base = channel_name(&graph.stages[stage].name, graph.stages[stage].kind.outputs[port].name);
    let consumers = graph.consumers(stage, port);
    let mut policies: Vec<QueuePolicy> = Vec::new();
    for c in &consumers {
        if !policies.contains(&c.queue.policy) {
            policies.push(c.queue.policy);
        }
    }
    if policies.is_empty() {
        return vec![ChannelSpec::new(base, QueuePolicy::Latest, &[])];
    }
    let mixed = policies.len() > 1;
    policies
        .into_iter()
        .map(|policy| {
            let readers: Vec<(usize, String)> =
                readers(&consumers, policy).map(|c| (c.queue.depth, bell_name(&graph.stages[c.stage].name))).collect();
            let service = if mixed { format!("{base}/{}", policy.name()) } else { base.clone() };
            ChannelSpec::new(service, policy, &readers)
        })
        .collect()
}

/// The channel an input reads, its producer's channel for the input's queue policy, and the
/// input's place among that channel's readers.
pub fn input_spec(graph: &Graph, stage: usize, input: usize) -> (ChannelSpec, usize) {
    let decl = &graph.stages[stage].inputs[input];
    let specs = channel_specs(graph, decl.from_stage, decl.from_port);
    let spec =
        specs.into_iter().find(|s| s.policy == decl.queue.policy).expect("every consumer's policy has its channel");
    let reader = readers(&graph.consumers(decl.from_stage, decl.from_port), decl.queue.policy)
        .position(|c| c.stage == stage && c.port == decl.port)
        .expect("an input is among its producer's consumers");
    (spec, reader)
}

/// The readers of one channel, in the order that numbers them: a port's consumers that read
/// it with `policy`.
fn readers(consumers: &[Consumer], policy: QueuePolicy) -> impl Iterator<Item = &Consumer> {
    consumers.iter().filter(move |c| c.queue.policy == policy)
}
