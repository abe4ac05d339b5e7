//! A job's identity: the SHA-256 of its canonical JSON and the simulator
//! version, and the spec of a job rebuilt from its state point's template.

use sha2::{Digest, Sha256};

use super::JobSpec;
use crate::sim::SIM_VERSION;

/// The spec of a job from its state point's template and its seed.
pub fn spec_from_template(template: &str, seed: u64) -> Result<JobSpec, serde_json::Error> {
    let mut value: serde_json::Value = serde_json::from_str(template)?;
    value["seed"] = serde_json::json!(seed);
    serde_json::from_value(value)
}

/// The identity of a job: SHA-256 of the simulator version and the job's
/// canonical JSON (numbers normalised, so `1` and `1.0` hash alike).
pub fn job_hash(spec: &JobSpec) -> String {
    canonical_hash(SIM_VERSION, spec)
}

/// SHA-256 (hex) of `salt` and the canonical JSON of `value`.
pub fn canonical_hash<T: serde::Serialize>(salt: &str, value: &T) -> String {
    hash_text(salt, &canonical_json(value))
}

/// JSON with sorted keys and normalised numbers: equal values, equal text.
pub(crate) fn canonical_json<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_string(&canonical_value(value)).expect("a value serialises")
}

pub(crate) fn canonical_value<T: serde::Serialize>(value: &T) -> serde_json::Value {
    let mut value = serde_json::to_value(value).expect("specs serialise");
    normalise_numbers(&mut value);
    value
}

/// SHA-256 (hex) of `salt` and `text`.
pub fn hash_text(salt: &str, text: &str) -> String {
    let mut hasher = Sha256::new();
    hasher.update(salt.as_bytes());
    hasher.update([0u8]);
    hasher.update(text.as_bytes());
    const HEX: &[u8; 16] = b"0123456789abcdef";
    let mut hex = String::with_capacity(64);
    for b in hasher.finalize() {
        hex.push(HEX[usize::from(b >> 4)] as char);
        hex.push(HEX[usize::from(b & 15)] as char);
    }
    hex
}

/// Floats as floats (`-0.0` as `0.0`); integers stay integers.
fn normalise_numbers(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().expect("f64") + 0.0;
            *value = serde_json::json!(x);
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(normalise_numbers),
        serde_json::Value::Object(map) => map.values_mut().for_each(normalise_numbers),
        _ => {}
    }
}
