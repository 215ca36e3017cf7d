//! What `posewatch study accuracy` writes: study.json (the figures), errors.csv (one row per
//! frame), error_model.json (for the error-model stage), camera_refined.yml, and the plots
//! in the style of the seed's Figures 3.9–3.16 and 4.3.

use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;
use posewatch_stages::maths::geometry::six;
use posewatch_stages::study::coverage::Judged;
use posewatch_stages::study::error_model::{self, ErrorModel, IntrinsicsSigma, Model};
use posewatch_stages::study::model::{Fitted, Trained};
use posewatch_stages::study::roles::Role;
use posewatch_stages::study::sample;
use serde_json::{json, Value};

use crate::plot::{histogram_with_normal, range, Figure, BLUE, GREY, ORANGE, RED};
use posewatch_stages::study::pipeline::Outcome;

const DIMS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];

/// NaN and infinities are not JSON: null.
fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// A pose as `{"xyz_m": [..], "rpy_deg": [..]}`, as study.json and the synthetic answers hold it.
pub fn pose_json(p: &Isometry3<f64>) -> Value {
    let s = six(p);
    json!({ "xyz_m": &s[..3], "rpy_deg": &s[3..] })
}

/// The seed's MSE of its networks (§4.3), normalised (targets mapped to [−1, 1]): the
/// position network's, then the orientation network's, (training, validation).
const SEED_MSE: [(f64, f64); 2] = [(9.44e-2, 7.14e-2), (5.13e-3, 6.1e-3)];

fn network_json(t: &Trained, seed: (f64, f64)) -> Value {
    let best = t.sweep.iter().min_by(|a, b| a.3.total_cmp(&b.3));
    json!({
        "spread": t.size.spread, "neurons": t.network.centres.len(),
        "target": "ln(|error| / pose sigma)",
        "train_mse": num(t.train_mse), "validation_mse": num(t.validation_mse),
        "train_mse_normalised": num(t.train_mse_normalised), "validation_mse_normalised": num(t.validation_mse_normalised),
        "seed_mse_normalised": { "train": seed.0, "validation": seed.1, "note": "the seed's networks learned |error|, not its ratio to the pose's σ" },
        "sweep": t.sweep.iter().map(|s| json!({ "spread": s.0, "neurons": s.1, "train_mse": num(s.2), "validation_mse": num(s.3) })).collect::<Vec<_>>(),
        "best": best.map(|s| json!({ "spread": s.0, "neurons": s.1, "validation_mse": num(s.3) })),
    })
}

fn judged_json(j: &Judged) -> Value {
    json!({ "samples": j.samples, "coverage_2sigma": j.coverage, "mean_sigma": j.mean_sigma, "rms_error": j.rms_error,
            "sigma_to_rms": std::array::from_fn::<f64, 6, _>(|d| j.mean_sigma[d] / j.rms_error[d]).map(num), "nll": j.nll })
}

fn held_out_json(j: &[Judged; 3]) -> Value {
    json!({ "model": judged_json(&j[0]), "pose_covariance": judged_json(&j[1]), "constant": judged_json(&j[2]) })
}

fn pairs(v: &[(f64, f64); 6]) -> Vec<[f64; 2]> {
    v.iter().map(|(a, b)| [*a, *b]).collect()
}

/// The training set and the box it is uniform in: what was cut, and what that leaves out.
fn training_json(o: &Outcome) -> Value {
    let (t, d) = (&o.study.config.training, &o.fitted.domain);
    let sel = &d.selection;
    json!({
        "samples": sel.train.len(), "asked": t.samples, "min_p": t.min_p, "bins": sel.bins, "strict": t.strict,
        "chi2_p": sel.p_values.iter().map(|p| num(*p)).collect::<Vec<_>>(),
        "tried": d.tried.iter().map(|(n, p)| json!({ "samples": n, "lowest_p": num(*p) })).collect::<Vec<_>>(),
        "box": {
            "min": d.range.min, "max": d.range.max, "session_min": d.session.min, "session_max": d.session.max,
            "cut": d.cuts.iter().map(|c| json!({ "dimension": sample::INPUTS[c.dim], "session": [c.session.0, c.session.1], "kept": [c.kept.0, c.kept.1] })).collect::<Vec<_>>(),
            "poses_outside": d.outside, "poses": d.poses, "search_steps": d.steps,
            "note": "the training set is uniform (χ² p ≥ min_p per dimension) in this box; where none spans the session's range, the box is the largest that holds one, and poses outside it get the model's extrapolated band",
        },
    })
}

/// What each role of the stratified blocks covers.
fn roles_json(o: &Outcome) -> Value {
    let r = &o.fitted.roles;
    let c = &r.coverage;
    let role = |k: usize, role: Role| json!({ "blocks": r.blocks[k], "samples": r.samples(role).len(), "range": pairs(&c.range[k]), "bins_reached": c.reached[k] });
    json!({
        "block_s": o.study.config.training.block_s, "bins": c.bins, "bins_occupied": c.occupied,
        "train": role(0, Role::Train), "validation": role(1, Role::Validation), "test": role(2, Role::Test),
        "note": "blocks of time dealt to the roles by what they hold, so that each bin of each dimension the session saw reaches every role it can; range per dimension (m, deg), bins_reached of bins_occupied",
    })
}

fn motion_json(f: &Fitted) -> Value {
    let t = &f.terciles;
    let thirds = |j: &[Judged; 3]| j.iter().map(judged_json).collect::<Vec<_>>();
    json!({
        "knee_px_s": f.motion.knee_px_s, "unknown_px_s": f.motion.unknown_px_s,
        "test_terciles": { "edges_px_s": t.edges_px_s, "model": thirds(&t.model), "pose_only": t.pose_only.as_ref().map(thirds) },
        "note": "σ_pose widened by √(1 + (v/knee)²) for the board's image speed v (px/s), knee per dimension fitted on the training blocks (null: no growth with speed shown); the test blocks in range judged per third of the speed, for this model and for a model of the pose alone fitted on the same blocks (null: the model has no motion factor, so the two are one)",
    })
}

fn extrapolation_json(f: &Fitted) -> Value {
    let e = &f.extrapolation;
    json!({
        "method": e.method, "ratio": e.ratio, "inflation": e.inflation,
        "judged": e.judged.as_ref().map(|j| json!({ "samples": j.samples, "coverage_2sigma": j.coverage })),
        "rules_on_test_outside": f.outside_judged.as_ref().map(|j| json!({ "ratio": judged_json(&j[0]), "inflated": judged_json(&j[1]) })),
        "test_outside": f.test_outside.len(),
        "note": "the band of a pose outside the box: ratio = σ_pose × the model's largest σ/σ_pose in the box; inflated = the model's σ at the box's nearest point × (1 + inflation·u), u the distance outside in box widths, calibrated on the validation blocks' poses outside the box; chosen on the test blocks' poses outside it",
    })
}

pub fn study_json(o: &Outcome) -> Value {
    let f = &o.fitted;
    let e = &o.refined.estimate;
    let sg = &o.refined.sigma;
    let s = &o.summary;
    json!({
        "time_offset_s": e.offset_s,
        "fx_px": e.fx, "fy_px": e.fy, "cx_px": e.cx, "cy_px": e.cy,
        "sigma": { "time_offset_s": sg.offset_s, "fx_px": sg.fx, "fy_px": sg.fy, "cx_px": sg.cx, "cy_px": sg.cy },
        "error_mean": s.mean, "error_std": s.std, "error_covariance": s.covariance,
        "error_normality_p": s.normality_p.map(num),
        "error_units": ["m", "m", "m", "deg", "deg", "deg"],
        "frames_used": o.rows.len(), "frames_total": o.frames_total, "frames_with_board": o.found.len(),
        "frame_times": o.times_from,
        "camera_sigma": { "with_reference_noise": o.error_sigma, "without": o.camera_sigma, "reference": o.reference_sigma, "marker_sigma_m": o.mocap.marker_sigma_m,
                          "note": "σ of the error against motion capture, and of the camera alone: the reference's variance (marker fits, resampling, clock) taken out" },
        "networks": { "preset": o.study.config.networks.preset, "position": network_json(&f.position, SEED_MSE[0]), "orientation": network_json(&f.orientation, SEED_MSE[1]) },
        "model": {
            "scale": f.scale,
            "blocks": { "block_s": o.study.config.training.block_s, "train": f.blocks[0], "validation": f.blocks[1], "test": f.blocks[2] },
            "validation": held_out_json(&f.validation),
            "test": held_out_json(&f.test),
            "extrapolation": extrapolation_json(f),
            "motion": motion_json(f),
            "note": "coverage: the share of errors within ±2·√(σ² + σ_ref²); sigma_to_rms: the mean σ over the camera's RMS error; nll: mean negative log-likelihood (lower is better). The model's and the constant's scales are calibrated on the validation blocks; test blocks are judged only.",
        },
        "transforms": {
            "camera_markers_camera": pose_json(&o.marker_camera),
            "board_markers_board": { "sigma_m": sg.marker_board_m, "sigma_deg": sg.marker_board_deg, "pose": pose_json(&e.marker_board) },
            "world_camera": { "sigma_m": sg.world_camera_m, "sigma_deg": sg.world_camera_deg, "pose": pose_json(&e.world_camera) },
            "world_camera_markers": pose_json(&o.mocap.world_camera_markers),
        },
        "sync": { "method": o.sync_method, "offset_s": o.sync.offset_s, "score": num(o.sync.score), "samples": o.sync.samples },
        "refinement": {
            "evaluations": o.refined.evaluations, "rms_before_px": o.refined.rms_before_px, "rms_after_px": o.refined.rms_after_px,
            "frames_used": o.refined.frames_used, "frames_dropped": o.refined.frames_dropped,
            "initial": { "fx_px": o.initial.fx, "fy_px": o.initial.fy, "time_offset_s": o.initial.offset_s },
        },
        "pose_error_rms": {
            "before": { "position_m": o.rms_before.0, "orientation_deg": o.rms_before.1 },
            "after": { "position_m": o.rms_after.0, "orientation_deg": o.rms_after.1 },
        },
        "training_set": training_json(o),
        "roles": roles_json(o),
        "mocap": { "samples": o.mocap.samples, "filled": o.mocap.filled, "open_gaps": o.mocap.open_gaps, "bad_fits": o.mocap.bad_fits, "camera_motion_m": o.mocap.camera_motion_m },
        "seconds": o.seconds,
    })
}

fn errors_csv(o: &Outcome, path: &Path) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    let cols =
        |p: &str| ["tx_m", "ty_m", "tz_m", "roll_deg", "pitch_deg", "yaw_deg"].map(|c| format!("{p}_{c}")).join(",");
    writeln!(
        w,
        "source,t_video_s,{},{},err_x_m,err_y_m,err_z_m,err_roll_deg,err_pitch_deg,err_yaw_deg,distance_m,{},{},role",
        cols("cam"),
        cols("ref"),
        cols("pose_sigma"),
        cols("ref_sigma")
    )?;
    for (r, role) in o.rows.iter().zip(&o.fitted.roles.of_sample) {
        let f = |v: &[f64; 6]| v.iter().map(|x| format!("{x:.7}")).collect::<Vec<_>>().join(",");
        let role = role.name();
        writeln!(
            w,
            "{},{:.6},{},{},{},{:.5},{},{},{role}",
            r.source,
            r.t_s,
            f(&r.cam),
            f(&r.reference),
            f(&r.err),
            r.distance_m,
            f(&r.pose_sigma),
            f(&r.ref_sigma)
        )?;
    }
    w.flush()
}

fn error_model(o: &Outcome) -> ErrorModel {
    let f = &o.fitted;
    let outputs = |names: [&str; 3]| names.map(String::from);
    ErrorModel {
        format: error_model::FORMAT.into(),
        version: error_model::VERSION,
        inputs: sample::INPUTS.map(String::from),
        measured_with: posewatch_stages::study::sample::MeasuredWith::of(&o.study.board, &o.refined_camera),
        training_range: f.range.clone(),
        extrapolation: f.extrapolation.clone(),
        position: Model {
            outputs: outputs(["ln_ratio_x", "ln_ratio_y", "ln_ratio_z"]),
            network: f.position.network.clone(),
        },
        orientation: Model {
            outputs: outputs(["ln_ratio_roll", "ln_ratio_pitch", "ln_ratio_yaw"]),
            network: f.orientation.network.clone(),
        },
        scale: f.scale,
        intrinsics_sigma: IntrinsicsSigma {
            fx_px: o.refined.sigma.fx,
            fy_px: o.refined.sigma.fy,
            cx_px: o.refined.sigma.cx,
            cy_px: o.refined.sigma.cy,
        },
        motion: f.motion,
    }
}

/// Position errors in mm, angles in degrees, for the plots.
fn shown(d: usize, v: f64) -> f64 {
    if d < 3 {
        v * 1e3
    } else {
        v
    }
}

fn unit(d: usize) -> &'static str {
    if d < 3 {
        "mm"
    } else {
        "deg"
    }
}

fn plots(o: &Outcome, dir: &Path) -> Result<(), String> {
    let rows = &o.rows;
    // Figures 3.9–3.14: error histograms with the fitted normal.
    let mut fig = Figure::new(2, 3, 420, 300)?;
    for d in 0..6 {
        let v: Vec<f64> = rows.iter().map(|r| shown(d, r.err[d])).collect();
        histogram_with_normal(
            &mut fig,
            (d / 3) as i32,
            (d % 3) as i32,
            &format!("{} error ({})", DIMS[d], unit(d)),
            unit(d),
            &v,
        )?;
    }
    fig.save(&dir.join("histograms.png"))?;
    // Reference against camera over time.
    let mut fig = Figure::new(6, 1, 1100, 190)?;
    let t: Vec<f64> = rows.iter().map(|r| r.t_s).collect();
    for d in 0..6 {
        let (cam, reference): (Vec<f64>, Vec<f64>) = rows.iter().map(|r| (r.cam[d], r.reference[d])).unzip();
        let label = format!("{} ({})", DIMS[d], if d < 3 { "m" } else { "deg" });
        let mut p = fig.panel(
            d as i32,
            0,
            &label,
            "video time (s)",
            range(t.iter().copied()),
            range(cam.iter().chain(&reference).copied()),
        )?;
        p.line(&t, &reference, GREY)?;
        p.line(&t, &cam, BLUE)?;
        p.legend(&[("motion capture", GREY), ("camera", BLUE)])?;
    }
    fig.save(&dir.join("timeseries.png"))?;
    // Figures 3.15–3.16: error against distance, and each error against each pose dimension.
    let mut fig = Figure::new(2, 3, 420, 300)?;
    let dist: Vec<f64> = rows.iter().map(|r| r.distance_m).collect();
    for d in 0..6 {
        let v: Vec<f64> = rows.iter().map(|r| shown(d, r.err[d])).collect();
        let mut p = fig.panel(
            (d / 3) as i32,
            (d % 3) as i32,
            &format!("{} error ({}) against distance", DIMS[d], unit(d)),
            "distance (m)",
            range(dist.iter().copied()),
            range(v.iter().copied()),
        )?;
        p.points(&dist, &v, BLUE)?;
    }
    fig.save(&dir.join("error_vs_distance.png"))?;
    let mut fig = Figure::new(6, 6, 230, 170)?;
    for d in 0..6 {
        let v: Vec<f64> = rows.iter().map(|r| shown(d, r.err[d])).collect();
        for x in 0..6 {
            let xs: Vec<f64> = rows.iter().map(|r| r.cam[x]).collect();
            let mut p = fig.panel(
                d as i32,
                x as i32,
                &format!("{} err ({})", DIMS[d], unit(d)),
                &format!("camera {} ({})", DIMS[x], if x < 3 { "m" } else { "deg" }),
                range(xs.iter().copied()),
                range(v.iter().copied()),
            )?;
            p.points(&xs, &v, BLUE)?;
        }
    }
    fig.save(&dir.join("error_vs_pose.png"))?;
    // The band on the test blocks: each error over its σ (reference noise included), with
    // the ±2 lines; and the share inside ±kσ against the normal's, k from 0 to 3.
    let f = &o.fitted;
    let model = error_model(o);
    let z: Vec<[f64; 6]> = f
        .test_used
        .iter()
        .zip(&f.test_sigma)
        .map(|(&i, s)| std::array::from_fn(|d| rows[i].err[d] / (s[d].powi(2) + rows[i].ref_sigma[d].powi(2)).sqrt()))
        .collect();
    let mut fig = Figure::new(2, 3, 420, 300)?;
    let ks: Vec<f64> = (0..=30).map(|k| k as f64 / 10.0).collect();
    let normal: Vec<f64> = ks.iter().map(|k| 1.0 - 2.0 * posewatch_stages::study::stats::normal_sf(*k)).collect();
    for d in 0..6 {
        let share: Vec<f64> =
            ks.iter().map(|k| z.iter().filter(|v| v[d].abs() <= *k).count() as f64 / z.len().max(1) as f64).collect();
        let mut p = fig.panel(
            (d / 3) as i32,
            (d % 3) as i32,
            &format!("{}: share within ±kσ (test blocks)", DIMS[d]),
            "k",
            (0.0, 3.0),
            (0.0, 1.0),
        )?;
        p.line(&ks, &normal, GREY)?;
        p.line(&ks, &share, BLUE)?;
        p.legend(&[("normal", GREY), ("model", BLUE)])?;
    }
    fig.save(&dir.join("coverage.png"))?;
    // Figure 4.3: training and validation inputs, normalised to the training range.
    let norm = |i: usize, d: usize| {
        let (lo, hi) = (model.training_range.min[d], model.training_range.max[d]);
        if hi > lo {
            2.0 * (rows[i].cam[d] - lo) / (hi - lo) - 1.0
        } else {
            0.0
        }
    };
    let mut fig = Figure::new(1, 2, 480, 440)?;
    for (c, (a, b, title)) in [
        (0usize, 2usize, "position inputs: x against z (normalised)"),
        (3, 4, "orientation inputs: roll against pitch (normalised)"),
    ]
    .into_iter()
    .enumerate()
    {
        let mut p = fig.panel(0, c as i32, title, &format!("{} (normalised)", DIMS[a]), (-1.3, 1.3), (-1.3, 1.3))?;
        for (set, colour) in [(&f.validation_used, ORANGE), (&f.domain.selection.train, BLUE)] {
            let (xs, ys): (Vec<f64>, Vec<f64>) = set.iter().map(|&i| (norm(i, a), norm(i, b))).unzip();
            p.points(&xs, &ys, colour)?;
        }
        p.legend(&[("training", BLUE), ("validation", ORANGE)])?;
    }
    fig.save(&dir.join("training.png"))?;
    // The sweep: validation MSE against neurons, a line per spread.
    let mut fig = Figure::new(1, 2, 560, 380)?;
    for (c, (t, name)) in [(&f.position, "position"), (&f.orientation, "orientation")].into_iter().enumerate() {
        let ys: Vec<f64> = t.sweep.iter().map(|s| s.3).collect();
        let xs: Vec<f64> = t.sweep.iter().map(|s| s.1 as f64).collect();
        let mut p = fig.panel(
            0,
            c as i32,
            &format!("{name} network: validation MSE by neurons, per spread"),
            "neurons",
            range(xs.iter().copied()),
            range(ys.iter().copied()),
        )?;
        let spreads: Vec<f64> = t.sweep.iter().map(|s| s.0).fold(Vec::new(), |mut v, s| {
            if !v.contains(&s) {
                v.push(s);
            }
            v
        });
        for (k, spread) in spreads.iter().enumerate() {
            let (x, y): (Vec<f64>, Vec<f64>) =
                t.sweep.iter().filter(|s| s.0 == *spread).map(|s| (s.1 as f64, s.3)).unzip();
            let colour = [BLUE, ORANGE, RED, GREY][k % 4];
            p.line(&x, &y, colour)?;
            p.points(&x, &y, colour)?;
        }
        p.note(&format!("spreads {}", spreads.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(" ")))?;
    }
    fig.save(&dir.join("sweep.png"))
}

pub fn write(o: &Outcome, dir: &Path) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: cannot create: {e}", dir.display()))?;
    let io = |name: &str| {
        let p = dir.join(name);
        move |e: std::io::Error| format!("{}: {e}", p.display())
    };
    let pretty = |v: &Value| serde_json::to_string_pretty(v).expect("JSON of plain values");
    std::fs::write(dir.join("study.json"), pretty(&study_json(o))).map_err(io("study.json"))?;
    errors_csv(o, &dir.join("errors.csv")).map_err(io("errors.csv"))?;
    let model = serde_json::to_value(error_model(o)).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("error_model.json"), pretty(&model)).map_err(io("error_model.json"))?;
    o.refined_camera.save(&dir.join("camera_refined.yml"))?;
    plots(o, dir)
}
