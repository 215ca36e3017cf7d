//! Each flight of a campaign read back from its comparison's folder, checked alike, and
//! each condition tested in each dimension over the flights whose drone σ is resolved there.

use std::path::Path;

use posewatch_stages::flight::campaign::{fit, Design, Fit, LogSigma, Unresolved};
use posewatch_stages::flight::verdict::{verdict, Verdict};
use posewatch_stages::study::error_model::ModelNote;
use posewatch_stages::study::sample::MeasuredWith;
use serde_json::Value;

use super::file::Campaign;
use crate::report::flight::DIMS;

/// One flight's comparison, as the campaign uses it.
pub struct Loaded {
    pub summary: Value,
    pub verdict: Verdict,
    /// Per dimension: the deviations the verdict counted, centred, for the box plots.
    pub centred: [Vec<f64>; 6],
    pub log_sigma: [Result<LogSigma, Unresolved>; 6],
    /// The board and camera of each error model the flight was compared with (none is known
    /// of a folder from before the notes).
    pub measured_with: Vec<MeasuredWith>,
}

/// A condition's test in one dimension, or why there is none.
pub enum Tested {
    Yes { fit: Fit, index: usize, flights: usize, levels: Vec<usize> },
    No(String),
}

/// A flight's samples as its verdict counted them, the verdict again from them, and what
/// its comparison was made with.
pub fn load(folder: &Path) -> Result<Loaded, String> {
    let (summary, samples, _) = crate::report::posts::samples(folder)?;
    let devs: Vec<[f64; 6]> = samples.iter().map(|s| s.deviation).collect();
    let sigmas: Vec<[f64; 6]> = samples.iter().map(|s| s.sigma).collect();
    let column = |rows: &[[f64; 6]], d: usize| rows.iter().map(|r| r[d]).collect::<Vec<f64>>();
    let centred = std::array::from_fn(|d| {
        let x = column(&devs, d);
        let m = x.iter().sum::<f64>() / x.len().max(1) as f64;
        x.iter().map(|v| v - m).collect()
    });
    let log_sigma = std::array::from_fn(|d| LogSigma::of(&column(&devs, d), &column(&sigmas, d)));
    let measured_with = ModelNote::read_all(folder)?.into_iter().map(|n| n.measured_with).collect();
    Ok(Loaded { verdict: verdict(&devs, &sigmas), summary, centred, log_sigma, measured_with })
}

/// Every flight measured with one board and camera: the camera's share of each deviation
/// comes from its error model, and a campaign that changes the camera compares cameras.
pub fn alike(campaign: &Campaign, loaded: &[Loaded]) -> Result<(), String> {
    let known: Vec<(usize, &MeasuredWith)> =
        loaded.iter().enumerate().flat_map(|(i, l)| l.measured_with.iter().map(move |m| (i, m))).collect();
    let Some(&(first, with)) = known.first() else { return Ok(()) };
    for &(i, other) in &known[1..] {
        if let Some(d) = with.differs(other) {
            let (f, g) = (&campaign.flights[first], &campaign.flights[i]);
            return Err(format!(
                "{}:{}: flight {} was measured with another board or camera than flight {} (line {}): {d}; expected one board and camera over the campaign",
                campaign.path.display(),
                g.line,
                g.name,
                f.name,
                f.line
            ));
        }
    }
    Ok(())
}

/// Condition `c` in dimension `d`: the flights whose drone σ is resolved there, fitted with
/// every condition that has two levels or more among them.
pub fn test(campaign: &Campaign, loaded: &[Loaded], c: usize, d: usize) -> Tested {
    let levels = &campaign.levels;
    if levels[c].len() < 2 {
        return Tested::No(format!("one level ({})", levels[c][0]));
    }
    let used: Vec<usize> = (0..loaded.len()).filter(|&i| loaded[i].log_sigma[d].is_ok()).collect();
    // Each condition's levels among the flights used, in the campaign's order.
    let present: Vec<Vec<usize>> = (0..levels.len())
        .map(|k| (0..levels[k].len()).filter(|l| used.iter().any(|&i| campaign.flights[i].levels[k] == *l)).collect())
        .collect();
    if present[c].len() < 2 {
        return Tested::No(format!(
            "the drone's σ is resolved above the camera's in {} of {} flights, all at one level",
            used.len(),
            loaded.len()
        ));
    }
    let kept: Vec<usize> = (0..levels.len()).filter(|&k| present[k].len() >= 2).collect();
    let design = Design {
        conditions: kept.iter().map(|&k| campaign.conditions[k].clone()).collect(),
        levels: kept.iter().map(|&k| present[k].iter().map(|&l| levels[k][l].clone()).collect()).collect(),
        of: used
            .iter()
            .map(|&i| {
                kept.iter()
                    .map(|&k| present[k].iter().position(|&l| l == campaign.flights[i].levels[k]).expect("present"))
                    .collect()
            })
            .collect(),
    };
    let flights: Vec<LogSigma> = used.iter().map(|&i| *loaded[i].log_sigma[d].as_ref().expect("used")).collect();
    match fit(&design, &flights) {
        Ok(fit) => Tested::Yes {
            fit,
            index: kept.iter().position(|&k| k == c).expect("kept"),
            flights: used.len(),
            levels: present[c].clone(),
        },
        Err(e) => Tested::No(format!("{e} ({} flights resolved in {})", used.len(), DIMS[d])),
    }
}
