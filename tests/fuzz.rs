//! The parsers of outside input under `posewatch bench fuzz`, a short pass with a fixed
//! seed (BENCHMARKS.md holds a long one): no panic, no hang, bounded memory; and proof that
//! the pass reached each parser's far side (some inputs parsed) as well as its errors.

mod common;

use common::*;

#[test]
fn every_parser_survives_a_fixed_seed_pass() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("fuzz.json");
    let recordings = shared_data("README.md").parent().unwrap().to_path_buf();
    let out = run(&[
        "bench",
        "fuzz",
        "--execs",
        "1500",
        "--seed",
        "1",
        "--data",
        recordings.to_str().unwrap(),
        "--crashes",
        dir.path().to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}\n{}", text(&out.stdout), text(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let targets = doc["targets"].as_array().unwrap();
    let names: Vec<&str> = targets.iter().map(|t| t["target"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "mavlink",
            "tlog",
            "dataflash",
            "ulog",
            "nexus",
            "camera",
            "graph",
            "frame-times",
            "link-batch",
            "link-frame",
            "cdr",
            "cdr-corners",
            "foxglove",
            "http"
        ]
    );
    for t in targets {
        assert_eq!(t["execs"], 1500, "{t}");
        assert!(
            t["parsed"].as_u64().unwrap() > 0 && t["refused"].as_u64().unwrap() > 0,
            "the pass reached both sides of the parser: {t}"
        );
        assert!(t["corpus"].as_u64().unwrap() > 3, "mutants with new outcomes were kept: {t}");
    }
    assert!(doc["peak_rss_mb"].as_u64().unwrap() < 1024);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no crash or hang file beside fuzz.json");
}
