//! Planners that act by optimising the differentiable driving cost.
