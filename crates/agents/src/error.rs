//! Errors of building agents and writing their pictures.

use std::path::PathBuf;

/// What can go wrong building an agent, rendering its view or writing its pictures.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The BEV renderer refused a configuration or a frame.
    #[error("BEV: {0}")]
    Bev(#[from] tarmac_bev::BevError),
    /// The cost crate refused a frame or parameters.
    #[error("cost: {0}")]
    Cost(#[from] tarmac_cost::CostError),
    /// The cost crate refused a BEV buffer.
    #[error("cost BEV: {0}")]
    CostBev(#[from] tarmac_cost::BevError),
    /// A planner refused its configuration.
    #[error("planner: {0}")]
    Plan(#[from] tarmac_plan::PlanError),
    /// The ego model file could not be read or parsed.
    #[error("{}: ego model: {reason}", path.display())]
    EgoModel {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the place (line and column) for JSON errors.
        reason: String,
    },
    /// An agent option is invalid.
    #[error("agent option `{field}`: {reason}")]
    Option {
        /// The option.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// The driving contract refused a frame, a rule or a scripted actor.
    #[error(transparent)]
    Drive(#[from] tarmac_drive::DriveError),
    /// A picture has nothing to show.
    #[error("picture: {0}")]
    Picture(String),
    /// The world predictor failed.
    #[error("world predictor: {0}")]
    Predictor(String),
}
