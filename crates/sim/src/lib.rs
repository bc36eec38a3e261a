//! The embedded urban-driving simulator that stands in for CARLA.
