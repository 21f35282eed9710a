//! A hand's taxel response calibration: per taxel, the 3x3 matrix that turns its tared counts
//! into the counts a reference taxel would give for the same force (the reference's
//! sensitivity per axis, no crosstalk). It is measured with known loads
//! (`tactile sim-rig`, `tactile fit-response`); the driver applies it after the tare
//! (`tactile_driver::calibration`). An idle hand cannot measure it: a quiet window says where
//! a taxel's zero is, not how many counts a newton gives.
//!
//! The file is JSON (`FORMAT`):
//!
//! ```json
//! {"format": "tactile-taxel-response/1", "hand": "seed-4",
//!  "reference_counts_per_newton": [8000.0, 8000.0, 16000.0],
//!  "taxels": [[[1.02, -0.01, -0.11], [0.0, 0.97, 0.05], [0.01, 0.0, 1.1]], ...],
//!  "fit": {...}}
//! ```
//!
//! `taxels` holds one matrix per taxel in the layout's order (patch by patch, each patch's
//! taxels in order), rows the corrected x, y, z: `corrected[a] = sum_b taxels[t][a][b] *
//! tared[b]`. `fit` is free-form: how the matrices were measured.

use std::path::Path;

/// The `format` a taxel response file declares.
pub const FORMAT: &str = "tactile-taxel-response/1";

/// A correction whose matrix entries exceed this in magnitude is refused: a taxel that needs
/// a gain of 100 is dead or misread, not calibrated.
pub const MAX_ENTRY: f32 = 100.0;

/// Per taxel, tared counts -> a reference taxel's counts. See the module docs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TaxelResponse {
    pub format: String,
    /// The hand the matrices were measured on (free text; the simulator writes `seed-H`).
    pub hand: String,
    /// Counts per newton of the reference taxel, per axis (x, y, z).
    pub reference_counts_per_newton: [f32; 3],
    /// One matrix per taxel, in the layout's order.
    pub taxels: Vec<[[f32; 3]; 3]>,
    /// How the matrices were measured.
    #[serde(default)]
    pub fit: serde_json::Value,
}

/// Why a taxel response file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ResponseError {
    #[error("taxel response {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("taxel response {path}: not a taxel response file: {source}")]
    Json {
        path: String,
        source: serde_json::Error,
    },
    #[error("taxel response {path}: {reason}")]
    Invalid { path: String, reason: String },
}

impl TaxelResponse {
    /// The identity: every taxel already the reference.
    pub fn identity(hand: &str, taxels: usize, reference: [f32; 3]) -> TaxelResponse {
        TaxelResponse {
            format: FORMAT.to_string(),
            hand: hand.to_string(),
            reference_counts_per_newton: reference,
            taxels: vec![[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]; taxels],
            fit: serde_json::Value::Null,
        }
    }

    /// Reads and checks a file (see [`TaxelResponse::validate`]).
    pub fn load(path: &Path) -> Result<TaxelResponse, ResponseError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ResponseError::Io {
            path: name.clone(),
            source,
        })?;
        let r: TaxelResponse =
            serde_json::from_str(&text).map_err(|source| ResponseError::Json {
                path: name.clone(),
                source,
            })?;
        r.validate()
            .map_err(|reason| ResponseError::Invalid { path: name, reason })?;
        Ok(r)
    }

    /// The file's text (JSON).
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }

    /// Checks the format, the reference and every entry; `Err` holds the reason.
    pub fn validate(&self) -> Result<(), String> {
        if self.format != FORMAT {
            return Err(format!(
                "format is {:?}; this build reads {FORMAT:?}",
                self.format
            ));
        }
        if !self
            .reference_counts_per_newton
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(format!(
                "reference_counts_per_newton is {:?}; three positive numbers",
                self.reference_counts_per_newton
            ));
        }
        for (t, m) in self.taxels.iter().enumerate() {
            if let Some(v) = m
                .iter()
                .flatten()
                .find(|v| !v.is_finite() || v.abs() > MAX_ENTRY)
            {
                return Err(format!(
                    "taxel {t}'s matrix holds {v}; entries are finite and at most {MAX_ENTRY} in magnitude"
                ));
            }
        }
        Ok(())
    }

    /// Checks that there is one matrix per taxel of a layout with `taxels` taxels.
    pub fn check_taxels(&self, taxels: usize) -> Result<(), String> {
        if self.taxels.len() != taxels {
            return Err(format!(
                "holds {} taxel matrices for hand {:?}; the layout has {taxels} taxels",
                self.taxels.len(),
                self.hand
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_refusals() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.json");
        let mut r = TaxelResponse::identity("seed-4", 3, [8000.0, 8000.0, 16000.0]);
        r.taxels[1][0][2] = -0.12;
        std::fs::write(&path, r.to_json().unwrap()).unwrap();
        assert_eq!(TaxelResponse::load(&path).unwrap(), r);
        assert!(r.check_taxels(3).is_ok());
        assert!(r
            .check_taxels(240)
            .unwrap_err()
            .contains("3 taxel matrices"));

        let mut bad = r.clone();
        bad.taxels[2][1][1] = f32::NAN;
        std::fs::write(&path, serde_json::to_string(&bad).unwrap()).unwrap();
        // serde_json writes NaN as null, which is not a number: refused as JSON.
        assert!(TaxelResponse::load(&path).is_err());
        bad.taxels[2][1][1] = 1e4;
        let e = bad.validate().unwrap_err();
        assert!(e.contains("taxel 2"), "{e}");
        let mut other = r.clone();
        other.format = "something/2".into();
        assert!(other.validate().unwrap_err().contains("format"));
        std::fs::write(&path, "{}").unwrap();
        let e = TaxelResponse::load(&path).unwrap_err().to_string();
        assert!(
            e.starts_with("taxel response ") && e.contains("not a taxel response file"),
            "{e}"
        );
    }
}
