//! The error model's training and validation sets (seed §4.2.2): a training set spread
//! uniformly over the range of every input dimension, checked by a χ² goodness-of-fit test
//! per dimension (the seed required p ≥ 0.45), and a random validation set from the rest.
//!
//! The seed does not say how it picked its uniform set. Here it is built greedily: each step
//! takes the sample that best evens the bin counts over all dimensions at once, then random
//! swaps keep any exchange that evens them further. Dimensions whose data cannot fill
//! every bin (a board never seen at some distance) end with a low p, which is reported.

use super::stats::uniformity_p;
use crate::trajectory::Rng;

#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    pub train: Vec<usize>,
    pub validation: Vec<usize>,
    /// χ² uniformity p-value of the training set, per dimension.
    pub p_values: Vec<f64>,
    pub bins: usize,
}

/// Bin of each sample in each dimension: `bins` equal bins over that dimension's range.
fn bin_table<const N: usize>(x: &[[f64; N]], bins: usize) -> Vec<[usize; N]> {
    let lo: [f64; N] = std::array::from_fn(|d| x.iter().map(|r| r[d]).fold(f64::INFINITY, f64::min));
    let hi: [f64; N] = std::array::from_fn(|d| x.iter().map(|r| r[d]).fold(f64::NEG_INFINITY, f64::max));
    x.iter().map(|r| std::array::from_fn(|d| if hi[d] > lo[d] { (((r[d] - lo[d]) / (hi[d] - lo[d]) * bins as f64) as usize).min(bins - 1) } else { 0 })).collect()
}

pub fn select<const N: usize>(x: &[[f64; N]], train_n: usize, validation_n: usize, bins: usize, seed: u64) -> Result<Selection, String> {
    if bins < 2 || train_n < bins {
        return Err(format!("{train_n} training samples in {bins} bins: expected at least 2 bins and a sample per bin"));
    }
    if x.len() < train_n + validation_n {
        return Err(format!("{} samples: too few for {train_n} training and {validation_n} validation samples", x.len()));
    }
    let table = bin_table(x, bins);
    let e = train_n as f64 / bins as f64;
    let mut counts = vec![[0usize; N]; bins];
    let mut rng = Rng::new(seed, 0);
    let mut order: Vec<usize> = (0..x.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    // Change in Σ (count − e)² from adding (+1) or removing (−1) sample i.
    let delta = |counts: &Vec<[usize; N]>, i: usize, sign: f64| -> f64 { (0..N).map(|d| 2.0 * sign * (counts[table[i][d]][d] as f64 - e) + 1.0).sum() };
    let mut chosen = vec![false; x.len()];
    let mut train = Vec::with_capacity(train_n);
    while train.len() < train_n {
        let best = order.iter().copied().filter(|&i| !chosen[i]).min_by(|&a, &b| delta(&counts, a, 1.0).total_cmp(&delta(&counts, b, 1.0))).expect("enough samples, checked above");
        chosen[best] = true;
        train.push(best);
        for d in 0..N {
            counts[table[best][d]][d] += 1;
        }
    }
    let rest: Vec<usize> = order.iter().copied().filter(|&i| !chosen[i]).collect();
    for _ in 0..40 * train_n {
        let (s, u) = ((rng.next_u64() % train_n as u64) as usize, rest[(rng.next_u64() % rest.len() as u64) as usize]);
        let (out, into) = (train[s], u);
        if chosen[into] {
            continue;
        }
        // Σ change of removing `out` then adding `into`.
        let mut after = counts.clone();
        for d in 0..N {
            after[table[out][d]][d] -= 1;
        }
        if delta(&counts, out, -1.0) + delta(&after, into, 1.0) < 0.0 {
            for d in 0..N {
                after[table[into][d]][d] += 1;
            }
            counts = after;
            chosen[out] = false;
            chosen[into] = true;
            train[s] = into;
        }
    }
    let validation: Vec<usize> = order.iter().copied().filter(|&i| !chosen[i]).take(validation_n).collect();
    let p_values = (0..N).map(|d| uniformity_p(&counts.iter().map(|c| c[d]).collect::<Vec<_>>())).collect();
    train.sort_unstable();
    Ok(Selection { train, validation, p_values, bins })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// From 3000 samples bunched towards the middle in three dimensions (sums of uniforms),
    /// a random 300 fails the χ² check badly, the selected 300 pass at p ≥ 0.45 in every
    /// dimension, and the validation set is disjoint from it.
    #[test]
    fn the_training_set_is_uniform_where_a_random_one_is_not() {
        let mut rng = Rng::new(5, 0);
        let x: Vec<[f64; 3]> = (0..3000).map(|_| std::array::from_fn(|_| rng.uniform() + rng.uniform())).collect();
        let s = select(&x, 300, 300, 10, 1).unwrap();
        assert!(s.p_values.iter().all(|p| *p >= 0.45), "{:?}", s.p_values);
        let random: Vec<[f64; 3]> = x[..300].to_vec();
        let table = bin_table(&random, 10);
        let counts: Vec<usize> = (0..10).map(|b| table.iter().filter(|t| t[0] == b).count()).collect();
        assert!(uniformity_p(&counts) < 0.01, "a random subset is not uniform: {counts:?}");
        assert_eq!(s.validation.len(), 300);
        assert!(s.validation.iter().all(|v| !s.train.contains(v)));
    }
}
