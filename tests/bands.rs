//! The error-model stage's band: the model's formula (scale · σ_pose · exp(f(x)), f the RBF
//! networks through the general `Network::predict`), not one allocation per pose (counted by
//! a global allocator around the calls), and a model of another board or camera refused.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use posewatch_stages::messages::{Pose, SourceTag};
use posewatch_stages::study::error_model::{Bander, ErrorModel};
use posewatch_stages::study::extrapolation::Method;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the thread under test counts: the harness runs other tests beside it.
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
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
            // A pose's own σ: 0.5–2 mm and 0.05–0.2°.
            for d in 0..6 {
                let s = (0.5 + 1.5 * ((k * 13 + d * 7) % 11) as f64 / 10.0)
                    * if d < 3 { 1e-3 } else { 0.1f64.to_radians() };
                p.cov[d * 7] = s * s;
            }
            p
        })
        .collect()
}

/// The band is band_sigma · scale · σ_pose · exp(f(x)) of the study's networks, to 1e-9 of
/// its size (the same sums in another order); the pose beyond the range is marked; and
/// banding allocates nothing.
#[test]
fn the_band_is_the_models_formula_without_allocating() {
    let model = ErrorModel::load(&model_path()).unwrap();
    let bander = Bander::load(&model_path(), 2.0, &model.measured_with, false).unwrap();
    let poses = poses(&model);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let bands: Vec<_> = {
        let mut out = [posewatch_stages::messages::Banded {
            pose: poses[0],
            band: [0.0; 6],
            sigma: [0.0; 6],
            in_range: 0,
            extrapolated: 0,
        }; 51];
        for (o, p) in out.iter_mut().zip(&poses) {
            *o = bander.band(p, None);
        }
        COUNTING.with(|c| c.set(false));
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(after - before, 0, "banding 51 poses allocated {} times", after - before);
        out.to_vec()
    };
    let e = &model.extrapolation;
    let (ic, fx, fy) = (&model.intrinsics_sigma, model.measured_with.fx, model.measured_with.fy);
    for (i, (b, p)) in bands.iter().zip(&poses).enumerate() {
        let inside = i < 50;
        // The networks at the pose, or at the box's nearest point for the pose beyond it.
        let r = &model.training_range;
        let raw = [
            p.tvec[0],
            p.tvec[1],
            p.tvec[2],
            p.euler[0].to_degrees(),
            p.euler[1].to_degrees(),
            p.euler[2].to_degrees(),
        ];
        let at: Vec<f64> = (0..6).map(|d| raw[d].clamp(r.min[d], r.max[d])).collect();
        let x = nalgebra::DMatrix::from_column_slice(6, 1, &at);
        let (pos, ori) = (model.position.network.predict(&x).unwrap(), model.orientation.network.predict(&x).unwrap());
        // How far beyond the box, in its widths (the pose beyond is out in z only).
        let u = (raw[2] - r.max[2]).max(0.0) / (r.max[2] - r.min[2]);
        // The calibration's part, by hand: the range scales with the focal length's error;
        // a principal point's error moves the board sideways by its range (rotation: none
        // here, the model's principal point was not refined).
        assert_eq!((ic.cx_px, ic.cy_px), (0.0, 0.0));
        let calibration = [0.0, 0.0, p.tvec[2] * (ic.fx_px / fx).max(ic.fy_px / fy), 0.0, 0.0, 0.0];
        for k in 0..6 {
            let sigma_pose = if k < 3 { p.cov[k * 7].sqrt() } else { p.cov[k * 7].sqrt().to_degrees() };
            let model_sigma = model.scale[k] * sigma_pose * if k < 3 { pos[(k, 0)] } else { ori[(k - 3, 0)] }.exp();
            let sigma = match (inside, e.method) {
                (true, _) => model_sigma,
                (false, Method::Ratio) => sigma_pose * e.ratio[k],
                (false, Method::Inflated) => model_sigma * (1.0 + e.inflation[k] * u),
            };
            let want = 2.0 * sigma.hypot(calibration[k]);
            assert!(want > 0.0);
            assert!(
                (b.band[k] - want).abs() <= 1e-9 * want.abs().max(1e-9),
                "pose {i}, dimension {k}: {} against {want}",
                b.band[k]
            );
        }
    }
    assert!(
        bands[..50].iter().all(|b| (b.in_range, b.extrapolated) == (1, 0))
            && (bands[50].in_range, bands[50].extrapolated) == (0, 1)
    );
}

/// A model file without its range, or with a range or extrapolation that is not numbers, is
/// refused naming the file and what was expected.
#[test]
fn a_model_without_its_range_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(model_path()).unwrap()).unwrap();
    v.as_object_mut().unwrap().remove("training_range");
    let path = dir.path().join("no_range.json");
    std::fs::write(&path, v.to_string()).unwrap();
    let e = ErrorModel::load(&path).unwrap_err();
    assert!(e.contains("no_range.json") && e.contains("training_range") && e.contains("expected"), "{e}");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(model_path()).unwrap()).unwrap();
    v["training_range"]["min"][2] = serde_json::json!(9.0);
    std::fs::write(&path, v.to_string()).unwrap();
    let e = ErrorModel::load(&path).unwrap_err();
    assert!(e.contains("training_range") && e.contains("min ≤ max"), "{e}");
}

/// A model measured with a 4x5 board of 0.1 m squares refuses a board of 0.05 m squares, and
/// a camera 10 % longer in focal length, naming what differs; `allow_other_board` lets it
/// through and says what differs.
#[test]
fn another_board_or_camera_is_refused() {
    let model = ErrorModel::load(&model_path()).unwrap();
    let half = posewatch_stages::study::sample::MeasuredWith {
        square_m: model.measured_with.square_m / 2.0,
        ..model.measured_with.clone()
    };
    let e = Bander::load(&model_path(), 2.0, &half, false).err().unwrap();
    assert!(
        e.contains("error_model.json") && e.contains("board 4x5 of 0.1 m squares") && e.contains("--allow-other-board"),
        "{e}"
    );
    let long = posewatch_stages::study::sample::MeasuredWith {
        fx: model.measured_with.fx * 1.1,
        fy: model.measured_with.fy * 1.1,
        ..model.measured_with.clone()
    };
    let e = Bander::load(&model_path(), 2.0, &long, false).err().unwrap();
    assert!(e.contains("focal length"), "{e}");
    let allowed = Bander::load(&model_path(), 2.0, &half, true).unwrap();
    assert!(allowed.other_board.unwrap().contains("0.05"));
}

/// A model with a motion factor widens the band of a moving board by √(1 + (v/knee)²) in a
/// dimension with a knee and not at all in one without (x here, whose calibration part is 0,
/// so the factor shows whole; yaw has no knee), takes a pose of unknown speed at the model's
/// `unknown_px_s`, and a knee that is not a positive speed is refused by name.
#[test]
fn a_moving_board_gets_the_motion_factor_of_its_speed() {
    let dir = tempfile::tempdir().unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(model_path()).unwrap()).unwrap();
    v["version"] = serde_json::json!(4);
    v["motion"] = serde_json::json!({ "knee_px_s": [400.0, 400.0, 400.0, 400.0, 400.0, null], "unknown_px_s": 300.0 });
    let path = dir.path().join("moving.json");
    std::fs::write(&path, v.to_string()).unwrap();
    let model = ErrorModel::load(&path).unwrap();
    let bander = Bander::load(&path, 2.0, &model.measured_with, false).unwrap();
    let p = poses(&model)[3];
    let (still, _) = bander.sigma(&p, Some(0.0));
    let (fast, _) = bander.sigma(&p, Some(300.0));
    let (unknown, _) = bander.sigma(&p, None);
    // By hand: √(1 + (300/400)²) = 1.25.
    assert!((fast[0] / still[0] - 1.25).abs() < 1e-12, "{} against {}", fast[0], still[0]);
    assert_eq!(fast[5], still[5]);
    assert_eq!(unknown, fast);
    v["motion"]["knee_px_s"][2] = serde_json::json!(-1.0);
    std::fs::write(&path, v.to_string()).unwrap();
    let e = ErrorModel::load(&path).unwrap_err();
    assert!(e.contains("moving.json") && e.contains("knee_px_s") && e.contains("expected positive speeds"), "{e}");
}
