//! `posewatch campaign CAMPAIGN.toml --out DIR`: many flights in one answer. Each flight is
//! the folder a comparison wrote, with its conditions ([`file`]); out come each flight's and
//! each level's drone σ with its interval, and per condition and dimension a test of whether
//! the drone's σ differs between the levels, the other conditions allowed for
//! ([`posewatch_stages::flight::campaign`]), with report.json, report.md, report.html and a
//! box plot per condition ([`report`]).

mod analysis;
mod file;
mod report;

use std::path::PathBuf;

use crate::failure::Failure;
use analysis::{alike, load, test, Loaded, Tested};
use file::Campaign;

#[derive(clap::Args)]
pub struct Args {
    /// The campaign: a [[flight]] table per flight, its `folder` (a comparison's, relative to
    /// this file) and its conditions as key = value pairs.
    pub campaign: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let campaign = Campaign::read(&a.campaign).map_err(Failure::Input)?;
    let loaded: Vec<Loaded> = campaign
        .flights
        .iter()
        .map(|f| load(&f.folder).map_err(|e| format!("{}:{}: flight {}: {e}", campaign.path.display(), f.line, f.name)))
        .collect::<Result<_, _>>()
        .map_err(Failure::Input)?;
    alike(&campaign, &loaded).map_err(Failure::Input)?;
    for (c, levels) in campaign.conditions.iter().zip(&campaign.levels).filter(|(_, l)| l.len() < 2) {
        eprintln!(
            "posewatch campaign: warning: `{c}` is {} in every flight: one level, nothing to compare it with",
            levels[0]
        );
    }
    let tests: Vec<[Tested; 6]> =
        (0..campaign.conditions.len()).map(|c| std::array::from_fn(|d| test(&campaign, &loaded, c, d))).collect();
    std::fs::create_dir_all(&a.out).map_err(|e| Failure::Run(format!("{}: cannot create: {e}", a.out.display())))?;
    report::write(&a.out, &campaign, &loaded, &tests).map_err(Failure::Run)?;
    eprintln!("posewatch campaign: {}", a.out.join("report.html").display());
    Ok(())
}
