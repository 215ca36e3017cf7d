//! One flight's report, from what the `compare` stage wrote into DIR (compare.json,
//! compare.csv, and poses.csv if the graph recorded the camera's poses):
//! report.json, report.md, report.html, PNG plots in the style of the seed's Figures 5.2–5.9,
//! and both trajectories as TUM files for evo (drone.tum, camera.tum: launch frame, drone
//! clock).

use std::io::Write;
use std::path::Path;

use nalgebra::UnitQuaternion;
use serde_json::{json, Value};

use crate::plot::{histogram_with_normal, range, Figure, BLUE, GREY, ORANGE, RED};

pub(crate) const DIMS: [&str; 6] = ["x", "y", "z", "roll", "pitch", "yaw"];
pub(crate) const UNITS: [&str; 6] = ["m", "m", "m", "deg", "deg", "deg"];

pub(crate) struct Table {
    head: Vec<String>,
    rows: Vec<Vec<String>>,
    name: String,
}

impl Table {
    pub(crate) fn read(path: &Path) -> Result<Table, String> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let mut lines = text.lines();
        let head: Vec<String> = lines
            .next()
            .ok_or_else(|| format!("{name}: empty, expected a header row"))?
            .split(',')
            .map(String::from)
            .collect();
        let rows = lines.filter(|l| !l.is_empty()).map(|l| l.split(',').map(String::from).collect()).collect();
        Ok(Table { head, rows, name })
    }

    /// The six columns `PREFIX_x_m` … `PREFIX_yaw_deg`, a row each.
    pub(crate) fn sixes(&self, prefix: &str) -> Result<Vec<[f64; 6]>, String> {
        let cols: Vec<Vec<f64>> = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"]
            .iter()
            .map(|c| self.column(&format!("{prefix}_{c}")))
            .collect::<Result<_, _>>()?;
        Ok((0..self.rows.len()).map(|i| std::array::from_fn(|d| cols[d][i])).collect())
    }

    pub(crate) fn column(&self, c: &str) -> Result<Vec<f64>, String> {
        let i = self.head.iter().position(|h| h == c).ok_or_else(|| format!("{}:1: no column `{c}`", self.name))?;
        self.rows
            .iter()
            .enumerate()
            .map(|(k, r)| {
                r.get(i)
                    .and_then(|v| v.parse().ok())
                    .ok_or_else(|| format!("{}:{}: column `{c}` is not a number", self.name, k + 2))
            })
            .collect()
    }
}

pub(crate) fn six(v: &Value, key: &str) -> Result<[f64; 6], String> {
    let a = v[key]
        .as_array()
        .filter(|a| a.len() == 6)
        .ok_or_else(|| format!("compare.json: `{key}` is not six numbers"))?;
    let out: Vec<f64> = a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect();
    Ok([out[0], out[1], out[2], out[3], out[4], out[5]])
}

fn tum(path: &Path, t: &[f64], pose: &[[f64; 6]]) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    for (t, p) in t.iter().zip(pose) {
        let q = UnitQuaternion::from_euler_angles(p[3].to_radians(), p[4].to_radians(), p[5].to_radians());
        writeln!(w, "{t:.6} {} {} {} {} {} {} {}", p[0], p[1], p[2], q.i, q.j, q.k, q.w)?;
    }
    w.flush()
}

pub(crate) fn compare_json(dir: &Path) -> Result<Value, String> {
    let p = dir.join("compare.json");
    let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e} (run posewatch compare, or a graph with a compare stage, into this folder first; or a graph of several camera posts, which writes a folder for each)", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

/// What report.md's table and report.json hold of compare.json, checked.
struct Verdicts {
    mean: [f64; 6],
    std: [f64; 6],
    inside: [f64; 6],
    camera_sigma: [f64; 6],
    drone_sigma: [f64; 6],
    ci: Vec<Value>,
    more: Vec<String>,
    /// Written by `posewatch compare`: whether the model was measured with another board.
    other_board: Value,
}

impl Verdicts {
    fn read(dir: &Path, summary: &Value) -> Result<Verdicts, String> {
        let ci = summary["drone_sigma_ci95"]
            .as_array()
            .filter(|a| a.len() == 6)
            .ok_or("compare.json: `drone_sigma_ci95` is not six intervals")?
            .clone();
        let more: Vec<String> = summary["more_accurate"]
            .as_array()
            .filter(|a| a.len() == 6)
            .ok_or("compare.json: `more_accurate` is not six verdicts")?
            .iter()
            .map(|v| v.as_str().unwrap_or("undecided").to_string())
            .collect();
        // A model of another board or camera says so (the first such, of several posts').
        let notes = posewatch_stages::study::error_model::ModelNote::read_all(dir)?;
        let other_board = notes.iter().find_map(|n| n.other_board.clone()).map_or(Value::Null, Value::from);
        Ok(Verdicts {
            mean: six(summary, "deviation_mean")?,
            std: six(summary, "deviation_std")?,
            inside: six(summary, "inside_band_fraction")?,
            camera_sigma: six(summary, "camera_sigma")?,
            drone_sigma: six(summary, "drone_sigma")?,
            ci,
            more,
            other_board,
        })
    }

    /// report.json: these, with what compare.json says of the clock and the samples.
    fn json(&self, summary: &Value) -> Value {
        json!({
            "deviation_mean": self.mean, "deviation_std": self.std,
            "offset": summary["offset"], "time_offset_s": summary["time_offset_s"], "time_offset_sigma_s": summary["time_offset_sigma_s"],
            "inside_band_fraction": self.inside, "samples": summary["samples"],
            "camera_sigma": self.camera_sigma, "drone_sigma": self.drone_sigma, "drone_sigma_ci95": self.ci, "effective_samples": summary["effective_samples"],
            "more_accurate": self.more, "out_of_range": summary["out_of_range"],
            "in_range_samples": summary["in_range_samples"], "extrapolated_samples": summary["extrapolated_samples"], "samples_used": summary["samples_used"],
            "in_range_fraction": summary["in_range_fraction"], "hold": summary["hold"],
            "clock": summary["clock"], "estimate_latency_s": summary["estimate_latency_s"], "stream_latency_s": summary["stream_latency_s"],
            "position_lag_s": summary["position_lag_s"], "clock_evidence": summary["clock_evidence"],
            "other_board": self.other_board, "relative_error": summary["relative_error"],
            "claimed_uncertainty": summary["claimed_uncertainty"],
            "units": UNITS,
        })
    }
}

/// compare.csv's columns the report draws.
struct Samples {
    table: Table,
    t: Vec<f64>,
    drone: Vec<[f64; 6]>,
    camera: Vec<[f64; 6]>,
    dev: Vec<[f64; 6]>,
    band: Vec<[f64; 6]>,
}

impl Samples {
    fn read(dir: &Path) -> Result<Samples, String> {
        let table = Table::read(&dir.join("compare.csv"))?;
        let t = table.column("t_camera_s")?;
        let (drone, camera, dev, band) =
            (table.sixes("drone")?, table.sixes("camera")?, table.sixes("dev")?, table.sixes("band")?);
        Ok(Samples { table, t, drone, camera, dev, band })
    }
}

fn write_file(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The report from `dir`'s comparison; with `mcap`, report.mcap too, written last.
pub fn write(dir: &Path, mcap: bool) -> Result<(), String> {
    let summary = compare_json(dir)?;
    let v = Verdicts::read(dir, &summary)?;
    write_file(&dir.join("report.json"), &serde_json::to_string_pretty(&v.json(&summary)).expect("JSON"))?;
    let s = Samples::read(dir)?;
    let dt = summary["time_offset_s"].as_f64().unwrap_or(0.0);
    let t_drone: Vec<f64> = s.t.iter().map(|t| t + dt).collect();
    tum(&dir.join("drone.tum"), &t_drone, &s.drone)
        .and_then(|_| tum(&dir.join("camera.tum"), &t_drone, &s.camera))
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    estimate_figure(dir, &s)?;
    histograms(dir, &s)?;
    let in_range = s.table.column("in_range")?;
    // compare.csv from before extrapolated bands: none is.
    let extrapolated = s.table.column("extrapolated").unwrap_or_else(|_| vec![0.0; in_range.len()]);
    training_range_figure(dir, &s, &in_range)?;
    let md = markdown(&summary, &v, dt);
    write_file(&dir.join("report.md"), &md)?;
    write_file(&dir.join("report.html"), &markdown_to_html(&md))?;
    if mcap {
        let sixes = [&s.drone[..], &s.camera[..], &s.dev[..], &s.band[..]];
        let frames = static_frames(&summary)?;
        write_mcap(&dir.join("report.mcap"), &s.table, &t_drone, dt, frames, [&in_range, &extrapolated], sixes)?;
    }
    Ok(())
}

/// Figures 5.3–5.8: the drone's estimate against the camera's pose and its band.
fn estimate_figure(dir: &Path, s: &Samples) -> Result<(), String> {
    let t0 = s.t.first().copied().unwrap_or(0.0);
    let tr: Vec<f64> = s.t.iter().map(|v| v - t0).collect();
    let mut fig = Figure::new(6, 1, 1100, 190)?;
    for d in 0..6 {
        let (c, e): (Vec<f64>, Vec<f64>) = s.camera.iter().zip(&s.drone).map(|(c, e)| (c[d], e[d])).unzip();
        let lo: Vec<f64> = s.camera.iter().zip(&s.band).map(|(c, b)| c[d] - b[d]).collect();
        let hi: Vec<f64> = s.camera.iter().zip(&s.band).map(|(c, b)| c[d] + b[d]).collect();
        let mut p = fig.panel(
            d as i32,
            0,
            &format!("{} ({})", DIMS[d], UNITS[d]),
            "flight time (s)",
            range(tr.iter().copied()),
            range(e.iter().chain(&c).copied()),
        )?;
        p.line(&tr, &e, ORANGE)?;
        p.line(&tr, &lo, GREY)?;
        p.line(&tr, &hi, GREY)?;
        p.line(&tr, &c, BLUE)?;
        p.legend(&[("drone's estimate", ORANGE), ("camera", BLUE), ("camera's error band", GREY)])?;
    }
    fig.save(&dir.join("estimate_vs_camera.png"))
}

/// Figure 5.9: deviation histograms with the fitted normal.
fn histograms(dir: &Path, s: &Samples) -> Result<(), String> {
    let mut fig = Figure::new(2, 3, 420, 300)?;
    for d in 0..6 {
        let v: Vec<f64> = s.dev.iter().map(|x| x[d]).collect();
        let title = format!("{} deviation ({})", DIMS[d], UNITS[d]);
        histogram_with_normal(&mut fig, (d / 3) as i32, (d % 3) as i32, &title, UNITS[d], &v)?;
    }
    fig.save(&dir.join("deviation_histograms.png"))
}

/// Figure 5.2: the camera's poses, inside the model's training range or not.
fn training_range_figure(dir: &Path, s: &Samples, in_range: &[f64]) -> Result<(), String> {
    let mut fig = Figure::new(1, 2, 480, 420)?;
    for (c, (a, b)) in [(0usize, 1usize), (3, 4)].into_iter().enumerate() {
        let (xs, ys): (Vec<f64>, Vec<f64>) = s.camera.iter().map(|p| (p[a], p[b])).unzip();
        let mut p = fig.panel(
            0,
            c as i32,
            &format!("camera-derived {} against {}", DIMS[b], DIMS[a]),
            &format!("{} ({})", DIMS[a], UNITS[a]),
            range(xs.iter().copied()),
            range(ys.iter().copied()),
        )?;
        let split = |want: bool| -> (Vec<f64>, Vec<f64>) {
            xs.iter().zip(&ys).zip(in_range).filter(|(_, r)| (**r > 0.5) == want).map(|((x, y), _)| (*x, *y)).unzip()
        };
        let (ix, iy) = split(true);
        let (ox, oy) = split(false);
        p.points(&ix, &iy, BLUE)?;
        p.points(&ox, &oy, RED)?;
        p.legend(&[("inside the training range", BLUE), ("outside (band extrapolated)", RED)])?;
    }
    fig.save(&dir.join("training_range.png"))
}

/// report.md: what was compared and how, the table of verdicts, the figures.
fn markdown(summary: &Value, v: &Verdicts, dt: f64) -> String {
    let mut md = String::from("# Flight report\n\n");
    md += &format!(
        "{} synchronised samples; the drone's clock is {:+.3} s (σ {:.1} ms) from the camera's; the camera sits at {} in the launch frame (x, y, z m; roll, pitch, yaw deg). {:.0} % of the camera's poses lie inside the error model's training range. The camera's error band holds what the uncertainty of these two offsets adds to the camera's own error.\n\n",
        summary["samples"],
        dt,
        1e3 * summary["time_offset_sigma_s"].as_f64().unwrap_or(f64::NAN),
        summary["offset"],
        100.0 * summary["in_range_fraction"].as_f64().unwrap_or(0.0)
    );
    if let Some(d) = v.other_board.as_str() {
        md += &format!("**The error model was measured with another board or camera** ({d}): its bands are not calibrated for this one.\n\n");
    }
    if summary["in_range_only"].as_bool() == Some(true) {
        md += &format!("{} poses outside the model's training range are left out of the statistics and the verdict (--in-range-only).", summary["out_of_range"]);
    } else {
        md += &format!("The statistics and the verdict hold {} poses inside the model's training range and {} outside it, whose bands are the model's extrapolation.", summary["in_range_samples"], summary["extrapolated_samples"]);
    }
    if let Some(l) = summary["stream_latency_s"].as_object() {
        md += &format!(" One clock stamped camera and telemetry; the drone's attitude lags the camera by {:.3} s and its position by {:.3} s.", l["attitude"].as_f64().unwrap_or(f64::NAN), l["position"].as_f64().unwrap_or(f64::NAN));
    } else if let Some(l) = summary["position_lag_s"].as_f64() {
        md += &format!(" The drone's position is stamped {:+.3} s after its attitude.", l);
    }
    if let Some(a) = summary["clock_evidence"]["advice"].as_str() {
        md += &format!("\n\n**The clock:** {a}.");
    }
    md += "\n\n| dimension | deviation σ | deviation mean | drone σ | drone σ, 95 % interval | camera σ | inside band | more accurate |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for d in 0..6 {
        let lo_hi = |i: usize| v.ci[d][i].as_f64().unwrap_or(f64::NAN);
        md += &format!(
            "| {} ({}) | {:.4} | {:+.4} | {:.4} | [{:.4}, {:.4}] | {:.4} | {:.0} % | {} |\n",
            DIMS[d],
            UNITS[d],
            v.std[d],
            v.mean[d],
            v.drone_sigma[d],
            lo_hi(0),
            lo_hi(1),
            v.camera_sigma[d],
            100.0 * v.inside[d],
            v.more[d]
        );
    }
    md += "\nThe deviation is the drone's estimate minus the camera-derived body pose, in the launch frame; it holds both systems' errors. The drone's σ is √(deviation σ² − camera σ²), its interval allowing for the autocorrelation of the drone's error; a verdict needs the interval clear of the camera's σ.\n\n";
    md += &relative_table(&summary["relative_error"]);
    md += &claimed_table(&summary["claimed_uncertainty"]);
    md += "![estimate against camera](estimate_vs_camera.png)\n\n![deviation histograms](deviation_histograms.png)\n\n![training range](training_range.png)\n";
    md
}

/// The drone's relative pose error against the camera, per span (compare.json's
/// `relative_error`), as a paragraph and a table; nothing for a comparison without it.
fn relative_table(relative: &Value) -> String {
    let Some(spans) = relative["spans"].as_array() else { return String::new() };
    let mut md = String::from("The relative pose error (evo_rpe's, the camera-derived pose as the reference, a pair from every pose): how far the drone's estimate of its own motion over a span is from the camera's, whatever its error before.\n\n| span | pairs | translation RMSE (m) | translation max (m) | rotation RMSE (deg) | rotation max (deg) |\n| --- | --- | --- | --- | --- | --- |\n");
    for s in spans {
        let r = &s["rpe"];
        let n = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.4}"));
        md += &format!(
            "| {} s | {} | {} | {} | {} | {} |\n",
            s["span_s"],
            r["pairs"].as_u64().unwrap_or(0),
            n(&r["translation_m"]["rmse"]),
            n(&r["translation_m"]["max"]),
            n(&r["rotation_deg"]["rmse"]),
            n(&r["rotation_deg"]["max"])
        );
    }
    md + "\n"
}

/// What the drone claimed of its own uncertainty against what it was (compare.json's
/// `claimed_uncertainty`), as a paragraph and a table; nothing where it claimed nothing.
fn claimed_table(claimed: &Value) -> String {
    if claimed.is_null() {
        return String::new();
    }
    let mut md = String::from("The drone's own claim (the σ its ODOMETRY or LOCAL_POSITION_NED_COV reported) against what it was: a drone that claims right has 95 % of its deviations inside ±2σ of its claim (with the camera's share added), and its σ as the verdict finds it equals the claim.\n\n| dimension | samples | claimed σ | inside claimed ±2σ | realised / claimed | 95 % interval |\n| --- | --- | --- | --- | --- | --- |\n");
    for d in 0..6 {
        let n = |v: &Value| v.as_f64().map_or("–".to_string(), |x| format!("{x:.3}"));
        let ci = &claimed["realised_over_claimed_ci95"][d];
        md += &format!(
            "| {} ({}) | {} | {} | {} | {} | [{}, {}] |\n",
            DIMS[d],
            UNITS[d],
            claimed["samples"][d],
            n(&claimed["claimed_sigma"][d]),
            claimed["inside_claimed_2sigma"][d].as_f64().map_or("–".to_string(), |x| format!("{:.0} %", 100.0 * x)),
            n(&claimed["realised_over_claimed"][d]),
            n(&ci[0]),
            n(&ci[1])
        );
    }
    md + "\n"
}

/// The report's own Markdown (a heading, paragraphs, tables, images) as HTML.
pub(crate) fn markdown_to_html(md: &str) -> String {
    let mut out = String::from("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>Flight report</title><style>body{font-family:sans-serif;max-width:1150px;margin:2em auto}table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:4px 10px;text-align:right}img{max-width:100%}</style></head><body>\n");
    let mut in_table = false;
    for line in md.lines() {
        if let Some(h) = line.strip_prefix("# ") {
            out += &format!("<h1>{h}</h1>\n");
        } else if line.starts_with("| ---") {
            continue;
        } else if let Some(row) = line.strip_prefix('|') {
            let cells: Vec<&str> = row.trim_end_matches('|').split('|').map(str::trim).collect();
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                out += "<table>\n";
                in_table = true;
            }
            out += &format!("<tr>{}</tr>\n", cells.iter().map(|c| format!("<{tag}>{c}</{tag}>")).collect::<String>());
        } else {
            if in_table {
                out += "</table>\n";
                in_table = false;
            }
            if let Some(rest) = line.strip_prefix("![") {
                let (alt, src) = rest.split_once("](").unwrap_or((rest, ""));
                out += &format!("<p><img alt=\"{alt}\" src=\"{}\"></p>\n", src.trim_end_matches(')'));
            } else if !line.is_empty() {
                out += &format!("<p>{line}</p>\n");
            }
        }
    }
    out + "</body></html>\n"
}

/// report.mcap, from compare.csv (its final offsets) as `write` read it, on the topics of
/// [`posewatch_stages::ros2::record_deviation`].
/// `poses`: the drone's, the camera's, their deviations and the bands.
/// Then the frames an `mcap-frames` stage recorded in the run (every other .mcap file in
/// `dir` with [`posewatch_stages::ros2::IMAGE`]), stamped again at their camera time plus the
/// final offset `dt`.
/// The comparison's fixed frames: the camera in the launch frame (its fitted offset) and the
/// board on the body (its mount), each x, y, z (m), roll, pitch, yaw (deg).
fn static_frames(summary: &Value) -> Result<[[f64; 6]; 2], String> {
    let offset = six(summary, "offset")?;
    let mount = summary["board_mount"].as_str().ok_or("compare.json: `board_mount` is not a pose's text")?;
    let mount =
        posewatch_stages::flight::frames::parse_pose(mount).map_err(|e| format!("compare.json: `board_mount`: {e}"))?;
    Ok([offset, posewatch_stages::maths::geometry::six(&mount)])
}

fn write_mcap(
    path: &Path,
    table: &Table,
    t_drone: &[f64],
    dt: f64,
    [launch_camera, body_board]: [[f64; 6]; 2],
    [in_range, extrapolated]: [&[f64]; 2],
    poses: [&[[f64; 6]]; 4],
) -> Result<(), String> {
    use posewatch_stages::messages::DeviationSample;
    use posewatch_stages::ros2::{record_deviation, Recording};
    let [drone, camera, dev, band] = poses;
    let sigma = table
        .sixes("sigma")
        .map_err(|e| format!("{e} (a compare.csv from before report --mcap: run the comparison again)"))?;
    let mut rec = Recording::create(path)?;
    let start = posewatch_stages::ros2::Stamp::from_secs(t_drone.first().copied().unwrap_or(0.0));
    posewatch_stages::ros2::record_static_frames(&mut rec, start, Some((&launch_camera, &body_board)))?;
    for k in 0..t_drone.len() {
        let sample = DeviationSample {
            t_drone_s: t_drone[k],
            t_camera_s: t_drone[k] - dt,
            drone: drone[k],
            camera: camera[k],
            deviation: dev[k],
            sigma: sigma[k],
            band: band[k],
            in_range: (in_range[k] > 0.5) as u32,
            extrapolated: (extrapolated[k] > 0.5) as u32,
            revision: 0,
            concluded: 1,
        };
        record_deviation(&mut rec, &sample)?;
    }
    for file in frame_recordings(path)? {
        copy_frames(&file, dt, &mut rec)?;
    }
    rec.finish()
}

/// The run's other MCAP files, by name, which may hold frames.
fn frame_recordings(report: &Path) -> Result<Vec<std::path::PathBuf>, String> {
    let dir = report.parent().unwrap_or(Path::new("."));
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.as_path() != report)
        .collect();
    files.sort();
    Ok(files)
}

/// Every frame of `file` into `rec`, and the corners found in it, at its camera time (its
/// publish time) plus `dt`.
fn copy_frames(
    file: &Path,
    dt: f64,
    rec: &mut posewatch_stages::ros2::Recording<std::io::BufWriter<std::fs::File>>,
) -> Result<(), String> {
    use posewatch_stages::ros2::{read_corners, read_frame, record_corners, record_frame, CORNERS, IMAGE};
    let bytes = std::fs::read(file).map_err(|e| format!("{}: {e}", file.display()))?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: not an MCAP file: {e}", file.display()))?;
    for message in stream {
        let message = message.map_err(|e| format!("{}: {e}", file.display()))?;
        let topic = message.channel.topic.as_str();
        if topic != IMAGE && topic != CORNERS {
            continue;
        }
        let at = |e: String| format!("{}: message {}: {e}", file.display(), message.sequence);
        let t_drone = message.publish_time.checked_add_signed((dt * 1e9).round() as i64).ok_or_else(|| {
            format!("{}: message {}: its time plus the offset {dt} s is out of range", file.display(), message.sequence)
        })?;
        if topic == CORNERS {
            let (_, found, points) = read_corners(&message.data).map_err(at)?;
            let mut c = posewatch_stages::messages::Corners::empty(bytemuck::Zeroable::zeroed());
            c.found = found as u32;
            c.count = points.len() as u32;
            c.points[..points.len()].copy_from_slice(&points);
            record_corners(rec, t_drone, message.publish_time, &c)?;
            continue;
        }
        let (_, format, data) = read_frame(&message.data).map_err(at)?;
        if format != "jpeg" {
            return Err(at(format!("a frame in {format}, where posewatch writes jpeg")));
        }
        record_frame(rec, t_drone, message.publish_time, data)?;
    }
    Ok(())
}
