//! The modules' layers: each top-level module of `src/` may use only the
//! modules below it, in the order of ARCHITECTURE.md's data flow. A module
//! reaching up (or a new module not placed here) fails this test.

use std::collections::BTreeMap;
use std::path::Path;

/// Low to high: the simulator, the job, what is built on jobs, the store,
/// the live parts, the HTTP boundary, the server, the commands.
const LAYERS: &[&[&str]] = &[
    &["sim"],
    &["job", "meshfile"],
    &["analysis", "protocol", "bench"],
    &["campaign", "figures", "offline", "remote"],
    &["store", "report", "study", "sensitivity", "plan", "targets"],
    &["events", "collapse_study"],
    &["queue", "live"],
    &["api"],
    &["server"],
    &["runner", "bench_api"],
    &["cli"],
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_module_uses_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut paths = Vec::new();
    files(&src, &mut paths);
    let mut wrong: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut seen = 0;
    for path in paths {
        let relative = path.strip_prefix(&src).unwrap();
        let top = relative
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = top.trim_end_matches(".rs").to_string();
        if ["lib", "main"].contains(&module.as_str()) {
            continue;
        }
        let Some(own) = layer_of(&module) else {
            panic!("src/{module} has no layer here: place it in LAYERS");
        };
        let text = std::fs::read_to_string(&path).unwrap();
        for (i, _) in text.match_indices("crate::") {
            let used: String = text[i + 7..]
                .chars()
                .take_while(|c| c.is_alphanumeric() || *c == '_')
                .collect();
            if used == module {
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
    assert!(seen > 50, "only {seen} uses of crate:: read");
    assert!(wrong.is_empty(), "modules reaching up: {wrong:?}");
}
