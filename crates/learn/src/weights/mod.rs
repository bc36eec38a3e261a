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
            channel_table: tarmac_geom::CHANNEL_TABLE_VERSION,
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
        if file.channel_table != tarmac_geom::CHANNEL_TABLE_VERSION {
            return Err(bad(format!(
                "class weights of BEV channel table {}, this build has table {}",
                file.channel_table,
                tarmac_geom::CHANNEL_TABLE_VERSION
            )));
        }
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
    let all = w
        .class
        .iter()
        .chain([&w.location, &w.yaw, &w.acc_jerk, &w.steer_jerk]);
    if let Some(x) = all.clone().find(|x| !x.is_finite()) {
        return Err(format!("weight {x} is not finite"));
    }
    let bounds = ioc::bounds();
    let v = ioc::to_vector(w);
    let names = ioc::feature_names();
    for d in 0..ioc::FEATURES {
        if bounds[d] == ioc::Bound::NonNegative && v[d] < 0.0 {
            return Err(format!("`{}` is {} but must be ≥ 0", names[d], v[d]));
        }
    }
    Ok(())
}
