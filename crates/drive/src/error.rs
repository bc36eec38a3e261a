//! Errors of perceiving a world and building drivers.

/// What can go wrong rendering a driver's view, placing scripted actors or building a driver.
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// The BEV renderer refused a configuration or a frame.
    #[error("BEV: {0}")]
    Bev(#[from] tarmac_bev::BevError),
    /// The cost crate refused a BEV buffer.
    #[error("cost BEV: {0}")]
    CostBev(#[from] tarmac_cost::BevError),
    /// A scripted scenario cannot be placed on its route.
    #[error("scripted actor: {0}")]
    Script(String),
    /// A drive rule is invalid.
    #[error("drive rule `{field}`: {reason}")]
    Rule {
        /// The rule.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// No driver of that name is registered.
    #[error("unknown agent '{name}' (available: {})", known.join(", "))]
    UnknownDriver {
        /// The name asked for.
        name: String,
        /// The registered names.
        known: Vec<String>,
    },
    /// A registered driver could not be built (a missing model file, a bad option).
    #[error("agent '{name}': {reason}")]
    Build {
        /// The driver.
        name: String,
        /// What is wrong.
        reason: String,
    },
}
