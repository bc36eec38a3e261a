//! Cost weights learned from the expert's drives (the thesis's future work, issue #24).
//!
//! - [`ioc`]: the maximum-entropy inverse optimal control of one situation's weight vector over
//!   sampled alternative plans (why maximum entropy: the cost is linear in its weights, so the
//!   expert's negative log-likelihood among alternatives is convex, needs no margin or loss to be
//!   designed, and tolerates an expert the cost cannot explain exactly — the privileged expert
//!   sees what no BEV cost does).
//! - [`train`]: `tarmac train weights`, the rounds of planning and fitting over a `collect world`
//!   dataset at the planner's frame.
//! - [`WeightsFile`]: `weights.json`, what the `mpc-learned` and `gradcem-learned` agents read.

pub mod ioc;
pub mod train;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tarmac_cost::{CostWeights, SituationalWeights, channel};

use crate::atomic::read_json;
use crate::error::{LearnError, Result};
use train::{DataRef, WeightSets};

/// The learned weights' file in a run's output directory.
pub const WEIGHTS_FILE: &str = "weights.json";

/// Format tag of [`WeightsFile`].
pub const WEIGHTS_FORMAT: &str = "tarmac.cost-weights.v1";

/// The shipped learned weights (`assets/models/weights/situational`).
pub fn shipped_weights_dir() -> PathBuf {
    crate::world::assets_dir()
        .join("models")
        .join("weights")
        .join("situational")
}

/// `weights.json`: the three situational sets and where they were learned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WeightsFile {
    /// [`WEIGHTS_FORMAT`].
    pub format: String,
    /// The BEV channel table the class weights are ordered by.
    pub channel_table: u32,
    /// The sets.
    pub sets: WeightSets,
    /// The datasets they were learned from.
    pub data: Vec<DataRef>,
    /// The training round they come from.
    pub round: usize,
}

impl WeightsFile {
    /// A file for `sets` learned from `data` in `round`.
    pub fn new(sets: WeightSets, data: &[DataRef], round: usize) -> Self {
        Self {
            format: WEIGHTS_FORMAT.into(),
            channel_table: crate::channels::current_channel_table(),
            sets,
            data: data.to_vec(),
            round,
        }
    }

    /// Reads `dir/weights.json`, checking its format, channel table and every weight, naming the
    /// file.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(WEIGHTS_FILE);
        let file: WeightsFile = read_json(&path)?;
        let bad = |message: String| LearnError::Model {
            path: path.clone(),
            message,
        };
        if file.format != WEIGHTS_FORMAT {
            return Err(bad(format!(
                "format `{}`, expected `{WEIGHTS_FORMAT}`",
                file.format
            )));
        }
        crate::channels::check_channel_table(
            &path,
            file.channel_table,
            "learn the weights again with `tarmac train weights`",
        )?;
        for (name, set) in [
            ("drive", &file.sets.drive),
            ("stop", &file.sets.stop),
            ("turn", &file.sets.turn),
        ] {
            check_set(set).map_err(|m| bad(format!("set `{name}`: {m}")))?;
        }
        Ok(file)
    }

    /// The sets as the planner agents' situational weights (the default rule; the agent
    /// replaces it by its own).
    pub fn situational(&self) -> SituationalWeights {
        self.sets.situational()
    }
}

fn check_set(w: &CostWeights) -> std::result::Result<(), String> {
    if w.class.len() != channel::COUNT {
        return Err(format!(
            "{} class weights, expected {}",
            w.class.len(),
            channel::COUNT
        ));
    }
    let (v, bounds, names) = (ioc::to_vector(w), ioc::bounds(), ioc::feature_names());
    for d in 0..ioc::FEATURES {
        if !v[d].is_finite() {
            return Err(format!("`{}` is {}, not a finite weight", names[d], v[d]));
        }
        if bounds[d] == ioc::Bound::NonNegative && v[d] < 0.0 {
            return Err(format!("`{}` is {} but must be ≥ 0", names[d], v[d]));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped file loads; a file of another format, channel table, a negative hazard or
    /// thin-feature weight or a non-finite weight is refused naming the file and what is wrong.
    #[test]
    fn weight_files_are_checked_on_load() {
        let shipped = WeightsFile::load(&shipped_weights_dir()).expect("shipped weights");
        let dir = std::env::temp_dir().join(format!("tarmac-wfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let refused = |change: &dyn Fn(&mut serde_json::Value), needle: &str| {
            let mut v = serde_json::to_value(&shipped).unwrap();
            change(&mut v);
            std::fs::write(dir.join(WEIGHTS_FILE), v.to_string()).unwrap();
            let e = WeightsFile::load(&dir).unwrap_err().to_string();
            assert!(e.contains(WEIGHTS_FILE) && e.contains(needle), "{e}");
        };
        refused(&|v| v["format"] = "other".into(), "format");
        refused(&|v| v["channel_table"] = 99.into(), "99");
        refused(
            &|v| v["sets"]["drive"]["class"][channel::VEHICLES] = (-1.0).into(),
            "vehicles",
        );
        refused(
            &|v| v["sets"]["turn"]["class"][channel::GREEN_LIGHTS] = (-1.0).into(),
            "green_lights",
        );
        refused(&|v| v["sets"]["turn"]["class"][0] = "nan".into(), "invalid");
        refused(
            &|v| v["sets"]["stop"]["class"] = serde_json::json!([1.0]),
            "class weights",
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
