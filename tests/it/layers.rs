//! The layers inside each crate. The crates' own boundaries are held by the
//! compiler (`avmfss-sim` depends on nothing of ours, `avmfss-core` on the
//! simulator alone); inside a crate, a module may use only the modules
//! below it, in the order of ARCHITECTURE.md's data flow. A module reaching
//! up, or a new module not placed here, fails this test.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `avmfss-core`, low to high: the re-exported simulator and the float key, the job, the
/// analysis of its results, what is built on both, what is built on those,
/// and the targets, which price their decisions with the plan's cost model.
const CORE: &[&[&str]] = &[
    &["sim", "num"],
    &["job"],
    &["analysis"],
    &["campaign", "figures"],
    &["report", "study", "plan"],
    &["targets"],
];

/// `avmfss`, low to high: the core (re-exported), the store and the wire
/// types, the pilot, the events and the cost model, the targets applied,
/// the queue and the live analysis, the HTTP routes, the server that starts
/// them all, the commands.
const SERVICE: &[&[&str]] = &[
    &[
        "sim", "num", "job", "analysis", "campaign", "figures", "report", "study", "plan",
        "targets",
    ],
    &["store", "pilot::protocol"],
    &[
        "service::events",
        "service::cost",
        "pilot::run",
        "pilot::slurm",
    ],
    &["service::targets"],
    &["service::queue", "service::live"],
    &["api"],
    &["service::server"],
    &["cli"],
];

/// Folders whose modules are layered one by one (`service::queue`).
const FOLDERS: &[&str] = &["service", "pilot"];

fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The unit a path inside `src/` belongs to: its top module, or
/// `folder::module` inside one of [`FOLDERS`]; `None` for the crate roots
/// and the folders' `mod.rs`.
fn unit_of_file(relative: &Path) -> Option<String> {
    let parts: Vec<String> = relative
        .components()
        .map(|c| {
            c.as_os_str()
                .to_string_lossy()
                .trim_end_matches(".rs")
                .to_string()
        })
        .collect();
    match parts.as_slice() {
        [only] if ["lib", "main"].contains(&only.as_str()) => None,
        [folder, module, ..] if FOLDERS.contains(&folder.as_str()) => {
            (module != "mod").then(|| format!("{folder}::{module}"))
        }
        [top, ..] => Some(top.clone()),
        [] => None,
    }
}

/// The unit a `crate::` path names, read from the text after `crate::`.
fn unit_of_use(after: &str) -> String {
    let word = |s: &str| -> String {
        s.chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect()
    };
    let top = word(after);
    match after[top.len()..].strip_prefix("::") {
        Some(rest) if FOLDERS.contains(&top.as_str()) => format!("{top}::{}", word(rest)),
        _ => top,
    }
}

/// Every use of a unit at or above the user's own layer, by file; and the
/// number of uses read.
fn reaching_up(src: &Path, layers: &[&[&str]]) -> (BTreeMap<String, Vec<String>>, usize) {
    let layer_of = |unit: &str| layers.iter().position(|l| l.contains(&unit));
    let mut paths = Vec::new();
    files(src, &mut paths);
    let mut wrong: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut seen = 0;
    for path in paths {
        let relative = path.strip_prefix(src).unwrap();
        let Some(own_unit) = unit_of_file(relative) else {
            continue;
        };
        let Some(own) = layer_of(&own_unit) else {
            panic!(
                "{} has no layer here: place {own_unit} in its table",
                path.display()
            );
        };
        let text = std::fs::read_to_string(&path).unwrap();
        for (i, _) in text.match_indices("crate::") {
            let used = unit_of_use(&text[i + 7..]);
            if used == own_unit {
                continue;
            }
            seen += 1;
            match layer_of(&used) {
                Some(l) if l < own => {}
                _ => wrong
                    .entry(format!("{}", relative.display()))
                    .or_default()
                    .push(used),
            }
        }
    }
    (wrong, seen)
}

#[test]
fn no_module_of_the_core_uses_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/core/src");
    let (wrong, seen) = reaching_up(&src, CORE);
    assert!(seen > 50, "only {seen} uses of crate:: read");
    assert!(wrong.is_empty(), "modules reaching up: {wrong:?}");
}

#[test]
fn no_module_of_the_service_uses_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let (wrong, seen) = reaching_up(&src, SERVICE);
    assert!(seen > 50, "only {seen} uses of crate:: read");
    assert!(wrong.is_empty(), "modules reaching up: {wrong:?}");
}

/// The invariants the crates' manifests hold: the simulator and the core
/// have no async runtime, no SQL, no HTTP and no argument parser among
/// their dependencies, direct or pulled in by another (read from the
/// resolved graph in Cargo.lock, so a renamed or a transitive dependency
/// counts too).
#[test]
fn the_simulator_and_the_core_depend_on_no_runtime_sql_or_http() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let lock: toml::Table = std::fs::read_to_string(root.join("Cargo.lock"))
        .unwrap()
        .parse()
        .unwrap();
    // name -> the names it depends on ("name version" when two versions
    // are locked).
    let mut graph: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for package in lock["package"].as_array().unwrap() {
        let name = package["name"].as_str().unwrap().to_string();
        let deps: Vec<String> = package
            .get("dependencies")
            .and_then(|d| d.as_array())
            .map(|d| {
                d.iter()
                    .map(|x| x.as_str().unwrap().split(' ').next().unwrap().to_string())
                    .collect()
            })
            .unwrap_or_default();
        graph.entry(name).or_default().extend(deps);
    }
    let banned = [
        "tokio",
        "sqlx",
        "sqlx-core",
        "libsqlite3-sys",
        "axum",
        "hyper",
        "ureq",
        "tower-http",
        "clap",
    ];
    // Every package `start` depends on, itself included.
    let closure = |start: &str| {
        let mut seen = std::collections::BTreeSet::new();
        let mut stack = vec![start.to_string()];
        while let Some(name) = stack.pop() {
            if seen.insert(name.clone()) {
                stack.extend(graph.get(&name).cloned().unwrap_or_default());
            }
        }
        seen
    };
    for start in ["avmfss-sim", "avmfss-core"] {
        let seen = closure(start);
        assert!(seen.len() > 5, "{start}: its dependencies were not read");
        for b in banned {
            assert!(!seen.contains(b), "{start} depends on {b}, directly or not");
        }
    }
    // And the service does (the check reads the graph it claims to).
    let service = closure("avmfss");
    assert!(service.contains("tokio") && service.contains("sqlx"));
}

/// The Dockerfile builds every crate of the workspace: each member's
/// manifest goes into the dependency layer and its sources after it (no
/// Docker engine runs in CI, so this is what keeps it in step).
#[test]
fn the_dockerfile_copies_every_crate_of_the_workspace() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let manifest: toml::Table = std::fs::read_to_string(root.join("Cargo.toml"))
        .unwrap()
        .parse()
        .unwrap();
    let members = manifest["workspace"]["members"].as_array().unwrap();
    assert!(members.len() >= 2, "{members:?}");
    let dockerfile = std::fs::read_to_string(root.join("Dockerfile")).unwrap();
    for member in members {
        let member = member.as_str().unwrap();
        assert!(
            dockerfile.contains(&format!("COPY {member}/Cargo.toml {member}/")),
            "the Dockerfile does not copy {member}/Cargo.toml"
        );
        assert!(
            dockerfile.contains(&format!(" {member}/src/lib.rs")),
            "the Dockerfile does not stub {member}/src/lib.rs"
        );
    }
    assert!(dockerfile.contains("COPY crates crates"));
}
