//! The host's link in a build without the `zenoh` feature: a one-machine posewatch. A graph
//! of one host runs as ever; one host's part of a graph of several is refused before any
//! stage starts, since nothing could carry its ports to the others.

use std::time::Duration;

use crate::graph::Graph;
use crate::observe::health::LinkReport;

/// No link can be made, so no value of this type exists; its methods are never called.
pub enum HostLink {}

impl HostLink {
    pub fn start(
        part: &Graph,
        _config: &iceoryx2::config::Config,
        _grace: Duration,
    ) -> Result<Option<HostLink>, String> {
        let (Some(here), Some(_)) = (part.part_of, part.link_index()) else { return Ok(None) };
        Err(format!(
            "host `{}`: this posewatch was built without the `zenoh` feature (--no-default-features), so it cannot link to the graph's other hosts; build it with the default features to run a graph over several machines",
            part.hosts[here].name
        ))
    }

    pub fn start_ingress(&mut self, _part: &Graph) -> Result<(), String> {
        match *self {}
    }

    pub fn stop(&self) {
        match *self {}
    }

    pub fn ingress_done(&self) -> bool {
        match *self {}
    }

    pub fn finished(&self) -> bool {
        match *self {}
    }

    pub fn reports(&self) -> Vec<LinkReport> {
        match *self {}
    }

    pub fn end(self) -> (Vec<LinkReport>, Option<String>) {
        match self {}
    }
}
