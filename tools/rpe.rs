//! `posewatch rpe`: relative pose error of an estimate against a reference (TUM files), as
//! `evo_rpe tum REF EST --delta D --delta_unit f|m [--all_pairs] --t_max_diff S` computes
//! it (translation and rotation angle), into a JSON file; and spans in seconds, which evo
//! has not.

use std::path::PathBuf;

use posewatch_stages::maths::trajectory_error::{pairs, Delta, DeltaUnit, Rpe, DELTA_UNITS};
use serde_json::json;

use crate::align::{associated, PairArgs};
use crate::choice;
use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub pair: PairArgs,
    /// The span between the two poses of a pair, in --unit.
    #[arg(long, default_value_t = 1.0)]
    pub delta: f64,
    /// f: frames (poses), m: metres travelled by the estimate, s: seconds.
    #[arg(long, default_value = "f", value_parser = choice::table(DELTA_UNITS))]
    pub unit: DeltaUnit,
    /// A pair from every pose (evo's --all_pairs), not consecutive spans.
    #[arg(long)]
    pub all_pairs: bool,
    #[arg(long)]
    pub json: PathBuf,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let delta = Delta::new(a.delta, a.unit).map_err(|e| Failure::Input(format!("--{e}")))?;
    let (reference, estimate, associated) = associated(&a.pair)?;
    let r: Vec<_> = associated.iter().map(|&(i, _)| reference.pose(i)).collect();
    let e: Vec<_> = associated.iter().map(|&(_, j)| estimate.pose(j)).collect();
    let t: Vec<f64> = associated.iter().map(|&(_, j)| estimate.t[j]).collect();
    let rpe = Rpe::of(&r, &e, pairs(&e, &t, delta, a.all_pairs));
    let Some((translation, rotation)) = rpe.stats() else {
        return Err(Failure::Input(format!(
            "no two of the {} associated poses are {} {} apart: try a smaller --delta",
            associated.len(),
            a.delta,
            choice::word(DELTA_UNITS, a.unit)
        )));
    };
    let doc = json!({
        "associated": associated.len(),
        "pairs": rpe.pairs.len(),
        "delta": a.delta,
        "unit": choice::word(DELTA_UNITS, a.unit),
        "all_pairs": a.all_pairs,
        "rpe_translation_m": translation,
        "rpe_rotation_deg": rotation,
    });
    std::fs::write(&a.json, serde_json::to_string_pretty(&doc).unwrap_or_default())
        .map_err(|e| Failure::Run(format!("{}: {e}", a.json.display())))?;
    println!(
        "{} pairs {} {} apart: RPE translation RMSE {:.4} m, rotation RMSE {:.3}° → {}",
        rpe.pairs.len(),
        a.delta,
        choice::word(DELTA_UNITS, a.unit),
        translation.rmse,
        rotation.rmse,
        a.json.display()
    );
    Ok(())
}
