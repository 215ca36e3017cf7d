//! `posewatch plan`: before a flight, how sure its answer will be. For a planned post (the
//! camera under the hover point, the drone `--height` up), board, frame rate and duration,
//! and the drone's expected σ and correlation time, predict each dimension's 95 % interval
//! for the drone's σ and whether the verdict will be decided, and if not, how long a flight
//! would decide it.
//!
//! The camera's part comes from a short generated hover of an exact drone at the post,
//! compared as a flight is (`synth`, then `compare` with the error model): the bands the
//! verdict will subtract, the variance and autocorrelation of what an exact drone still
//! deviates by (the camera's own error, and what the offsets' error adds as the drone
//! sways), and the detector's share of frames. The rest is the verdict's own arithmetic
//! ([`judge`]) over the effective samples the deviation will have: the drone's part a
//! first-order Gauss–Markov error sampled every frame, ρ_k = aᵏ with a = e^(−1/(fps·τ)), the
//! camera's as measured, mixed by their shares of the variance; n_eff = n / (1 + 2 Σ ρ_k²).
//! `--check N` flies N generated flights of the plan and sets their intervals' widths
//! beside the prediction.
//!
//! What the fitted clock offset's own error adds is left out: a constant per flight, it
//! moves the drone's pose by its rate as it sways and so correlates the deviations, but the
//! clock's fit reads the drone's track smoothed over a frame period, and for a
//! drone as good as the camera (1 mm; 0.2°, 0.2°, 0.02°, white) it is now 0.1–0.4 ms off,
//! where it was 5–15 ms: the realised widths came out 0.95–1.03× the prediction (three
//! flights), where they were up to 1.56×.

use std::path::{Path, PathBuf};
use std::process::Command;

use posewatch_stages::flight::verdict::{judge, positive_autocorrelations, Verdict};
use posewatch_stages::synthetic::quad_sim::Triple;
use serde_json::{json, Value};

use crate::choice;
use crate::failure::Failure;
use crate::pose::BoardArgs;
use crate::report::flight::{DIMS, UNITS};

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    pub camera: PathBuf,
    #[command(flatten)]
    pub board: BoardArgs,
    /// error_model.json from `posewatch study accuracy`.
    #[arg(long)]
    pub model: PathBuf,
    /// How high the drone will hover above the launch point, with the camera's post (0.15 m)
    /// under it, metres.
    #[arg(long, default_value_t = 1.5)]
    pub height: f64,
    /// The yaw it will hold, degrees; without it, the seed's 0, 22.5 and 45° in turn.
    #[arg(long, allow_hyphen_values = true)]
    pub yaw: Option<f64>,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// How long the flight will be watched, seconds.
    #[arg(long, default_value_t = 40.0)]
    pub seconds: f64,
    /// The drone's expected σ north,east,down (m).
    #[arg(long, default_value = "0.15,0.15,0.15", value_parser = choice::text::<Triple>)]
    pub drone_sigma_m: Triple,
    /// The drone's expected σ roll,pitch,yaw (deg).
    #[arg(long, default_value = "3.27,1.9,1.0", value_parser = choice::text::<Triple>)]
    pub drone_sigma_deg: Triple,
    /// How long the drone's error stays correlated, seconds (0: white).
    #[arg(long, default_value_t = 0.0)]
    pub correlation_s: f64,
    /// Fly this many generated flights of the plan and compare their intervals with the prediction.
    #[arg(long, default_value_t = 0)]
    pub check: usize,
    /// Where the generated runs and plan.json go.
    #[arg(long)]
    pub out: PathBuf,
}

/// One dimension's prediction.
struct Predicted {
    camera_sigma: f64,
    effective_samples: f64,
    ci95: [f64; 2],
    more_accurate: &'static str,
    /// For an undecided dimension, the shortest flight that decides it (s), if under an hour.
    decided_after_s: Option<f64>,
}

pub fn main(a: Args) -> Result<(), Failure> {
    if !(a.height.is_finite() && a.fps > 0.0 && a.seconds > 0.0 && a.correlation_s >= 0.0) {
        return Err(Failure::Input(
            "expected a height in metres, and a frame rate, a duration and a correlation time above 0".into(),
        ));
    }
    std::fs::create_dir_all(&a.out).map_err(|e| Failure::Run(format!("{}: cannot create: {e}", a.out.display())))?;
    let drone = drone_sigma(&a);
    let post = camera_at_post(&a)?;
    let n = post.seen * a.fps * a.seconds;
    let predicted: Vec<Predicted> = (0..6).map(|d| predict(&a, drone[d], &post, d, n)).collect();
    let checked = (a.check > 0).then(|| check(&a)).transpose()?;
    print(&a, &drone, &predicted, checked.as_deref());
    let plan = json!({
        "camera_sigma": predicted.iter().map(|p| p.camera_sigma).collect::<Vec<_>>(),
        "frames_with_the_board": post.seen,
        "drone_sigma": drone,
        "effective_samples": predicted.iter().map(|p| p.effective_samples).collect::<Vec<_>>(),
        "drone_sigma_ci95": predicted.iter().map(|p| p.ci95).collect::<Vec<_>>(),
        "ci95_width": predicted.iter().map(|p| p.ci95[1] - p.ci95[0]).collect::<Vec<_>>(),
        "more_accurate": predicted.iter().map(|p| p.more_accurate).collect::<Vec<_>>(),
        "decided_after_s": predicted.iter().map(|p| p.decided_after_s).collect::<Vec<_>>(),
        "check": checked.as_ref().map(|c| json!({
            "flights": c.len(),
            "ci95_width": c.iter().map(|f| f.iter().map(|(w, _)| *w).collect::<Vec<_>>()).collect::<Vec<_>>(),
            "mean_width_over_predicted": (0..6).map(|d| mean_width(c, d) / width(&predicted[d])).collect::<Vec<_>>(),
            "more_accurate": c.iter().map(|f| f.iter().map(|(_, m)| m.clone()).collect::<Vec<_>>()).collect::<Vec<_>>(),
        })),
        "units": UNITS,
    });
    let path = a.out.join("plan.json");
    std::fs::write(&path, serde_json::to_string_pretty(&plan).expect("JSON"))
        .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))
}

fn drone_sigma(a: &Args) -> [f64; 6] {
    let (m, deg) = (a.drone_sigma_m.values, a.drone_sigma_deg.values);
    [m[0], m[1], m[2], deg[0], deg[1], deg[2]]
}

/// This binary, to run `synth` and `compare` as a user would.
fn posewatch(args: &[&str]) -> Result<(), Failure> {
    let exe = std::env::current_exe().map_err(|e| Failure::Run(e.to_string()))?;
    let out = Command::new(exe).args(args).output().map_err(|e| Failure::Run(e.to_string()))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(Failure::Input(format!(
            "posewatch {}: {}",
            args.first().copied().unwrap_or(""),
            String::from_utf8_lossy(&out.stderr).trim()
        )))
    }
}

/// A generated flight of the plan in `dir`, compared: its compare.json.
fn fly(a: &Args, dir: &Path, seconds: f64, drone: [Triple; 2], wander_s: f64, seed: u64) -> Result<Value, Failure> {
    let s = |v: f64| v.to_string();
    let (camera, dir_s) = (a.camera.display().to_string(), dir.display().to_string());
    let board = String::from(a.board.board);
    let mut synth = vec![
        "synth".to_string(),
        "--camera".into(),
        camera.clone(),
        "--board".into(),
        board.clone(),
        "--square".into(),
        s(a.board.square),
        "--trajectory".into(),
        "flight".into(),
        "--seconds".into(),
        s(seconds),
        "--fps".into(),
        s(a.fps),
        "--hover-height".into(),
        s(a.height),
        "--drone-noise-m".into(),
        String::from(drone[0].clone()),
        "--drone-noise-deg".into(),
        String::from(drone[1].clone()),
        "--drone-wander-s".into(),
        s(wander_s),
        "--seed".into(),
        seed.to_string(),
        "--format".into(),
        "video".into(),
        "--out".into(),
        dir_s,
    ];
    if let Some(y) = a.yaw {
        synth.extend(["--hover-yaw".to_string(), s(y)]);
    }
    posewatch(&synth.iter().map(String::as_str).collect::<Vec<_>>())?;
    let flight: Value = read_json(&dir.join("flight.json"))?;
    let mount = flight["board_mount"].as_str().unwrap_or_default().to_string();
    let path = |f: &str| dir.join(f).display().to_string();
    let compared = dir.join("compared");
    let model = a.model.display().to_string();
    let mut compare = vec!["compare", "-q", "--video", &path("video.avi"), "--frame-times", &path("FRAMES.csv")]
        .into_iter()
        .map(String::from)
        .collect::<Vec<_>>();
    compare.extend([
        "--camera".into(),
        camera,
        "--board".into(),
        board,
        "--square".into(),
        s(a.board.square),
        format!("--board-mount={mount}"),
        "--telemetry".into(),
        path("flight.tlog"),
        "--model".into(),
        model,
        "--out".into(),
        compared.display().to_string(),
    ]);
    if a.board.allow_symmetric {
        compare.push("--allow-symmetric".into());
    }
    posewatch(&compare.iter().map(String::as_str).collect::<Vec<_>>())?;
    let _ = std::fs::remove_file(dir.join("video.avi"));
    read_json(&compared.join("compare.json"))
}

fn read_json(path: &Path) -> Result<Value, Failure> {
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))
}

/// What an exact drone at the post deviates by, per dimension: the band's mean variance
/// (what the verdict subtracts), the deviations' own variance and autocorrelation; and the
/// share of frames the board was found in.
struct Post {
    band_var: [f64; 6],
    variance: [f64; 6],
    rho: [Vec<f64>; 6],
    seen: f64,
}

fn camera_at_post(a: &Args) -> Result<Post, Failure> {
    let exact = || Triple::try_from("0,0,0".to_string()).expect("three numbers");
    // Long enough to see the sway's slow periods (5–11 s) in the camera's correlation.
    let seconds = a.seconds.min(20.0);
    let dir = a.out.join("camera_at_post");
    let c = fly(a, &dir, seconds, [exact(), exact()], 0.0, 1)?;
    let seen = c["samples"].as_f64().unwrap_or(0.0) / (a.fps * seconds).round();
    let (_, samples, _) = crate::report::posts::samples(&dir.join("compared")).map_err(Failure::Run)?;
    if !(seen > 0.0) || samples.len() < 10 {
        return Err(Failure::Input(format!(
            "the board is not found at {} m above a camera of {}: no pose to compare",
            a.height,
            a.camera.display()
        )));
    }
    let n = samples.len() as f64;
    let column = |d: usize| samples.iter().map(|s| s.deviation[d]).collect::<Vec<f64>>();
    let variance = std::array::from_fn(|d| {
        let x = column(d);
        let m = x.iter().sum::<f64>() / n;
        x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)
    });
    Ok(Post {
        band_var: std::array::from_fn(|d| samples.iter().map(|s| s.sigma[d].powi(2)).sum::<f64>() / n),
        variance,
        rho: std::array::from_fn(|d| positive_autocorrelations(&column(d)).collect()),
        seen: seen.min(1.0),
    })
}

/// The effective samples of `n` deviations of dimension `d`: the drone's part (variance
/// `drone2`) a Gauss–Markov error of the plan's correlation time, the camera's as the post
/// showed it.
fn effective_samples(a: &Args, post: &Post, d: usize, drone2: f64, n: f64) -> f64 {
    let w = drone2 / (drone2 + post.variance[d]).max(f64::MIN_POSITIVE);
    let step = if a.correlation_s > 0.0 { (-1.0 / (a.fps * a.correlation_s)).exp() } else { 0.0 };
    let (mut sum, mut drone_rho) = (0.0, 1.0);
    for k in 1..(n as usize / 2).max(2) {
        drone_rho *= step;
        let camera_rho = post.rho[d].get(k - 1).copied().unwrap_or(0.0);
        let rho = w * drone_rho + (1.0 - w) * camera_rho;
        if rho < 1e-6 {
            break;
        }
        sum += rho * rho;
    }
    (n / (1.0 + 2.0 * sum)).clamp(2.0, n)
}

fn verdict_of(a: &Args, drone: f64, post: &Post, d: usize, n: f64) -> (Verdict, f64) {
    let drone2 = drone * drone;
    let n_eff = effective_samples(a, post, d, drone2, n);
    let mut v = Verdict::undecided();
    judge(&mut v, 0, drone2 + post.variance[d], post.band_var[d], n_eff);
    (v, n_eff)
}

fn predict(a: &Args, drone: f64, post: &Post, d: usize, n: f64) -> Predicted {
    let (v, n_eff) = verdict_of(a, drone, post, d, n);
    let per_s = n / a.seconds;
    let decided_after_s = (v.more_accurate[0] == "undecided")
        .then(|| {
            (1..=360)
                .map(|k| 10.0 * k as f64)
                .find(|&t| verdict_of(a, drone, post, d, per_s * t).0.more_accurate[0] != "undecided")
        })
        .flatten();
    Predicted {
        camera_sigma: post.band_var[d].sqrt(),
        effective_samples: n_eff,
        ci95: v.drone_sigma_ci95[0],
        more_accurate: v.more_accurate[0],
        decided_after_s,
    }
}

/// `--check` flights of the plan: per flight and dimension, the interval's width and the verdict.
fn check(a: &Args) -> Result<Vec<Vec<(f64, String)>>, Failure> {
    (1..=a.check as u64)
        .map(|k| {
            let dir = a.out.join(format!("check{k}"));
            let c = fly(
                a,
                &dir,
                a.seconds,
                [a.drone_sigma_m.clone(), a.drone_sigma_deg.clone()],
                a.correlation_s,
                100 + k,
            )?;
            Ok((0..6)
                .map(|d| {
                    let ci = &c["drone_sigma_ci95"][d];
                    let w = ci[1].as_f64().unwrap_or(f64::NAN) - ci[0].as_f64().unwrap_or(f64::NAN);
                    (w, c["more_accurate"][d].as_str().unwrap_or("undecided").to_string())
                })
                .collect())
        })
        .collect()
}

fn width(p: &Predicted) -> f64 {
    p.ci95[1] - p.ci95[0]
}

/// The checked flights' mean interval width in dimension `d`: one flight's width varies
/// with its own n_eff estimate (by ±40 % for an error correlated over a second in a 40 s flight).
fn mean_width(c: &[Vec<(f64, String)>], d: usize) -> f64 {
    c.iter().map(|f| f[d].0).sum::<f64>() / c.len().max(1) as f64
}

fn print(a: &Args, drone: &[f64; 6], p: &[Predicted], checked: Option<&[Vec<(f64, String)>]>) {
    println!(
        "plan: {} s at {} fps, {} m up{}; the drone's error {}",
        a.seconds,
        a.fps,
        a.height,
        a.yaw.map_or(String::new(), |y| format!(", yaw {y}°")),
        if a.correlation_s > 0.0 { format!("correlated over {} s", a.correlation_s) } else { "white".into() }
    );
    println!("dimension   drone σ   camera σ   effective   95 % interval          width     verdict");
    for d in 0..6 {
        let q = &p[d];
        let after = q.decided_after_s.map_or(String::new(), |t| format!(" (decided after {t:.0} s)"));
        println!(
            "{:<11} {:<9.4} {:<10.4} {:<11.0} [{:.4}, {:.4}]       {:<9.4} {}{after}",
            format!("{} ({})", DIMS[d], UNITS[d]),
            drone[d],
            q.camera_sigma,
            q.effective_samples,
            q.ci95[0],
            q.ci95[1],
            q.ci95[1] - q.ci95[0],
            q.more_accurate
        );
    }
    if let Some(c) = checked {
        println!("checked on {} generated flights: the realised width over the predicted, per dimension", c.len());
        for d in 0..6 {
            let widths: Vec<String> = c.iter().map(|f| format!("{:.2}", f[d].0 / width(&p[d]))).collect();
            let agree = c.iter().filter(|f| f[d].1 == p[d].more_accurate).count();
            println!(
                "{:<11} {} (mean width {:.2}×)   verdict as predicted in {agree} of {}",
                DIMS[d],
                widths.join(" "),
                mean_width(c, d) / width(&p[d]),
                c.len()
            );
        }
    }
}
