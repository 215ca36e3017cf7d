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
            if span > 0.0 {
                2.0 * (m[(r, c)] - self.min[r]) / span - 1.0
            } else {
                m[(r, c)]
            }
        })
    }

    pub fn reverse(&self, m: &DMatrix<f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |r, c| {
            let span = self.max[r] - self.min[r];
            if span > 0.0 {
                (m[(r, c)] + 1.0) * span / 2.0 + self.min[r]
            } else {
                m[(r, c)]
            }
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

/// The linear output layer's least squares (weights and bias on the activations), grown
/// one neuron at a time as newrb refits it after every neuron. The design's columns (the
/// bias's ones, then each neuron's activation over the samples) are orthonormalised as they
/// come (Gram–Schmidt, done twice for accuracy), so a neuron costs O(samples × neurons)
/// where a fresh solve costs O(samples × neurons²). A column within 1e-10 of the span of
/// the ones before adds nothing to the fit and gets weight 0.
struct OutputLayer {
    /// Orthonormal basis of the independent columns, each over the samples.
    basis: Vec<DVector<f64>>,
    /// Per design column: its coefficients on the basis so far (R's column), None if dependent.
    r: Vec<Option<Vec<f64>>>,
    /// The targets' coefficients on each basis vector, per output.
    coef: Vec<Vec<f64>>,
    /// The fit at the training samples: samples × outputs (normalised units).
    fitted: DMatrix<f64>,
}

impl OutputLayer {
    /// The bias alone, for targets `d` (samples × outputs): the fit is their mean.
    fn new(d: &DMatrix<f64>) -> OutputLayer {
        let mut layer = OutputLayer {
            basis: Vec::new(),
            r: Vec::new(),
            coef: Vec::new(),
            fitted: DMatrix::zeros(d.nrows(), d.ncols()),
        };
        layer.add(DVector::from_element(d.nrows(), 1.0), d);
        layer
    }

    /// Adds a design column: a neuron's activation over the samples.
    fn add(&mut self, column: DVector<f64>, d: &DMatrix<f64>) {
        let norm0 = column.norm();
        let mut v = column;
        let mut r = vec![0.0; self.basis.len()];
        for _ in 0..2 {
            for (k, q) in self.basis.iter().enumerate() {
                let c = q.dot(&v);
                r[k] += c;
                v.axpy(-c, q, 1.0);
            }
        }
        let norm = v.norm();
        if !(norm > 1e-10 * norm0) {
            self.r.push(None);
            return;
        }
        v /= norm;
        r.push(norm);
        let coef: Vec<f64> = d.column_iter().map(|t| v.dot(&t)).collect();
        for (o, c) in coef.iter().enumerate() {
            self.fitted.column_mut(o).axpy(*c, &v, 1.0);
        }
        self.basis.push(v);
        self.coef.push(coef);
        self.r.push(Some(r));
    }

    /// (weights: outputs × neurons, bias: outputs), by back substitution through R.
    fn weights(&self) -> (DMatrix<f64>, DVector<f64>) {
        let outputs = self.fitted.ncols();
        let independent: Vec<(usize, &Vec<f64>)> =
            self.r.iter().enumerate().filter_map(|(c, r)| r.as_ref().map(|r| (c, r))).collect();
        let mut beta = DMatrix::<f64>::zeros(outputs, self.r.len());
        for o in 0..outputs {
            for j in (0..independent.len()).rev() {
                let mut v = self.coef[j][o];
                for (col, r) in independent.iter().skip(j + 1) {
                    v -= r[j] * beta[(o, *col)];
                }
                let (col, r) = independent[j];
                beta[(o, col)] = v / r[j];
            }
        }
        (beta.columns(1, self.r.len() - 1).into_owned(), beta.column(0).into_owned())
    }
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
pub fn train_validated(
    p: &DMatrix<f64>,
    t: &DMatrix<f64>,
    s: Settings,
    validation: Option<(&DMatrix<f64>, &DMatrix<f64>)>,
) -> Result<(Network, Vec<f64>), String> {
    let q = p.ncols();
    if q == 0 || t.ncols() != q {
        return Err(format!(
            "{q} input samples and {} target samples: expected the same number, at least 1",
            t.ncols()
        ));
    }
    if !(s.spread.is_finite() && s.spread > 0.0) {
        return Err(format!("spread {}: expected a positive number", s.spread));
    }
    let (input_map, target_map) = if s.minmax { (Some(MinMax::of(p)), Some(MinMax::of(t))) } else { (None, None) };
    let pn = input_map.as_ref().map_or_else(|| p.clone(), |m| m.apply(p));
    let tn = target_map.as_ref().map_or_else(|| t.clone(), |m| m.apply(t));
    let b = SPREAD_CONSTANT / s.spread;
    let unmap = |y: DMatrix<f64>| target_map.as_ref().map_or_else(|| y.clone(), |m| m.reverse(&y));

    let d = tn.transpose(); // samples × outputs
                            // Zero neurons: the output is the targets' mean (the bias column alone).
    let mut output = OutputLayer::new(&d);
    let fitted = |output: &OutputLayer| unmap(output.fitted.transpose());
    let mut history = vec![mse(t, &fitted(&output))];
    if let Some((vp, vt)) = validation {
        if vp.nrows() != p.nrows() || vt.nrows() != t.nrows() || vp.ncols() != vt.ncols() {
            return Err(format!(
                "validation set of {}×{} inputs and {}×{} targets for a network of {} inputs and {} outputs",
                vp.nrows(),
                vp.ncols(),
                vt.nrows(),
                vt.ncols(),
                p.nrows(),
                t.nrows()
            ));
        }
    }
    // The validation inputs, and each chosen neuron's activation over them (one row each).
    let validation = validation.map(|(vp, vt)| (input_map.as_ref().map_or_else(|| vp.clone(), |m| m.apply(vp)), vt));
    let mut validation_act: Vec<DVector<f64>> = Vec::new();
    let score = |output: &OutputLayer, act: &[DVector<f64>]| {
        validation.as_ref().map(|(_, vt)| {
            let (w2, b2) = output.weights();
            let y = DMatrix::from_fn(w2.nrows(), vt.ncols(), |o, j| {
                b2[o] + act.iter().enumerate().map(|(k, a)| w2[(o, k)] * a[j]).sum::<f64>()
            });
            mse(vt, &unmap(y))
        })
    };
    let mut validation_history: Vec<f64> = score(&output, &validation_act).into_iter().collect();
    // Column j of `cand` is the activation over all samples of a neuron centred at sample j,
    // orthogonalised against the neurons chosen so far (`chosen_w`).
    let mut cand = activations(&pn.transpose(), &pn, b).transpose();
    let dd: Vec<f64> = (0..d.ncols()).map(|o| d.column(o).norm_squared()).collect();
    let mut left: Vec<usize> = (0..q).collect();
    let mut centres_idx: Vec<usize> = Vec::new();
    let mut chosen_w: Option<DVector<f64>> = None;
    let max = s.max_neurons.min(q);
    while centres_idx.len() < max && history.last().is_some_and(|m| *m >= s.goal) {
        if let Some(w) = &chosen_w {
            let ww = w.norm_squared();
            if ww > 0.0 {
                for mut col in cand.column_iter_mut() {
                    let a = w.dot(&col) / ww;
                    col.axpy(-a, w, 1.0);
                }
            }
        }
        // The error reduction of each candidate: Σ over outputs of ((cᵀd)² / (dd·cᵀc))².
        let mut best = (0usize, f64::NEG_INFINITY);
        for (c, col) in cand.column_iter().enumerate() {
            let pp = col.norm_squared();
            let score: f64 = (0..d.ncols())
                .map(|o| {
                    let e = col.dot(&d.column(o)).powi(2) / (dd[o] * pp);
                    if e.is_finite() {
                        e * e
                    } else {
                        0.0
                    }
                })
                .sum();
            if score > best.1 {
                best = (c, score);
            }
        }
        let pick = best.0;
        chosen_w = Some(cand.column(pick).into_owned());
        cand = cand.remove_column(pick);
        let centre = left.remove(pick);
        centres_idx.push(centre);
        let at = |x: &DMatrix<f64>| activations(&DMatrix::from_fn(1, p.nrows(), |_, r| pn[(r, centre)]), x, b);
        output.add(at(&pn).row(0).transpose(), &d);
        history.push(mse(t, &fitted(&output)));
        if let Some((vpn, _)) = &validation {
            validation_act.push(at(vpn).row(0).transpose());
        }
        validation_history.extend(score(&output, &validation_act));
    }
    let (w2, b2) = output.weights();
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
