//! `posewatch align`: absolute trajectory error of an estimate against a reference (TUM
//! files), as `evo_ape tum REF EST [-a] --t_max_diff S` computes it, into a JSON file.

use std::path::{Path, PathBuf};

use posewatch_stages::maths::trajectory_error::stats;
use posewatch_stages::study::align::{associate, read_tum, umeyama, Trajectory};
use serde_json::json;

use crate::choice;
use crate::failure::Failure;

/// `--align`: se3 (the estimate aligned to the reference first), or none.
const ALIGN: &[(&str, bool)] = &[("se3", true), ("none", false)];

/// Two trajectories and how their poses are associated, as `align` and `rpe` take them.
#[derive(clap::Args)]
pub struct PairArgs {
    /// The reference trajectory (TUM).
    #[arg(long)]
    pub reference: PathBuf,
    /// The estimated trajectory (TUM).
    #[arg(long)]
    pub estimate: PathBuf,
    /// Largest time difference for two poses to be associated, seconds (evo's --t_max_diff).
    #[arg(long, default_value_t = 0.01)]
    pub t_max_diff: f64,
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub pair: PairArgs,
    /// se3: align the estimate to the reference first (evo's -a); none: compare as they are.
    #[arg(long = "align", default_value = "se3", value_parser = choice::table(ALIGN), action = clap::ArgAction::Set, value_name = "ALIGN")]
    pub se3: bool,
    #[arg(long)]
    pub json: PathBuf,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let (reference, estimate, pairs) = associated(&a.pair)?;
    let r: Vec<_> = pairs.iter().map(|&(i, _)| reference.p[i]).collect();
    let e: Vec<_> = pairs.iter().map(|&(_, j)| estimate.p[j]).collect();
    let (rot, t, scale) =
        if a.se3 { umeyama(&e, &r, false) } else { (nalgebra::Matrix3::identity(), nalgebra::Vector3::zeros(), 1.0) };
    let errors: Vec<f64> = r.iter().zip(&e).map(|(r, e)| (r - (scale * rot * e + t)).norm()).collect();
    let s = stats(&errors);
    let doc = json!({
        "pairs": pairs.len(),
        "ape_translation_m": s,
        "alignment": {"method": choice::word(ALIGN, a.se3), "rotation": [rot.row(0).iter().collect::<Vec<_>>(), rot.row(1).iter().collect::<Vec<_>>(), rot.row(2).iter().collect::<Vec<_>>()], "translation_m": [t.x, t.y, t.z], "scale": scale},
    });
    std::fs::write(&a.json, serde_json::to_string_pretty(&doc).unwrap_or_default())
        .map_err(|e| Failure::Run(format!("{}: {e}", a.json.display())))?;
    println!(
        "{} pairs: APE translation RMSE {:.4} m, mean {:.4} m, max {:.4} m → {}",
        pairs.len(),
        s.rmse,
        s.mean,
        s.max,
        a.json.display()
    );
    Ok(())
}

/// The two TUM files, read, and their poses associated as evo associates them (the nearest
/// time within `t_max_diff`): index pairs (reference, estimate), at least 3.
pub fn associated(a: &PairArgs) -> Result<(Trajectory, Trajectory, Vec<(usize, usize)>), Failure> {
    let t_max_diff = a.t_max_diff;
    let load = |p: &Path| -> Result<_, Failure> {
        let text = std::fs::read_to_string(p).map_err(|e| Failure::Input(format!("{}: {e}", p.display())))?;
        read_tum(&p.display().to_string(), &text).map_err(Failure::Input)
    };
    let (reference, estimate) = (load(&a.reference)?, load(&a.estimate)?);
    let pairs = associate(&reference.t, &estimate.t, t_max_diff);
    if pairs.len() < 3 {
        return Err(Failure::Input(format!("{} pairs of poses within {t_max_diff} s of each other: at least 3 are needed (is --t-max-diff too small, or are the clocks apart?)", pairs.len())));
    }
    Ok((reference, estimate, pairs))
}
