//! The frames a USB camera really delivers: not every one it exposed, not always a new one,
//! and stamped by the host when they arrive, not when they were exposed. Per slot (one frame
//! period of the camera) the camera may drop the frame (a full buffer, a bus hiccup), or the
//! driver may hand over the last frame again in its place (a repeat: the same image under a
//! later stamp); each stamp is late by a random jitter (USB transfer and scheduling). A
//! camera whose clock runs fast against the host's exposes its frames closer together than
//! the nominal period (`sequence::Settings::fps` is then the camera's true rate).

use crate::maths::rng::Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivery {
    /// σ of the stamps' jitter, seconds.
    pub jitter_s: f64,
    /// Share of slots whose frame never comes.
    pub drop: f64,
    /// Share of slots that bring the frame before again.
    pub repeat: f64,
    pub seed: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    Deliver,
    Drop,
    Repeat,
}

impl Delivery {
    /// Every frame, on time.
    pub fn perfect() -> Delivery {
        Delivery { jitter_s: 0.0, drop: 0.0, repeat: 0.0, seed: 1 }
    }

    /// Refused with the name of what is wrong and what was expected.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.jitter_s.is_finite() && (0.0..=0.1).contains(&self.jitter_s)) {
            return Err((
                "frame_jitter_ms",
                format!("frame jitter {} ms: expected a σ of 0 to 100 ms", self.jitter_s * 1e3),
            ));
        }
        for (name, v) in [("drop", self.drop), ("repeat", self.repeat)] {
            if !(v.is_finite() && (0.0..0.5).contains(&v)) {
                return Err((name, format!("{name} {v}: expected a share of frames from 0 to less than 0.5")));
            }
        }
        Ok(())
    }

    /// What becomes of slot `slot`'s frame. The first is always delivered (a repeat needs a
    /// frame before it).
    pub fn fate(&self, slot: u64) -> Fate {
        let u = Rng::new(self.seed ^ 0x5553_4230, slot).uniform();
        match slot {
            0 => Fate::Deliver,
            _ if u < self.drop => Fate::Drop,
            _ if u < self.drop + self.repeat => Fate::Repeat,
            _ => Fate::Deliver,
        }
    }

    /// The slot whose frame a repeat at `slot` shows: the last one delivered before it.
    pub fn last_delivered(&self, slot: u64) -> u64 {
        let mut j = slot.saturating_sub(1);
        while j > 0 && self.fate(j) != Fate::Deliver {
            j -= 1;
        }
        j
    }

    /// How late the host stamps slot `slot`'s delivery, seconds: |N(0, σ)|, since a frame
    /// cannot arrive before it was read out.
    pub fn lateness_s(&self, slot: u64) -> f64 {
        if self.jitter_s == 0.0 {
            return 0.0;
        }
        self.jitter_s * Rng::new(self.seed ^ 0x4A49_5454, slot).normal().abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over 20,000 slots the shares are what was asked (±3σ of a binomial: ±0.6 % at 10 %),
    /// the lateness is a half-normal of that σ (mean σ·√(2/π), within 3 %), and the first
    /// frame always comes.
    #[test]
    fn slots_are_dropped_repeated_and_late_as_asked() {
        let d = Delivery { jitter_s: 0.004, drop: 0.05, repeat: 0.1, seed: 7 };
        assert!(d.check().is_ok());
        let n = 20_000;
        let fates: Vec<Fate> = (0..n).map(|k| d.fate(k)).collect();
        assert_eq!(fates[0], Fate::Deliver);
        let share = |f: Fate| fates.iter().filter(|x| **x == f).count() as f64 / n as f64;
        assert!((share(Fate::Drop) - 0.05).abs() < 0.0046, "drops {}", share(Fate::Drop));
        assert!((share(Fate::Repeat) - 0.1).abs() < 0.0064, "repeats {}", share(Fate::Repeat));
        let mean = (0..n).map(|k| d.lateness_s(k)).sum::<f64>() / n as f64;
        let want = 0.004 * (2.0 / std::f64::consts::PI).sqrt();
        assert!((mean / want - 1.0).abs() < 0.03, "mean lateness {:.3} ms, want {:.3}", mean * 1e3, want * 1e3);
        assert!((0..n).all(|k| d.lateness_s(k) >= 0.0));
        for k in 1..n {
            if fates[k as usize] == Fate::Repeat {
                let j = d.last_delivered(k);
                assert!(
                    j < k
                        && fates[j as usize] == Fate::Deliver
                        && (j + 1..k).all(|i| fates[i as usize] != Fate::Deliver),
                    "slot {k} shows {j}"
                );
            }
        }
        assert!(Delivery::perfect().check().is_ok() && (1..100).all(|k| Delivery::perfect().fate(k) == Fate::Deliver));
        assert_eq!(Delivery { drop: 0.6, ..d }.check().unwrap_err().0, "drop");
        assert_eq!(Delivery { jitter_s: -0.001, ..d }.check().unwrap_err().0, "frame_jitter_ms");
    }
}
