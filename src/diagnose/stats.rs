//! Statistics mode: engagement statistics against the candidate effects (`diagnose --stats`).

use super::DiagnoseError;
use crate::params::Params;
use serde_json::{json, Value};
use std::path::Path;

/// Diagnose engagement statistics. Placeholder until the physics statistics API is wired in: reports
/// that the mode is not available rather than inventing a result.
pub fn diagnose_stats(file: &Path, _p: &Params) -> Result<Value, DiagnoseError> {
    let _ = json!({});
    Err(DiagnoseError::Stats(format!(
        "statistics mode for {} is not implemented yet",
        file.display()
    )))
}
