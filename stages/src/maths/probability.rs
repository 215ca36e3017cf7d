//! Tail probabilities of the distributions the tests of the study and the flights use.

use statrs::distribution::{ChiSquared, ContinuousCDF};

/// P(χ²_k > x).
pub fn chi2_sf(x: f64, k: f64) -> f64 {
    match ChiSquared::new(k) {
        Ok(d) if x > 0.0 => d.sf(x),
        Ok(_) => 1.0,
        Err(_) => f64::NAN,
    }
}
