//! The final pass over the whole flight: every pose compared again under the final offsets,
//! NAME.csv's rows anew, the verdict with its interval, and the summary NAME.json holds.

use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;
use serde_json::json;

use super::{LiveComparison, Settings};

use crate::flight::comparison::{deviation, Deviation, Running};
use crate::flight::frames::format_pose;
use crate::flight::offsets::{estimate, Offset};
use crate::flight::rows::{row, CSV_HEADER};
use crate::flight::track::{Claim, Hold};
use crate::maths::geometry::{pose, six};
use crate::maths::trajectory_error::{pairs, Delta, Rpe};
use crate::messages::DeviationSample;

impl LiveComparison {
    /// The final offsets, estimated over the whole flight.
    pub fn final_offsets(&mut self) -> Result<Offset, String> {
        if self.quad.attitude.is_empty() || self.quad.position.is_empty() {
            return Err(format!("no drone poses arrived on `quad` ({} attitudes, {} positions): the telemetry has no ATTITUDE with LOCAL_POSITION_NED (or GLOBAL_POSITION_INT)", self.quad.attitude.len(), self.quad.position.len()));
        }
        self.estimate(self.kept.len(), true)?;
        self.offset.ok_or_else(|| "no offset could be estimated".into())
    }

    /// Every pose compared again under the final offsets `o`: its row into `w` (NAME.csv
    /// anew; `tmp` names it in errors) and its sample, `concluded`, to `send` (or, compared
    /// live but not now, its withdrawal), so that what viewers and recorders hold ends as
    /// NAME.csv does. Gives the summary NAME.json holds.
    pub fn conclude<E: From<String>>(
        &mut self,
        o: Offset,
        w: &mut impl Write,
        tmp: &Path,
        mut send: impl FnMut(&DeviationSample) -> Result<(), E>,
    ) -> Result<serde_json::Value, E> {
        let fail = |p: &Path, e: std::io::Error| E::from(format!("{}: {e}", p.display()));
        writeln!(w, "{CSV_HEADER}").map_err(|e| fail(tmp, e))?;
        let mut running = Running::default();
        let (mut compared, mut in_range, mut extrapolated) = (0u64, 0u64, 0u64);
        let (mut devs, mut sigmas) = (Vec::with_capacity(self.kept.len()), Vec::with_capacity(self.kept.len()));
        let mut relative = Relative::default();
        let mut claimed = Claimed::default();
        for (i, k) in self.kept.as_slice().iter().enumerate() {
            let Some(d) = deviation(&self.observed(i), k.k, &o, &self.quad, &self.s.mount, self.s.hold) else {
                // Compared live, but not under the final offsets (no telemetry at its time
                // now): its live sample goes.
                if i < self.next {
                    send(&self.withdrawn(k, &o, true))?;
                }
                continue;
            };
            send(&self.sample(k, &d, &o, true))?;
            compared += 1;
            in_range += (k.in_range != 0) as u64;
            extrapolated += (k.extrapolated != 0) as u64;
            if self.s.counts(k) {
                running.add(&d);
                devs.push(d.deviation);
                sigmas.push(d.sigma);
                relative.add(k.obs.t_s, &d);
                claimed.add(self.quad.claims.standing(k.obs.t_s + o.time_offset_s), &d);
            }
            row(w, k, &d).map_err(|e| fail(tmp, e))?;
        }
        let verdict = crate::flight::verdict::verdict(&devs, &sigmas);
        self.verdict = Some(verdict);
        // With one clock, the shift that best aligns each stream of the drone's estimate with
        // the camera is that stream's latency.
        let latency = if self.s.shared_clock {
            let poses = self.sampled(self.kept.len(), |k| self.s.counts(k));
            let s = Settings { shared_clock: false, ..self.s.clone() };
            estimate(&poses, &self.quad, &self.s.mount, s.clock())
                .ok()
                .map(|f| (f.time_offset_s - self.s.guess_s, f.time_offset_s + f.position_lag_s - self.s.guess_s))
        } else {
            None
        };
        self.running = running;
        let clock = o.clock.map(|c| {
            json!({
                "sigma_s": c.sigma_s(), "local_sigma_s": c.local_sigma_s, "profile_sigma_s": c.profile_sigma_s,
                "competing_offsets_s": c.competing_s.iter().flatten().collect::<Vec<_>>(), "range_s": [c.range_s.0, c.range_s.1],
                "pinned": c.pinned(), "advice": c.advice(),
            })
        });
        let samples_used = if self.s.in_range_only { "in range" } else { "in range and extrapolated" };
        Ok(json!({
            "deviation_mean": running.mean, "deviation_std": running.std(),
            "offset": six(&o.launch_camera), "time_offset_s": o.time_offset_s, "time_offset_sigma_s": o.time_offset_sigma_s(),
            "position_lag_s": o.position_lag_s, "position_lag_sigma_s": o.cov[(7, 7)].max(0.0).sqrt(),
            "clock_evidence": clock, "stamp_jitter_s": o.stamp_jitter_s,
            "estimates": self.estimates.iter().map(|(t, dt, sd, p)| json!({ "t_camera_s": t, "time_offset_s": dt, "time_offset_sigma_s": sd, "provisional": p })).collect::<Vec<_>>(),
            "inside_band_fraction": running.inside_fraction(), "samples": running.n,
            "camera_sigma": running.camera_sigma(),
            "drone_sigma": verdict.drone_sigma, "drone_sigma_ci95": verdict.drone_sigma_ci95,
            "effective_samples": verdict.effective_samples, "more_accurate": verdict.more_accurate,
            "samples_used": samples_used, "in_range_only": self.s.in_range_only,
            "in_range_samples": in_range, "extrapolated_samples": extrapolated,
            "out_of_range": compared - in_range,
            "in_range_fraction": in_range as f64 / compared.max(1) as f64,
            "clock": if self.s.shared_clock { "shared" } else { "fit" },
            "estimate_latency_s": latency.map(|l| l.0),
            "stream_latency_s": latency.map(|(a, p)| json!({ "attitude": a, "position": p })),
            "offset_fit": { "rms_m": o.rms_m, "rms_deg": o.rms_deg, "pairs": o.pairs },
            "hold": if self.s.hold == Hold::Zoh { "zoh" } else { "interpolate" },
            "board_mount": format_pose(&self.s.mount),
            "units": ["m", "m", "m", "deg", "deg", "deg"],
            "relative_error": relative.summary(),
            "claimed_uncertainty": claimed.summary(&verdict),
        }))
    }
}

/// What the drone claimed of its own uncertainty, against what it was: per dimension, at
/// each sample the verdict counts with a claim standing, the claimed σ and whether the
/// deviation lay inside ±2σ of the claim with the camera's share added.
#[derive(Default)]
struct Claimed {
    samples: [u64; 6],
    inside: [u64; 6],
    sum_sq: [f64; 6],
}

impl Claimed {
    fn add(&mut self, claim: Option<Claim>, d: &Deviation) {
        let Some(Claim(c)) = claim else { return };
        for i in 0..6 {
            // Claimed in m and rad; the deviation is in m and deg.
            let sigma = if i < 3 { c[i] } else { c[i].to_degrees() };
            if !sigma.is_finite() {
                continue;
            }
            self.samples[i] += 1;
            self.sum_sq[i] += sigma * sigma;
            self.inside[i] += (d.deviation[i].abs() <= 2.0 * (sigma * sigma + d.sigma[i] * d.sigma[i]).sqrt()) as u64;
        }
    }

    /// Per dimension: the samples with a claim, the claimed σ (RMS over them), the share
    /// inside ±2σ of the claim (a Gaussian drone that claims right has 95 %), and the drone's
    /// σ as the verdict found it over the claimed one, with its interval; null where nothing
    /// was claimed.
    fn summary(&self, v: &crate::flight::verdict::Verdict) -> serde_json::Value {
        if self.samples.iter().all(|&n| n == 0) {
            return serde_json::Value::Null;
        }
        let per = |f: &dyn Fn(usize, f64) -> serde_json::Value| {
            (0..6)
                .map(|i| {
                    let n = self.samples[i];
                    if n == 0 {
                        serde_json::Value::Null
                    } else {
                        f(i, (self.sum_sq[i] / n as f64).sqrt())
                    }
                })
                .collect::<Vec<_>>()
        };
        json!({
            "samples": self.samples,
            "claimed_sigma": per(&|_, c| json!(c)),
            "inside_claimed_2sigma": per(&|i, _| json!(self.inside[i] as f64 / self.samples[i] as f64)),
            "realised_over_claimed": per(&|i, c| json!(v.drone_sigma[i] / c)),
            "realised_over_claimed_ci95": per(&|i, c| json!([v.drone_sigma_ci95[i][0] / c, v.drone_sigma_ci95[i][1] / c])),
        })
    }
}

/// The spans the drone's relative pose error is taken over, seconds: a hovering drone
/// travels too little for spans in metres.
pub const RELATIVE_SPANS_S: [f64; 2] = [1.0, 10.0];

/// The poses the verdict counts, camera-derived (the reference) and the drone's, for the
/// drone's relative pose error against the camera, as evo_rpe takes it.
#[derive(Default)]
struct Relative {
    t: Vec<f64>,
    camera: Vec<Isometry3<f64>>,
    drone: Vec<Isometry3<f64>>,
}

impl Relative {
    fn add(&mut self, t: f64, d: &Deviation) {
        let iso = |v: &[f64; 6]| pose([v[0], v[1], v[2]], [v[3], v[4], v[5]]);
        self.t.push(t);
        self.camera.push(iso(&d.camera));
        self.drone.push(iso(&d.drone));
    }

    /// Per span, a pair from every pose (evo's --all_pairs: a flight is short, and a
    /// consecutive span of 10 s leaves a handful): their count and the statistics of the
    /// translation (m) and rotation (deg) errors; null for a span longer than the flight.
    fn summary(&self) -> serde_json::Value {
        let spans = RELATIVE_SPANS_S.map(|span| {
            let rpe = Rpe::of(&self.camera, &self.drone, pairs(&self.drone, &self.t, Delta::Seconds(span), true));
            let stats =
                rpe.stats().map(|(t, r)| json!({ "pairs": rpe.pairs.len(), "translation_m": t, "rotation_deg": r }));
            json!({ "span_s": span, "rpe": stats })
        });
        json!({ "reference": "camera", "pairs": "all", "spans": spans })
    }
}
