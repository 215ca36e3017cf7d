//! The band of a pose outside the box the error model was trained in.
//!
//! Inside the box the model's σ is scale · σ_pose · exp(f(x)). Outside it the networks were
//! never fitted, so a pose there gets a band by one of two rules, both from its own σ_pose
//! (which already grows with distance and tilt, as its corners' geometry makes it):
//!
//! - **`ratio`**: σ_pose times the largest ratio σ / σ_pose the calibrated model gives
//!   anywhere in the box (per dimension): the most the model ever adds to a pose's own σ.
//! - **`inflated`**: the model's σ at the nearest point of the box, times 1 + a·u, u how far
//!   outside the pose is in widths of the box, a fitted per dimension (maximum likelihood) on
//!   the validation blocks' poses outside the box.
//!
//! Which rule a model uses is chosen by measurement, on the test blocks' poses outside the box
//! (fitted to by neither rule): of the rules that hold ≥ 90 % there in every dimension, the
//! one with the lower negative log-likelihood (the sharper honest band); if neither holds,
//! the one that holds more. Too few poses outside to judge: `ratio`, which needs no
//! calibration, and the model says it was not judged.

use serde::{Deserialize, Serialize};

use super::coverage::Judged;
use super::domain::Range;
use super::sample::Sample;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Ratio,
    Inflated,
}

/// A held-out judgement of the chosen rule: its samples, and the share of errors within ±2σ
/// (with the reference's noise) per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Held {
    pub samples: usize,
    pub coverage: [f64; 6],
}

/// The extrapolation rule of a model, as error_model.json stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Extrapolation {
    pub method: Method,
    /// The largest σ / σ_pose of the calibrated model in the box, per dimension.
    pub ratio: [f64; 6],
    /// a per dimension: σ grows by a for each width of the box outside it.
    pub inflation: [f64; 6],
    /// How the chosen rule did on the test blocks' poses outside the box; None: too few.
    pub judged: Option<Held>,
}

/// Fewer held-out poses outside the box than this cannot judge a rule (a share of 90 % from
/// 20 samples is known to ±7 %).
pub const MIN_JUDGED: usize = 20;

impl Extrapolation {
    /// σ of a pose outside the box: `in_box` is the model's σ at the box's nearest point for
    /// this pose, `pose_sigma` the pose's own, `u` how far outside it is (box widths).
    pub fn sigma(&self, pose_sigma: &[f64; 6], in_box: &[f64; 6], u: f64) -> [f64; 6] {
        match self.method {
            Method::Ratio => std::array::from_fn(|d| pose_sigma[d] * self.ratio[d]),
            Method::Inflated => std::array::from_fn(|d| in_box[d] * (1.0 + self.inflation[d] * u)),
        }
    }

    pub fn check(&self) -> Result<(), String> {
        let good = |v: &[f64; 6], floor: f64| v.iter().all(|x| x.is_finite() && *x >= floor);
        if !good(&self.ratio, f64::MIN_POSITIVE) || !good(&self.inflation, 0.0) {
            return Err(format!(
                "extrapolation: ratio {:?} and inflation {:?}: expected six positive and six non-negative numbers",
                self.ratio, self.inflation
            ));
        }
        Ok(())
    }
}

/// One held-out pose outside the box, with what each rule needs: the model's σ at the box's
/// nearest point, and how far out it is.
pub struct Outside<'a> {
    pub sample: &'a Sample,
    pub in_box: [f64; 6],
    pub u: f64,
}

/// The a per dimension under which `held` is most likely: each error
/// e ~ N(0, (σ·(1 + a·u))² + σ_ref²), a ≥ 0, over a grid from 0 to 1000 per box width. Maximum likelihood rather
/// than a quantile: a quantile of (needed − 1) / u is set by the one or two poses just past
/// the box's face that the band misses, which ask for any growth at all (measured: a of
/// 100–400 per width from 40 poses, bands 14× the errors).
fn inflation(held: &[Outside]) -> [f64; 6] {
    let grid = std::iter::once(0.0).chain((0..=60).map(|k| 10f64.powf(-2.0 + 5.0 * k as f64 / 60.0)));
    std::array::from_fn(|d| {
        let nll = |a: f64| {
            held.iter()
                .map(|o| {
                    let v = (o.in_box[d] * (1.0 + a * o.u)).powi(2) + o.sample.ref_sigma[d].powi(2);
                    v.ln() + o.sample.err[d].powi(2) / v
                })
                .sum::<f64>()
        };
        grid.clone().map(|a| (a, nll(a))).min_by(|x, y| x.1.total_cmp(&y.1)).map_or(0.0, |(a, _)| a)
    })
}

fn judge(rule: &Extrapolation, held: &[Outside]) -> Judged {
    let samples: Vec<Sample> = held.iter().map(|o| *o.sample).collect();
    let sigma: Vec<[f64; 6]> = held.iter().map(|o| rule.sigma(&o.sample.pose_sigma, &o.in_box, o.u)).collect();
    Judged::of(&samples, &sigma)
}

/// The rule for a model whose largest ratio in the box is `ratio`, calibrated on `validation`
/// and chosen on `test` (held-out poses outside the box); with the judgement of both rules on
/// the test poses, `ratio`'s first.
pub fn choose(ratio: [f64; 6], validation: &[Outside], test: &[Outside]) -> (Extrapolation, Option<[Judged; 2]>) {
    let inflation = inflation(validation);
    let rule = |method| Extrapolation { method, ratio, inflation, judged: None };
    if test.len() < MIN_JUDGED || validation.len() < MIN_JUDGED {
        return (rule(Method::Ratio), None);
    }
    let judged = [judge(&rule(Method::Ratio), test), judge(&rule(Method::Inflated), test)];
    let worst = |j: &Judged| j.coverage.iter().copied().fold(f64::INFINITY, f64::min);
    let nll = |j: &Judged| j.nll.iter().sum::<f64>();
    let holds = |j: &Judged| worst(j) >= 0.9;
    let k = match (holds(&judged[0]), holds(&judged[1])) {
        (true, true) => usize::from(nll(&judged[1]) < nll(&judged[0])),
        (false, false) => usize::from(worst(&judged[1]) > worst(&judged[0])),
        (a, _) => usize::from(!a),
    };
    let method = [Method::Ratio, Method::Inflated][k];
    let chosen =
        Extrapolation { judged: Some(Held { samples: test.len(), coverage: judged[k].coverage }), ..rule(method) };
    (chosen, Some(judged))
}

/// How far outside `range` each of `rows` is, with the σ of the model at the nearest point.
pub fn outside<'a>(
    samples: &'a [Sample],
    rows: &[usize],
    range: &Range,
    in_box: impl Fn(&Sample, &[f64; 6]) -> Result<[f64; 6], String>,
) -> Result<Vec<Outside<'a>>, String> {
    rows.iter()
        .map(|&i| {
            let s = &samples[i];
            Ok(Outside { sample: s, in_box: in_box(s, &range.clamp(&s.x))?, u: range.outside_by(&s.x) })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;

    /// Poses outside the box whose true σ grows as 1 + 3u over the model's σ at the box's
    /// face: the inflation is fitted to about 3, the inflated rule holds about 95 % on
    /// poses it was not calibrated on and wins; the ratio rule (here the model's σ, so the
    /// growth unseen) holds less.
    #[test]
    fn the_rule_that_holds_outside_is_chosen() {
        let mut rng = Rng::new(4, 0);
        let mut samples = Vec::new();
        for _ in 0..4000 {
            let u = 0.5 * rng.uniform();
            let sigma = 1.0 + 3.0 * u;
            let mut x = [0.5; 6];
            x[0] = 1.0 + u;
            samples.push(Sample {
                t_s: 0.0,
                x,
                err: std::array::from_fn(|_| sigma * rng.normal()),
                pose_sigma: [1.0; 6],
                ref_sigma: [0.0; 6],
                speed_px_s: None,
            });
        }
        let range = Range { min: [0.0; 6], max: [1.0; 6] };
        let rows: Vec<usize> = (0..samples.len()).collect();
        let held = outside(&samples, &rows, &range, |_, _| Ok([1.0; 6])).unwrap();
        let (validation, test) = held.split_at(2000);
        let (rule, judged) = choose([1.0; 6], validation, test);
        assert_eq!(rule.method, Method::Inflated);
        assert!(rule.inflation.iter().all(|a| (2.4..3.8).contains(a)), "{:?}", rule.inflation);
        let judged = judged.unwrap();
        assert!(judged[1].coverage.iter().all(|c| (0.93..0.975).contains(c)), "{:?}", judged[1].coverage);
        assert!(judged[0].coverage.iter().all(|c| *c < 0.9), "{:?}", judged[0].coverage);
        assert_eq!(rule.judged.unwrap().samples, 2000);
    }
}
