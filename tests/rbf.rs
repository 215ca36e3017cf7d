//! `posewatch rbf train` / `predict` (Matlab's newrb): the properties the algorithm has by
//! construction, checked on functions with known values, through the command line.

mod common;

use posewatch_stages::maths::rng::Rng;

use common::*;

fn write(path: &std::path::Path, header: &str, rows: &[Vec<f64>]) {
    let mut s = format!("{header}\n");
    for r in rows {
        s.push_str(&r.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(","));
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// Samples of f(x, y) = (sin x · cos y, x·y/4) at random points of [-2, 2]²; `scale` and
/// `shift` move the inputs, to test normalisation.
fn samples(n: usize, seed: u64, scale: f64, shift: f64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut rng = Rng::new(seed, 0);
    (0..n)
        .map(|_| {
            let (x, y) = (2.0 * rng.signed(), 2.0 * rng.signed());
            (vec![x * scale + shift, y * scale + shift], vec![x.sin() * y.cos(), x * y / 4.0])
        })
        .unzip()
}

fn train(
    dir: &std::path::Path,
    inputs: &[Vec<f64>],
    targets: &[Vec<f64>],
    extra: &[&str],
) -> (std::path::PathBuf, serde_json::Value) {
    let (x, t, model) = (dir.join("x.csv"), dir.join("t.csv"), dir.join("model.json"));
    write(&x, "x,y", inputs);
    write(&t, "a,b", targets);
    let mut args = vec![
        "rbf",
        "train",
        "--inputs",
        x.to_str().unwrap(),
        "--targets",
        t.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ];
    args.extend(extra);
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&model).unwrap()).unwrap();
    (model, m)
}

fn predict(dir: &std::path::Path, model: &std::path::Path, inputs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let (x, y) = (dir.join("px.csv"), dir.join("py.csv"));
    write(&x, "x,y", inputs);
    let out = run(&[
        "rbf",
        "predict",
        "--model",
        model.to_str().unwrap(),
        "--inputs",
        x.to_str().unwrap(),
        "--out",
        y.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (header, rows) = csv(&y);
    assert_eq!(header, vec!["a", "b"]);
    rows.iter().map(|r| r.iter().map(|v| v.parse().unwrap()).collect()).collect()
}

/// With as many neurons as samples, newrb interpolates: the training MSE goes to ~0, and it
/// never grows as neurons are added (each addition refits the output layer by least squares
/// over a larger set of functions).
#[test]
fn all_neurons_interpolate_and_the_error_never_grows() {
    let dir = tempfile::tempdir().unwrap();
    let (x, t) = samples(30, 1, 1.0, 0.0);
    let (model, m) = train(dir.path(), &x, &t, &["--spread", "1.0", "--max-neurons", "30"]);
    let history: Vec<f64> =
        m["network"]["mse_history"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(history.len(), 31, "0 to 30 neurons");
    assert!(history.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-9) + 1e-15), "{history:?}");
    assert!(history[30] < 1e-12, "MSE with every sample a neuron: {}", history[30]);
    let y = predict(dir.path(), &model, &x);
    for (yi, ti) in y.iter().zip(&t) {
        assert!((yi[0] - ti[0]).abs() < 1e-5 && (yi[1] - ti[1]).abs() < 1e-5);
    }
}

/// On a smooth function it generalises: 40 neurons of spread 1.0 from 300 samples predict 200
/// fresh points with an MSE under 1e-3 (the targets' variance is ~0.1), and the training stops
/// at the goal with fewer neurons when the goal is loose.
#[test]
fn it_generalises_and_stops_at_the_goal() {
    let dir = tempfile::tempdir().unwrap();
    let (x, t) = samples(300, 2, 1.0, 0.0);
    let (model, m) = train(dir.path(), &x, &t, &["--spread", "1.0", "--max-neurons", "40"]);
    assert_eq!(m["network"]["centres"].as_array().unwrap().len(), 40);
    let (vx, vt) = samples(200, 3, 1.0, 0.0);
    let y = predict(dir.path(), &model, &vx);
    let mse = y.iter().zip(&vt).map(|(a, b)| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sum::<f64>() / 400.0;
    assert!(mse < 1e-3, "validation MSE {mse}");
    let (_, m) = train(dir.path(), &x, &t, &["--spread", "1.0", "--max-neurons", "40", "--goal", "0.01"]);
    let n = m["network"]["centres"].as_array().unwrap().len();
    let last = m["network"]["mse_history"].as_array().unwrap().last().unwrap().as_f64().unwrap();
    assert!(n < 40 && last < 0.01, "{n} neurons, MSE {last}");
}

/// With `--normalize minmax`, inputs are mapped to [−1, 1] first, so moving and scaling them
/// changes nothing: the network trained on x·1000 + 50 predicts what the one on x does.
#[test]
fn minmax_makes_the_network_blind_to_the_inputs_units() {
    let dir = tempfile::tempdir().unwrap();
    let (x, t) = samples(100, 4, 1.0, 0.0);
    let (xs, _) = samples(100, 4, 1000.0, 50.0);
    let (a, _) =
        train(&dir.path().join("."), &x, &t, &["--spread", "0.8", "--max-neurons", "20", "--normalize", "minmax"]);
    let a2 = dir.path().join("a.json");
    std::fs::rename(&a, &a2).unwrap();
    let (b, _) = train(dir.path(), &xs, &t, &["--spread", "0.8", "--max-neurons", "20", "--normalize", "minmax"]);
    let (vx, _) = samples(50, 5, 1.0, 0.0);
    let (vxs, _) = samples(50, 5, 1000.0, 50.0);
    let (ya, yb) = (predict(dir.path(), &a2, &vx), predict(dir.path(), &b, &vxs));
    for (p, q) in ya.iter().zip(&yb) {
        assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9, "{p:?} vs {q:?}");
    }
}

#[test]
fn bad_csvs_get_clear_errors_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let (x, t) = (dir.path().join("x.csv"), dir.path().join("t.csv"));
    std::fs::write(&x, "x,y\n1,2\n3,oops\n").unwrap();
    std::fs::write(&t, "a\n1\n2\n").unwrap();
    let model = dir.path().join("m.json");
    let out = run(&[
        "rbf",
        "train",
        "--inputs",
        x.to_str().unwrap(),
        "--targets",
        t.to_str().unwrap(),
        "--spread",
        "1",
        "--max-neurons",
        "2",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("{}:3: expected 2 numbers", x.display())), "{}", text(&out.stderr));
    std::fs::write(&x, "x,y\n1,2\n3,4\n5,6\n").unwrap();
    let out = run(&[
        "rbf",
        "train",
        "--inputs",
        x.to_str().unwrap(),
        "--targets",
        t.to_str().unwrap(),
        "--spread",
        "1",
        "--max-neurons",
        "2",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("has 3 samples") && text(&out.stderr).contains("has 2"),
        "{}",
        text(&out.stderr)
    );
}

/// The same training against a line-by-line numpy transcription of newrb
/// (`tests/peers/newrb.py`): the same samples are picked as centres, in the same order, and
/// the MSE after each neuron agrees to 1e-9 relative.
#[test]
fn training_matches_a_transcription_of_newrb() {
    let dir = tempfile::tempdir().unwrap();
    let (x, t) = samples(120, 6, 1.0, 0.0);
    let (_, m) = train(dir.path(), &x, &t, &["--spread", "0.9", "--max-neurons", "25"]);
    let peer = std::process::Command::new("python3")
        .arg(repo("tests/peers/newrb.py"))
        .args([
            dir.path().join("x.csv").to_str().unwrap(),
            dir.path().join("t.csv").to_str().unwrap(),
            "0.9",
            "25",
            "0",
        ])
        .output()
        .unwrap();
    assert!(peer.status.success(), "{}", text(&peer.stderr));
    let theirs: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap();
    let ours_h: Vec<f64> =
        m["network"]["mse_history"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    let theirs_h: Vec<f64> = theirs["mse_history"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(ours_h.len(), theirs_h.len());
    for (a, b) in ours_h.iter().zip(&theirs_h) {
        assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "MSE {a} vs {b}");
    }
    // Our centres are stored as points; theirs as sample indices. (To 1e-12: serde_json's
    // default parser may read the last digit of a float one unit off.)
    let centres: Vec<Vec<f64>> = m["network"]["centres"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect())
        .collect();
    for (c, i) in centres.iter().zip(theirs["centres"].as_array().unwrap()) {
        let sample = &x[i.as_u64().unwrap() as usize];
        assert!(c.iter().zip(sample).all(|(a, b)| (a - b).abs() < 1e-12), "centre {c:?}, sample {sample:?}");
    }
}
