//! A host's link as its supervisor runs it: the session, and its threads (egress and
//! ingress, each a thread per [`Lane`] that has ports).
//!
//! All of it runs at the host's real-time priority (`rt_priority`): the link's threads raise
//! themselves, and the session is opened on a thread at that priority, so that the threads
//! zenoh starts for it (its runtimes' workers) inherit it. On loaded cores a woken thread of
//! normal priority waits milliseconds for one, and a message crosses on four wake-ups.
//! The supervisor's own thread, which starts the stages, stays at normal priority.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::egress::Egress;
use super::ingress::Ingress;
use super::{Lane, Reports};
use crate::graph::Graph;
use crate::observe::health::LinkReport;

pub struct HostLink {
    session: zenoh::Session,
    config: iceoryx2::config::Config,
    reports: Reports,
    stop: Arc<AtomicBool>,
    egress: Vec<JoinHandle<Result<(), String>>>,
    ingress: Vec<JoinHandle<Result<(), String>>>,
    /// What ended it, if a thread failed.
    failure: Option<String>,
    /// The real-time priority its threads run at (0: normal).
    rt_priority: i32,
}

impl HostLink {
    /// The session and the egress, before any stage starts (producers wait for every
    /// consumer of their ports, the egress among them). `None` if nothing crosses.
    pub fn start(part: &Graph, config: &iceoryx2::config::Config, grace: Duration) -> Result<Option<HostLink>, String> {
        let (Some(here), Some(_)) = (part.part_of, part.link_index()) else { return Ok(None) };
        let host = &part.hosts[here];
        let (session, rt_priority) = open_session(host, crate::graph::plan::crossings(part))?;
        let reports: Reports = Default::default();
        let stop = Arc::new(AtomicBool::new(false));
        let run = crate::os::clock::monotonic_ns() ^ ((std::process::id() as u64) << 32);
        let mut egress = Vec::new();
        for lane in Lane::ALL {
            let (part, session, config, reports) = (part.clone(), session.clone(), config.clone(), reports.clone());
            // iceoryx2's ports stay on the thread that made them: it opens them, says so, runs.
            egress.extend(spawn_opened(
                &lane.thread("egress"),
                rt_priority,
                move || Egress::open(&part, lane, &session, &config, &reports, run),
                move |e| e.run(grace),
            )?);
        }
        Ok(Some(HostLink {
            session,
            config: config.clone(),
            reports,
            stop,
            egress,
            ingress: Vec::new(),
            failure: None,
            rt_priority,
        }))
    }

    /// The ingress, once every stage of this host is up: its ports' consumers are there.
    pub fn start_ingress(&mut self, part: &Graph) -> Result<(), String> {
        for lane in Lane::ALL {
            let (part, session, config, reports, stop) =
                (part.clone(), self.session.clone(), self.config.clone(), self.reports.clone(), self.stop.clone());
            self.ingress.extend(spawn_opened(
                &lane.thread("ingress"),
                self.rt_priority,
                move || Ingress::open(&part, lane, &session, &config, &reports, stop),
                |i| i.run(),
            )?);
        }
        Ok(())
    }

    /// A stop request (Ctrl-C): the ports that come from other hosts end here.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether the ports from other hosts have all ended (their stand-ins are gone).
    pub fn ingress_done(&self) -> bool {
        self.ingress.iter().all(|h| h.is_finished())
    }

    pub fn finished(&self) -> bool {
        self.ingress_done() && self.egress.iter().all(|h| h.is_finished())
    }

    /// What each port has carried so far, for the run's health.
    pub fn reports(&self) -> Vec<LinkReport> {
        self.reports.lock().map(|r| r.clone()).unwrap_or_default()
    }

    /// Joins the threads (when [`HostLink::finished`]) and says what each port carried.
    pub fn end(mut self) -> (Vec<LinkReport>, Option<String>) {
        for handle in self.egress.drain(..).chain(self.ingress.drain(..)) {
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

/// Opens the host's session on a thread at its real-time priority, and says the priority the
/// link got: the host's, or 0 if the kernel refused it (which is said, and is not fatal: the
/// link works at normal priority, with a longer tail of latency on busy cores).
fn open_session(
    host: &crate::graph::HostDecl,
    crossings: Vec<crate::graph::plan::Crossing>,
) -> Result<(zenoh::Session, i32), String> {
    let (host, level) = (host.clone(), host.rt_priority);
    let opening = std::thread::Builder::new()
        .name("link-session".into())
        .spawn(move || {
            let raised = if level > 0 { crate::os::priority::real_time(level) } else { Ok(()) };
            let session = super::session::open(&host, &crossings)?;
            Ok::<_, String>((session, raised))
        })
        .map_err(|e| format!("cannot start the host link's thread link-session: {e}"))?;
    let (session, raised) =
        opening.join().map_err(|_| "the host link's thread link-session panicked".to_string())??;
    match raised {
        Ok(()) => Ok((session, level)),
        Err(e) => {
            eprintln!("posewatch: the host link: {e}; it runs at normal priority (`rt_priority = 0` in [hosts.NAME] asks for that without this warning)");
            Ok((session, 0))
        }
    }
}

/// Runs `open` on a thread of its own at real-time priority `rt_priority` (0: normal) and, if
/// it opened something, `run` on it after; returns once it has opened (or failed to). `None`
/// inside: nothing to run.
fn spawn_opened<T: 'static>(
    name: &str,
    rt_priority: i32,
    open: impl FnOnce() -> Result<Option<T>, String> + Send + 'static,
    run: impl FnOnce(T) -> Result<(), String> + Send + 'static,
) -> Result<Option<JoinHandle<Result<(), String>>>, String> {
    let (tx, rx) = std::sync::mpsc::channel();
    let handle = std::thread::Builder::new()
        .name(name.to_string())
        .spawn(move || {
            // The session's thread already had this refused or granted; granted, it is again.
            if rt_priority > 0 {
                let _ = crate::os::priority::real_time(rt_priority);
            }
            match open() {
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
