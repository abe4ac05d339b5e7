//! Short reasons attached to a number that should not be read as clean:
//! a point left out, a fit that misses its points, a collapse with little
//! overlap. One type, so every table writes them the same way, and each
//! reason has a kind, so that a table can count them and a page can show
//! them as badges.

use serde::{Serialize, Serializer};

/// What a reason is about: a short code for the tables (`flag_codes`) and
/// the dashboard's badges, a label, and what a reader should make of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum FlagKind {
    LowerBound,
    ShortRun,
    ShortLags,
    FewSeeds,
    FailedSeeds,
    PeakAtEdge,
    MixedRuns,
    Extrapolated,
    OnBound,
    BadFit,
    NoDof,
    MasterOff,
    LeftOut,
    NoCollapse,
    Resampling,
    ErrorsScaled,
    PoorlyFixed,
    Simplified,
    SparseSizes,
    AllFailed,
    NoRatio,
    Substeps,
    FewOrigins,
}

impl FlagKind {
    pub const ALL: [FlagKind; 23] = [
        FlagKind::LowerBound,
        FlagKind::ShortRun,
        FlagKind::ShortLags,
        FlagKind::FewSeeds,
        FlagKind::FailedSeeds,
        FlagKind::PeakAtEdge,
        FlagKind::MixedRuns,
        FlagKind::Extrapolated,
        FlagKind::OnBound,
        FlagKind::BadFit,
        FlagKind::NoDof,
        FlagKind::MasterOff,
        FlagKind::LeftOut,
        FlagKind::NoCollapse,
        FlagKind::Resampling,
        FlagKind::ErrorsScaled,
        FlagKind::PoorlyFixed,
        FlagKind::Simplified,
        FlagKind::SparseSizes,
        FlagKind::AllFailed,
        FlagKind::NoRatio,
        FlagKind::Substeps,
        FlagKind::FewOrigins,
    ];

    /// The code in `flag_codes` and on a badge: lower case, no spaces.
    pub fn code(self) -> &'static str {
        match self {
            FlagKind::LowerBound => "lower-bound",
            FlagKind::ShortRun => "short-run",
            FlagKind::ShortLags => "short-lags",
            FlagKind::FewSeeds => "few-seeds",
            FlagKind::FailedSeeds => "failed-seeds",
            FlagKind::PeakAtEdge => "peak-at-edge",
            FlagKind::MixedRuns => "mixed-runs",
            FlagKind::Extrapolated => "extrapolated",
            FlagKind::OnBound => "on-bound",
            FlagKind::BadFit => "bad-fit",
            FlagKind::NoDof => "no-dof",
            FlagKind::MasterOff => "master-off",
            FlagKind::LeftOut => "left-out",
            FlagKind::NoCollapse => "no-collapse",
            FlagKind::Resampling => "resampling",
            FlagKind::ErrorsScaled => "errors-scaled",
            FlagKind::PoorlyFixed => "poorly-fixed",
            FlagKind::Simplified => "simplified",
            FlagKind::SparseSizes => "sparse-sizes",
            FlagKind::AllFailed => "all-failed",
            FlagKind::NoRatio => "no-ratio",
            FlagKind::Substeps => "substeps",
            FlagKind::FewOrigins => "few-origins",
        }
    }

    /// A few words for a legend or a count.
    pub fn label(self) -> &'static str {
        match self {
            FlagKind::LowerBound => "tau is a lower bound",
            FlagKind::ShortRun => "t_run < 20 tau",
            FlagKind::ShortLags => "t_lag_max < 3 tau",
            FlagKind::FewSeeds => "one seed",
            FlagKind::FailedSeeds => "seeds failed",
            FlagKind::PeakAtEdge => "chi4 peak not reached",
            FlagKind::MixedRuns => "seeds of another t_run left out",
            FlagKind::Extrapolated => "extrapolated",
            FlagKind::OnBound => "on a bound of its search",
            FlagKind::BadFit => "fit misses its points",
            FlagKind::NoDof => "no degrees of freedom",
            FlagKind::MasterOff => "curves off one master curve",
            FlagKind::LeftOut => "points left out",
            FlagKind::NoCollapse => "no collapse",
            FlagKind::Resampling => "errors from part of the resamples",
            FlagKind::ErrorsScaled => "errors scaled up by the scatter",
            FlagKind::PoorlyFixed => "poorly fixed or undetermined",
            FlagKind::Simplified => "master curve simplified",
            FlagKind::SparseSizes => "too little overlap to compare",
            FlagKind::AllFailed => "every seed failed",
            FlagKind::NoRatio => "no xi_s / xi_d",
            FlagKind::Substeps => "steps taken in substeps",
            FlagKind::FewOrigins => "chi4 from few time origins",
        }
    }

    /// Whether the number it is attached to is still a result (a warning)
    /// or should not be read as one (a fault): the badge's colour.
    pub fn is_fault(self) -> bool {
        matches!(
            self,
            FlagKind::LowerBound
                | FlagKind::PeakAtEdge
                | FlagKind::OnBound
                | FlagKind::BadFit
                | FlagKind::NoDof
                | FlagKind::MasterOff
                | FlagKind::NoCollapse
                | FlagKind::AllFailed
        )
    }

    pub fn from_code(code: &str) -> Option<FlagKind> {
        FlagKind::ALL.into_iter().find(|k| k.code() == code)
    }
}

/// One reason and its kind.
#[derive(Clone, Debug, PartialEq)]
pub struct Flag {
    pub kind: FlagKind,
    pub text: String,
}

/// Reasons, in the order found. Serialised as one string joined by `"; "`
/// (empty when there are none), the same in JSON and CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Flags(Vec<Flag>);

impl Flags {
    pub fn push(&mut self, kind: FlagKind, reason: impl Into<String>) {
        self.0.push(Flag {
            kind,
            text: reason.into(),
        });
    }

    /// Another row's reasons, each kept with its kind, after `prefix`
    /// (which names where they come from).
    pub fn extend_prefixed(&mut self, other: &Flags, prefix: &str) {
        for f in &other.0 {
            self.push(f.kind, format!("{prefix}{}", f.text));
        }
    }

    /// The doubts of the inputs a number is built from, one reason per
    /// kind that names the inputs carrying it, e.g. `inputs: t_run < 20 tau
    /// (v0 = 0.12, N = 256; v0 = 0.15, N = 256)`; the inputs' own rows keep
    /// their sentences. (A caller leaves out what is not about its number
    /// with [`Flags::retained`].)
    pub fn extend_from_inputs<'a>(
        &mut self,
        inputs: impl IntoIterator<Item = (String, &'a Flags)>,
    ) {
        let mut by_kind: std::collections::BTreeMap<FlagKind, Vec<String>> = Default::default();
        for (input, flags) in inputs {
            for kind in flags.codes().0 {
                by_kind.entry(kind).or_default().push(input.clone());
            }
        }
        for (kind, inputs) in by_kind {
            self.push(
                kind,
                format!("inputs: {} ({})", kind.label(), inputs.join("; ")),
            );
        }
    }

    /// The reasons `keep` keeps, in order.
    pub fn retained(&self, keep: impl Fn(&Flag) -> bool) -> Flags {
        Flags(self.0.iter().filter(|f| keep(f)).cloned().collect())
    }

    /// Whether any reason is a fault (the number is not a result as is).
    pub fn has_fault(&self) -> bool {
        self.0.iter().any(|f| f.kind.is_fault())
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = &str> {
        self.0.iter().map(|f| f.text.as_str())
    }

    pub fn flags(&self) -> &[Flag] {
        &self.0
    }

    /// Whether any reason starts with `prefix`.
    pub fn has(&self, prefix: &str) -> bool {
        self.0.iter().any(|r| r.text.starts_with(prefix))
    }

    pub fn has_kind(&self, kind: FlagKind) -> bool {
        self.0.iter().any(|f| f.kind == kind)
    }

    /// The kinds, each once, in the order first found.
    pub fn codes(&self) -> FlagCodes {
        let mut kinds: Vec<FlagKind> = Vec::new();
        for f in &self.0 {
            if !kinds.contains(&f.kind) {
                kinds.push(f.kind);
            }
        }
        FlagCodes(kinds)
    }
}

impl std::fmt::Display for Flags {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let texts: Vec<&str> = self.iter().collect();
        f.write_str(&texts.join("; "))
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

/// The kinds of a row's flags, each once: serialised as their codes joined
/// by spaces (`"short-run short-lags"`), the same in JSON and CSV.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FlagCodes(pub Vec<FlagKind>);

impl std::fmt::Display for FlagCodes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let codes: Vec<&str> = self.0.iter().map(|k| k.code()).collect();
        f.write_str(&codes.join(" "))
    }
}

impl Serialize for FlagCodes {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.to_string())
    }
}

impl utoipa::PartialSchema for FlagCodes {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        String::schema()
    }
}

impl utoipa::ToSchema for FlagCodes {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_unique_and_read_back() {
        for k in FlagKind::ALL {
            assert_eq!(FlagKind::from_code(k.code()), Some(k));
            assert!(!k.code().contains(' '));
        }
        let mut codes: Vec<&str> = FlagKind::ALL.iter().map(|k| k.code()).collect();
        codes.sort();
        codes.dedup();
        assert_eq!(codes.len(), FlagKind::ALL.len());
    }

    #[test]
    fn codes_follow_the_reasons_once_each_and_prefixes_keep_kinds() {
        let mut a = Flags::default();
        a.push(FlagKind::ShortRun, "t_run < 20 tau");
        a.push(FlagKind::LeftOut, "v0 = 1: left out");
        a.push(FlagKind::ShortRun, "again");
        assert_eq!(a.codes().to_string(), "short-run left-out");
        let mut b = Flags::default();
        b.extend_prefixed(&a, "chi4 collapse: ");
        assert_eq!(
            b.to_string(),
            "chi4 collapse: t_run < 20 tau; chi4 collapse: v0 = 1: left out; chi4 collapse: again"
        );
        assert_eq!(b.codes(), a.codes());
        assert_eq!(Flags::default().codes().to_string(), "");
    }
}
