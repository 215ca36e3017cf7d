//! The live dashboard: a web page the graph serves itself, for the person flying. The
//! `dashboard` stage ([`crate::kinds::dashboard`]) puts what it receives on a [`Blackboard`];
//! the [`server`] reads the board from its own threads and streams it to browsers as
//! server-sent events ([`events`]), with the page ([`PAGE`]) built into the binary; the
//! camera's [`preview`] is made on the stage's thread, when one is due.
//!
//! The stage only ever takes the board's lock to copy a message in (no allocation, no
//! formatting, no I/O); everything a browser costs is paid on the server's threads.

pub mod access;
pub mod events;
pub mod preview;
pub mod server;

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

use posewatch_engine::observe::health::{LinkHealth, StageHealth};

use crate::messages::{DeviationSample, DeviationStats};

/// The page, with its script and style inline: nothing else is fetched but the stream and
/// the preview frame, so it works with no internet on any browser.
pub const PAGE: &str = include_str!("page.html");

/// Compared poses kept for a browser that connects (or reconnects) late: two minutes at 30
/// a second, about 0.9 MB.
pub const HISTORY: usize = 3600;

/// One compared pose, numbered from 1 in the order the dashboard received it.
#[derive(Clone, Copy)]
pub struct Entry {
    pub id: u64,
    pub sample: DeviationSample,
    /// Wall-clock time (ms since the Unix epoch) at which `compare` sent it.
    pub made_ms: f64,
}

/// The latest preview frame: downscaled pixels (grey or BGR), with the corners found on it
/// in the preview's pixels.
#[derive(Default)]
pub struct Preview {
    /// 0 until the first; then counts up with every new preview.
    pub version: u64,
    pub index: u64,
    pub t_s: f64,
    pub width: u32,
    pub height: u32,
    pub channels: u32,
    pub pixels: Vec<u8>,
    pub corners: Vec<[f32; 2]>,
    /// Whether the detector found the board on this frame (it may have skipped the frame).
    pub found: bool,
    /// The JPEG of `pixels`, made by the first browser that asks, and the version it shows.
    pub jpeg: Vec<u8>,
    pub jpeg_version: u64,
}

#[derive(Default)]
pub struct State {
    pub samples: VecDeque<Entry>,
    /// The id of the latest sample (0: none yet).
    pub received: u64,
    pub stats: Option<(DeviationStats, f64)>,
    pub stats_version: u64,
    pub health: Vec<StageHealth>,
    /// The ports of the host's link, in a graph over several hosts.
    pub links: Vec<LinkHealth>,
    pub health_version: u64,
    pub preview: Preview,
    /// Every input has ended: browsers are told, and the server stops.
    pub ended: bool,
}

/// What a browser has been sent of the [`State`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Seen {
    pub sample: u64,
    pub stats: u64,
    pub health: u64,
    pub preview: u64,
    pub ended: bool,
}

impl State {
    pub fn seen(&self) -> Seen {
        Seen {
            sample: self.received,
            stats: self.stats_version,
            health: self.health_version,
            preview: self.preview.version,
            ended: self.ended,
        }
    }
}

/// The state shared by the stage and the server's threads.
pub struct Blackboard {
    state: Mutex<State>,
    changed: Condvar,
}

impl Blackboard {
    pub fn new() -> Blackboard {
        let state = State { samples: VecDeque::with_capacity(HISTORY), ..Default::default() };
        Blackboard { state: Mutex::new(state), changed: Condvar::new() }
    }

    /// The state, for a change, after which [`Blackboard::tell`] wakes the browsers' threads.
    /// A thread that panicked holding the lock left whole values (every change is a copy),
    /// so the state is taken over rather than given up.
    pub fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn tell(&self) {
        self.changed.notify_all();
    }

    pub fn push_sample(&self, sample: &DeviationSample, made_ms: f64) {
        let mut s = self.lock();
        if s.samples.len() == HISTORY {
            s.samples.pop_front();
        }
        s.received += 1;
        let id = s.received;
        s.samples.push_back(Entry { id, sample: *sample, made_ms });
        drop(s);
        self.tell();
    }

    pub fn set_stats(&self, stats: &DeviationStats, made_ms: f64) {
        let mut s = self.lock();
        s.stats = Some((*stats, made_ms));
        s.stats_version += 1;
        drop(s);
        self.tell();
    }

    pub fn end(&self) {
        self.lock().ended = true;
        self.tell();
    }

    /// Waits until the state differs from `seen`, or `timeout` passes; the state either way.
    pub fn wait_past(&self, seen: Seen, timeout: Duration) -> MutexGuard<'_, State> {
        let guard = self.lock();
        let (guard, _) =
            self.changed.wait_timeout_while(guard, timeout, |s| s.seen() == seen).unwrap_or_else(|e| e.into_inner());
        guard
    }
}

impl Default for Blackboard {
    fn default() -> Self {
        Blackboard::new()
    }
}
