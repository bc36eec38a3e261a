//! The explainer replays a result exactly and names what the ego waited for; the expert is no
//! longer blocked where the explainer found the ego's junction requests stuck (issue 19).

use std::path::{Path, PathBuf};

use tarmac_drive::Registry;
use tarmac_eval::explain::{ExplainOptions, explain};
use tarmac_eval::{
    Assets, Protocol, RouteResult, RunConfig, SeedRange, Shard, Suite, SuiteSpec, evaluate,
    load_results,
};
use tarmac_sim::expert::Expert;
use tarmac_sim::scenario::{Scenario, TrafficLevel};
use tarmac_sim::world::Cause;

fn assets() -> Assets {
    Assets::under(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets"))
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("explain-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn expert_registry() -> Registry {
    let mut r = Registry::new();
    r.register_privileged("expert", "the expert", |_| Ok(Box::new(Expert::new())));
    r
}

/// The expert's results on the routes of `suite` with the given ids (regular traffic).
fn expert_results(suite: &Suite, ids: &[&str], seeds: &str, out: &Path) -> Vec<RouteResult> {
    expert_results_in(suite, ids, seeds, TrafficLevel::Regular, out)
}

/// [`expert_results`] in the given traffic.
fn expert_results_in(
    suite: &Suite,
    ids: &[&str],
    seeds: &str,
    traffic: TrafficLevel,
    out: &Path,
) -> Vec<RouteResult> {
    let shards = ids.iter().map(|id| {
        let index = suite.routes.iter().position(|r| r.id == *id).unwrap();
        Shard {
            index,
            count: suite.routes.len(),
        }
    });
    for shard in shards {
        let cfg = RunConfig {
            agent: "expert".into(),
            traffic,
            protocol: Protocol::Leaderboard,
            seeds: seeds.parse::<SeedRange>().unwrap(),
            shard,
            jobs: 1,
            out: out.to_path_buf(),
            progress: false,
        };
        evaluate(suite, &cfg, &expert_registry(), &Scenario::default()).unwrap();
    }
    load_results(out)
        .unwrap()
        .into_iter()
        .map(|(_, r)| r)
        .collect()
}

/// Every run completed, with no collision and no block.
fn assert_clean(results: &[RouteResult]) {
    for r in results {
        assert!(
            !r.collided && !r.blocked && r.route_completion > 99.9,
            "route {} seed {}: {:?}, RC {:.1}, infractions {:?}",
            r.route_id,
            r.seed,
            r.end,
            r.route_completion,
            r.infractions
        );
    }
}

/// Town04 route 39 with seed 2: the ego drove into a vehicle on the road under its bridge (the
/// world was planar). Town06 routes 41 (seed 1) and 45 (seed 2): the route leads into the next
/// lane where a vehicle drives alongside, and the ego merged into its side; it now lets it pass.
#[test]
fn the_expert_drives_cleanly_where_bridges_merges_and_queues_tripped_it() {
    let spec: SuiteSpec = "lb1-training".parse().unwrap();
    let suite = Suite::load(&spec, &assets()).unwrap();
    let mut results = expert_results(&suite, &["39"], "2", &scratch("levels-39"));
    results.extend(expert_results(&suite, &["41"], "1", &scratch("merge-41")));
    results.extend(expert_results(&suite, &["45"], "2", &scratch("merge-45")));
    // random-Town03-20 route 14 with seed 3: a vehicle queued behind the ego's box held the
    // junction lane next to the one the ego waited for; the ego now goes first.
    let spec: SuiteSpec = "random-Town03-20".parse().unwrap();
    let random = Suite::load(&spec, &assets()).unwrap();
    results.extend(expert_results(&random, &["14"], "3", &scratch("behind-14")));
    assert_eq!(results.len(), 4);
    assert_clean(&results);
}

/// Routes that ended blocked in gridlocks before issue 19's junction fixes. Town04's centre in
/// dense traffic (route 35 with seeds 1 and 2, route 36 with seed 3): two 51 m junction lanes
/// merge there and were used one vehicle at a time, and the ego kept the lane of the junction it
/// had left while it queued in the next one. Town03 (route 12 with seed 2, dense; route 17
/// with seed 0, regular): cycles between junctions a few metres apart.
#[test]
fn the_expert_gets_through_the_gridlocks_of_close_junctions() {
    let spec: SuiteSpec = "lb1-training".parse().unwrap();
    let suite = Suite::load(&spec, &assets()).unwrap();
    let dense = TrafficLevel::Dense;
    let mut results = expert_results_in(&suite, &["35"], "1..3", dense, &scratch("grid-35"));
    results.extend(expert_results_in(
        &suite,
        &["36"],
        "3",
        dense,
        &scratch("grid-36"),
    ));
    results.extend(expert_results_in(
        &suite,
        &["12"],
        "2",
        dense,
        &scratch("grid-12"),
    ));
    results.extend(expert_results(&suite, &["17"], "0", &scratch("grid-17")));
    assert_eq!(results.len(), 5);
    assert_clean(&results);
}

/// Town03 routes 23 and 28, Town04 routes 36 and 38 and Town06 route 44 ended blocked: the ego
/// did not ask for its junction while a vehicle queued behind it on the next route lane counted
/// as "ahead" (23, 28), or while its box still overlapped the junction run it had just left
/// (36, 38); on 44 the expert stopped for a vehicle beside it that waited for the ego.
#[test]
fn the_expert_completes_the_routes_it_was_blocked_on() {
    let spec: SuiteSpec = "lb1-training".parse().unwrap();
    let suite = Suite::load(&spec, &assets()).unwrap();
    let out = scratch("blocked");
    let mut results = expert_results(&suite, &["23", "28", "36", "38", "44"], "0", &out);
    assert_eq!(results.len(), 5);
    // Route 27 with seed 3: the ego, its box already in the junction, waited for a vehicle
    // whose earlier request waited for the ego's box to clear.
    results.extend(expert_results(&suite, &["27"], "3", &scratch("blocked-27")));
    // Route 13 with seed 2: a queue behind a vehicle that waited for a pedestrian standing on
    // the road, who waited for that vehicle.
    results.extend(expert_results(&suite, &["13"], "2", &scratch("blocked-13")));
    assert_eq!(results.len(), 7);
    for r in &results {
        assert!(
            !r.blocked && r.route_completion > 99.9,
            "route {}: {:?}, RC {:.1}",
            r.route_id,
            r.end,
            r.route_completion
        );
    }
    // The replay is the same episode, and its standstills are explained: route 23 waits at
    // red lights (itself, or queued behind a vehicle that does), each named with when it turns
    // green.
    let r23 = results.iter().find(|r| r.route_id == "23").unwrap();
    let e = explain(
        r23,
        &suite,
        &expert_registry(),
        &Scenario::default(),
        &ExplainOptions::default(),
        |_, _| {},
    )
    .unwrap();
    assert!(e.replay_matches);
    assert!(!e.standstills.is_empty());
    for s in &e.standstills {
        assert!(!s.until_end);
        let links = &s.early.chain.links;
        assert_eq!(links[0].id, 0);
        assert!(s.early.chain.cycle.is_none());
        let root = links.last().unwrap();
        assert!(
            matches!(
                root.cause,
                Cause::Light {
                    changes_in_s: Some(_),
                    ..
                }
            ),
            "{links:?}"
        );
    }
    // At a red light in regular traffic a queue forms behind the ego: the explainer names the
    // vehicles it holds up, each standing still with the ego as its obstacle.
    let held: Vec<_> = e
        .standstills
        .iter()
        .flat_map(|s| s.early.held_up.iter())
        .collect();
    assert!(
        !held.is_empty(),
        "nobody queued behind the ego at route 23's lights"
    );
    for w in held {
        assert_ne!(w.id, 0);
        assert!(
            w.speed < 0.1 && matches!(w.cause, Cause::Vehicle { id: 0 }),
            "{w:?}"
        );
    }
}
