//! A host's link as its supervisor runs it: the session, and the two threads.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::egress::Egress;
use super::ingress::Ingress;
use super::{LinkReport, Reports};
use crate::graph::Graph;

pub struct HostLink {
    session: zenoh::Session,
    config: iceoryx2::config::Config,
    reports: Reports,
    stop: Arc<AtomicBool>,
    egress: Option<JoinHandle<Result<(), String>>>,
    ingress: Option<JoinHandle<Result<(), String>>>,
    /// What ended it, if a thread failed.
    failure: Option<String>,
}

impl HostLink {
    /// The session and the egress, before any stage starts (producers wait for every
    /// consumer of their ports, the egress among them). `None` if nothing crosses.
    pub fn start(part: &Graph, config: &iceoryx2::config::Config, grace: Duration) -> Result<Option<HostLink>, String> {
        let (Some(here), Some(_)) = (part.part_of, part.link_index()) else { return Ok(None) };
        let session = super::session::open(&part.hosts[here])?;
        let reports: Reports = Default::default();
        let stop = Arc::new(AtomicBool::new(false));
        let run = crate::clock::monotonic_ns() ^ ((std::process::id() as u64) << 32);
        let egress = {
            let (part, session, config, reports) = (part.clone(), session.clone(), config.clone(), reports.clone());
            // iceoryx2's ports stay on the thread that made them: it opens them, says so, runs.
            spawn_opened("link-egress", move || Egress::open(&part, &session, &config, &reports, run), move |e| e.run(grace))?
        };
        Ok(Some(HostLink { session, config: config.clone(), reports, stop, egress, ingress: None, failure: None }))
    }

    /// The ingress, once every stage of this host is up: its ports' consumers are there.
    pub fn start_ingress(&mut self, part: &Graph) -> Result<(), String> {
        let (part, session, config, reports, stop) = (part.clone(), self.session.clone(), self.config.clone(), self.reports.clone(), self.stop.clone());
        self.ingress = spawn_opened("link-ingress", move || Ingress::open(&part, &session, &config, &reports, stop), |i| i.run())?;
        Ok(())
    }

    /// A stop request (Ctrl-C): the ports that come from other hosts end here.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether the ports from other hosts have all ended (their stand-ins are gone).
    pub fn ingress_done(&self) -> bool {
        self.ingress.as_ref().is_none_or(|h| h.is_finished())
    }

    pub fn finished(&self) -> bool {
        self.ingress_done() && self.egress.as_ref().is_none_or(|h| h.is_finished())
    }

    /// What each port has carried so far, for the run's health.
    pub fn reports(&self) -> Vec<LinkReport> {
        self.reports.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// Joins the threads (when [`HostLink::finished`]) and says what each port carried.
    pub fn end(mut self) -> (Vec<LinkReport>, Option<String>) {
        for handle in [self.egress.take(), self.ingress.take()].into_iter().flatten() {
            match handle.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => self.failure = Some(e),
                Err(_) => self.failure = Some("a thread of the host's link panicked".into()),
            }
        }
        let reports = self.reports.lock().map(|r| r.clone()).unwrap_or_default();
        let _ = zenoh::Wait::wait(self.session.close());
        (reports, self.failure)
    }
}

/// Runs `open` on a thread of its own and, if it opened something, `run` on it after; returns
/// once it has opened (or failed to). `None` inside: nothing to run.
fn spawn_opened<T: 'static>(name: &str, open: impl FnOnce() -> Result<Option<T>, String> + Send + 'static, run: impl FnOnce(T) -> Result<(), String> + Send + 'static) -> Result<Option<JoinHandle<Result<(), String>>>, String> {
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = std::thread::Builder::new()
        .name(name.to_string())
        .spawn(move || match open() {
            Ok(Some(t)) => {
                let _ = tx.send(Ok(true));
                run(t)
            }
            Ok(None) => {
                let _ = tx.send(Ok(false));
                Ok(())
            }
            Err(e) => {
                let _ = tx.send(Err(e.clone()));
                Err(e)
            }
        })
        .map_err(|e| format!("cannot start the host link's thread {name}: {e}"))?;
    match rx.recv() {
        Ok(Ok(true)) => Ok(Some(handle)),
        Ok(Ok(false)) => Ok(None),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(format!("the host link's thread {name} died while opening")),
    }
}
