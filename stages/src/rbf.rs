//! Radial-basis-function networks as Matlab's `newrb` builds them (the seed's error model,
//! Chapter 4): radbas(n) = exp(−n²) neurons with bias 0.8326/spread (so a neuron's output
//! falls to 0.5 at `spread` from its centre), added one at a time where the orthogonal
//! least-squares error reduction is largest, with a linear output layer (weights and bias)
//! refit by least squares after each addition; training stops when the mean squared error
//! is below the goal or the network has its most neurons.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// sqrt(−ln 0.5): radbas(0.8326) = 0.5.
pub const SPREAD_CONSTANT: f64 = 0.832_554_611_157_697_7;

/// The map of `mapminmax` onto [−1, 1], per row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MinMax {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
}

impl MinMax {
    /// Of each row of `m` (a dimension × samples matrix).
    pub fn of(m: &DMatrix<f64>) -> MinMax {
        let rows = 0..m.nrows();
        MinMax { min: rows.clone().map(|r| m.row(r).min()).collect(), max: rows.map(|r| m.row(r).max()).collect() }
    }

    pub fn apply(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |r, c| {
            let span = self.max[r] - self.min[r];
            if span > 0.0 { 2.0 * (m[(r, c)] - self.min[r]) / span - 1.0 } else { m[(r, c)] }
        })
    }

    pub fn reverse(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |r, c| {
            let span = self.max[r] - self.min[r];
            if span > 0.0 { (m[(r, c)] + 1.0) * span / 2.0 + self.min[r] } else { m[(r, c)] }
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Network {
    pub spread: f64,
    /// Neuron centres, one row each, in (normalised) input space.
    pub centres: Vec<Vec<f64>>,
    /// Output weights, one row per output, one column per neuron; and the output biases.
    pub weights: Vec<Vec<f64>>,
    pub bias: Vec<f64>,
    /// The maps of inputs and targets onto [−1, 1], if the network was trained with them.
    pub input_map: Option<MinMax>,
    pub target_map: Option<MinMax>,
    /// Training MSE after 0, 1, 2, … neurons (in the targets' own units, before any map).
    pub mse_history: Vec<f64>,
}

/// Training settings, as `newrb(P, T, goal, spread, max_neurons)` takes them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub goal: f64,
    pub spread: f64,
    pub max_neurons: usize,
    pub minmax: bool,
}

/// Activations of neurons at `centres` (rows) for inputs `x` (columns): neurons × samples.
fn activations(centres: &DMatrix<f64>, x: &DMatrix<f64>, b: f64) -> DMatrix<f64> {
    DMatrix::from_fn(centres.nrows(), x.ncols(), |i, j| {
        let d2: f64 = (0..x.nrows()).map(|r| (centres[(i, r)] - x[(r, j)]).powi(2)).sum();
        (-(d2.sqrt() * b).powi(2)).exp()
    })
}

/// Least squares of targets `t` (outputs × samples) on activations `a` plus a bias row:
/// (weights, bias).
fn solve_output(a: &DMatrix<f64>, t: &DMatrix<f64>) -> Result<(DMatrix<f64>, DVector<f64>), String> {
    let q = t.ncols();
    let mut design = DMatrix::<f64>::from_element(q, a.nrows() + 1, 1.0);
    for i in 0..a.nrows() {
        for j in 0..q {
            design[(j, i)] = a[(i, j)];
        }
    }
    let svd = design.svd(true, true);
    let solution = svd.solve(&t.transpose(), 1e-12).map_err(|e| format!("output layer least squares: {e}"))?;
    let k = a.nrows();
    let weights = solution.rows(0, k).transpose();
    let bias = solution.row(k).transpose();
    Ok((weights, bias))
}

fn mse(t: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    (t - y).iter().map(|v| v * v).sum::<f64>() / (t.nrows() * t.ncols()) as f64
}

/// Trains on inputs `p` (dimensions × samples) and targets `t` (outputs × samples).
pub fn train(p: &DMatrix<f64>, t: &DMatrix<f64>, s: Settings) -> Result<Network, String> {
    train_validated(p, t, s, None).map(|(n, _)| n)
}

/// [`train`], scoring the network on a validation set (inputs, targets) after each neuron:
/// the validation MSE after 0, 1, 2, … neurons, so one training sweeps every neuron count.
pub fn train_validated(p: &DMatrix<f64>, t: &DMatrix<f64>, s: Settings, validation: Option<(&DMatrix<f64>, &DMatrix<f64>)>) -> Result<(Network, Vec<f64>), String> {
    let q = p.ncols();
    if q == 0 || t.ncols() != q {
        return Err(format!("{q} input samples and {} target samples: expected the same number, at least 1", t.ncols()));
    }
    if !(s.spread.is_finite() && s.spread > 0.0) {
        return Err(format!("spread {}: expected a positive number", s.spread));
    }
    let (input_map, target_map) = if s.minmax { (Some(MinMax::of(p)), Some(MinMax::of(t))) } else { (None, None) };
    let pn = input_map.as_ref().map_or_else(|| p.clone(), |m| m.apply(p));
    let tn = target_map.as_ref().map_or_else(|| t.clone(), |m| m.apply(t));
    let b = SPREAD_CONSTANT / s.spread;
    let unmap = |y: DMatrix<f64>| target_map.as_ref().map_or_else(|| y.clone(), |m| m.reverse(&y));

    // Zero neurons: the output is the targets' mean.
    let (mut w2, mut b2) = solve_output(&DMatrix::zeros(0, q), &tn)?;
    let mut history = vec![mse(t, &unmap(predict_raw(&DMatrix::zeros(0, p.nrows()), &w2, &b2, &pn, b)))];
    if let Some((vp, vt)) = validation {
        if vp.nrows() != p.nrows() || vt.nrows() != t.nrows() || vp.ncols() != vt.ncols() {
            return Err(format!("validation set of {}×{} inputs and {}×{} targets for a network of {} inputs and {} outputs", vp.nrows(), vp.ncols(), vt.nrows(), vt.ncols(), p.nrows(), t.nrows()));
        }
    }
    let validation = validation.map(|(vp, vt)| (input_map.as_ref().map_or_else(|| vp.clone(), |m| m.apply(vp)), vt));
    let score = |centres: &DMatrix<f64>, w2: &DMatrix<f64>, b2: &DVector<f64>| validation.as_ref().map(|(vpn, vt)| mse(vt, &unmap(predict_raw(centres, w2, b2, vpn, b))));
    let mut validation_history: Vec<f64> = score(&DMatrix::zeros(0, p.nrows()), &w2, &b2).into_iter().collect();
    // Column j of `cand` is the activation over all samples of a neuron centred at sample j,
    // orthogonalised against the neurons chosen so far (`chosen_w`).
    let mut cand = activations(&pn.transpose(), &pn, b).transpose();
    let d = tn.transpose(); // samples × outputs
    let dd: Vec<f64> = (0..d.ncols()).map(|o| d.column(o).norm_squared()).collect();
    let mut left: Vec<usize> = (0..q).collect();
    let mut centres_idx: Vec<usize> = Vec::new();
    let mut chosen_w: Vec<DVector<f64>> = Vec::new();
    let max = s.max_neurons.min(q);
    while centres_idx.len() < max && history.last().is_some_and(|m| *m >= s.goal) {
        if let Some(w) = chosen_w.last() {
            let ww = w.norm_squared();
            if ww > 0.0 {
                for c in 0..cand.ncols() {
                    let a = w.dot(&cand.column(c)) / ww;
                    let col = cand.column(c) - w * a;
                    cand.set_column(c, &col);
                }
            }
        }
        // The error reduction of each candidate: Σ over outputs of ((cᵀd)² / (dd·cᵀc))².
        let mut best = (0usize, f64::NEG_INFINITY);
        for c in 0..cand.ncols() {
            let pp = cand.column(c).norm_squared();
            let score: f64 = (0..d.ncols())
                .map(|o| {
                    let e = cand.column(c).dot(&d.column(o)).powi(2) / (dd[o] * pp);
                    if e.is_finite() { e * e } else { 0.0 }
                })
                .sum();
            if score > best.1 {
                best = (c, score);
            }
        }
        let pick = best.0;
        chosen_w.push(cand.column(pick).into_owned());
        cand = cand.remove_column(pick);
        centres_idx.push(left.remove(pick));
        let centres = DMatrix::from_fn(centres_idx.len(), p.nrows(), |i, r| pn[(r, centres_idx[i])]);
        let a1 = activations(&centres, &pn, b);
        (w2, b2) = solve_output(&a1, &tn)?;
        history.push(mse(t, &unmap(predict_raw(&centres, &w2, &b2, &pn, b))));
        validation_history.extend(score(&centres, &w2, &b2));
    }
    let centres: Vec<Vec<f64>> = centres_idx.iter().map(|&j| pn.column(j).iter().copied().collect()).collect();
    let network = Network {
        spread: s.spread,
        centres,
        weights: (0..w2.nrows()).map(|o| w2.row(o).iter().copied().collect()).collect(),
        bias: b2.iter().copied().collect(),
        input_map,
        target_map,
        mse_history: history,
    };
    Ok((network, validation_history))
}

fn predict_raw(centres: &DMatrix<f64>, w2: &DMatrix<f64>, b2: &DVector<f64>, x: &DMatrix<f64>, b: f64) -> DMatrix<f64> {
    let a1 = activations(centres, x, b);
    let mut y = w2 * a1;
    for mut col in y.column_iter_mut() {
        col += b2;
    }
    y
}

impl Network {
    /// Outputs (outputs × samples) for inputs `x` (dimensions × samples), in target units.
    pub fn predict(&self, x: &DMatrix<f64>) -> Result<DMatrix<f64>, String> {
        let dims = self.centres.first().map_or(x.nrows(), Vec::len);
        if x.nrows() != dims {
            return Err(format!("{} input columns for a network of {dims}", x.nrows()));
        }
        let xn = self.input_map.as_ref().map_or_else(|| x.clone(), |m| m.apply(x));
        let centres = DMatrix::from_fn(self.centres.len(), dims, |i, r| self.centres[i][r]);
        let w2 = DMatrix::from_fn(self.bias.len(), self.centres.len(), |o, i| self.weights[o][i]);
        let y = predict_raw(&centres, &w2, &DVector::from_vec(self.bias.clone()), &xn, SPREAD_CONSTANT / self.spread);
        Ok(self.target_map.as_ref().map_or_else(|| y.clone(), |m| m.reverse(&y)))
    }
}
