//! Several camera posts watching one drone (issue 16). Each post's `compare` finds its own
//! pose in the launch frame and clock offset and bands its own poses, so each post's
//! deviations are the drone's error minus that camera's. At an instant two posts both saw the
//! board, their camera-derived body poses are two measurements of one pose with independent
//! errors: weighed by the inverse of their variances, per dimension, they make one camera
//! of σ² = 1 / Σ 1/σᵢ², and the drone's deviation from it is the same weighing of the posts'
//! deviations. [`fuse`] does that instant by instant; an instant only one post saw keeps that
//! post's sample. The verdict over the fused samples then measures the drone against a
//! camera better than any one post, and counts each instant once (pooling the posts' samples
//! would count the drone's error at one instant twice, and make its interval too narrow).

/// One post's compared pose, in the error model's range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostSample {
    /// The drone's time of the pose (its camera time plus that post's clock offset).
    pub t_drone_s: f64,
    pub deviation: [f64; 6],
    pub sigma: [f64; 6],
}

/// One instant, fused over the posts that saw it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    pub t_drone_s: f64,
    pub deviation: [f64; 6],
    pub sigma: [f64; 6],
    /// How many posts saw this instant.
    pub posts: usize,
}

/// The posts' samples (each post's in time order), fused instant by instant: samples of
/// different posts less than half the shortest frame period apart are one instant.
pub fn fuse(posts: &[Vec<PostSample>]) -> Vec<Fused> {
    let within = 0.5 * posts.iter().filter_map(|p| median_spacing(p)).fold(f64::INFINITY, f64::min);
    let mut all: Vec<(usize, &PostSample)> =
        posts.iter().enumerate().flat_map(|(k, p)| p.iter().map(move |s| (k, s))).collect();
    all.sort_by(|a, b| a.1.t_drone_s.total_cmp(&b.1.t_drone_s));
    let mut out = Vec::with_capacity(all.len());
    let mut i = 0;
    while i < all.len() {
        let mut group = vec![all[i]];
        let mut j = i + 1;
        while j < all.len()
            && all[j].1.t_drone_s - all[i].1.t_drone_s < within
            && !group.iter().any(|g| g.0 == all[j].0)
        {
            group.push(all[j]);
            j += 1;
        }
        out.push(weigh(&group));
        i = j;
    }
    out
}

/// The inverse-variance weighing of one instant's samples, dimension by dimension.
fn weigh(group: &[(usize, &PostSample)]) -> Fused {
    let mut f = Fused {
        t_drone_s: group.iter().map(|g| g.1.t_drone_s).sum::<f64>() / group.len() as f64,
        deviation: [0.0; 6],
        sigma: [0.0; 6],
        posts: group.len(),
    };
    for d in 0..6 {
        // A σ of zero (a degenerate band) would take all the weight; 1e-12 keeps it finite.
        let w: Vec<f64> = group.iter().map(|g| 1.0 / g.1.sigma[d].max(1e-12).powi(2)).collect();
        let total: f64 = w.iter().sum();
        f.deviation[d] = group.iter().zip(&w).map(|(g, w)| w * g.1.deviation[d]).sum::<f64>() / total;
        f.sigma[d] = 1.0 / total.sqrt();
    }
    f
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

    /// Two posts at 30 Hz, post b 3 ms later and blind at every tenth instant; the drone's
    /// error σ 0.15, the cameras' 0.02 and 0.04. Hand-derived: a fused instant's σ is
    /// 1/√(1/0.02² + 1/0.04²) = 0.017889; the fused deviations' spread is
    /// √(0.15² + 0.017889²) at paired instants; the verdict finds the drone's 0.15 (to 5 %,
    /// about 3σ of a σ estimate over 3000 samples), with the camera's share taken out.
    #[test]
    fn two_posts_make_one_better_camera() {
        let mut rng = crate::maths::rng::Rng::new(5, 0);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for k in 0..3000 {
            let t = k as f64 / 30.0;
            let drone: [f64; 6] = std::array::from_fn(|_| 0.15 * rng.normal());
            a.push(PostSample {
                t_drone_s: t,
                deviation: std::array::from_fn(|d| drone[d] - 0.02 * rng.normal()),
                sigma: [0.02; 6],
            });
            if k % 10 != 0 {
                b.push(PostSample {
                    t_drone_s: t + 0.003,
                    deviation: std::array::from_fn(|d| drone[d] - 0.04 * rng.normal()),
                    sigma: [0.04; 6],
                });
            }
        }
        let fused = fuse(&[a, b]);
        assert_eq!(fused.len(), 3000, "one sample per instant");
        assert_eq!(fused.iter().filter(|f| f.posts == 2).count(), 2700);
        let paired: Vec<&Fused> = fused.iter().filter(|f| f.posts == 2).collect();
        assert!(paired.iter().all(|f| (f.sigma[0] - 0.017889).abs() < 1e-6), "{:?}", paired[0].sigma);
        assert!(fused.iter().filter(|f| f.posts == 1).all(|f| f.sigma[0] == 0.02));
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
            .map(|k| PostSample { t_drone_s: k as f64 * 0.1, deviation: [k as f64; 6], sigma: [0.5; 6] })
            .collect();
        let fused = fuse(std::slice::from_ref(&a));
        assert_eq!(fused.len(), 50);
        assert!(fused.iter().zip(&a).all(|(f, s)| f.deviation == s.deviation && f.sigma == s.sigma && f.posts == 1));
    }
}
