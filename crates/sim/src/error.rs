//! The ways a simulation can fail. Each says what broke, when and where.

use std::fmt;

/// The invariants of the mesh that every step must keep (docs/model.md §1).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Invariant {
    /// The cell areas add up to the box area `L^2`.
    AreaSum,
    /// Every vertex belongs to exactly three cells.
    VertexDegree,
    /// Every cell has at least three sides.
    MinSides,
    /// Every cell has a positive (counter-clockwise) area.
    PositiveArea,
    /// All positions and polarities are finite numbers.
    Finite,
    /// T1 transitions settle within a bounded number of passes.
    T1Settles,
}

impl fmt::Display for Invariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Invariant::AreaSum => "sum of cell areas equals L^2",
            Invariant::VertexDegree => "every vertex has degree 3",
            Invariant::MinSides => "every cell has at least 3 sides",
            Invariant::PositiveArea => "every cell has positive area",
            Invariant::Finite => "all numbers are finite",
            Invariant::T1Settles => "T1 transitions settle",
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A run broke an invariant; it must stop and write no result.
    #[error("invariant '{invariant}' broken at t = {time} (step {step}){}: {detail}", cell_text(*.cell))]
    Invariant {
        invariant: Invariant,
        time: f64,
        step: u64,
        cell: Option<usize>,
        detail: String,
    },
    /// A parameter that no run can use; the message says what to change.
    #[error("{name}: {message}")]
    Parameter { name: &'static str, message: String },
    /// The initial tessellation could not be built from the point set.
    #[error("initial tessellation: {0}")]
    Tessellation(String),
    /// A mesh given from outside (a file) is not a valid tiling.
    #[error("invalid mesh: {0}")]
    InvalidMesh(String),
}

fn cell_text(cell: Option<usize>) -> String {
    cell.map(|c| format!(" in cell {c}")).unwrap_or_default()
}

impl SimError {
    /// The error of a Heun step's predicted state (at the step's end, by an
    /// Euler step from the state at its start, whose time it is given).
    pub fn in_heun_predictor(mut self) -> Self {
        if let SimError::Invariant { detail, .. } = &mut self {
            detail.push_str(" (in this step's Heun predictor)");
        }
        self
    }

    /// The error of the relaxation of a `relaxed` initial state, whose time
    /// and step are the relaxation's own, before the job's time 0.
    pub fn in_relaxation(mut self) -> Self {
        if let SimError::Invariant { detail, .. } = &mut self {
            detail.push_str(
                " (while relaxing the initial state, on the relaxation's own clock; try initial = \"voronoi\" or a smaller dt)",
            );
        }
        self
    }

    /// True for a cell found with no positive area: a move crushed it.
    pub fn is_crushed(&self) -> bool {
        matches!(
            self,
            SimError::Invariant {
                invariant: Invariant::PositiveArea,
                ..
            }
        )
    }

    /// The error of a step whose move crushes a cell even in the most
    /// substeps.
    pub fn not_saved_by_substeps(mut self) -> Self {
        if let SimError::Invariant { detail, .. } = &mut self {
            detail.push_str(&format!(
                " even in {} substeps: the cell collapses in the dynamics itself, not by the explicit step (a T2, which this model does not have, would remove it)",
                crate::dynamics::MAX_SUBSTEPS
            ));
        }
        self
    }

    /// The error with the time and step of the run it happened in.
    pub fn at(mut self, t: f64, n: u64) -> Self {
        if let SimError::Invariant { time, step, .. } = &mut self {
            (*time, *step) = (t, n);
        }
        self
    }

    pub fn parameter(name: &'static str, message: impl Into<String>) -> Self {
        SimError::Parameter {
            name,
            message: message.into(),
        }
    }
}
