//! The campaign's report: report.json, report.md, report.html and a box plot per condition
//! (condition_NAME.png).

use std::path::Path;

use posewatch_stages::flight::campaign::{Effect, Fit, Unresolved};
use posewatch_stages::study::stats::quantile_of_sorted;
use serde_json::{json, Value};

use super::analysis::{Loaded, Tested};
use super::file::Campaign;
use crate::plot::{range, Figure, BLUE, ORANGE};
use crate::report::flight::{markdown_to_html, DIMS, UNITS};

/// A difference is found below this p, and none is found above [`NONE_ABOVE`].
pub const FOUND_BELOW: f64 = 0.01;
pub const NONE_ABOVE: f64 = 0.05;

fn finding(p: f64) -> &'static str {
    if p < FOUND_BELOW {
        "differs"
    } else if p < NONE_ABOVE {
        "perhaps"
    } else {
        "no difference found"
    }
}

pub fn write(dir: &Path, campaign: &Campaign, loaded: &[Loaded], tests: &[[Tested; 6]]) -> Result<(), String> {
    let report = json!({
        "campaign": std::path::absolute(&campaign.path).unwrap_or_else(|_| campaign.path.clone()),
        "title": campaign.title,
        "flights": campaign.flights.iter().zip(loaded).map(|(f, l)| flight_json(campaign, f, l)).collect::<Vec<_>>(),
        "conditions": (0..campaign.conditions.len()).map(|c| condition_json(campaign, loaded, c, &tests[c])).collect::<Vec<_>>(),
        "significance": { "differs_below_p": FOUND_BELOW, "none_found_above_p": NONE_ABOVE },
        "units": UNITS,
    });
    write_file(&dir.join("report.json"), &serde_json::to_string_pretty(&report).expect("JSON"))?;
    for c in 0..campaign.conditions.len() {
        if campaign.levels[c].len() >= 2 {
            boxes(&dir.join(figure_name(&campaign.conditions[c])), campaign, loaded, c, &tests[c])?;
        }
    }
    let md = markdown(campaign, loaded, tests);
    write_file(&dir.join("report.md"), &md)?;
    write_file(&dir.join("report.html"), &markdown_to_html(&md))
}

fn write_file(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

fn figure_name(condition: &str) -> String {
    let safe: String = condition.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect();
    format!("condition_{safe}.png")
}

fn flight_json(campaign: &Campaign, f: &super::file::Flight, l: &Loaded) -> Value {
    let v = &l.verdict;
    let conditions: serde_json::Map<String, Value> = campaign
        .conditions
        .iter()
        .zip(&f.levels)
        .enumerate()
        .map(|(c, (name, &lv))| (name.clone(), json!(campaign.levels[c][lv])))
        .collect();
    json!({
        "name": f.name, "folder": f.folder, "conditions": conditions, "samples": l.centred[0].len(),
        "drone_sigma": v.drone_sigma, "drone_sigma_ci95": v.drone_sigma_ci95, "camera_sigma": v.camera_sigma,
        "effective_samples": v.effective_samples, "more_accurate": v.more_accurate,
        "tested": l.log_sigma.iter().map(|s| match s {
            Ok(_) => json!(true),
            Err(Unresolved::TooFewSamples) => json!("too few samples"),
            Err(Unresolved::BelowCamera) => json!("not resolved above the camera"),
        }).collect::<Vec<_>>(),
        "relative_error": relative(&l.summary),
        "time_offset_s": l.summary["time_offset_s"],
    })
}

/// A flight's relative pose error per span: (span s, pairs, translation RMSE m, rotation RMSE deg).
fn relative_spans(summary: &Value) -> Vec<(f64, f64, f64, f64)> {
    summary["relative_error"]["spans"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|s| {
            let r = &s["rpe"];
            Some((
                s["span_s"].as_f64()?,
                r["pairs"].as_f64()?,
                r["translation_m"]["rmse"].as_f64()?,
                r["rotation_deg"]["rmse"].as_f64()?,
            ))
        })
        .collect()
}

fn relative(summary: &Value) -> Value {
    relative_spans(summary)
        .iter()
        .map(|(s, n, t, r)| json!({ "span_s": s, "pairs": n, "translation_rmse_m": t, "rotation_rmse_deg": r }))
        .collect()
}

/// The relative pose error of the flights at one level pooled: per span, the RMSE over all
/// their pairs.
fn pooled_relative(loaded: &[&Loaded]) -> Vec<(f64, f64, f64)> {
    let spans: Vec<Vec<(f64, f64, f64, f64)>> = loaded.iter().map(|l| relative_spans(&l.summary)).collect();
    let Some(first) = spans.first() else { return Vec::new() };
    (0..first.len())
        .filter_map(|k| {
            let rows: Vec<&(f64, f64, f64, f64)> = spans.iter().filter_map(|s| s.get(k)).collect();
            let n: f64 = rows.iter().map(|r| r.1).sum();
            (rows.len() == spans.len() && n > 0.0).then(|| {
                let pool = |f: fn(&(f64, f64, f64, f64)) -> f64| {
                    (rows.iter().map(|r| r.1 * f(r).powi(2)).sum::<f64>() / n).sqrt()
                };
                (first[k].0, pool(|r| r.2), pool(|r| r.3))
            })
        })
        .collect()
}

fn at_level<'a>(campaign: &Campaign, loaded: &'a [Loaded], c: usize, level: usize) -> Vec<&'a Loaded> {
    campaign.flights.iter().zip(loaded).filter(|(f, _)| f.levels[c] == level).map(|(_, l)| l).collect()
}

fn condition_json(campaign: &Campaign, loaded: &[Loaded], c: usize, tests: &[Tested; 6]) -> Value {
    let levels = &campaign.levels[c];
    let dims: Vec<Value> = tests
        .iter()
        .enumerate()
        .map(|(d, t)| match t {
            Tested::No(why) => json!({ "dimension": DIMS[d], "tested": false, "why": why }),
            Tested::Yes { fit, index, flights, levels: present } => {
                let e = &fit.effects[*index];
                let name = |i: usize| levels[present[i]].clone();
                json!({
                    "dimension": DIMS[d], "tested": true, "flights": flights,
                    "chi2": e.chi2, "df": e.df, "p": e.p, "finding": finding(e.p),
                    "levels": (0..present.len()).map(name).collect::<Vec<_>>(),
                    "drone_sigma": e.sigma, "drone_sigma_ci95": e.sigma_ci95, "effective_samples": e.effective_samples,
                    "largest_over_smallest": e.ratio, "largest_over_smallest_ci95": e.ratio_ci95,
                    "largest_over_smallest_levels": [name(e.ratio_levels[0]), name(e.ratio_levels[1])],
                    "residual": residual_json(fit),
                })
            }
        })
        .collect();
    let relative: Vec<Value> = (0..levels.len())
        .map(|l| {
            let spans = pooled_relative(&at_level(campaign, loaded, c, l));
            json!({ "level": levels[l], "spans": spans.iter().map(|(s, t, r)| json!({ "span_s": s, "translation_rmse_m": t, "rotation_rmse_deg": r })).collect::<Vec<_>>() })
        })
        .collect();
    json!({ "condition": campaign.conditions[c], "levels": levels, "dimensions": dims, "relative_error": relative })
}

fn residual_json(fit: &Fit) -> Value {
    fit.residual.map_or(Value::Null, |(chi2, df, p)| json!({ "chi2": chi2, "df": df, "p": p }))
}

fn markdown(campaign: &Campaign, loaded: &[Loaded], tests: &[[Tested; 6]]) -> String {
    let mut md = format!("# {}\n\n", campaign.title);
    let conditions: Vec<String> =
        campaign.conditions.iter().zip(&campaign.levels).map(|(c, l)| format!("{c} ({})", l.join(", "))).collect();
    md += &format!(
        "{} flights, under {} condition{}: {}. Per condition and dimension, the flights' drone σ are fitted on the log scale with every condition's effect at once, each flight weighed by its own interval (its effective samples, the autocorrelation allowed for); a condition is found to change the drone's σ at p < {FOUND_BELOW}, and no difference is found at p ≥ {NONE_ABOVE}.\n\n",
        loaded.len(),
        campaign.conditions.len(),
        if campaign.conditions.len() == 1 { "" } else { "s" },
        if conditions.is_empty() { "none given".to_string() } else { conditions.join("; ") },
    );
    md += &flights_table(campaign, loaded);
    for c in 0..campaign.conditions.len() {
        md += &condition_section(campaign, loaded, c, &tests[c]);
    }
    md += "\nThe σ per level is a least-squares mean: the fitted σ at that level with every other condition at the mean of its levels, so a level is not made worse by happening to be flown more often at another condition's worse level. A flight whose drone variance is within two of its standard errors of the camera's is left out of that dimension's test: its σ is not resolved. A residual p below 0.01 says the flights differ by more than the conditions and their intervals explain (a condition not listed, or conditions acting together).\n";
    md
}

fn cell(sigma: f64, ci: [f64; 2]) -> String {
    format!("{sigma:.4} [{:.4}, {:.4}]", ci[0], ci[1])
}

fn flights_table(campaign: &Campaign, loaded: &[Loaded]) -> String {
    let mut md = String::from(
        "## Flights\n\nThe drone's σ with its 95 % interval; under it, the effective samples.\n\n| flight |",
    );
    for c in &campaign.conditions {
        md += &format!(" {c} |");
    }
    for d in 0..6 {
        md += &format!(" {} ({}) |", DIMS[d], UNITS[d]);
    }
    md += &format!("\n|{}\n", " --- |".repeat(1 + campaign.conditions.len() + 6));
    for (f, l) in campaign.flights.iter().zip(loaded) {
        md += &format!("| {} |", f.name);
        for (c, &lv) in f.levels.iter().enumerate() {
            md += &format!(" {} |", campaign.levels[c][lv]);
        }
        for d in 0..6 {
            let v = &l.verdict;
            md += &format!(" {} ({:.0}) |", cell(v.drone_sigma[d], v.drone_sigma_ci95[d]), v.effective_samples[d]);
        }
        md += "\n";
    }
    md
}

fn condition_section(campaign: &Campaign, loaded: &[Loaded], c: usize, tests: &[Tested; 6]) -> String {
    let (name, levels) = (&campaign.conditions[c], &campaign.levels[c]);
    let mut md = format!("\n## {name}\n\n");
    if levels.len() < 2 {
        return md + &format!("Every flight was flown at {name} = {}: one level, nothing to compare.\n", levels[0]);
    }
    md += "| dimension | p | finding | drone σ per level, 95 % interval | largest / smallest | flights |\n| --- | --- | --- | --- | --- | --- |\n";
    for (d, t) in tests.iter().enumerate() {
        match t {
            Tested::No(why) => md += &format!("| {} ({}) | | not tested: {why} | | | |\n", DIMS[d], UNITS[d]),
            Tested::Yes { fit, index, flights, levels: present } => {
                let e: &Effect = &fit.effects[*index];
                let per: Vec<String> = present
                    .iter()
                    .enumerate()
                    .map(|(i, &l)| format!("{}: {}", levels[l], cell(e.sigma[i], e.sigma_ci95[i])))
                    .collect();
                md += &format!(
                    "| {} ({}) | {:.2e} | {} | {} | {:.2} [{:.2}, {:.2}] ({} over {}) | {flights} |\n",
                    DIMS[d],
                    UNITS[d],
                    e.p,
                    finding(e.p),
                    per.join("; "),
                    e.ratio,
                    e.ratio_ci95[0],
                    e.ratio_ci95[1],
                    levels[present[e.ratio_levels[0]]],
                    levels[present[e.ratio_levels[1]]],
                );
            }
        }
    }
    md += &format!("\n![{name}]({})\n\n", figure_name(name));
    md += "The drone's relative pose error against the camera, per level, over all its flights' pairs:\n\n| level | span | translation RMSE (m) | rotation RMSE (deg) |\n| --- | --- | --- | --- |\n";
    for (l, level) in levels.iter().enumerate() {
        for (span, t, r) in pooled_relative(&at_level(campaign, loaded, c, l)) {
            md += &format!("| {level} | {span} s | {t:.4} | {r:.3} |\n");
        }
    }
    md
}

/// Box plots of the flights' centred deviations, a box per level, a panel per dimension:
/// the box holds the middle half, its whiskers the middle 95 %.
fn boxes(path: &Path, campaign: &Campaign, loaded: &[Loaded], c: usize, tests: &[Tested; 6]) -> Result<(), String> {
    let levels = &campaign.levels[c];
    let mut fig = Figure::new(2, 3, 420, 320)?;
    let xlabel: String =
        levels.iter().enumerate().map(|(i, l)| format!("{}: {l}", i + 1)).collect::<Vec<_>>().join("  ");
    for d in 0..6 {
        let quantiles: Vec<[f64; 5]> = (0..levels.len())
            .map(|l| {
                let mut v: Vec<f64> =
                    at_level(campaign, loaded, c, l).iter().flat_map(|f| f.centred[d].clone()).collect();
                v.sort_by(f64::total_cmp);
                [0.025, 0.25, 0.5, 0.75, 0.975].map(|q| if v.is_empty() { f64::NAN } else { quantile_of_sorted(&v, q) })
            })
            .collect();
        let p = match &tests[d] {
            Tested::Yes { fit, index, .. } => format!("p {:.1e}", fit.effects[*index].p),
            Tested::No(_) => "not tested".into(),
        };
        let title = format!("{} ({}) by {}", DIMS[d], UNITS[d], campaign.conditions[c]);
        let mut panel = fig.panel(
            d as i32 / 3,
            d as i32 % 3,
            &title,
            &xlabel,
            (0.4, levels.len() as f64 + 0.6),
            range(quantiles.iter().flatten().copied()),
        )?;
        for (l, q) in quantiles.iter().enumerate() {
            if q[0].is_finite() {
                panel.box_at(l as f64 + 1.0, 0.25, *q, if l % 2 == 0 { BLUE } else { ORANGE })?;
            }
        }
        panel.note(&p)?;
    }
    fig.save(path)
}
