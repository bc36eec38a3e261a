//! The differentiable driving cost of the thesis (§5.2.1) and its analytic gradient.
