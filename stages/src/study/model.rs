//! The error model, fitted and judged on data it was not fitted to (the seed's Chapter 4,
//! with its validation made honest).
//!
//! - Frames are split by **blocks of time** into training, validation and test: neighbouring
//!   frames are nearly the same pose, so a random split would judge the model on its own
//!   training data. Blocks are dealt to the roles by what they hold, so that a region the
//!   session saw only a few times reaches every role ([`crate::study::roles`]).
//! - The **training set** is picked from the training blocks to be uniform in all six pose
//!   dimensions (χ² p ≥ `min_p`, the seed's 0.45), with fewer samples if need be, down to
//!   `min_samples`; where no such set spans the session, in the largest box of pose space
//!   where one can be drawn ([`crate::study::domain`]; `strict` refuses instead).
//! - Poses **outside the box** get an extrapolated band, by the rule that held on the
//!   held-out poses outside it ([`crate::study::extrapolation`]).
//! - The two networks learn ln(|e| / σ_pose) (see [`crate::study::error_model`]); their spread and
//!   size are chosen by validation MSE, or are the seed's (0.8 / 85, 0.9 / 60) as a preset.
//! - The **scale** per dimension is calibrated on the validation blocks so that ±2σ holds
//!   95.4 % of the camera's errors, with the reference's own noise allowed for: a validation
//!   error is camera error plus reference noise, e ~ N(0, σ_cam² + σ_ref²).
//! - On the **test** blocks the model is reported against the pose's own covariance and a
//!   constant σ: coverage, sharpness, and the mean negative log-likelihood.

use nalgebra::DMatrix;

use super::coverage::{calibrate_scale, Judged};
use super::domain::{uniform_domain, Domain};
use super::extrapolation::{self, Extrapolation};
use super::motion::Motion;
use super::roles::{self, Role, Roles};
use super::stats::quantile_of_sorted;
use crate::study::error_model::sigma_of;
use crate::study::rbf::{self, Network};
use crate::study::sample::{Sample, Training};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkSize {
    pub spread: f64,
    pub neurons: usize,
}

/// The seed's sizes (§4.3): position 0.8 / 85, orientation 0.9 / 60.
pub const SEED_SIZES: [NetworkSize; 2] =
    [NetworkSize { spread: 0.8, neurons: 85 }, NetworkSize { spread: 0.9, neurons: 60 }];

#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub training: Training,
    /// None: chosen by validation MSE over the sweep; Some: these (position, orientation).
    pub fixed: Option<[NetworkSize; 2]>,
    pub goal: f64,
    pub sweep_spreads: Vec<f64>,
    pub sweep_neurons: Vec<usize>,
}

/// A trained network with how it did: MSE on its training set and the validation blocks, in
/// the targets' units (ln ratio) and normalised as the seed did (targets mapped to [−1, 1]).
#[derive(Debug, Clone, PartialEq)]
pub struct Trained {
    pub network: Network,
    pub size: NetworkSize,
    pub train_mse: f64,
    pub validation_mse: f64,
    pub train_mse_normalised: f64,
    pub validation_mse_normalised: f64,
    /// (spread, neurons, train MSE, validation MSE) over the sweep.
    pub sweep: Vec<(f64, usize, f64, f64)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Fitted {
    /// The box the model was trained in, and its training set.
    pub domain: Domain,
    pub roles: Roles,
    pub position: Trained,
    pub orientation: Trained,
    pub scale: [f64; 6],
    pub range: crate::study::error_model::Range,
    pub extrapolation: Extrapolation,
    /// Samples per role, and the validation and test samples used, inside the box.
    pub blocks: [usize; 3],
    pub validation_used: Vec<usize>,
    pub test_used: Vec<usize>,
    /// The model's σ of each of `test_used`.
    pub test_sigma: Vec<[f64; 6]>,
    /// On the test blocks: the model, the pose's own covariance, a constant σ.
    pub test: [Judged; 3],
    /// The same three on the validation blocks (where the model and the constant were scaled).
    pub validation: [Judged; 3],
    /// Outside the box, on the validation and the test blocks: the samples, and the `ratio`
    /// and `inflated` rules judged on the test blocks' (None: too few to judge).
    pub validation_outside: Vec<usize>,
    pub test_outside: Vec<usize>,
    pub outside_judged: Option<[Judged; 2]>,
    /// The motion factor on σ_pose (none if the training blocks showed no growth with speed).
    pub motion: Motion,
    /// The test blocks judged per tercile of the board's image speed.
    pub terciles: Terciles,
}

/// The test blocks' samples in range split in thirds by the board's image speed, each judged
/// for the model, and for the same study's model of the pose alone where the model has a
/// motion factor (None: it has none, so the two are one).
#[derive(Debug, Clone, PartialEq)]
pub struct Terciles {
    /// The speeds (px/s) between the thirds.
    pub edges_px_s: [f64; 2],
    pub model: [Judged; 3],
    pub pose_only: Option<[Judged; 3]>,
}

/// The network's target: ln(|e| / σ_pose), the ratio floored at 1e-3 (an error of exactly
/// zero would have no logarithm; a thousandth of σ is as good as zero).
fn target(s: &Sample, d: usize) -> f64 {
    (s.err[d].abs() / s.pose_sigma[d]).max(1e-3).ln()
}

fn matrix(samples: &[Sample], rows: &[usize], f: impl Fn(&Sample) -> Vec<f64>) -> DMatrix<f64> {
    let dims = rows.first().map_or(0, |&i| f(&samples[i]).len());
    let mut m = DMatrix::zeros(dims, rows.len());
    for (c, &i) in rows.iter().enumerate() {
        for (r, v) in f(&samples[i]).into_iter().enumerate() {
            m[(r, c)] = v;
        }
    }
    m
}

fn train_one(
    samples: &[Sample],
    train: &[usize],
    validation: &[usize],
    dims: std::ops::Range<usize>,
    size: Option<NetworkSize>,
    s: &Settings,
) -> Result<Trained, String> {
    let x = matrix(samples, train, |r| r.x.to_vec());
    let vx = matrix(samples, validation, |r| r.x.to_vec());
    let y = matrix(samples, train, |r| dims.clone().map(|d| target(r, d)).collect());
    let vy = matrix(samples, validation, |r| dims.clone().map(|d| target(r, d)).collect());
    let settings =
        |spread: f64, neurons: usize| rbf::Settings { goal: s.goal, spread, max_neurons: neurons, minmax: true };
    let most = s.sweep_neurons.iter().copied().max().unwrap_or(0).min(train.len());
    let mut sweep = Vec::new();
    for &spread in &s.sweep_spreads {
        let (net, val) = rbf::train_validated(&x, &y, settings(spread, most), Some((&vx, &vy)))?;
        // Zero neurons is a candidate too: a constant ratio, the pose's own covariance scaled.
        for &n in std::iter::once(&0).chain(&s.sweep_neurons) {
            let k = n.min(net.mse_history.len() - 1);
            sweep.push((spread, n, net.mse_history[k], val[k]));
        }
    }
    let size = size
        .or_else(|| simplest_within_noise(&sweep, validation.len()).map(|b| NetworkSize { spread: b.0, neurons: b.1 }))
        .ok_or("an empty sweep: training.sweep_spreads and sweep_neurons need one value each at least")?;
    let (network, val) = rbf::train_validated(&x, &y, settings(size.spread, size.neurons), Some((&vx, &vy)))?;
    // The seed's normalised MSE: the targets mapped to [−1, 1] by the training set's range.
    let span = network
        .target_map
        .as_ref()
        .map_or(2.0, |m| (0..m.min.len()).map(|r| (m.max[r] - m.min[r]).max(1e-12)).sum::<f64>() / m.min.len() as f64);
    let normalise = |mse: f64| mse * (2.0 / span).powi(2);
    let (train_mse, validation_mse) =
        (*network.mse_history.last().expect("the zero-neuron MSE"), *val.last().expect("validation history"));
    Ok(Trained {
        train_mse,
        validation_mse,
        train_mse_normalised: normalise(train_mse),
        validation_mse_normalised: normalise(validation_mse),
        network,
        size,
        sweep,
    })
}

/// The simplest network the validation blocks cannot tell from the best: the fewest neurons
/// (then the widest spread) whose validation MSE is within the best's sampling error,
/// √(2/n) of it. The MSE of the best of 64 candidates is biased low by chance, and a bigger
/// network chosen on that noise extrapolates badly into the next block of time.
fn simplest_within_noise(sweep: &[(f64, usize, f64, f64)], n: usize) -> Option<(f64, usize, f64, f64)> {
    let best = sweep.iter().map(|c| c.3).filter(|v| v.is_finite()).fold(f64::INFINITY, f64::min);
    let within = best * (1.0 + (2.0 / n.max(1) as f64).sqrt());
    sweep.iter().copied().filter(|c| c.3 <= within).min_by(|a, b| a.1.cmp(&b.1).then(b.0.total_cmp(&a.0)))
}

/// The networks' log ratios f(x) for a sample.
fn log_ratio(position: &Network, orientation: &Network, x: &[f64; 6]) -> Result<[f64; 6], String> {
    let m = DMatrix::from_column_slice(6, 1, x);
    let (p, o) = (position.predict(&m)?, orientation.predict(&m)?);
    Ok([p[(0, 0)], p[(1, 0)], p[(2, 0)], o[(0, 0)], o[(1, 0)], o[(2, 0)]])
}

/// Each sample's σ by three methods before scaling: the model's shape σ_pose·exp(f), the
/// pose's own σ, and 1 (a constant).
fn shapes(
    samples: &[Sample],
    rows: &[usize],
    position: &Network,
    orientation: &Network,
) -> Result<[Vec<[f64; 6]>; 3], String> {
    let mut model = Vec::with_capacity(rows.len());
    for &i in rows {
        model.push(sigma_of(&[1.0; 6], &samples[i].pose_sigma, &log_ratio(position, orientation, &samples[i].x)?));
    }
    Ok([model, rows.iter().map(|&i| samples[i].pose_sigma).collect(), vec![[1.0; 6]; rows.len()]])
}

/// The scale that makes ±2σ (with the reference noise) hold 95.4 % of `rows`, per dimension.
fn scales(samples: &[Sample], rows: &[usize], shape: &[[f64; 6]]) -> [f64; 6] {
    std::array::from_fn(|d| {
        let e: Vec<f64> = rows.iter().map(|&i| samples[i].err[d]).collect();
        let r: Vec<f64> = rows.iter().map(|&i| samples[i].ref_sigma[d]).collect();
        let s: Vec<f64> = shape.iter().map(|v| v[d]).collect();
        let floor: Vec<f64> = rows.iter().map(|&i| samples[i].pose_sigma[d]).collect();
        calibrate_scale(&e, &s, &r, &floor)
    })
}

/// The error model of a study's samples: the motion factor fitted on the training blocks
/// (unless `training.motion` is off), then the networks, the scale and the rule beyond the box
/// over each pose's σ so widened; where the factor is not one, the model of the pose alone is
/// fitted beside it, to be judged per speed tercile on the same test blocks.
pub fn fit(samples: &[Sample], s: &Settings) -> Result<Fitted, String> {
    let times: Vec<f64> = samples.iter().map(|r| r.t_s).collect();
    let poses: Vec<[f64; 6]> = samples.iter().map(|r| r.x).collect();
    let roles = roles::assign(&times, &poses, s.training.block_s, s.training.bins);
    let train = roles.samples(Role::Train);
    let still = Motion::still(samples, &train);
    let motion = if s.training.motion { still.fit(samples, &train) } else { still };
    let moving = motion != still;
    let mut fitted = fit_with(samples, s, roles.clone(), motion)?;
    let pose_only = if moving { Some(fit_with(samples, s, roles, still)?) } else { None };
    fitted.terciles = terciles(samples, &fitted, pose_only.as_ref());
    Ok(fitted)
}

/// The test blocks in range judged per third of the image speed, for `fitted` and for a model
/// of the pose alone fitted on the same roles (so on the same test samples).
fn terciles(samples: &[Sample], fitted: &Fitted, pose_only: Option<&Fitted>) -> Terciles {
    let speed = |i: usize| samples[i].speed_px_s.unwrap_or(fitted.motion.unknown_px_s);
    let mut sorted: Vec<f64> = fitted.test_used.iter().map(|&i| speed(i)).collect();
    sorted.sort_by(f64::total_cmp);
    let edges_px_s = [quantile_of_sorted(&sorted, 1.0 / 3.0), quantile_of_sorted(&sorted, 2.0 / 3.0)];
    let third = |v: f64| usize::from(v >= edges_px_s[0]) + usize::from(v >= edges_px_s[1]);
    let judge = |f: &Fitted| -> [Judged; 3] {
        std::array::from_fn(|k| {
            let (rows, sigma): (Vec<Sample>, Vec<[f64; 6]>) = f
                .test_used
                .iter()
                .zip(&f.test_sigma)
                .filter(|(&i, _)| third(speed(i)) == k)
                .map(|(&i, s)| (samples[i], *s))
                .unzip();
            Judged::of(&rows, &sigma)
        })
    };
    Terciles { edges_px_s, model: judge(fitted), pose_only: pose_only.map(judge) }
}

fn fit_with(samples: &[Sample], s: &Settings, roles: Roles, motion: Motion) -> Result<Fitted, String> {
    // Every later step works on each pose's σ widened for its motion, as the stage does.
    let widened: Vec<Sample> =
        samples.iter().map(|x| Sample { pose_sigma: motion.widen(&x.pose_sigma, x.speed_px_s), ..*x }).collect();
    let samples = &widened[..];
    let poses: Vec<[f64; 6]> = samples.iter().map(|r| r.x).collect();
    let (train_pool, validation_all, test_all) =
        (roles.samples(Role::Train), roles.samples(Role::Validation), roles.samples(Role::Test));
    let domain = uniform_domain(&poses, &train_pool, &s.training)?;
    let range = domain.range.clone();
    let (validation, validation_outside): (Vec<usize>, Vec<usize>) =
        validation_all.iter().partition(|&&i| range.contains(&samples[i].x));
    let (test, test_outside): (Vec<usize>, Vec<usize>) = test_all.iter().partition(|&&i| range.contains(&samples[i].x));
    if validation.len() < 30 || test.len() < 30 {
        return Err(format!(
            "{} validation and {} test samples inside the training range (blocks of {} s): too few to calibrate and judge the model (30 each); record a longer session or shorten training.block_s",
            validation.len(),
            test.len(),
            s.training.block_s
        ));
    }
    let train = &domain.selection.train;
    let [pos_size, ori_size] = s.fixed.map_or([None, None], |f| [Some(f[0]), Some(f[1])]);
    let (position, orientation) = std::thread::scope(|scope| {
        let p = scope.spawn(|| train_one(samples, train, &validation, 0..3, pos_size, s));
        let o = train_one(samples, train, &validation, 3..6, ori_size, s);
        (p.join().map_err(|_| "position network training panicked".to_string()).and_then(|r| r), o)
    });
    let (position, orientation) = (position?, orientation?);
    let val_shapes = shapes(samples, &validation, &position.network, &orientation.network)?;
    let test_shapes = shapes(samples, &test, &position.network, &orientation.network)?;
    // The model and the constant are scaled on the validation blocks; the pose's own
    // covariance is taken as it is.
    let scale_of =
        [scales(samples, &validation, &val_shapes[0]), [1.0; 6], scales(samples, &validation, &val_shapes[2])];
    let scaled = |shape: &[[f64; 6]], m: usize| -> Vec<[f64; 6]> {
        shape.iter().map(|v| std::array::from_fn(|d| v[d] * scale_of[m][d])).collect()
    };
    let judge = |rows: &[usize], shape: &[Vec<[f64; 6]>; 3]| -> [Judged; 3] {
        std::array::from_fn(|m| {
            Judged::of(&rows.iter().map(|&i| samples[i]).collect::<Vec<_>>(), &scaled(&shape[m], m))
        })
    };
    let scale = scale_of[0];
    // The rule beyond the box: the largest ratio the model gives over the session's poses in
    // it, and the model's σ at the box's nearest point for the held-out poses outside.
    let mut ratio = [0.0f64; 6];
    for x in poses.iter().filter(|x| range.contains(x)) {
        let f = log_ratio(&position.network, &orientation.network, x)?;
        for d in 0..6 {
            ratio[d] = ratio[d].max(scale[d] * f[d].exp());
        }
    }
    let in_box = |s: &Sample, nearest: &[f64; 6]| {
        log_ratio(&position.network, &orientation.network, nearest).map(|f| sigma_of(&scale, &s.pose_sigma, &f))
    };
    let held_validation = extrapolation::outside(samples, &validation_outside, &range, in_box)?;
    let held_test = extrapolation::outside(samples, &test_outside, &range, in_box)?;
    let (extrapolation, outside_judged) = extrapolation::choose(ratio, &held_validation, &held_test);
    Ok(Fitted {
        test_sigma: scaled(&test_shapes[0], 0),
        validation: judge(&validation, &val_shapes),
        test: judge(&test, &test_shapes),
        scale,
        blocks: [train_pool.len(), validation_all.len(), test_all.len()],
        domain,
        roles,
        position,
        orientation,
        range,
        extrapolation,
        validation_used: validation,
        test_used: test,
        validation_outside,
        test_outside,
        outside_judged,
        motion,
        terciles: Terciles { edges_px_s: [0.0; 2], model: Default::default(), pose_only: None },
    })
}
