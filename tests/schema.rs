//! `posewatch schema`: the JSON Schema of graph files, judged by a peer validator (Python's
//! `jsonschema`, Draft 2020-12) against the graphs the repository ships and against mistakes
//! `posewatch check` refuses, so the schema and the check are seen to agree; and the pages
//! of docs/ made from the code (the commands' options, the kinds' parameters), which must be
//! current, with every link between the documents leading to a file that exists.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;

fn schema_text() -> String {
    let out = run(&["schema"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    text(&out.stdout)
}

/// The peer's errors for each file, in order.
fn peer(schema: &Path, files: &[&Path]) -> Vec<Vec<String>> {
    let out = Command::new("python3")
        .arg(repo("tests/peers/jsonschema_check.py"))
        .arg(schema)
        .args(files)
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "jsonschema_check.py: {}", text(&out.stderr));
    text(&out.stdout)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["errors"].as_array().unwrap().iter().map(|e| e.as_str().unwrap().to_string()).collect()
        })
        .collect()
}

/// The schema the repository ships (the one `#:schema` lines in configs/ point at) is the one
/// the kinds give now: a parameter added or changed without regenerating it fails here.
#[test]
fn the_shipped_schema_is_current() {
    let shipped = std::fs::read_to_string(repo("configs/posewatch.schema.json")).unwrap();
    assert!(
        shipped == schema_text(),
        "configs/posewatch.schema.json is stale: run `posewatch schema > configs/posewatch.schema.json`"
    );
}

/// docs/cli.md and docs/stage-kinds.md are what `posewatch docs` makes now: an option or a
/// parameter changed without remaking them fails here.
#[test]
fn the_reference_pages_are_current() {
    for (page, what) in [("docs/cli.md", "cli"), ("docs/stage-kinds.md", "kinds")] {
        let out = run(&["docs", what]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let shipped = std::fs::read_to_string(repo(page)).unwrap_or_default();
        assert!(shipped == text(&out.stdout), "{page} is stale: run `posewatch docs {what} > {page}`");
    }
}

/// ARCHITECTURE.md, the page for changing the code, names every stage kind a graph can use.
#[test]
fn the_architecture_names_every_stage_kind() {
    let page = std::fs::read_to_string(repo("ARCHITECTURE.md")).unwrap();
    let missing: Vec<&str> = posewatch_stages::registry()
        .kinds()
        .iter()
        .map(|k| k.name)
        .filter(|n| !page.contains(&format!("`{n}`")))
        .collect();
    assert!(missing.is_empty(), "ARCHITECTURE.md does not name the kinds {missing:?}");
}

/// Every relative link of the README and of docs/ leads to a file of the repository.
#[test]
fn the_documents_links_lead_somewhere() {
    let mut pages = vec![repo("README.md"), repo("ARCHITECTURE.md")];
    pages.extend(
        std::fs::read_dir(repo("docs"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "md")),
    );
    let mut broken = Vec::new();
    for page in &pages {
        let body = std::fs::read_to_string(page).unwrap();
        for target in body.split("](").skip(1).filter_map(|rest| rest.split(')').next()) {
            let file = target.split('#').next().unwrap();
            if file.is_empty() || file.contains("://") {
                continue;
            }
            if !page.parent().unwrap().join(file).exists() {
                broken.push(format!("{}: {target}", page.display()));
            }
        }
    }
    assert!(broken.is_empty(), "links to nothing: {broken:#?}");
}

/// Every parameter of every kind says what it is: the schema's description is what an
/// editor shows on hover.
#[test]
fn every_parameter_is_described() {
    let schema: serde_json::Value = serde_json::from_str(&schema_text()).unwrap();
    let kinds = schema["properties"]["stages"]["additionalProperties"]["oneOf"].as_array().unwrap();
    assert_eq!(kinds.len(), posewatch_stages::registry().kinds().len());
    for k in kinds {
        for (name, p) in k["properties"].as_object().unwrap() {
            assert!(
                p.get("description").and_then(|d| d.as_str()).is_some_and(|d| !d.is_empty()),
                "{}.{name} has no description",
                k["title"]
            );
        }
    }
}

/// The peer accepts every shipped graph, and refuses each mistake `posewatch check` refuses
/// that a schema can see: an unknown parameter, a wrong type, a word not among the choices,
/// a source or a board of no known form, an unknown kind, an input port the kind lacks, a missing
/// required parameter.
#[test]
fn a_peer_validator_agrees_with_check() {
    let dir = tempfile::tempdir().unwrap();
    let schema = dir.path().join("schema.json");
    std::fs::write(&schema, schema_text()).unwrap();
    let shipped: Vec<_> = ["demo", "demo-two-hosts", "demo-two-posts", "flight-replay", "live", "live-replay", "hd"]
        .iter()
        .map(|g| repo(&format!("configs/{g}.toml")))
        .collect();
    for (g, errors) in shipped.iter().zip(peer(&schema, &shipped.iter().map(|p| p.as_path()).collect::<Vec<_>>())) {
        assert!(errors.is_empty(), "{}: {errors:?}", g.display());
    }
    let camera = repo("configs/camera_640x480.yml");
    let good = format!("[stages.capture]\nkind = \"capture\"\nsource = \"synthetic\"\ncamera = \"{}\"\n\n[stages.detect]\nkind = \"detect\"\ninputs.frames = \"capture.frames\"\nboard = \"4x5\"\n", camera.display());
    let mistakes = [
        ("good", good.clone()),
        ("unknown parameter", good.replace("board = ", "bord = ")),
        ("wrong type", good.replace("board = \"4x5\"", "board = \"4x5\"\nbudget_ms = \"fast\"")),
        ("unknown word", good.replace("board = \"4x5\"", "board = \"4x5\"\ndetector = \"fastest\"")),
        ("unknown source", good.replace("source = \"synthetic\"", "source = \"vidoe:flight.avi\"")),
        ("board of no known form", good.replace("board = \"4x5\"", "board = \"4by5\"")),
        ("unknown kind", good.replace("kind = \"detect\"", "kind = \"detekt\"")),
        ("unknown input", good.replace("inputs.frames", "inputs.images")),
        ("missing parameter", good.replace("board = \"4x5\"\n", "")),
    ];
    let files: Vec<_> = mistakes
        .iter()
        .enumerate()
        .map(|(i, (_, g))| {
            let f = dir.path().join(format!("g{i}.toml"));
            std::fs::write(&f, g).unwrap();
            f
        })
        .collect();
    let verdicts = peer(&schema, &files.iter().map(|p| p.as_path()).collect::<Vec<_>>());
    for (((what, _), file), errors) in mistakes.iter().zip(&files).zip(verdicts) {
        let checked = run(&["check", file.to_str().unwrap()]);
        let good = *what == "good";
        assert_eq!(errors.is_empty(), good, "{what}: the peer says {errors:?}");
        assert_eq!(checked.status.success(), good, "{what}: check says {}", text(&checked.stderr));
    }
}
