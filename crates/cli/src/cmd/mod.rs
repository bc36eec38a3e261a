//! One module per subcommand.

pub mod map;
pub mod cost;
pub mod bench_cost;
pub mod eval;
