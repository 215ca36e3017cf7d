//! Levenberg–Marquardt (MINPACK's, from the `levenberg-marquardt` crate) over a displacement
//! from a starting point, with the Jacobian by central differences: what the study's joint
//! refinement and the flight comparison's offset fit both are. A problem says only what its
//! residuals are at a displacement and how far to step each parameter.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, VecStorage, U1};

pub trait Problem: Sync {
    /// The residuals at displacement `d` from the start, into `out` (always as many).
    fn residuals(&self, d: &[f64], out: &mut Vec<f64>);
    /// Central-difference step per parameter: far below its uncertainty, far above rounding.
    fn steps(&self) -> &[f64];
}

/// ∂residuals/∂d at `d`, its columns shared out over the cores (each is two evaluations of
/// every residual: most of a refinement's time).
pub fn jacobian(p: &dyn Problem, d: &[f64]) -> DMatrix<f64> {
    let steps = p.steps();
    let column = |c: usize, plus: &mut Vec<f64>, minus: &mut Vec<f64>| {
        let (h, mut x) = (steps[c], d.to_vec());
        x[c] = d[c] + h;
        p.residuals(&x, plus);
        x[c] = d[c] - h;
        p.residuals(&x, minus);
        DVector::from_iterator(plus.len(), plus.iter().zip(minus.iter()).map(|(a, b)| (a - b) / (2.0 * h)))
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, steps.len().max(1));
    let mut columns: Vec<(usize, DVector<f64>)> = std::thread::scope(|scope| {
        let column = &column;
        let workers: Vec<_> = (0..cores)
            .map(|w| {
                scope.spawn(move || {
                    let (mut plus, mut minus) = (Vec::new(), Vec::new());
                    (w..steps.len()).step_by(cores).map(|c| (c, column(c, &mut plus, &mut minus))).collect::<Vec<_>>()
                })
            })
            .collect();
        workers.into_iter().flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))).collect()
    });
    columns.sort_by_key(|(c, _)| *c);
    DMatrix::from_columns(&columns.into_iter().map(|(_, v)| v).collect::<Vec<_>>())
}

/// The solution's displacement, its cost (½ Σ r², as MINPACK reports it) and the residual
/// evaluations used; `patience` bounds them at patience × (parameters + 1).
pub fn minimize(p: &dyn Problem, patience: usize) -> Result<(Vec<f64>, f64, usize), String> {
    let adapter = Adapter { p, d: DVector::zeros(p.steps().len()) };
    let (adapter, report) = LevenbergMarquardt::new().with_patience(patience.max(1)).minimize(adapter);
    if report.termination.was_usage_issue() || !report.objective_function.is_finite() {
        return Err(format!("Levenberg–Marquardt failed: {:?}", report.termination));
    }
    Ok((adapter.d.iter().copied().collect(), report.objective_function, report.number_of_evaluations))
}

struct Adapter<'a> {
    p: &'a dyn Problem,
    d: DVector<f64>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Adapter<'_> {
    type ResidualStorage = VecStorage<f64, Dyn, U1>;
    type JacobianStorage = VecStorage<f64, Dyn, Dyn>;
    type ParameterStorage = VecStorage<f64, Dyn, U1>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.d.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.d.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let mut r = Vec::new();
        self.p.residuals(self.d.as_slice(), &mut r);
        Some(DVector::from_vec(r))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        Some(jacobian(self.p, self.d.as_slice()))
    }
}

/// The covariance of a least-squares fit whose residuals are correlated within blocks of
/// rows (and not across them): the sandwich A⁻¹·B·A⁻¹, with `a_inv` = (JᵀJ)⁻¹ and B the
/// spread of J_gᵀr_g over the blocks, with the usual small-sample correction G/(G − 1).
/// Right for any size and weighting of the residuals. At least two blocks.
pub fn block_sandwich(
    j: nalgebra::DMatrixView<f64>,
    r: &[f64],
    blocks: &[std::ops::Range<usize>],
    a_inv: &DMatrix<f64>,
) -> DMatrix<f64> {
    let p = j.ncols();
    let mut b = DMatrix::<f64>::zeros(p, p);
    for rows in blocks {
        let g = j.rows(rows.start, rows.len()).transpose() * DVector::from_column_slice(&r[rows.clone()]);
        b += &g * g.transpose();
    }
    let g = blocks.len() as f64;
    b *= g / (g - 1.0);
    a_inv * b * a_inv
}

/// The block jackknife of a least-squares fit whose residuals are correlated within blocks
/// of rows: each block left out in turn, the fit moved by one Gauss–Newton step,
/// (A − J_gᵀJ_g)⁻¹·J_gᵀr_g, and the spread of those moves, (G − 1)/G·Σ(d − d̄)(d − d̄)ᵀ. It is
/// [`block_sandwich`] with each block's lever on the fit counted: a block that alone shows
/// something the others do not moves the fit more when it is left out, where the sandwich
/// weighs it as any other. `a` is the fit's whole JᵀJ (priors' rows included); `j` and `r`
/// hold the rows the blocks index. None if a block cannot be left out (without it A is
/// singular).
pub fn block_jackknife(
    j: nalgebra::DMatrixView<f64>,
    r: &[f64],
    blocks: &[std::ops::Range<usize>],
    a: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let p = j.ncols();
    let g = blocks.len() as f64;
    let moves = blocks
        .iter()
        .map(|rows| {
            let jg = j.rows(rows.start, rows.len());
            let score = jg.transpose() * DVector::from_column_slice(&r[rows.clone()]);
            (a - jg.transpose() * jg).try_inverse().map(|inv| inv * score)
        })
        .collect::<Option<Vec<_>>>()?;
    let mean = moves.iter().fold(DVector::<f64>::zeros(p), |m, d| m + d) / g;
    let spread = moves.iter().fold(DMatrix::<f64>::zeros(p, p), |v, d| v + (d - &mean) * (d - &mean).transpose());
    Some(spread * ((g - 1.0) / g))
}
