//! Latency histograms. Allocated once when a stage starts; recording never allocates.

use hdrhistogram::Histogram;

pub struct Latency {
    hist: Histogram<u64>,
}

/// When frames are done at a stage, from their capture: each frame counted once, and how
/// many were done within their source's frame period (the share a live camera needs).
#[derive(Default)]
pub struct EndToEnd {
    pub latency: Latency,
    pub within_period: u64,
    /// The frames' period (ns), as the last one carried it; 0 for a source without one.
    pub period_ns: u64,
    /// Of every frame recorded, for the live status's mean.
    pub sum_ns: u64,
    /// The frame recorded last, so that its other messages are not counted again.
    last_seq: Option<u64>,
    /// Frames captured after the stage said its warm-up was over ([`EndToEnd::settle`]),
    /// counted again here: a stage that holds its first frames until it can use them (compare,
    /// before its first estimate) would otherwise show that wait in every percentile.
    pub settled: Option<Settled>,
}

/// The frames done after a stage's warm-up (see [`EndToEnd::settled`]).
pub struct Settled {
    /// CLOCK_MONOTONIC when the warm-up ended: frames captured from then on count.
    pub since_ns: u64,
    pub latency: Latency,
    pub within_period: u64,
}

impl EndToEnd {
    /// The frame `origin` describes is done here at `now_ns` (a message derived from it sent,
    /// or, at a stage without outputs, taken). Its further messages are not counted again.
    pub fn done(&mut self, origin: &crate::message::Header, now_ns: u64) {
        if origin.t_capture_ns == 0 || self.last_seq == Some(origin.seq) {
            return;
        }
        self.last_seq = Some(origin.seq);
        let ns = now_ns.saturating_sub(origin.t_capture_ns);
        self.latency.record_ns(ns);
        self.sum_ns += ns;
        self.period_ns = origin.period_ns;
        let within = origin.period_ns > 0 && ns <= origin.period_ns;
        self.within_period += within as u64;
        if let Some(s) = self.settled.as_mut().filter(|s| origin.t_capture_ns >= s.since_ns) {
            s.latency.record_ns(ns);
            s.within_period += within as u64;
        }
    }

    /// The stage's warm-up is over (the first time it says so counts).
    pub fn settle(&mut self, now_ns: u64) {
        self.settled.get_or_insert_with(|| Settled { since_ns: now_ns, latency: Latency::new(), within_period: 0 });
    }

    pub fn count(&self) -> u64 {
        self.latency.hist.len()
    }
}

/// A histogram's figures, in microseconds, as they go into reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Quantiles {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    pub fn new() -> Self {
        // 1 ns to 100 s at 3 significant digits: ~200 kB, enough range for any stall.
        let hist = Histogram::new_with_bounds(1, 100_000_000_000, 3).expect("static bounds are valid");
        Latency { hist }
    }

    pub fn record_ns(&mut self, ns: u64) {
        self.hist.saturating_record(ns.max(1));
    }

    pub fn quantile_ns(&self, q: f64) -> u64 {
        self.hist.value_at_quantile(q)
    }

    pub fn quantiles(&self) -> Quantiles {
        let us = |ns: u64| ns as f64 / 1000.0;
        Quantiles {
            count: self.hist.len(),
            p50_us: us(self.hist.value_at_quantile(0.5)),
            p99_us: us(self.hist.value_at_quantile(0.99)),
            p999_us: us(self.hist.value_at_quantile(0.999)),
            max_us: us(self.hist.max()),
        }
    }
}
