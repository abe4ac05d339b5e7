//! The JSON form of a mesh, as written by `avmfss mesh` and read by
//! `avmfss forces`:
//!
//! ```text
//! {"box": L, "vertices": [[x,y],...], "cells": [[i,j,k,...],...],
//!  "cell_type": ["alpha"|"beta",...], "a0": [...], "p0": [...],
//!  "lambda_a": x, "lambda_p": x}
//! ```
//!
//! Cells list their vertices counter-clockwise.

use serde::{Deserialize, Serialize};

use crate::{CellType, Elasticity, Mesh, SimError};

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshFile {
    #[serde(rename = "box")]
    pub side: f64,
    pub vertices: Vec<[f64; 2]>,
    pub cells: Vec<Vec<u32>>,
    pub cell_type: Vec<CellType>,
    pub a0: Vec<f64>,
    pub p0: Vec<f64>,
    pub lambda_a: f64,
    pub lambda_p: f64,
}

impl MeshFile {
    pub fn from_mesh(mesh: &Mesh, elasticity: &Elasticity) -> Self {
        MeshFile {
            side: mesh.torus.side(),
            vertices: mesh.positions.clone(),
            cells: mesh.cells.clone(),
            cell_type: mesh.cell_type.clone(),
            a0: mesh.target_area.clone(),
            p0: mesh.target_perimeter.clone(),
            lambda_a: elasticity.lambda_a,
            lambda_p: elasticity.lambda_p,
        }
    }

    /// The mesh and its moduli, after checking that the file is a tiling.
    pub fn into_mesh(self) -> Result<(Mesh, Elasticity), SimError> {
        let elasticity = Elasticity {
            lambda_a: self.lambda_a,
            lambda_p: self.lambda_p,
            line_tension: 0.0,
        };
        let mesh = Mesh::with_targets(
            self.side,
            self.vertices,
            self.cells,
            self.cell_type,
            self.a0,
            self.p0,
        )?;
        Ok((mesh, elasticity))
    }
}
