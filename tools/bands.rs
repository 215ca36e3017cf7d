//! `posewatch bands --model error_model.json --poses poses.csv --out bands.csv`: σ of each
//! camera pose's error as the error model gives it, the same code the `error-model` stage
//! runs. σ is in the study's definition of the error: translation t_cam − t_ref in the
//! camera frame (m); rotation the Euler angles of R_ref⁻¹·R_cam (deg).

use std::io::Write;
use std::path::PathBuf;

use posewatch_stages::messages::{Pose, SourceTag};
use posewatch_stages::study::error_model::{inputs, Bander, Domain};
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::camera::Camera;

use crate::failure::Failure;
use crate::pose::BoardArgs;

#[derive(clap::Args)]
pub struct Args {
    /// error_model.json from `posewatch study accuracy`.
    #[arg(long)]
    pub model: PathBuf,
    /// poses.csv from `posewatch pose` or a graph's `record` stage (with its sigma_ columns).
    #[arg(long)]
    pub poses: PathBuf,
    /// The camera file the poses were solved with (checked against the model's).
    #[arg(long)]
    pub camera: PathBuf,
    #[command(flatten)]
    pub board: BoardArgs,
    /// Use a model measured with another board or camera anyway.
    #[arg(long)]
    pub allow_other_board: bool,
    #[arg(long)]
    pub out: PathBuf,
}

pub const HEADER: &str = "frame,source,sigma_tx_m,sigma_ty_m,sigma_tz_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg,in_range,extrapolated,speed_px_s";
const NEEDED: [&str; 15] = [
    "frame",
    "source",
    "tx_m",
    "ty_m",
    "tz_m",
    "rvec_x",
    "rvec_y",
    "rvec_z",
    "roll_deg",
    "pitch_deg",
    "yaw_deg",
    "sigma_tx_m",
    "sigma_ty_m",
    "sigma_tz_m",
    "sigma_roll_deg",
];

/// The poses of a poses.csv, each with its row's frame and source.
fn read_poses(path: &std::path::Path) -> Result<Vec<(String, String, Pose)>, String> {
    let name = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
    let mut lines = text.lines();
    let head: Vec<&str> =
        lines.next().ok_or_else(|| format!("{name}: empty, expected poses.csv's header"))?.split(',').collect();
    let col = |c: &str| {
        head.iter()
            .position(|h| *h == c)
            .ok_or_else(|| format!("{name}:1: no column `{c}` (expected poses.csv as `posewatch pose` writes it)"))
    };
    for c in NEEDED.iter().chain(&["sigma_pitch_deg", "sigma_yaw_deg"]) {
        col(c)?;
    }
    let mut out = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let cells: Vec<&str> = line.split(',').collect();
        let num = |c: &str| -> Result<f64, String> {
            let k = col(c)?;
            cells.get(k).and_then(|v| v.trim().parse().ok()).filter(|v: &f64| v.is_finite()).ok_or_else(|| {
                format!("{name}:{}: column `{c}`: expected a number, found `{}`", i + 2, cells.get(k).unwrap_or(&""))
            })
        };
        // The capture time gives the board's speed; a poses.csv without it gives none.
        let t_s = if col("t_capture_s").is_ok() { num("t_capture_s")? } else { f64::NAN };
        let mut p = Pose::not_found(SourceTag::numbered(i as u64, t_s));
        p.found = 1;
        p.tvec = [num("tx_m")?, num("ty_m")?, num("tz_m")?];
        p.rvec = [num("rvec_x")?, num("rvec_y")?, num("rvec_z")?];
        p.euler = [num("roll_deg")?.to_radians(), num("pitch_deg")?.to_radians(), num("yaw_deg")?.to_radians()];
        let sigma = [
            num("sigma_tx_m")?,
            num("sigma_ty_m")?,
            num("sigma_tz_m")?,
            num("sigma_roll_deg")?.to_radians(),
            num("sigma_pitch_deg")?.to_radians(),
            num("sigma_yaw_deg")?.to_radians(),
        ];
        for (k, s) in sigma.iter().enumerate() {
            p.cov[k * 7] = s * s;
        }
        out.push((cells[col("frame")?].to_string(), cells[col("source")?].to_string(), p));
    }
    Ok(out)
}

pub fn main(a: Args) -> Result<(), Failure> {
    let board = Board::new(a.board.board, a.board.square, true).map_err(|e| Failure::Input(format!("--board: {e}")))?;
    let camera = Camera::load(&a.camera).map_err(Failure::Input)?;
    let bander = Bander::load(
        &a.model,
        2.0,
        &posewatch_stages::study::sample::MeasuredWith::of(&board, &camera),
        a.allow_other_board,
    )
    .map_err(Failure::Input)?;
    if let Some(d) = &bander.other_board {
        eprintln!(
            "posewatch bands: warning: {} was measured with {d}; used anyway (--allow-other-board)",
            a.model.display()
        );
    }
    let poses = read_poses(&a.poses).map_err(Failure::Input)?;
    // Written whole to a temporary file, then renamed: a failure leaves no half a bands.csv.
    let tmp = a.out.with_extension("csv.tmp");
    let write = || -> std::io::Result<usize> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        writeln!(w, "{HEADER}")?;
        let mut outside = 0;
        let mut track = bander.track();
        for (frame, source, p) in &poses {
            let speed = track.next(p.tag.t_s, &inputs(p));
            let (s, domain) = bander.sigma(p, speed);
            let in_range = domain == Domain::InRange;
            outside += !in_range as usize;
            let speed = speed.map_or(String::new(), |v| format!("{v:.1}"));
            writeln!(
                w,
                "{frame},{source},{:.7},{:.7},{:.7},{:.6},{:.6},{:.6},{},{},{speed}",
                s[0], s[1], s[2], s[3], s[4], s[5], in_range as u8, !in_range as u8
            )?;
        }
        w.flush()?;
        drop(w);
        std::fs::rename(&tmp, &a.out)?;
        Ok(outside)
    };
    // A full disk or a folder that cannot be written: the partial file goes, the error says where.
    let outside = write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Failure::Run(format!("{}: {e}", a.out.display()))
    })?;
    eprintln!(
        "posewatch bands: {} poses, {outside} outside the training range (their bands extrapolated) → {}",
        poses.len(),
        a.out.display()
    );
    Ok(())
}
