//! What changed between two versions of a campaign spec, field by field: an
//! edited campaign file is run again only when the user says so, and is told
//! what the file changes.

use serde_json::Value;

use super::CampaignSpec;

/// One field that differs: its dotted path (`run.t_run`, `grid.v0`) and its
/// old and new values as the spec writes them (`unset` when absent).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Change {
    pub field: String,
    pub old: String,
    pub new: String,
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {} -> {}", self.field, self.old, self.new)
    }
}

/// Every field whose value differs, in the spec's order; lists compare
/// whole (`grid.v0: [0.3] -> [0.3, 0.4]`).
pub fn changes(old: &CampaignSpec, new: &CampaignSpec) -> Vec<Change> {
    let as_json = |s: &CampaignSpec| serde_json::to_value(s).expect("specs serialise");
    let mut out = Vec::new();
    walk("", Some(&as_json(old)), Some(&as_json(new)), &mut out);
    out
}

fn walk(path: &str, old: Option<&Value>, new: Option<&Value>, out: &mut Vec<Change>) {
    if old == new {
        return;
    }
    if let (Some(Value::Object(a)), Some(Value::Object(b))) = (old, new) {
        let mut keys: Vec<&String> = a.keys().collect();
        keys.extend(b.keys().filter(|k| !a.contains_key(*k)));
        for key in keys {
            let field = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            walk(&field, a.get(key), b.get(key), out);
        }
        return;
    }
    let shown = |v: Option<&Value>| v.map_or_else(|| "unset".to_string(), Value::to_string);
    out.push(Change {
        field: path.to_string(),
        old: shown(old),
        new: shown(new),
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::parse_toml;

    const BASE: &str =
        "name = \"c\"\n[grid]\np0 = [3.8]\nv0 = [0.3]\nN = [64]\nseeds = 3\n[run]\nt_run = 300\n";

    #[test]
    fn names_each_changed_field_with_both_values() {
        let old = parse_toml(BASE).unwrap();
        assert!(changes(&old, &old).is_empty());
        let edited = BASE
            .replace("v0 = [0.3]", "v0 = [0.3, 0.4]")
            .replace("t_run = 300", "t_run = 600\nt_equil = 20");
        let new = parse_toml(&edited).unwrap();
        let said: Vec<String> = changes(&old, &new).iter().map(|c| c.to_string()).collect();
        assert!(
            said.contains(&"grid.v0: [0.3] -> [0.3,0.4]".to_string()),
            "{said:?}"
        );
        assert!(
            said.contains(&"run.t_run: 300.0 -> 600.0".to_string()),
            "{said:?}"
        );
        assert!(
            said.iter()
                .any(|c| c.starts_with("run.t_equil: ") && c.ends_with(" -> 20.0")),
            "{said:?}"
        );
        assert_eq!(said.len(), 3, "{said:?}");
    }
}
