//! Levenberg–Marquardt (MINPACK's, from the `levenberg-marquardt` crate) over a displacement
//! from a starting point, with the Jacobian by central differences: what the study's joint
//! refinement and the flight comparison's offset fit both are. A problem says only what its
//! residuals are at a displacement and how far to step each parameter.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, VecStorage, U1};

pub trait Problem {
    /// The residuals at displacement `d` from the start, into `out` (always as many).
    fn residuals(&self, d: &[f64], out: &mut Vec<f64>);
    /// Central-difference step per parameter: far below its uncertainty, far above rounding.
    fn steps(&self) -> &[f64];
}

/// ∂residuals/∂d at `d`.
pub fn jacobian(p: &dyn Problem, d: &[f64]) -> DMatrix<f64> {
    let (mut plus, mut minus) = (Vec::new(), Vec::new());
    let mut x = d.to_vec();
    let mut columns = Vec::with_capacity(d.len());
    for (c, h) in p.steps().iter().enumerate() {
        x[c] = d[c] + h;
        p.residuals(&x, &mut plus);
        x[c] = d[c] - h;
        p.residuals(&x, &mut minus);
        x[c] = d[c];
        columns.push(DVector::from_iterator(plus.len(), plus.iter().zip(&minus).map(|(a, b)| (a - b) / (2.0 * h))));
    }
    DMatrix::from_columns(&columns)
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
