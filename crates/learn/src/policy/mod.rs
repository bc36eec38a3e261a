//! The policy network trained through the differentiable cost (thesis §5.2.3, Fig. 5.5; SPEC §5).
//!
//! 1. [`samples`]: expert frames of a world dataset with the frozen world model's features and
//!    predictions, the cost's weighted maps and the expert's actions;
//! 2. [`net`]: the MLP on `[ego state, target, radar, world features]` → `(acc, steer)`;
//! 3. [`train`]: unrolled through the frozen ego model, trained on the cost, cost + BC or BC;
//! 4. [`agent`]: the `policy` agents and the policy as the MPC's action prior (`policy+mpc`).
pub mod agent;
pub mod net;
pub mod samples;
pub mod train;
