//! The error-model stage's band: the same numbers as the general RBF prediction, and not one
//! allocation per pose (counted by a global allocator around the calls).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use posewatch_stages::bands::Bander;
use posewatch_stages::error_model::ErrorModel;
use posewatch_stages::messages::{Pose, SourceTag};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn model_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/error_model.json")
}

/// Poses across the training range, and one beyond it.
fn poses(model: &ErrorModel) -> Vec<Pose> {
    let r = &model.training_range;
    (0..=50)
        .map(|k| {
            let f = |d: usize| r.min[d] + (r.max[d] - r.min[d]) * ((((k * (d + 3) * 37) % 51) as f64 + 0.5) / 51.0);
            let mut p = Pose::not_found(SourceTag::numbered(k as u64, 0.0));
            p.found = 1;
            p.tvec = [f(0), f(1), if k == 50 { r.max[2] + 0.5 } else { f(2) }];
            p.euler = [f(3).to_radians(), f(4).to_radians(), f(5).to_radians()];
            p
        })
        .collect()
}

/// The band is band_sigma · √(π/2) · |prediction| of the study's networks, to 1e-9 of its
/// size (the same sums in another order); the pose beyond the range is marked; and banding
/// allocates nothing.
#[test]
fn the_band_is_the_networks_prediction_without_allocating() {
    let bander = Bander::load(&model_path(), 2.0).unwrap();
    let model = ErrorModel::load(&model_path()).unwrap();
    let poses = poses(&model);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    let bands: Vec<_> = {
        let mut out = [posewatch_stages::messages::Banded { pose: poses[0], band: [0.0; 6], sigma: [0.0; 6], in_range: 0, _pad: 0 }; 51];
        for (o, p) in out.iter_mut().zip(&poses) {
            *o = bander.band(p);
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "banding 51 poses allocated {} times", after - before);
        out.to_vec()
    };
    for (b, p) in bands.iter().zip(&poses) {
        let x = nalgebra::DMatrix::from_column_slice(6, 1, &[p.tvec[0], p.tvec[1], p.tvec[2], p.euler[0].to_degrees(), p.euler[1].to_degrees(), p.euler[2].to_degrees()]);
        let (pos, ori) = (model.position.network.predict(&x).unwrap(), model.orientation.network.predict(&x).unwrap());
        for k in 0..6 {
            let want = 2.0 * std::f64::consts::FRAC_PI_2.sqrt() * if k < 3 { pos[(k, 0)] } else { ori[(k - 3, 0)] }.abs();
            assert!((b.band[k] - want).abs() <= 1e-9 * want.abs().max(1e-9), "dimension {k}: {} against {want}", b.band[k]);
        }
    }
    assert!(bands[..50].iter().all(|b| b.in_range == 1) && bands[50].in_range == 0);
}
