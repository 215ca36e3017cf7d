//! The error model's training and validation sets (seed §4.2.2): a training set spread
//! uniformly over the range of every input dimension, checked by a χ² goodness-of-fit test
//! per dimension (the seed required p ≥ 0.45), and a random validation set from the rest.
//!
//! The seed does not say how it picked its uniform set. Here it is built greedily: each step
//! takes the sample that best evens the bin counts over all dimensions at once, then random
//! swaps keep any exchange that evens them further. Dimensions whose data cannot fill
//! every bin (a board never seen at some distance) end with a low p, which is reported.

use super::stats::uniformity_p;
use crate::maths::rng::Rng;

#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Indices into the samples given to [`select`].
    pub train: Vec<usize>,
    /// χ² uniformity p-value of the training set, per dimension.
    pub p_values: Vec<f64>,
    pub bins: usize,
    /// Per dimension: the range binned (lo, hi) and the training set's count in each bin.
    pub edges: Vec<(f64, f64)>,
    pub counts: Vec<Vec<usize>>,
    /// What the selection minimised, Σ_d χ²_d²: lower is more uniform.
    pub objective: f64,
}

impl Selection {
    /// Where dimension `d` falls short: its emptiest bin and what it holds.
    pub fn describe_bins(&self, d: usize) -> String {
        let (lo, hi) = self.edges[d];
        let w = (hi - lo) / self.bins as f64;
        let (b, c) = self.counts[d].iter().enumerate().min_by_key(|(_, c)| **c).map(|(b, c)| (b, *c)).unwrap_or((0, 0));
        let expected = self.train.len() as f64 / self.bins as f64;
        format!(
            "its bin {:.3} to {:.3} holds {c} samples where a uniform set has {expected:.0}",
            lo + w * b as f64,
            lo + w * (b + 1) as f64
        )
    }

    /// The least uniform dimension and its p.
    pub fn worst(&self) -> (usize, f64) {
        self.p_values.iter().copied().enumerate().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or((0, f64::NAN))
    }
}

/// A box: the lowest and the highest value of each dimension.
pub type Bounds<'a, const N: usize> = (&'a [f64; N], &'a [f64; N]);

/// Bin of each sample in each dimension: `bins` equal bins over the box `within`; None for a
/// sample outside it in any dimension.
fn bin_table<const N: usize>(x: &[[f64; N]], bins: usize, within: Bounds<N>) -> Vec<Option<[usize; N]>> {
    let (min, max) = within;
    x.iter()
        .map(|r| {
            (0..N).all(|d| (min[d]..=max[d]).contains(&r[d])).then(|| {
                std::array::from_fn(|d| {
                    let (lo, hi) = (min[d], max[d]);
                    if hi > lo {
                        (((r[d] - lo) / (hi - lo) * bins as f64).floor() as usize).min(bins - 1)
                    } else {
                        0
                    }
                })
            })
        })
        .collect()
}

/// Bin counts of a training set and each dimension's χ² statistic against `e` per bin. The
/// selection minimises Σ χ²_d², which presses hardest on the least uniform dimension (a plain
/// sum would trade it away against the easy ones).
#[derive(Clone)]
struct Counts<const N: usize> {
    c: Vec<[usize; N]>,
    e: f64,
    chi: [f64; N],
}

impl<const N: usize> Counts<N> {
    /// The change in Σ χ²_d² from adding (+1) or removing (−1) a sample in these bins.
    fn change(&self, bins: &[usize; N], sign: i32) -> f64 {
        (0..N)
            .map(|d| {
                let c = self.c[bins[d]][d] as f64;
                let dchi = (2.0 * sign as f64 * (c - self.e) + 1.0) / self.e;
                (self.chi[d] + dchi).powi(2) - self.chi[d].powi(2)
            })
            .sum()
    }

    fn apply(&mut self, bins: &[usize; N], sign: i32) {
        for d in 0..N {
            let c = self.c[bins[d]][d] as f64;
            self.chi[d] += (2.0 * sign as f64 * (c - self.e) + 1.0) / self.e;
            self.c[bins[d]][d] = (self.c[bins[d]][d] as i64 + sign as i64) as usize;
        }
    }
}

/// Up to `most_train` samples from those of `x` inside the box `within`, as uniform over
/// `bins` equal bins of every dimension of the box as they can be.
pub fn select<const N: usize>(
    x: &[[f64; N]],
    within: Bounds<N>,
    most_train: usize,
    bins: usize,
    seed: u64,
) -> Result<Selection, String> {
    if bins < 2 {
        return Err(format!("{bins} bins: the χ² check needs at least 2"));
    }
    let table = bin_table(x, bins, within);
    let edges = (0..N).map(|d| (within.0[d], within.1[d])).collect();
    let eligible: Vec<usize> = (0..x.len()).filter(|&i| table[i].is_some()).collect();
    let train_n = most_train.min(eligible.len());
    if train_n < 2 * bins {
        return Err(format!(
            "{} of {} samples inside the range: too few for a training set of two per bin in {bins} bins",
            eligible.len(),
            x.len()
        ));
    }
    let table: Vec<[usize; N]> = table.iter().map(|t| t.unwrap_or([0; N])).collect();
    let e = train_n as f64 / bins as f64;
    let mut rng = Rng::new(seed, 0);
    let mut order: Vec<usize> = eligible;
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let mut counts = Counts { c: vec![[0usize; N]; bins], e, chi: [bins as f64 * e; N] };
    let mut chosen = vec![false; x.len()];
    let mut train = Vec::with_capacity(train_n);
    while train.len() < train_n {
        let best = order
            .iter()
            .copied()
            .filter(|&i| !chosen[i])
            .min_by(|&a, &b| counts.change(&table[a], 1).total_cmp(&counts.change(&table[b], 1)))
            .expect("enough samples, checked above");
        chosen[best] = true;
        train.push(best);
        counts.apply(&table[best], 1);
    }
    // Swaps: for a random training sample, the outside sample that evens the counts most
    // in its place, if any does; until a round of trials changes nothing.
    for _round in 0..20 {
        let mut changed = false;
        for _ in 0..train_n {
            let s = (rng.next_u64() % train_n as u64) as usize;
            let out = train[s];
            let removal = counts.change(&table[out], -1);
            let mut after = counts.clone();
            after.apply(&table[out], -1);
            let best = order
                .iter()
                .copied()
                .filter(|&u| !chosen[u])
                .map(|u| (u, removal + after.change(&table[u], 1)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((into, _)) = best.filter(|b| b.1 < -1e-12) {
                after.apply(&table[into], 1);
                counts = after;
                chosen[out] = false;
                chosen[into] = true;
                train[s] = into;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let per_dim: Vec<Vec<usize>> = (0..N).map(|d| counts.c.iter().map(|c| c[d]).collect()).collect();
    let p_values = per_dim.iter().map(|c| uniformity_p(c)).collect();
    train.sort_unstable();
    let objective = counts.chi.iter().map(|c| c * c).sum();
    Ok(Selection { train, p_values, bins, edges, counts: per_dim, objective })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// From 3000 samples bunched towards the middle in three dimensions (sums of uniforms),
    /// a random 300 fails the χ² check badly, and 300 selected inside the box 0.05–1.95 pass at
    /// p ≥ 0.45 in every dimension.
    #[test]
    fn the_training_set_is_uniform_where_a_random_one_is_not() {
        let mut rng = Rng::new(5, 0);
        let x: Vec<[f64; 3]> = (0..3000).map(|_| std::array::from_fn(|_| rng.uniform() + rng.uniform())).collect();
        let s = select(&x, (&[0.05; 3], &[1.95; 3]), 300, 10, 1).unwrap();
        assert!(s.p_values.iter().all(|p| *p >= 0.45), "{:?}", s.p_values);
        let table = bin_table(&x[..300], 10, (&[0.0; 3], &[2.0; 3]));
        let counts: Vec<usize> = (0..10).map(|b| table.iter().filter(|t| t.unwrap()[0] == b).count()).collect();
        assert!(uniformity_p(&counts) < 0.01, "a random subset is not uniform: {counts:?}");
        assert_eq!(s.train.len(), 300);
        assert!(s.train.iter().all(|&i| x[i].iter().all(|v| (0.05..=1.95).contains(v))), "a sample outside the box");
    }
}
