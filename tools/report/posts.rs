//! `posewatch report DIR` over several camera posts: DIR holds a folder per post, each with
//! the compare.json and compare.csv of that post's `compare` (configs/demo-two-posts.toml).
//! Each post gets its own report in its folder; DIR gets the combined one (report.json,
//! report.md, report.html): every post's verdict side by side, and the verdict against the
//! posts fused instant by instant ([`posewatch_stages::flight::posts`]).

use std::path::{Path, PathBuf};

use posewatch_stages::flight::posts::{fuse, Fused, PostSample};
use posewatch_stages::flight::verdict::{verdict, Verdict};
use serde_json::{json, Value};

use crate::report::flight::{compare_json, six, Table, DIMS, UNITS};

/// The folders of DIR that hold a comparison, by name.
pub fn posts_in(dir: &Path) -> Vec<PathBuf> {
    let mut posts: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("compare.json").is_file())
        .collect();
    posts.sort();
    posts
}

/// One post's compare.json, the samples its statistics used (in range, and extrapolated
/// unless it was told `in_range_only`) on the drone's clock, and its band's half-width in σ.
pub(crate) fn samples(post: &Path) -> Result<(Value, Vec<PostSample>, f64), String> {
    let summary = compare_json(post)?;
    let dt = summary["time_offset_s"]
        .as_f64()
        .ok_or_else(|| format!("{}: `time_offset_s` is not a number", post.join("compare.json").display()))?;
    let table = Table::read(&post.join("compare.csv"))?;
    let (t, in_range) = (table.column("t_camera_s")?, table.column("in_range")?);
    let extrapolated = if summary["in_range_only"].as_bool() == Some(true) {
        vec![0.0; t.len()]
    } else {
        table.column("extrapolated").unwrap_or_else(|_| vec![0.0; t.len()])
    };
    let (camera, dev) = (table.sixes("camera")?, table.sixes("dev")?);
    let (sigma, band) = (table.sixes("sigma")?, table.sixes("band")?);
    let k = band.iter().zip(&sigma).find(|(_, s)| s[0] > 0.0).map_or(2.0, |(b, s)| b[0] / s[0]);
    let s = (0..t.len())
        .filter(|&i| in_range[i] > 0.5 || extrapolated[i] > 0.5)
        .map(|i| PostSample { t_drone_s: t[i] + dt, camera: camera[i], deviation: dev[i], sigma: sigma[i] })
        .collect();
    Ok((summary, s, k))
}

/// Mean, σ and the share inside ±k σ of the fused samples, per dimension.
fn spread(fused: &[Fused], k: f64) -> ([f64; 6], [f64; 6], [f64; 6]) {
    let n = fused.len().max(1) as f64;
    let mean: [f64; 6] = std::array::from_fn(|d| fused.iter().map(|f| f.deviation[d]).sum::<f64>() / n);
    let std = std::array::from_fn(|d| {
        (fused.iter().map(|f| (f.deviation[d] - mean[d]).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt()
    });
    let inside =
        std::array::from_fn(|d| fused.iter().filter(|f| f.deviation[d].abs() <= k * f.sigma[d]).count() as f64 / n);
    (mean, std, inside)
}

/// The combined report of `posts` into `dir`; each post's own report is written first.
pub fn write(dir: &Path, posts: &[PathBuf], mcap: bool) -> Result<(), String> {
    let mut per_post = Vec::new();
    let mut all = Vec::new();
    let mut k = 2.0;
    for p in posts {
        crate::report::flight::write(p, mcap)?;
        let (summary, s, band_k) = samples(p)?;
        k = band_k;
        let name = p.file_name().map_or(String::new(), |n| n.to_string_lossy().to_string());
        per_post.push((name, summary));
        all.push(s);
    }
    let fused = fuse(&all);
    let devs: Vec<[f64; 6]> = fused.iter().map(|f| f.deviation).collect();
    let sigmas: Vec<[f64; 6]> = fused.iter().map(|f| f.sigma).collect();
    let v = verdict(&devs, &sigmas);
    let (mean, std, inside) = spread(&fused, k);
    let seen_by: Vec<usize> = (1..=posts.len()).map(|n| fused.iter().filter(|f| f.posts == n).count()).collect();
    let posts_json: Vec<Value> = per_post
        .iter()
        .map(|(name, s)| json!({ "post": name, "samples": s["samples"], "offset": s["offset"], "time_offset_s": s["time_offset_s"], "camera_sigma": s["camera_sigma"], "drone_sigma": s["drone_sigma"], "drone_sigma_ci95": s["drone_sigma_ci95"], "more_accurate": s["more_accurate"] }))
        .collect();
    let report = json!({
        "posts": posts_json,
        "combined": {
            "instants": fused.len(), "instants_seen_by_posts": seen_by,
            "deviation_mean": mean, "deviation_std": std, "inside_band_fraction": inside,
            "camera_sigma": v.camera_sigma, "drone_sigma": v.drone_sigma, "drone_sigma_ci95": v.drone_sigma_ci95,
            "effective_samples": v.effective_samples, "more_accurate": v.more_accurate,
        },
        "units": UNITS,
    });
    let path = dir.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report).expect("JSON"))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let md = markdown(&per_post, &fused, &seen_by, &v, &inside)?;
    let path = dir.join("report.md");
    std::fs::write(&path, &md).map_err(|e| format!("{}: {e}", path.display()))?;
    let path = dir.join("report.html");
    std::fs::write(&path, crate::report::flight::markdown_to_html(&md)).map_err(|e| format!("{}: {e}", path.display()))
}

fn markdown(
    per_post: &[(String, Value)],
    fused: &[Fused],
    seen_by: &[usize],
    v: &Verdict,
    inside: &[f64; 6],
) -> Result<String, String> {
    let mut md = String::from("# Flight report: several camera posts\n\n");
    md += &format!(
        "{} camera posts watched the drone: {}. Each post's own report is in its folder. Combined, {} instants were seen, {} by every post. At each, the posts' camera-derived poses are weighed by the inverse of their band's variance, per dimension, so that the drone, read once per instant, is measured against one camera better than either; an instant one post saw alone keeps that post's sample.\n\n",
        per_post.len(),
        per_post.iter().map(|(n, s)| format!("{n} ({} samples, clock offset {:+.3} s)", s["samples"], s["time_offset_s"].as_f64().unwrap_or(f64::NAN))).collect::<Vec<_>>().join(", "),
        fused.len(),
        seen_by.last().copied().unwrap_or(0)
    );
    md += "| dimension | measured against | drone σ | drone σ, 95 % interval | camera σ | inside band | more accurate |\n| --- | --- | --- | --- | --- | --- | --- |\n";
    for d in 0..6 {
        for (name, s) in per_post {
            let (drone, cam) = (six(s, "drone_sigma")?, six(s, "camera_sigma")?);
            let ci = &s["drone_sigma_ci95"][d];
            let inside = six(s, "inside_band_fraction")?;
            md += &format!(
                "| {} ({}) | {name} | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.0} % | {} |\n",
                DIMS[d],
                UNITS[d],
                drone[d],
                ci[0].as_f64().unwrap_or(f64::NAN),
                ci[1].as_f64().unwrap_or(f64::NAN),
                cam[d],
                100.0 * inside[d],
                s["more_accurate"][d].as_str().unwrap_or("undecided")
            );
        }
        md += &format!(
            "| {} ({}) | combined | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.0} % | {} |\n",
            DIMS[d],
            UNITS[d],
            v.drone_sigma[d],
            v.drone_sigma_ci95[d][0],
            v.drone_sigma_ci95[d][1],
            v.camera_sigma[d],
            100.0 * inside[d],
            v.more_accurate[d]
        );
    }
    md += "\nThe camera σ of the combined rows is the RMS of the fused σ: where the posts' σ are alike it is about 1/√2 of either. Each instant counts once, so the interval is not narrowed by seeing the drone's error twice.\n";
    Ok(md)
}
