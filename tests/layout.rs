//! The rooms of ARCHITECTURE.md, kept apart: a domain folder reaches other domains only
//! through the message types and the shared maths (and the three named exceptions), and
//! knows neither the engine nor the command line. Test modules are not held to it: a test's
//! truth may well come from another room.

use std::path::Path;

const DOMAINS: &[&str] = &["vision", "telemetry", "study", "flight", "synthetic", "maths"];

/// What each domain may use besides itself: whole modules, or single files (`domain::file`).
fn allowed(domain: &str) -> &'static [&'static str] {
    match domain {
        "maths" => &[],
        "vision" | "telemetry" | "flight" => &["messages", "maths"],
        // The study measures a camera and a board: it refines the camera's intrinsics, and
        // its error model records which board and camera it was measured with.
        "study" => &["messages", "maths", "vision::camera", "vision::board"],
        // The synthetic world makes vision's and the study's inputs, so it knows their types.
        "synthetic" => &["messages", "maths", "vision::board", "vision::camera", "vision::charuco", "study::mocap"],
        _ => unreachable!(),
    }
}

/// The non-test, non-comment code of a source file.
fn code(text: &str) -> String {
    let body = text.split("#[cfg(test)]").next().unwrap_or("");
    body.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n")
}

/// Every `crate::a::b` path in `code`, as (a, b).
fn crate_paths(code: &str) -> Vec<(String, String)> {
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    code.match_indices("crate::")
        .map(|(i, _)| {
            let rest = &code[i + 7..];
            let a = ident(rest);
            let b = rest[a.len()..].strip_prefix("::").map(ident).unwrap_or_default();
            (a, b)
        })
        .collect()
}

#[test]
fn domains_reach_only_what_they_may() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("stages/src");
    let mut faults = Vec::new();
    let mut files = 0;
    for domain in DOMAINS {
        for entry in std::fs::read_dir(src.join(domain)).unwrap() {
            let path = entry.unwrap().path();
            let code = code(&std::fs::read_to_string(&path).unwrap());
            files += 1;
            for word in ["posewatch_engine", "clap::"] {
                if code.contains(word) {
                    faults.push(format!("{}: uses {word}", path.display()));
                }
            }
            for (a, b) in crate_paths(&code) {
                let ok = a == *domain || allowed(domain).iter().any(|x| *x == a || *x == format!("{a}::{b}"));
                if !ok {
                    faults.push(format!("{}: reaches crate::{a}::{b}", path.display()));
                }
            }
        }
    }
    assert!(files > 30, "only {files} domain files found: has the layout moved?");
    assert!(faults.is_empty(), "{}", faults.join("\n"));
}

/// The check itself can fail: a reach across domains in plain code is seen, one in a test
/// module or a comment is not.
#[test]
fn the_check_sees_a_reach() {
    let text = "use crate::maths::rng::Rng;\nuse crate::flight::frames::body_pose;\n// crate::study::rbf\n#[cfg(test)]\nmod tests { use crate::synthetic::quad_sim; }";
    let paths = crate_paths(&code(text));
    assert_eq!(paths, vec![("maths".into(), "rng".into()), ("flight".into(), "frames".into())]);
}
