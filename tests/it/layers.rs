//! The layers inside each crate. The crates' own boundaries are held by the
//! compiler (`avmfss-sim` depends on nothing of ours, `avmfss-core` on the
//! simulator alone); inside a crate, a module may use only the modules
//! below it, in the order of ARCHITECTURE.md's data flow. A module reaching
//! up, or a new module not placed here, fails this test.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `avmfss-core`, low to high: the re-exported simulator, the job, the
/// analysis of its results, what is built on both, what is built on those.
const CORE: &[&[&str]] = &[
    &["sim"],
    &["job"],
    &["analysis"],
    &["campaign", "figures"],
    &["report", "study", "plan", "targets"],
];

/// `avmfss`, low to high: the core (re-exported), the store and the wire
/// types, the pilot and the events, the queue and the live analysis, the
/// HTTP routes, the server that starts them all, the commands.
const SERVICE: &[&[&str]] = &[
    &[
        "sim", "job", "analysis", "campaign", "figures", "report", "study", "plan", "targets",
    ],
    &["store", "pilot::protocol"],
    &["service::events", "pilot::run", "pilot::slurm"],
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
/// have no async runtime, no SQL and no HTTP among their dependencies.
#[test]
fn the_simulator_and_the_core_depend_on_no_runtime_sql_or_http() {
    for manifest in ["crates/sim/Cargo.toml", "crates/core/Cargo.toml"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(manifest);
        let text = std::fs::read_to_string(&path).unwrap();
        let table: toml::Table = text.parse().unwrap();
        let deps = table["dependencies"].as_table().unwrap();
        for banned in ["tokio", "sqlx", "axum", "ureq", "tower-http", "clap"] {
            assert!(!deps.contains_key(banned), "{manifest} depends on {banned}");
        }
        assert!(deps.len() > 3, "{manifest}: its dependencies were not read");
    }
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
