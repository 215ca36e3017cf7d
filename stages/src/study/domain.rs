//! Where in pose space the error model is trained: the largest box in which a uniform
//! training set can be drawn.
//!
//! The seed trained on a set uniform over the range of every dimension (χ² p ≥ 0.45, §4.2.2).
//! A hand-held session is never uniform: the middle of each range is visited often and its
//! ends rarely, and a set uniform from end to end may not exist. Then, rather than refuse the
//! session, the box is shrunk: each dimension in turn is cut to its widest stretch whose
//! bins all hold enough of the training pool for a uniform set of `min_samples` (sparse ends
//! go; a hole keeps the side with more poses), across dimensions until none moves, starting
//! from each dimension in turn (one order can leave a dimension too lumpy for any stretch);
//! then the set is drawn, and if it is not uniform enough the bins are asked for more (the
//! box keeps as much of the session as it can, and the training set is as large as that box
//! allows). What was cut, and how many of the session's poses it leaves outside, is
//! reported; poses outside get an extrapolated band
//! ([`crate::study::extrapolation`]).

use serde::{Deserialize, Serialize};

use super::sample::{Training, INPUTS};
use super::selection::{self, Selection};

/// A box of pose space: the lowest and highest of each dimension (x, y, z in m; roll, pitch,
/// yaw in deg).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub min: [f64; 6],
    pub max: [f64; 6],
}

impl Range {
    /// The smallest box holding every one of `x`.
    pub fn of<'a>(x: impl Iterator<Item = &'a [f64; 6]> + Clone) -> Range {
        Range {
            min: std::array::from_fn(|d| x.clone().map(|r| r[d]).fold(f64::INFINITY, f64::min)),
            max: std::array::from_fn(|d| x.clone().map(|r| r[d]).fold(f64::NEG_INFINITY, f64::max)),
        }
    }

    pub fn contains(&self, x: &[f64; 6]) -> bool {
        x.iter().zip(self.min.iter().zip(&self.max)).all(|(v, (lo, hi))| v >= lo && v <= hi)
    }

    /// The nearest point of the box.
    pub fn clamp(&self, x: &[f64; 6]) -> [f64; 6] {
        std::array::from_fn(|d| x[d].clamp(self.min[d], self.max[d].max(self.min[d])))
    }

    /// How far outside the box `x` is, in widths of the box: the largest over the dimensions
    /// of the distance past the nearer face over the box's width there; 0 inside.
    pub fn outside_by(&self, x: &[f64; 6]) -> f64 {
        (0..6)
            .map(|d| {
                let past = (self.min[d] - x[d]).max(x[d] - self.max[d]).max(0.0);
                let width = self.max[d] - self.min[d];
                if past == 0.0 {
                    0.0
                } else if width > 0.0 {
                    past / width
                } else {
                    f64::INFINITY
                }
            })
            .fold(0.0, f64::max)
    }

    fn bounds(&self) -> selection::Bounds<'_, 6> {
        (&self.min, &self.max)
    }
}

/// One end of one dimension moved in, as the study reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct Cut {
    pub dim: usize,
    /// The session's range in this dimension, and the box's.
    pub session: (f64, f64),
    pub kept: (f64, f64),
}

/// The training set and the box it is uniform in.
#[derive(Debug, Clone, PartialEq)]
pub struct Domain {
    pub range: Range,
    /// The session's own range, where the search started.
    pub session: Range,
    /// Dimensions whose box is narrower than the session's.
    pub cuts: Vec<Cut>,
    /// The session's poses outside the box, of all.
    pub outside: usize,
    pub poses: usize,
    /// Indices into the session's samples.
    pub selection: Selection,
    /// (samples asked for, the lowest χ² p reached) for each training-set size tried in the box.
    pub tried: Vec<(usize, f64)>,
    /// Rounds of the search that cut the box (0: not cut).
    pub steps: usize,
}

/// Per dimension, the ends a box may be cut at are tried in steps of this share of the
/// poses inside, over at most [`MOST_CUT`] of them at each end.
const STEP_SHARE: f64 = 0.01;
const MOST_CUT: f64 = 0.45;
/// Rounds of tightening: each asks every bin for a quarter more poses than the last.
const ROUNDS: usize = 12;

/// The pool's samples inside `range`, their poses, and the selection of `n` among them.
fn try_box(
    x: &[[f64; 6]],
    pool: &[usize],
    range: &Range,
    n: usize,
    s: &Training,
) -> Result<(Selection, Vec<usize>), String> {
    let inside: Vec<usize> = pool.iter().copied().filter(|&i| range.contains(&x[i])).collect();
    let poses: Vec<[f64; 6]> = inside.iter().map(|&i| x[i]).collect();
    let sel = selection::select(&poses, range.bounds(), n, s.bins, s.seed)?;
    Ok((sel, inside))
}

/// The training sizes tried in a box, largest first: `samples`, then four fifths of it at a
/// time, down to `min_samples`.
fn sizes(s: &Training) -> Vec<usize> {
    let mut v = vec![s.samples.max(s.min_samples)];
    while let Some(&n) = v.last().filter(|&&n| n > s.min_samples) {
        v.push((n * 4 / 5).max(s.min_samples));
    }
    v
}

/// The largest training set `pool` (indices into `x`, the session's poses) gives uniformly in
/// `range`, if one of at least `min_samples` reaches `min_p`: the selection (indices into `x`)
/// and what each size tried gave; else the last selection tried.
// Called a few times per study: an error the size of a selection costs nothing.
#[allow(clippy::result_large_err)]
fn largest_set(
    x: &[[f64; 6]],
    pool: &[usize],
    range: &Range,
    s: &Training,
) -> Result<(Selection, Vec<(usize, f64)>), (Option<Selection>, String)> {
    let mut tried = Vec::new();
    let mut last = None;
    for n in sizes(s) {
        let (sel, inside) = try_box(x, pool, range, n, s).map_err(|e| (None, e))?;
        let worst = sel.worst().1;
        tried.push((sel.train.len(), worst));
        if worst >= s.min_p && sel.train.len() >= s.min_samples {
            let train = sel.train.iter().map(|&k| inside[k]).collect();
            return Ok((Selection { train, ..sel }, tried));
        }
        last = Some(sel);
    }
    Err((last, String::new()))
}

/// The widest stretch of a dimension now `lo..hi` (the most of `v`, the pool's values there,
/// sorted) whose `bins` equal bins each hold at least `least` of them; an end not cut stays
/// where it was.
fn stretch(v: &[f64], (lo, hi): (f64, f64), bins: usize, least: usize) -> Option<(f64, f64, usize)> {
    let n = v.len();
    let step = ((n as f64 * STEP_SHARE).ceil() as usize).max(1);
    let most = (n as f64 * MOST_CUT) as usize;
    let count = |a: f64, b: f64| v.partition_point(|x| *x <= b) - v.partition_point(|x| *x < a);
    let mut best: Option<(f64, f64, usize)> = None;
    for i in (0..=most.min(n.saturating_sub(1))).step_by(step) {
        for j in (0..=most.min(n.saturating_sub(1))).step_by(step) {
            let (a, b) = (if i == 0 { lo } else { v[i] }, if j == 0 { hi } else { v[n - 1 - j] });
            if b <= a || best.is_some_and(|(_, _, kept)| n - i - j <= kept) {
                continue;
            }
            let w = (b - a) / bins as f64;
            let full = (0..bins).all(|k| {
                let (lo, hi) = (a + w * k as f64, if k + 1 == bins { b } else { a + w * (k + 1) as f64 });
                let c = if k + 1 == bins {
                    count(lo, hi)
                } else {
                    count(lo, hi) - usize::from(v.binary_search_by(|x| x.total_cmp(&hi)).is_ok())
                };
                c >= least
            });
            if full {
                best = Some((a, b, count(a, b)));
            }
        }
    }
    best
}

/// The largest box whose every dimension's bins each hold at least `least` of the pool's
/// poses inside it: each dimension cut in turn, from dimension `first` on, to its widest such
/// stretch, until none moves. None if a dimension has no such stretch left.
fn marginal_box(
    x: &[[f64; 6]],
    pool: &[usize],
    start: &Range,
    bins: usize,
    least: usize,
    first: usize,
) -> Option<Range> {
    let mut range = start.clone();
    for _ in 0..20 {
        let before = range.clone();
        for d in (first..first + 6).map(|d| d % 6) {
            let mut v: Vec<f64> = pool.iter().map(|&i| x[i]).filter(|p| range.contains(p)).map(|p| p[d]).collect();
            v.sort_by(f64::total_cmp);
            let (a, b, _) = stretch(&v, (range.min[d], range.max[d]), bins, least)?;
            (range.min[d], range.max[d]) = (a, b);
        }
        if range == before {
            return Some(range);
        }
    }
    Some(range)
}

/// Whether a uniform set of `min_samples` can be drawn in `range`.
fn feasible(x: &[[f64; 6]], pool: &[usize], range: &Range, s: &Training) -> bool {
    try_box(x, pool, range, s.min_samples, s)
        .is_ok_and(|(sel, _)| sel.train.len() >= s.min_samples && sel.worst().1 >= s.min_p)
}

/// Halvings of the way back towards the session's end that [`regrown`] tries at each end.
const REGROW_HALVINGS: usize = 4;

/// `range`, each cut end moved back out towards the session's as far as a uniform set can
/// still be drawn (by halving the way back): asking every bin for the same share cuts every
/// dimension alike, where one least uniform dimension may be all that needed cutting.
fn regrown(x: &[[f64; 6]], pool: &[usize], mut range: Range, session: &Range, s: &Training) -> Range {
    for d in 0..6 {
        for high in [false, true] {
            let end = |r: &Range| if high { r.max[d] } else { r.min[d] };
            let (mut kept, mut far) = (end(&range), end(session));
            for i in 0..=REGROW_HALVINGS {
                if kept == far {
                    break;
                }
                let mut r = range.clone();
                // The whole way back first, then halves.
                let mid = if i == 0 { far } else { (kept + far) / 2.0 };
                if high {
                    r.max[d] = mid
                } else {
                    r.min[d] = mid
                }
                if feasible(x, pool, &r, s) {
                    (range, kept) = (r, mid);
                } else {
                    far = mid;
                }
            }
        }
    }
    range
}

/// The box and training set for a session (`x`, every pose; `pool`, the training blocks'),
/// as the module says; with `s.strict`, the session's whole range or a refusal.
pub fn uniform_domain(x: &[[f64; 6]], pool: &[usize], s: &Training) -> Result<Domain, String> {
    if pool.len() < s.min_samples {
        return Err(format!("{} of the session's {} poses are in its training blocks: too few for a training set of training.min_samples = {}; record a longer session", pool.len(), x.len(), s.min_samples));
    }
    let session = Range::of(x.iter());
    let done = |range: Range, selection: Selection, tried: Vec<(usize, f64)>, steps: usize| {
        let cuts = (0..6)
            .filter(|&d| range.min[d] > session.min[d] || range.max[d] < session.max[d])
            .map(|d| Cut { dim: d, session: (session.min[d], session.max[d]), kept: (range.min[d], range.max[d]) })
            .collect();
        let outside = x.iter().filter(|p| !range.contains(p)).count();
        Domain { range, session: session.clone(), cuts, outside, poses: x.len(), selection, tried, steps }
    };
    let refusal = |sel: &Selection, what: &str| {
        let (d, p) = sel.worst();
        format!(
            "no uniform training set{what}: with {} samples the χ² p of {} is {p:.3}, below min_p = {} ({}); the session lacks poses there: move the board through that range more evenly, record longer, or lower training.min_p",
            sel.train.len(),
            INPUTS[d],
            s.min_p,
            sel.describe_bins(d)
        )
    };
    let mut sel = match largest_set(x, pool, &session, s) {
        Ok((selection, tried)) => return Ok(done(session.clone(), selection, tried, 0)),
        Err((None, e)) => return Err(e),
        Err((Some(last), _)) if s.strict => {
            return Err(refusal(&last, " over the session's whole range (training.strict = true)"))
        }
        Err((Some(last), _)) => last,
    };
    // The box: each bin must offer a uniform set of `min_samples` at least its share; more,
    // round by round, until the set drawn in the box is uniform enough.
    let mut least = s.min_samples.div_ceil(s.bins);
    for step in 1..=ROUNDS {
        // The order the dimensions are cut in matters: cutting one first can leave another
        // too lumpy for any stretch (measured: a rolling-shutter session's x, after the other
        // five were cut). Each order is tried; of the boxes where a uniform set can be drawn,
        // the one that keeps most of the session.
        let boxes: Vec<Range> =
            (0..6).filter_map(|first| marginal_box(x, pool, &session, s.bins, least, first)).collect();
        if boxes.is_empty() {
            break;
        }
        let kept = |r: &Range| x.iter().filter(|p| r.contains(p)).count();
        if let Some(range) = boxes.iter().filter(|r| feasible(x, pool, r, s)).max_by_key(|r| kept(r)).cloned() {
            let range = regrown(x, pool, range, &session, s);
            let (selection, tried) = largest_set(x, pool, &range, s).map_err(|(_, e)| e)?;
            return Ok(done(range, selection, tried, step));
        }
        if let Ok((candidate, _)) = try_box(x, pool, &boxes[0], s.min_samples, s) {
            sel = candidate;
        }
        least = (least * 5).div_ceil(4);
    }
    Err(refusal(&sel, " in any box of this session's poses"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;

    fn training() -> Training {
        Training {
            samples: 300,
            min_samples: 100,
            bins: 10,
            min_p: 0.45,
            seed: 1,
            block_s: 2.0,
            strict: false,
            motion: true,
        }
    }

    /// Poses uniform over a box, but for what each case changes in dimension 0.
    fn session(n: usize, dim0: impl Fn(&mut Rng) -> f64) -> Vec<[f64; 6]> {
        let mut rng = Rng::new(9, 0);
        (0..n).map(|_| std::array::from_fn(|d| if d == 0 { dim0(&mut rng) } else { rng.uniform() * 10.0 })).collect()
    }

    /// A session uniform but for a sparse high end in x (a tail of 3 % of the poses stretched
    /// over twice the range): the box cuts that end and keeps the dense part, 0 to 1, and as
    /// much of the tail as a uniform set still allows (its bins there hold fewer poses).
    #[test]
    fn sparse_ends_are_cut() {
        let x = session(1500, |r| if r.uniform() < 0.03 { 1.0 + 2.0 * r.uniform() } else { r.uniform() });
        let pool: Vec<usize> = (0..x.len()).collect();
        let strict = uniform_domain(&x, &pool, &Training { strict: true, ..training() });
        assert!(strict.unwrap_err().contains("cam_tx_m"), "the strict study refuses and names x");
        let d = uniform_domain(&x, &pool, &training()).unwrap();
        assert_eq!(d.cuts.len(), 1, "{:?}", d.cuts);
        let c = &d.cuts[0];
        assert_eq!((c.dim, c.kept.0), (0, c.session.0), "only x's high end is cut: {c:?}");
        assert!((0.95..1.5).contains(&c.kept.1), "x cut at {:.3}", c.kept.1);
        assert!(d.selection.p_values.iter().all(|p| *p >= 0.45) && d.selection.train.len() >= 100);
        assert_eq!(d.outside, x.iter().filter(|p| !d.range.contains(p)).count());
    }

    /// A hole in the middle of x (nothing between 0.4 and 0.6, more on the upper side): no
    /// uniform set spans it, and the box keeps the larger side, 0.6 to 1.
    #[test]
    fn a_hole_keeps_the_larger_side() {
        let x = session(1500, |r| if r.uniform() < 0.35 { 0.4 * r.uniform() } else { 0.6 + 0.4 * r.uniform() });
        let pool: Vec<usize> = (0..x.len()).collect();
        let d = uniform_domain(&x, &pool, &training()).unwrap();
        let c = d.cuts.iter().find(|c| c.dim == 0).expect("x is cut");
        assert!(c.kept.0 >= 0.4 && c.kept.0 <= 0.65 && c.kept.1 == c.session.1, "x kept {:?}", c.kept);
        assert!(d.cuts.iter().all(|c| c.dim == 0), "{:?}", d.cuts);
    }

    /// A narrow range (x within 1 mm of a value, the rest wide): nothing needs cutting; the
    /// bins are the narrow range's own.
    #[test]
    fn a_narrow_range_is_kept_whole() {
        let x = session(800, |r| 0.5 + 0.001 * r.uniform());
        let pool: Vec<usize> = (0..x.len()).collect();
        let d = uniform_domain(&x, &pool, &training()).unwrap();
        assert!(d.cuts.is_empty() && d.outside == 0, "{:?}", d.cuts);
    }

    /// Thirty poses: too few for any box; refused, saying why.
    #[test]
    fn a_session_too_small_is_refused() {
        let x = session(30, |r| r.uniform());
        let pool: Vec<usize> = (0..x.len()).collect();
        let e = uniform_domain(&x, &pool, &training()).unwrap_err();
        assert!(e.contains("30 of the session's 30 poses") && e.contains("too few"), "{e}");
    }
}
