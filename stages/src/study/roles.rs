//! Which blocks of time train the error model, which calibrate it and which judge it.
//!
//! Frames are split by blocks of time (`block_s`): neighbouring frames are nearly the same
//! pose, so a split by frame would judge the model on its own training data. A fixed cycle of
//! roles (train, train, validation, train, test) loses whatever the session saw in one or two
//! blocks only to one role: a yaw swept through once is then in no training block, and no
//! uniform set can fill its bin. So blocks are dealt out by what they hold (stratified): each
//! session bin of each dimension (`bins` equal bins over the session's range) should have
//! poses in all three roles, and overall the roles keep the cycle's shares, 3 : 1 : 1.
//!
//! Blocks are dealt rarest first (a block's rarity is the fewest blocks that share one of its
//! bins); each goes to the role that lacks most of what it holds, the rarest bins weighing
//! most, and among equals to the role furthest behind its share. Bins seen by one or two
//! blocks cannot reach all three roles; [`Coverage`] says which did.

/// A block of time's part in the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Train,
    Validation,
    Test,
}

pub const ROLES: [Role; 3] = [Role::Train, Role::Validation, Role::Test];

impl Role {
    pub fn name(self) -> &'static str {
        match self {
            Role::Train => "train",
            Role::Validation => "validation",
            Role::Test => "test",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// The shares of the blocks the roles get: the fixed cycle's three, one and one of five.
const SHARES: [f64; 3] = [0.6, 0.2, 0.2];

/// Every sample's role, and what each role covers.
#[derive(Debug, Clone, PartialEq)]
pub struct Roles {
    pub of_sample: Vec<Role>,
    /// Blocks per role.
    pub blocks: [usize; 3],
    pub coverage: Coverage,
}

impl Roles {
    /// The samples of one role, in order.
    pub fn samples(&self, role: Role) -> Vec<usize> {
        (0..self.of_sample.len()).filter(|&i| self.of_sample[i] == role).collect()
    }
}

/// What each role covers of the session, per dimension: its lowest and highest value, and
/// how many of the session's occupied bins it has poses in.
#[derive(Debug, Clone, PartialEq)]
pub struct Coverage {
    pub bins: usize,
    /// Per dimension, the session's occupied bins.
    pub occupied: [usize; 6],
    /// Per role, per dimension: (lowest, highest) and the occupied bins it reaches.
    pub range: [[(f64, f64); 6]; 3],
    pub reached: [[usize; 6]; 3],
}

/// The bin of `v` among `bins` equal bins over lo..hi.
fn bin_of(v: f64, lo: f64, hi: f64, bins: usize) -> usize {
    if hi > lo {
        (((v - lo) / (hi - lo) * bins as f64).floor().max(0.0) as usize).min(bins - 1)
    } else {
        0
    }
}

/// Deals blocks of `block_s` seconds of the samples (times `t`, poses `x`) out to the three
/// roles, stratified by `bins` bins of each dimension.
pub fn assign(t: &[f64], x: &[[f64; 6]], block_s: f64, bins: usize) -> Roles {
    let n = t.len().min(x.len());
    let t0 = t.iter().copied().fold(f64::INFINITY, f64::min);
    let lo: [f64; 6] = std::array::from_fn(|d| x.iter().map(|r| r[d]).fold(f64::INFINITY, f64::min));
    let hi: [f64; 6] = std::array::from_fn(|d| x.iter().map(|r| r[d]).fold(f64::NEG_INFINITY, f64::max));
    let cell = |i: usize, d: usize| d * bins + bin_of(x[i][d], lo[d], hi[d], bins);
    // Blocks in time order, each with the samples and the cells (dimension × bin) it holds.
    let block_of = |i: usize| ((t[i] - t0) / block_s).floor().max(0.0) as u64;
    let mut ids: Vec<u64> = (0..n).map(block_of).collect();
    ids.sort_unstable();
    ids.dedup();
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); ids.len()];
    for i in 0..n {
        members[ids.binary_search(&block_of(i)).expect("every block is listed")].push(i);
    }
    let cells = 6 * bins;
    let holds: Vec<Vec<usize>> = members
        .iter()
        .map(|m| {
            let mut c = vec![0usize; cells];
            for &i in m {
                for d in 0..6 {
                    c[cell(i, d)] += 1;
                }
            }
            c
        })
        .collect();
    let sharing: Vec<usize> = (0..cells).map(|c| holds.iter().filter(|h| h[c] > 0).count()).collect();
    let rarity = |b: usize| (0..cells).filter(|&c| holds[b][c] > 0).map(|c| sharing[c]).min().unwrap_or(usize::MAX);
    let mut order: Vec<usize> = (0..ids.len()).collect();
    order.sort_by_key(|&b| (rarity(b), b));
    // Per role, the samples it has in each cell; and the blocks it has.
    let mut have = [vec![0usize; cells], vec![0usize; cells], vec![0usize; cells]];
    let mut blocks = [0usize; 3];
    let mut role_of_block = vec![Role::Train; ids.len()];
    for (dealt, &b) in order.iter().enumerate() {
        let lacks = |r: usize| {
            (0..cells).filter(|&c| holds[b][c] > 0 && have[r][c] == 0).map(|c| 1.0 / sharing[c] as f64).sum::<f64>()
        };
        let behind = |r: usize| SHARES[r] * (dealt + 1) as f64 - blocks[r] as f64;
        let best = (0..3)
            .max_by(|&a, &c| (lacks(a), behind(a)).partial_cmp(&(lacks(c), behind(c))).expect("finite"))
            .expect("three roles");
        // A role far past its share takes no more: the shares matter as much as the bins.
        let r = if behind(best) < -1.0 {
            (0..3).max_by(|&a, &c| behind(a).total_cmp(&behind(c))).expect("three roles")
        } else {
            best
        };
        role_of_block[b] = ROLES[r];
        blocks[r] += 1;
        for c in 0..cells {
            have[r][c] += holds[b][c];
        }
    }
    let mut of_sample = vec![Role::Train; n];
    for (b, m) in members.iter().enumerate() {
        for &i in m {
            of_sample[i] = role_of_block[b];
        }
    }
    let occupied: [usize; 6] = std::array::from_fn(|d| (0..bins).filter(|&k| sharing[d * bins + k] > 0).count());
    let range = ROLES.map(|role| {
        std::array::from_fn(|d| {
            let v = (0..n).filter(|&i| of_sample[i] == role).map(|i| x[i][d]);
            v.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)))
        })
    });
    let reached =
        ROLES.map(|role| std::array::from_fn(|d| (0..bins).filter(|&k| have[role.index()][d * bins + k] > 0).count()));
    Roles { of_sample, blocks, coverage: Coverage { bins, occupied, range, reached } }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A session whose yaw passes through its low end in only three blocks of 2 s: the fixed
    /// cycle can give all three to one role, the stratified deal gives one to each, and every
    /// other bin reaches all three roles too, with the shares near 3 : 1 : 1.
    #[test]
    fn a_region_seen_three_times_reaches_every_role() {
        let fps = 30.0;
        let n = (60.0 * fps) as usize;
        let t: Vec<f64> = (0..n).map(|i| i as f64 / fps).collect();
        // Yaw sweeps 0–30° every 4 s, and dips to −30° only in the blocks 2, 7 and 12.
        let x: Vec<[f64; 6]> = t
            .iter()
            .map(|&t| {
                let block = (t / 2.0).floor() as usize;
                let phase = (t / 4.0).fract();
                let yaw = if [2, 7, 12].contains(&block) {
                    -30.0 * (std::f64::consts::PI * (t / 2.0).fract()).sin()
                } else {
                    30.0 * phase
                };
                [
                    0.1 * (t / 3.0).sin(),
                    0.1 * (t / 5.0).cos(),
                    1.5 + 0.2 * (t / 7.0).sin(),
                    10.0 * (t / 2.5).sin(),
                    10.0 * (t / 3.5).cos(),
                    yaw,
                ]
            })
            .collect();
        let roles = assign(&t, &x, 2.0, 10);
        for d in 0..6 {
            for r in 0..3 {
                let missing = roles.coverage.occupied[d] - roles.coverage.reached[r][d];
                assert!(
                    missing <= 1,
                    "dimension {d}: role {r} misses {missing} of {} occupied bins",
                    roles.coverage.occupied[d]
                );
            }
        }
        // The low yaw (below −15°) is in every role.
        for role in ROLES {
            assert!(roles.samples(role).iter().any(|&i| x[i][5] < -15.0), "{} has no low yaw", role.name());
        }
        let total = roles.blocks.iter().sum::<usize>() as f64;
        for (r, share) in SHARES.iter().enumerate() {
            assert!(
                (roles.blocks[r] as f64 / total - share).abs() < 0.07,
                "role {r}: {} of {total} blocks",
                roles.blocks[r]
            );
        }
    }
}
