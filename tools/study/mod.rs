//! `posewatch study accuracy STUDY.toml --out DIR`: the camera system's own accuracy against
//! motion capture (`posewatch_stages::study::pipeline`), written out by [`output`].

pub mod output;

use std::path::PathBuf;

use crate::failure::Failure;

#[derive(clap::Subcommand)]
pub enum Command {
    /// The camera system's accuracy against motion capture: synchronisation, marker offsets,
    /// refined intrinsics, error statistics, plots and the RBF error model.
    Accuracy {
        /// The study's TOML file; its paths are relative to it.
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
    },
}

pub fn main(c: Command) -> Result<(), Failure> {
    let Command::Accuracy { config, out, quiet } = c;
    let outcome = posewatch_stages::study::pipeline::run(&config, quiet)?;
    output::write(&outcome, &out).map_err(Failure::Run)?;
    if !quiet {
        eprintln!(
            "study: {} frames used, fx {:.2} fy {:.2} px, offset {:.4} s, in {:.1} s → {}",
            outcome.rows.len(),
            outcome.refined.estimate.fx,
            outcome.refined.estimate.fy,
            outcome.refined.estimate.offset_s,
            outcome.seconds,
            out.display()
        );
    }
    Ok(())
}
