//! One module per subcommand.

pub mod bench;
pub mod map;
pub mod drive;
pub mod bench_sim;
pub mod route;
pub mod bench_map;
pub mod bev;
pub mod bench_bev;
pub mod cost;
pub mod bench_cost;
pub mod eval;
pub mod collect;
pub mod train;
pub mod eval_ego;
pub mod bench_train;
pub mod demo;
