//! Short reasons attached to a number that should not be read as clean:
//! a point left out, a fit that misses its points, a collapse with little
//! overlap. One type, so every table writes them the same way.

use serde::{Serialize, Serializer};

/// Reasons, in the order found. Serialised as one string joined by `"; "`
/// (empty when there are none), the same in JSON and CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Flags(Vec<String>);

impl Flags {
    pub fn push(&mut self, reason: impl Into<String>) {
        self.0.push(reason.into());
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = &str> {
        self.0.iter().map(String::as_str)
    }

    /// Whether any reason starts with `prefix`.
    pub fn has(&self, prefix: &str) -> bool {
        self.0.iter().any(|r| r.starts_with(prefix))
    }
}

impl std::fmt::Display for Flags {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0.join("; "))
    }
}

/// Described as what it serialises to: one string.
impl utoipa::PartialSchema for Flags {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        String::schema()
    }
}

impl utoipa::ToSchema for Flags {}

impl Serialize for Flags {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.to_string())
    }
}
