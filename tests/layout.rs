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
        // The study measures the camera system itself: it runs vision's detector and solver
        // on the session's frames, refines the camera's intrinsics, and its error model
        // records which board and camera it was measured with.
        "study" => &["messages", "maths", "vision"],
        // The synthetic world makes vision's, the study's and telemetry's inputs, so it knows their
        // types: its sequence is a frame source and its drone a packet feed.
        "synthetic" => &[
            "messages",
            "maths",
            "vision::board",
            "vision::camera",
            "vision::charuco",
            "vision::sources",
            "study::mocap",
            "telemetry::feeds",
            "telemetry::framing",
        ],
        _ => unreachable!(),
    }
}

/// The non-test, non-comment code of a source file.
fn code(text: &str) -> String {
    let body = text.split("#[cfg(test)]").next().unwrap_or("");
    body.lines().filter(|l| !l.trim_start().starts_with("//")).collect::<Vec<_>>().join("\n")
}

/// Where the modules of `domain` reach what they may not: each as `module: target (path)`.
fn forbidden_reaches(modules: &Modules, domain: &str) -> Vec<String> {
    let may = |target: &str| {
        let top = target.split("::").next().unwrap_or("");
        let two = target.split("::").take(2).collect::<Vec<_>>().join("::");
        top == domain || allowed(domain).iter().any(|x| *x == top || *x == two)
    };
    let mut faults = Vec::new();
    for m in modules.keys().filter(|m| m.split("::").next() == Some(domain)) {
        for (target, path) in uses(modules, m).into_iter().filter(|(t, _)| !may(t)) {
            faults.push(format!("{m}: reaches {target} (`{path}`)"));
        }
    }
    faults
}

#[test]
fn domains_reach_only_what_they_may() {
    let modules = modules_in(&Path::new(env!("CARGO_MANIFEST_DIR")).join("stages/src"));
    let mut faults = Vec::new();
    let mut files = 0;
    for domain in DOMAINS {
        for (m, (code, _)) in modules.iter().filter(|(m, _)| m.split("::").next() == Some(*domain)) {
            files += 1;
            for word in ["posewatch_engine", "clap::"] {
                if code.contains(word) {
                    faults.push(format!("{m}: uses {word}"));
                }
            }
        }
        faults.extend(forbidden_reaches(&modules, domain));
    }
    assert!(files > 30, "only {files} domain files found: has the layout moved?");
    assert!(faults.is_empty(), "{}", faults.join("\n"));
}

/// The check itself can fail: a reach across domains in plain code is seen, one in a test
/// module or a comment is not, and one to a module the domain may use is allowed.
#[test]
fn the_check_sees_a_reach() {
    let text = "use crate::maths::rng::Rng;\nuse crate::flight::frames::body_pose;\n// crate::study::rbf\n#[cfg(test)]\nmod tests { use crate::synthetic::quad_sim; }";
    let modules = crate_of(&[
        ("", "", true),
        ("vision", "pub mod camera;", true),
        ("vision::camera", text, false),
        ("maths", "pub mod rng;", true),
        ("maths::rng", "", false),
        ("flight", "pub mod frames;", true),
        ("flight::frames", "", false),
        ("study", "pub mod rbf;", true),
        ("study::rbf", "", false),
        ("synthetic", "pub mod quad_sim;", true),
        ("synthetic::quad_sim", "", false),
    ]);
    assert_eq!(
        forbidden_reaches(&modules, "vision"),
        vec!["vision::camera: reaches flight::frames (`crate::flight::frames::body_pose`)".to_string()]
    );
}

/// A crate's modules by path (`""` the root, `"a::b"`), each with its plain code and whether
/// it is a folder's (or the crate's) root, which may name its children as `child::…`.
type Modules = std::collections::BTreeMap<String, (String, bool)>;

/// A crate given as (module, source, is a folder's root), for the checks' own tests.
fn crate_of(files: &[(&str, &str, bool)]) -> Modules {
    files.iter().map(|(m, c, root)| (m.to_string(), (code(c), *root))).collect()
}

fn modules_in(src: &Path) -> Modules {
    fn walk(dir: &Path, src: &Path, out: &mut Modules) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(&path, src, out);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(src).unwrap().with_extension("");
                let mut parts: Vec<String> = rel.iter().map(|p| p.to_string_lossy().into_owned()).collect();
                let root = matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main"));
                if root {
                    parts.pop();
                }
                out.insert(parts.join("::"), (code(&std::fs::read_to_string(&path).unwrap()), root));
            }
        }
    }
    let mut out = Modules::new();
    walk(src, src, &mut out);
    out
}

/// What module `from` uses: every `crate::`, `super::` and `self::` path (and, in a folder's
/// root, `child::`), resolved to the longest module it names. A folder's root declaring its
/// children (`mod x;`) and re-exporting them (`pub use x::…`) is their facade, not a use.
fn uses(modules: &Modules, from: &str) -> std::collections::BTreeMap<String, String> {
    let (code, root) = &modules[from];
    let here: Vec<&str> = if from.is_empty() { vec![] } else { from.split("::").collect() };
    let is_child = |name: &str| {
        let mut path = here.clone();
        path.push(name);
        modules.contains_key(&path.join("::"))
    };
    let facade = |line: &str| {
        let l = line.trim_start().trim_start_matches("pub ");
        let first = |rest: &str| rest.split("::").next().unwrap_or("").to_string();
        (l.starts_with("mod ") && l.ends_with(';'))
            || l.strip_prefix("use ").is_some_and(|r| *root && is_child(&first(r)))
    };
    let code: String = code.lines().filter(|l| !facade(l)).collect::<Vec<_>>().join("\n");
    let ident = |s: &str| s.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>();
    let mut found = std::collections::BTreeMap::new();
    let bytes = code.as_bytes();
    let mut i = 0;
    while i < code.len() {
        let before_ok =
            i == 0 || !(bytes[i - 1].is_ascii_alphanumeric() || bytes[i - 1] == b'_' || bytes[i - 1] == b':');
        let word = ident(&code[i..]);
        if word.is_empty() || !before_ok {
            i += code[i..].chars().next().map_or(1, char::len_utf8);
            continue;
        }
        let start = i;
        i += word.len();
        let (mut base, child) = match word.as_str() {
            "crate" => (vec![], false),
            "self" => (here.clone(), false),
            "super" => (here[..here.len().saturating_sub(1)].to_vec(), false),
            w if *root && is_child(w) && code[i..].starts_with("::") => (here.clone(), true),
            _ => continue,
        };
        if !code[i..].starts_with("::") {
            continue;
        }
        let floor = base.len();
        let mut path: Vec<String> = base.drain(..).map(String::from).collect();
        if child {
            path.push(word.clone());
        }
        while let Some(rest) = code[i..].strip_prefix("::") {
            let seg = ident(rest);
            if seg.is_empty() {
                break;
            }
            i += 2 + seg.len();
            if seg == "super" {
                path.pop();
            } else {
                path.push(seg);
            }
        }
        let target = (floor..=path.len()).rev().map(|n| path[..n].join("::")).find(|m| modules.contains_key(m));
        if let Some(target) = target.filter(|t| t != from) {
            found.entry(target).or_insert_with(|| code[start..i].to_string());
        }
    }
    found
}

/// Every cycle among `modules`' uses, each as `a → b → … → a` with the path that makes each
/// step; empty when every module only reaches modules that do not reach it back.
fn cycles(modules: &Modules) -> Vec<String> {
    let graph: std::collections::BTreeMap<&str, std::collections::BTreeMap<String, String>> =
        modules.keys().map(|m| (m.as_str(), uses(modules, m))).collect();
    // Depth first; a module reached again while still on the path closes a cycle.
    fn visit<'a>(
        m: &'a str,
        graph: &'a std::collections::BTreeMap<&'a str, std::collections::BTreeMap<String, String>>,
        path: &mut Vec<&'a str>,
        done: &mut std::collections::BTreeSet<&'a str>,
        out: &mut Vec<String>,
    ) {
        if done.contains(m) {
            return;
        }
        if let Some(at) = path.iter().position(|p| *p == m) {
            let mut ring: Vec<&str> = path[at..].to_vec();
            ring.push(m);
            let steps: Vec<String> =
                ring.windows(2).map(|w| format!("{} → {} (`{}`)", w[0], w[1], graph[w[0]][w[1]])).collect();
            out.push(steps.join(", "));
            return;
        }
        path.push(m);
        for next in graph[m].keys() {
            visit(graph.get_key_value(next.as_str()).unwrap().0, graph, path, done, out);
        }
        path.pop();
        done.insert(m);
    }
    let (mut path, mut done, mut out) = (Vec::new(), Default::default(), Vec::new());
    for m in graph.keys() {
        visit(m, &graph, &mut path, &mut done, &mut out);
    }
    out
}

/// ARCHITECTURE.md's layers hold file by file: no module of the engine, the stages or the
/// command line reaches, by any path, a module that reaches it back.
#[test]
fn no_module_reaches_back_to_one_that_reaches_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for src in ["engine/src", "stages/src", "tools"] {
        let modules = modules_in(&root.join(src));
        assert!(modules.len() > 15, "only {} modules in {src}: has the layout moved?", modules.len());
        let found = cycles(&modules);
        assert!(found.is_empty(), "import cycles in {src}:\n{}", found.join("\n"));
    }
}

/// The cycle check can fail: a child reaching its folder's root through `super::`, or a
/// chain of three through `crate::`, is a cycle; a facade's `mod` and `pub use` are not.
#[test]
fn the_cycle_check_sees_a_cycle() {
    let facade = crate_of(&[
        ("", "pub mod a;\npub use a::Thing;", true),
        ("a", "pub mod b;\npub use b::Thing;\nfn f() { b::make(); }", true),
        ("a::b", "use crate::c::X;\npub struct Thing;", false),
        ("c", "pub struct X;", false),
    ]);
    assert_eq!(cycles(&facade), Vec::<String>::new());
    let through_super = crate_of(&[
        ("a", "pub mod b;\nfn f() { b::make(); }\npub fn helper() {}", true),
        ("a::b", "fn g() { super::helper(); }", false),
    ]);
    let found = cycles(&through_super);
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(found[0].contains("a::b → a (`super::helper`)"), "{found:?}");
    let chain = crate_of(&[
        ("", "", true),
        ("x", "use crate::y::Y;", false),
        ("y", "use crate::z::{self, Z};", false),
        ("z", "fn h() { crate::x::f(); }", false),
    ]);
    assert_eq!(cycles(&chain), vec!["x → y (`crate::y::Y`), y → z (`crate::z`), z → x (`crate::x::f`)".to_string()]);
}
