//! `posewatch campaign` on the seed's six conditions flown as six generated flights: the
//! drone hovering at 1 and 2 m, its yaw held at 0, 22.5 and 45° (`synth --hover-height
//! --hover-yaw`), each flight rendered and compared on its own. The drone's error is the
//! seed's (150 mm; 3.27°, 1.9°, 1.0°) but for two differences given on purpose: its down σ is
//! 1.5× at 2 m, and its yaw σ doubled at 45°. The campaign must find both (p < 0.01) and, in
//! the ten dimensions where nothing was given, find nothing in at least nine (p > 0.05: one
//! false alarm in ten is what a 5 % test makes, so nine of ten; over ten seeds by hand the
//! share is in the note).

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde_json::Value;

use common::*;

const HEIGHTS: [&str; 2] = ["1", "2"];
const YAWS: [&str; 3] = ["0", "22.5", "45"];

/// The drone's σ given for a flight at `height` m and `yaw`°: (m, deg) triples.
fn given(height: &str, yaw: &str) -> (String, String) {
    let down = if height == "2" { 0.225 } else { 0.15 };
    let yaw_sigma = if yaw == "45" { 2.0 } else { 1.0 };
    (format!("0.15,0.15,{down}"), format!("3.27,1.9,{yaw_sigma}"))
}

/// The six flights, each compared into its own folder of the campaign's folder.
fn flights() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = shared_dir();
        let camera = repo("configs/camera_640x480.yml");
        let model = repo("configs/error_model.json");
        let mut seed = 0;
        for h in HEIGHTS {
            for y in YAWS {
                seed += 1;
                let (m, deg) = given(h, y);
                let flight = dir.join(format!("h{h}-yaw{y}"));
                let path = |f: &str| flight.join(f).to_str().unwrap().to_string();
                let s = seed.to_string();
                let board = ["--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.1"];
                let mut synth = vec!["synth", "--trajectory", "flight", "--seconds", "20", "--format", "video"];
                synth.extend(["--hover-height", h, "--hover-yaw", y, "--drone-noise-m", &m, "--drone-noise-deg", &deg]);
                let dir_s = path("");
                synth.extend(["--seed", &s, "--out", &dir_s]);
                let out = run(&[&synth[..], &board].concat());
                assert!(out.status.success(), "synth {h} m {y}°: {}", text(&out.stderr));
                let (video, times, tlog, out_dir) =
                    (path("video.avi"), path("FRAMES.csv"), path("flight.tlog"), path("compared"));
                let mut compare =
                    vec!["compare", "-q", "--video", &video, "--frame-times", &times, "--telemetry", &tlog];
                compare.extend([
                    "--board-mount",
                    "-0.15,0.2,0.08,180,0,0",
                    "--model",
                    model.to_str().unwrap(),
                    "--out",
                    &out_dir,
                ]);
                let out = run(&[&compare[..], &board].concat());
                assert!(out.status.success(), "compare {h} m {y}°: {}", text(&out.stderr));
            }
        }
        dir
    })
}

/// A campaign file over `entries` (a folder and its extra lines each), written into the
/// flights' folder as `name`.
fn campaign_file(name: &str, entries: &[(String, String)]) -> PathBuf {
    let mut toml = String::from("title = \"The seed's six conditions\"\n");
    for (folder, extra) in entries {
        toml += &format!("\n[[flight]]\nfolder = \"{folder}\"\n{extra}");
    }
    let path = flights().join(name);
    std::fs::write(&path, toml).unwrap();
    path
}

fn six_flights() -> Vec<(String, String)> {
    HEIGHTS
        .iter()
        .flat_map(|h| {
            YAWS.iter().map(move |y| (format!("h{h}-yaw{y}/compared"), format!("height_m = {h}\nyaw_deg = {y}\n")))
        })
        .collect()
}

fn campaign(file: &Path, out: &str) -> (std::process::Output, PathBuf) {
    let out = flights().join(out);
    (run(&["campaign", file.to_str().unwrap(), "--out", out.to_str().unwrap()]), out)
}

fn report(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// Condition `name` of a campaign's report.
fn condition<'a>(r: &'a Value, name: &str) -> &'a Value {
    r["conditions"].as_array().unwrap().iter().find(|c| c["condition"] == name).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

#[test]
fn the_campaign_finds_the_differences_it_was_given_and_no_others() {
    let file = campaign_file("campaign.toml", &six_flights());
    let (out, dir) = campaign(&file, "campaign_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report(&dir);
    // Each flight's σ is its own comparison's: the verdict again from compare.csv's samples
    // (written to 9 significant digits, so to 1e-6).
    for flight in r["flights"].as_array().unwrap() {
        let own: Value = serde_json::from_str(
            &std::fs::read_to_string(Path::new(flight["folder"].as_str().unwrap()).join("compare.json")).unwrap(),
        )
        .unwrap();
        for d in 0..6 {
            let (a, b) = (f(&flight["drone_sigma"][d]), f(&own["drone_sigma"][d]));
            assert!((a / b - 1.0).abs() < 1e-6, "{}: dimension {d}: {a} against compare.json's {b}", flight["name"]);
        }
    }
    let given = [("height_m", "z", 1.5, ["2", "1"]), ("yaw_deg", "yaw", 2.0, ["45", ""])];
    let (mut null, mut quiet) = (0, 0);
    for c in r["conditions"].as_array().unwrap() {
        for d in c["dimensions"].as_array().unwrap() {
            assert_eq!(d["tested"], true, "{}: {d}", c["condition"]);
            let p = f(&d["p"]);
            let name = (c["condition"].as_str().unwrap(), d["dimension"].as_str().unwrap());
            match given.iter().find(|g| (g.0, g.1) == name) {
                Some(&(_, _, ratio, levels)) => {
                    assert!(p < 0.01, "{name:?}: a difference of ×{ratio} given, p {p}");
                    assert_eq!(d["finding"], "differs");
                    assert_eq!(d["largest_over_smallest_levels"][0], levels[0], "{d}");
                    // The given level's σ over the geometric mean of the others': the largest
                    // over the smallest picks the lower of two equal levels (yaw 0 and 22.5°),
                    // and so runs about one level's standard error high (×2.20 found for ×2 on
                    // one seed, where against both levels it was ×2.12). Each level's σ comes
                    // from two or three flights of some 450 poses; each flight's moves by a few
                    // per cent with which drone samples its clock offset pairs with the frames,
                    // so a level's log σ has a standard error near 2.5 % and the contrast's
                    // near 3 %: 10 % is over three of them.
                    let sigma = |k: usize| f(&d["drone_sigma"][k]);
                    let at = d["levels"].as_array().unwrap().iter().position(|l| *l == levels[0]).unwrap();
                    let others: Vec<usize> = (0..d["levels"].as_array().unwrap().len()).filter(|k| *k != at).collect();
                    let mean_log = others.iter().map(|k| sigma(*k).ln()).sum::<f64>() / others.len() as f64;
                    let contrast = sigma(at) / mean_log.exp();
                    assert!((contrast / ratio - 1.0).abs() < 0.1, "{name:?}: ×{ratio} given, ×{contrast} found");
                    let found = f(&d["largest_over_smallest"]);
                    let ci = [f(&d["largest_over_smallest_ci95"][0]), f(&d["largest_over_smallest_ci95"][1])];
                    assert!(ci[0] < found && found < ci[1] && ci[0] > 1.0, "{name:?}: ×{found} in {ci:?}");
                }
                None => {
                    null += 1;
                    quiet += (p > 0.05) as usize;
                }
            }
        }
    }
    assert_eq!(null, 10);
    assert!(quiet >= 9, "no difference was given in 10 dimensions, and {quiet} were found without one: {r}");
    for png in ["condition_height_m.png", "condition_yaw_deg.png"] {
        use opencv::prelude::MatTraitConst;
        assert!(opencv::imgcodecs::imread(dir.join(png).to_str().unwrap(), 1).unwrap().cols() > 0, "{png}");
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("## height_m") && md.contains("differs"), "{md}");
    assert!(dir.join("report.html").is_file());
}

/// Bad campaigns are refused naming the file, the line and what was expected; a condition
/// with one level is reported as untested.
#[test]
fn bad_campaigns_are_named() {
    let refused = |name: &str, entries: &[(String, String)], want: &[&str]| {
        let file = campaign_file(name, entries);
        let (out, _) = campaign(&file, &format!("{name}_out"));
        assert_eq!(out.status.code(), Some(2), "{name}: {}", text(&out.stderr));
        let err = text(&out.stderr);
        for w in want {
            assert!(err.contains(w), "{name}: expected `{w}` in: {err}");
        }
    };
    let mut entries = six_flights();
    entries[2].0 = "nowhere".into();
    refused("missing.toml", &entries, &["missing.toml:13:", "holds no compare.json"]);
    let mut entries = six_flights();
    entries[4].1 = "height_m = 2\n".into();
    refused("unsaid.toml", &entries, &["unsaid.toml:", "does not say its `yaw_deg`"]);
    refused("one.toml", &six_flights()[..1], &["one.toml", "two flights or more"]);
    let mut entries = six_flights();
    entries[1].0 = entries[0].0.clone();
    refused("twice.toml", &entries, &["twice.toml:8:", "flight at line 3 too"]);
    // A flight compared with another board: its comparison's model.json says so.
    let other = flights().join("otherboard");
    std::fs::create_dir_all(&other).unwrap();
    for file in ["compare.json", "compare.csv", "model.json"] {
        std::fs::copy(flights().join("h1-yaw0/compared").join(file), other.join(file)).unwrap();
    }
    let note = other.join("model.json");
    let mut m: Value = serde_json::from_str(&std::fs::read_to_string(&note).unwrap()).unwrap();
    m["measured_with"]["board_cols"] = 6.into();
    std::fs::write(&note, m.to_string()).unwrap();
    let mut entries = six_flights();
    entries[3].0 = "otherboard".into();
    refused("boards.toml", &entries, &["boards.toml:18:", "another board or camera", "board 4x5"]);
    // A run of two posts, one with another camera: its second error-model stage's note says so.
    let posts = flights().join("twoposts");
    std::fs::create_dir_all(&posts).unwrap();
    for file in ["compare.json", "compare.csv", "model.json"] {
        std::fs::copy(flights().join("h1-yaw0/compared").join(file), posts.join(file)).unwrap();
    }
    let mut m: Value = serde_json::from_str(&std::fs::read_to_string(posts.join("model.json")).unwrap()).unwrap();
    m["measured_with"]["image_width"] = 1280.into();
    std::fs::write(posts.join("model.error-model-b.json"), m.to_string()).unwrap();
    let mut entries = six_flights();
    entries[5].0 = "twoposts".into();
    refused("posts.toml", &entries, &["posts.toml:", "another board or camera", "1280"]);

    // One level: reported, and the other condition still tested.
    let entries: Vec<(String, String)> =
        six_flights().into_iter().map(|(f, extra)| (f, extra + "wind = \"calm\"\n")).collect();
    let file = campaign_file("calm.toml", &entries);
    let (out, dir) = campaign(&file, "calm_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("`wind` is calm in every flight"), "{}", text(&out.stderr));
    let r = report(&dir);
    let wind = condition(&r, "wind");
    assert!(wind["dimensions"].as_array().unwrap().iter().all(|d| d["tested"] == false), "{wind}");
    let height = condition(&r, "height_m");
    assert_eq!(height["dimensions"][2]["finding"], "differs", "{height}");

    // Conditions that vary together cannot be told apart: each test says so.
    let entries: Vec<(String, String)> = six_flights()
        .into_iter()
        .map(|(f, extra)| {
            let w = if extra.starts_with("height_m = 1") { "calm" } else { "gusty" };
            (f, extra + &format!("wind = \"{w}\"\n"))
        })
        .collect();
    let file = campaign_file("confounded.toml", &entries);
    let (out, dir) = campaign(&file, "confounded_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report(&dir);
    let wind = condition(&r, "wind");
    assert!(wind["dimensions"][0]["why"].as_str().unwrap().contains("cannot be told apart"), "{wind}");
}
