//! `posewatch align`: absolute trajectory error of an estimate against a reference (TUM
//! files), as `evo_ape tum REF EST [-a] --t_max_diff S` computes it, into a JSON file.

use std::path::PathBuf;

use posewatch_stages::study::align::{associate, read_tum, stats, umeyama};
use serde_json::json;

use crate::choice;
use crate::failure::Failure;

/// `--align`: se3 (the estimate aligned to the reference first), or none.
const ALIGN: &[(&str, bool)] = &[("se3", true), ("none", false)];

#[derive(clap::Args)]
pub struct Args {
    /// The reference trajectory (TUM).
    #[arg(long)]
    pub reference: PathBuf,
    /// The estimated trajectory (TUM).
    #[arg(long)]
    pub estimate: PathBuf,
    /// se3: align the estimate to the reference first (evo's -a); none: compare as they are.
    #[arg(long = "align", default_value = "se3", value_parser = choice::table(ALIGN), action = clap::ArgAction::Set, value_name = "ALIGN")]
    pub se3: bool,
    /// Largest time difference for two poses to be associated, seconds (evo's --t_max_diff).
    #[arg(long, default_value_t = 0.01)]
    pub t_max_diff: f64,
    #[arg(long)]
    pub json: PathBuf,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let load = |p: &PathBuf| -> Result<_, Failure> {
        let text = std::fs::read_to_string(p).map_err(|e| Failure::Input(format!("{}: {e}", p.display())))?;
        read_tum(&p.display().to_string(), &text).map_err(Failure::Input)
    };
    let (reference, estimate) = (load(&a.reference)?, load(&a.estimate)?);
    let pairs = associate(&reference.t, &estimate.t, a.t_max_diff);
    if pairs.len() < 3 {
        return Err(Failure::Input(format!("{} pairs of poses within {} s of each other: at least 3 are needed (is --t-max-diff too small, or are the clocks apart?)", pairs.len(), a.t_max_diff)));
    }
    let r: Vec<_> = pairs.iter().map(|&(i, _)| reference.p[i]).collect();
    let e: Vec<_> = pairs.iter().map(|&(_, j)| estimate.p[j]).collect();
    let (rot, t, scale) =
        if a.se3 { umeyama(&e, &r, false) } else { (nalgebra::Matrix3::identity(), nalgebra::Vector3::zeros(), 1.0) };
    let errors: Vec<f64> = r.iter().zip(&e).map(|(r, e)| (r - (scale * rot * e + t)).norm()).collect();
    let s = stats(&errors);
    let doc = json!({
        "pairs": pairs.len(),
        "ape_translation_m": {"rmse": s.rmse, "mean": s.mean, "median": s.median, "std": s.std, "min": s.min, "max": s.max, "sse": s.sse},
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
