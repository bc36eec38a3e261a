//! One module per subcommand.

pub mod agents;
pub mod bench;
pub mod bench_bev;
pub mod bench_cost;
pub mod bench_liveness;
pub mod bench_map;
pub mod bench_sim;
pub mod bench_train;
pub mod bev;
pub mod collect;
pub mod cost;
pub mod demo;
pub mod drive;
pub mod eval;
pub mod eval_ego;
pub mod eval_weights;
pub mod eval_world;
pub mod explain;
pub mod map;
pub mod route;
pub mod train;
