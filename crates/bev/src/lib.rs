//! The bird's-eye-view rasteriser: the world state of every model and the cost's input.
