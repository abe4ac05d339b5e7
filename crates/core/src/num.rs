//! A float as a key: the one rule for every table and set keyed by p0, v0
//! or a run length's v0. Ordered by `total_cmp`, with `-0.0` the same key
//! as `0.0` (as `==` has it), and hashed alike.

use std::cmp::Ordering;
use std::hash::{Hash, Hasher};

#[derive(Clone, Copy, Debug)]
pub struct Num(pub f64);

impl Num {
    /// The value with `-0.0` as `0.0`: what equality, order and hash see.
    fn normal(self) -> f64 {
        self.0 + 0.0
    }
}

impl PartialEq for Num {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}

impl Eq for Num {}

impl PartialOrd for Num {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Num {
    fn cmp(&self, other: &Self) -> Ordering {
        self.normal().total_cmp(&other.normal())
    }
}

impl Hash for Num {
    fn hash<H: Hasher>(&self, state: &mut H) {
        self.normal().to_bits().hash(state);
    }
}

#[cfg(test)]
mod tests {
    use super::Num;
    use std::collections::{BTreeSet, HashSet};

    #[test]
    fn minus_zero_is_zero_and_order_is_total() {
        assert_eq!(Num(-0.0), Num(0.0));
        let hashed: HashSet<Num> = [Num(0.0), Num(-0.0), Num(0.5)].into_iter().collect();
        assert_eq!(hashed.len(), 2);
        let ordered: Vec<f64> = [0.5, -1.0, f64::INFINITY, 0.0]
            .into_iter()
            .map(Num)
            .collect::<BTreeSet<_>>()
            .into_iter()
            .map(|n| n.0)
            .collect();
        assert_eq!(ordered, vec![-1.0, 0.0, 0.5, f64::INFINITY]);
        assert_ne!(Num(0.1 + 0.2), Num(0.3), "a key is the exact value");
    }
}
