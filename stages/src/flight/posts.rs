//! Several camera posts watching one drone (issue 16). Each post's `compare` finds its own
//! pose in the launch frame and clock offset and bands its own poses, so each post's
//! deviations are the drone's error minus that camera's. At an instant two posts both saw the
//! board, their camera-derived body poses are two measurements of one pose with independent
//! errors: weighed by the inverse of their variances, per dimension, they make one camera
//! of σ² = 1 / Σ 1/σᵢ². [`fuse`] does that instant by instant and measures the drone against
//! the fused camera with **one** read of the drone: the instant's first sample's. Each post
//! read the drone at its own time (its camera time plus its own clock offset), and a drone
//! whose error changes between those reads would, if the posts' deviations were averaged,
//! have its error averaged too and come out better than it is. The other posts' poses are
//! moved to that read's time along their own camera's rate. An instant only one post saw
//! keeps that post's sample. The verdict over the fused samples then measures the drone
//! against a camera better than any one post, and counts each instant once (pooling the
//! posts' samples would count the drone's error at one instant twice, and make its interval
//! too narrow).

use crate::flight::track::difference;

/// One post's compared pose, in the error model's range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostSample {
    /// The drone's time of the pose (its camera time plus that post's clock offset).
    pub t_drone_s: f64,
    /// The camera-derived body pose in the launch frame (m, deg): compare.csv's `camera_*`.
    pub camera: [f64; 6],
    pub deviation: [f64; 6],
    pub sigma: [f64; 6],
}

/// One instant, fused over the posts that saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    /// The time the drone was read at: the instant's first sample's.
    pub t_drone_s: f64,
    pub deviation: [f64; 6],
    pub sigma: [f64; 6],
    /// How many posts saw this instant.
    pub posts: usize,
}

/// A post's sample with its camera's rate (m/s, deg/s) at it.
#[derive(Clone, Copy)]
struct Seen<'a> {
    post: usize,
    sample: &'a PostSample,
    rate: [f64; 6],
}

/// The posts' samples (each post's in time order), fused instant by instant: samples of
/// different posts less than half the shortest frame period apart are one instant.
pub fn fuse(posts: &[Vec<PostSample>]) -> Vec<Fused> {
    let spacings: Vec<Option<f64>> = posts.iter().map(|p| median_spacing(p)).collect();
    let within = 0.5 * spacings.iter().flatten().fold(f64::INFINITY, |a, b| a.min(*b));
    let mut all: Vec<Seen> = posts
        .iter()
        .zip(&spacings)
        .enumerate()
        .flat_map(|(post, (p, spacing))| {
            rates(p, spacing.unwrap_or(0.0)).into_iter().zip(p).map(move |(rate, sample)| Seen { post, sample, rate })
        })
        .collect();
    all.sort_by(|a, b| a.sample.t_drone_s.total_cmp(&b.sample.t_drone_s));
    let mut out = Vec::with_capacity(all.len());
    let mut i = 0;
    while i < all.len() {
        let mut j = i + 1;
        while j < all.len()
            && all[j].sample.t_drone_s - all[i].sample.t_drone_s < within
            && !all[i..j].iter().any(|g| g.post == all[j].post)
        {
            j += 1;
        }
        out.push(weigh(&all[i..j]));
        i = j;
    }
    out
}

/// The inverse-variance weighing of one instant's camera poses, dimension by dimension,
/// against the drone as its first sample read it: that sample's deviation plus how far its
/// camera pose is from each other post's, moved to its time.
fn weigh(group: &[Seen]) -> Fused {
    let first = group[0].sample;
    let mut f = Fused { t_drone_s: first.t_drone_s, deviation: [0.0; 6], sigma: [0.0; 6], posts: group.len() };
    let apart: Vec<[f64; 6]> = group
        .iter()
        .map(|g| {
            let dt = first.t_drone_s - g.sample.t_drone_s;
            difference(&first.camera, &std::array::from_fn(|d| g.sample.camera[d] + g.rate[d] * dt))
        })
        .collect();
    for d in 0..6 {
        // A σ of zero (a degenerate band) would take all the weight; 1e-12 keeps it finite.
        let w: Vec<f64> = group.iter().map(|g| 1.0 / g.sample.sigma[d].max(1e-12).powi(2)).collect();
        let total: f64 = w.iter().sum();
        f.deviation[d] = first.deviation[d] + apart.iter().zip(&w).map(|(a, w)| w * a[d]).sum::<f64>() / total;
        f.sigma[d] = 1.0 / total.sqrt();
    }
    f
}

/// Each sample's camera rate, from its neighbours in the post (whose frames are `spacing`
/// apart): the central difference where both are less than two frame periods away, one side
/// where only one is, none alone.
fn rates(p: &[PostSample], spacing: f64) -> Vec<[f64; 6]> {
    let near = 2.0 * spacing;
    let close =
        |a: &PostSample, b: &PostSample| (b.t_drone_s - a.t_drone_s) > 0.0 && (b.t_drone_s - a.t_drone_s) < near;
    (0..p.len())
        .map(|i| {
            let before = i.checked_sub(1).map(|k| &p[k]).filter(|b| close(b, &p[i])).unwrap_or(&p[i]);
            let after = p.get(i + 1).filter(|a| close(&p[i], a)).unwrap_or(&p[i]);
            let dt = after.t_drone_s - before.t_drone_s;
            if dt > 0.0 {
                difference(&after.camera, &before.camera).map(|v| v / dt)
            } else {
                [0.0; 6]
            }
        })
        .collect()
}

fn median_spacing(p: &[PostSample]) -> Option<f64> {
    let mut gaps: Vec<f64> = p.windows(2).map(|w| w[1].t_drone_s - w[0].t_drone_s).filter(|g| *g > 0.0).collect();
    if gaps.is_empty() {
        return None;
    }
    gaps.sort_by(f64::total_cmp);
    Some(gaps[gaps.len() / 2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::verdict::verdict;

    /// The test's own angle difference, in (−180, 180].
    fn apart(a: f64, b: f64) -> f64 {
        180.0 - (180.0 - (a - b)).rem_euclid(360.0)
    }

    /// Two posts at 30 Hz, post b 12 ms later and blind at every tenth instant, watching a
    /// drone that moves fast (x at up to 6 m/s, yaw through ±180°) and whose error is new at
    /// every read (σ 0.15), the cameras' σ 0.02 and 0.04. Hand-derived: a fused instant's σ
    /// is 1/√(1/0.02² + 1/0.04²) = 0.017889, and the fused camera's error (the fused
    /// deviation against the drone's error at post a's read) is that σ too, to 5 % (3.5 σ of
    /// a σ estimate over 2700 samples); not moving post b's pose to post a's time would add
    /// its 0.2 weight × 12 ms × the motion, +15 %. The verdict finds the drone's 0.15, to 5 %:
    /// averaging the two posts' deviations would average two reads of the drone's error and
    /// find 0.15 × √(0.8² + 0.2²) = 0.124.
    #[test]
    fn two_posts_make_one_better_camera() {
        let mut rng = crate::maths::rng::Rng::new(5, 0);
        let truth = |t: f64| -> [f64; 6] {
            let yaw = 180.0 + 30.0 * (1.3 * t).sin();
            [
                3.0 * (2.0 * t).sin(),
                0.5 * t.cos(),
                -1.0,
                2.0 * t.sin(),
                1.0,
                yaw - if yaw > 180.0 { 360.0 } else { 0.0 },
            ]
        };
        let see = |t: f64, camera_sigma: f64, rng: &mut crate::maths::rng::Rng| {
            let (x, error): ([f64; 6], [f64; 6]) = (truth(t), std::array::from_fn(|_| 0.15 * rng.normal()));
            let camera: [f64; 6] = std::array::from_fn(|d| x[d] + camera_sigma * rng.normal());
            let deviation = std::array::from_fn(|d| {
                let drone = x[d] + error[d];
                if d < 3 {
                    drone - camera[d]
                } else {
                    apart(drone, camera[d])
                }
            });
            (PostSample { t_drone_s: t, camera, deviation, sigma: [camera_sigma; 6] }, error)
        };
        let (mut a, mut b, mut drone_at_a) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..3000 {
            let t = k as f64 / 30.0;
            let (s, error) = see(t, 0.02, &mut rng);
            a.push(s);
            drone_at_a.push(error);
            if k % 10 != 0 {
                b.push(see(t + 0.012, 0.04, &mut rng).0);
            }
        }
        let fused = fuse(&[a, b]);
        assert_eq!(fused.len(), 3000, "one sample per instant");
        assert_eq!(fused.iter().filter(|f| f.posts == 2).count(), 2700);
        let paired: Vec<(&Fused, &[f64; 6])> = fused.iter().zip(&drone_at_a).filter(|(f, _)| f.posts == 2).collect();
        assert!(paired.iter().all(|(f, _)| (f.sigma[0] - 0.017889).abs() < 1e-6), "{:?}", paired[0].0.sigma);
        assert!(fused.iter().filter(|f| f.posts == 1).all(|f| f.sigma[0] == 0.02));
        for d in 0..6 {
            let rms = (paired.iter().map(|(f, e)| (e[d] - f.deviation[d]).powi(2)).sum::<f64>() / 2700.0).sqrt();
            assert!((rms / 0.017889 - 1.0).abs() < 0.05, "dimension {d}: the fused camera errs {rms}");
        }
        let devs: Vec<[f64; 6]> = fused.iter().map(|f| f.deviation).collect();
        let sigmas: Vec<[f64; 6]> = fused.iter().map(|f| f.sigma).collect();
        let v = verdict(&devs, &sigmas);
        for d in 0..6 {
            assert!((v.drone_sigma[d] / 0.15 - 1.0).abs() < 0.05, "dimension {d}: {}", v.drone_sigma[d]);
            assert!(v.camera_sigma[d] < 0.0185, "{}", v.camera_sigma[d]);
        }
    }

    /// One post alone is itself, sample for sample.
    #[test]
    fn one_post_is_itself() {
        let a: Vec<PostSample> = (0..50)
            .map(|k| PostSample {
                t_drone_s: k as f64 * 0.1,
                camera: [0.0; 6],
                deviation: [k as f64; 6],
                sigma: [0.5; 6],
            })
            .collect();
        let fused = fuse(std::slice::from_ref(&a));
        assert_eq!(fused.len(), 50);
        assert!(fused.iter().zip(&a).all(|(f, s)| f.deviation == s.deviation && f.sigma == s.sigma && f.posts == 1));
    }
}
