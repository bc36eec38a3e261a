//! The evaluation harness end to end with the simulator's expert: sharding, resume, thread-count
//! independence and bad input.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::SystemTime;

use tarmac_drive::Registry;
use tarmac_eval::{
    Assets, EvalError, MergeReport, Protocol, RouteResult, RunConfig, SeedRange, Shard, Suite,
    SuiteSpec, evaluate, load_results, merge_dir, tasks,
};
use tarmac_sim::expert::Expert;
use tarmac_sim::scenario::{Scenario, TrafficLevel};

fn assets() -> Assets {
    Assets::under(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets"))
}

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("eval-{name}"));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).unwrap();
    dir
}

/// Three random Town01 routes (300 m – 1.5 km).
fn small_suite() -> Suite {
    let spec: SuiteSpec = "random-Town01-3".parse().unwrap();
    Suite::load(&spec, &assets()).unwrap()
}

fn config(out: &Path, shard: Shard, jobs: usize) -> RunConfig {
    RunConfig {
        agent: "expert".into(),
        traffic: TrafficLevel::Regular,
        protocol: Protocol::Leaderboard,
        seeds: "0..2".parse::<SeedRange>().unwrap(),
        shard,
        jobs,
        out: out.to_path_buf(),
        progress: false,
    }
}

/// The expert, counting how many agents (= episodes) were built.
fn counting_registry() -> (Registry, Arc<AtomicUsize>) {
    let count = Arc::new(AtomicUsize::new(0));
    let c = Arc::clone(&count);
    let mut r = Registry::new();
    r.register_privileged("expert", "the expert, counted", move |_| {
        c.fetch_add(1, Ordering::SeqCst);
        Ok(Box::new(Expert::new()))
    });
    (r, count)
}

/// Results by path relative to the output directory, without the wall-clock fields.
fn results(out: &Path) -> BTreeMap<PathBuf, RouteResult> {
    load_results(out)
        .unwrap()
        .into_iter()
        .map(|(p, r)| {
            (
                p.strip_prefix(out).unwrap().to_path_buf(),
                r.without_timing(),
            )
        })
        .collect()
}

fn without_timing(mut r: MergeReport) -> MergeReport {
    for a in r.agents.values_mut() {
        a.compute_ms_mean = 0.0;
        a.compute_ms_max = 0.0;
    }
    r
}

fn mtimes(out: &Path) -> BTreeMap<PathBuf, SystemTime> {
    load_results(out)
        .unwrap()
        .into_iter()
        .map(|(p, _)| {
            let t = fs::metadata(&p).unwrap().modified().unwrap();
            (p, t)
        })
        .collect()
}

#[test]
fn sharded_runs_merge_to_the_unsharded_table_whatever_the_thread_count() {
    let suite = small_suite();
    let scenario = Scenario::default();
    let (registry, _) = counting_registry();

    // The fixed task order: routes in suite order, seeds within a route.
    let order: Vec<(usize, usize, u64)> =
        tasks(&suite, &config(Path::new("/x"), Shard::default(), 1))
            .into_iter()
            .map(|t| (t.number, t.route, t.seed))
            .collect();
    assert_eq!(
        order,
        vec![
            (0, 0, 0),
            (1, 0, 1),
            (2, 1, 0),
            (3, 1, 1),
            (4, 2, 0),
            (5, 2, 1)
        ]
    );

    let whole = scratch("whole");
    let s = evaluate(
        &suite,
        &config(&whole, Shard::default(), 2),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!((s.total, s.in_shard, s.skipped, s.ran), (6, 6, 0, 6));

    let sharded = scratch("sharded");
    let mut ran = 0;
    for index in 0..2 {
        let shard = Shard { index, count: 2 };
        let s = evaluate(&suite, &config(&sharded, shard, 1), &registry, &scenario).unwrap();
        assert_eq!((s.total, s.in_shard), (6, 3));
        ran += s.ran;
    }
    assert_eq!(ran, 6);

    // Every result is bit-identical (2 threads unsharded vs 1 thread per shard)...
    let a = results(&whole);
    assert_eq!(a.len(), 6);
    assert_eq!(a, results(&sharded));
    // ...and so are the tables.
    let ta = merge_dir(&whole).unwrap();
    let tb = merge_dir(&sharded).unwrap();
    assert_eq!(without_timing(ta.clone()), without_timing(tb));
    let expert = &ta.agents["expert"];
    assert_eq!(
        (expert.routes, expert.distinct_routes, expert.seeds),
        (6, 3, 2)
    );
    // Different seeds give different traffic: the episodes are not all the same.
    let steps: std::collections::BTreeSet<u64> = a.values().map(|r| r.steps).collect();
    assert!(steps.len() > 3, "{steps:?}");
}

#[test]
fn an_interrupted_run_reruns_only_the_missing_routes() {
    let suite = small_suite();
    let scenario = Scenario::default();
    let (registry, count) = counting_registry();
    let out = scratch("resume");

    // "Interrupted" after a subset: shard 0/2 finished.
    evaluate(
        &suite,
        &config(&out, Shard { index: 0, count: 2 }, 2),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!(count.swap(0, Ordering::SeqCst), 3);
    let first = mtimes(&out);

    // The whole run now drives only the other three.
    let s = evaluate(
        &suite,
        &config(&out, Shard::default(), 2),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!((s.skipped, s.ran), (3, 3));
    assert_eq!(count.swap(0, Ordering::SeqCst), 3);
    let second = mtimes(&out);
    for (p, t) in &first {
        assert_eq!(second[p], *t, "{} was rewritten", p.display());
    }

    // Delete one result: exactly that one runs again, and comes out the same.
    let full = results(&out);
    let (victim, _) = load_results(&out).unwrap().into_iter().nth(4).unwrap();
    fs::remove_file(&victim).unwrap();
    let s = evaluate(
        &suite,
        &config(&out, Shard::default(), 2),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!((s.skipped, s.ran), (5, 1));
    assert_eq!(count.load(Ordering::SeqCst), 1);
    assert_eq!(results(&out), full);
    for (p, t) in &second {
        if *p != victim {
            assert_eq!(mtimes(&out)[p], *t);
        }
    }

    // Nothing missing: nothing runs.
    let s = evaluate(
        &suite,
        &config(&out, Shard::default(), 2),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!((s.skipped, s.ran), (6, 0));
}

#[test]
fn the_halt_protocol_stops_at_the_first_collision_and_is_kept_apart() {
    // One Town01 route, regular traffic and an agent that cannot brake.
    let suite = Suite::load(
        &format!("{}/lb1_routes_devtest.xml:0", assets().routes.display())
            .parse()
            .unwrap(),
        &assets(),
    )
    .unwrap();
    let mut registry = Registry::new();
    registry.register_privileged("no-brakes", "the expert without brakes", |_| {
        Ok(Box::new(NoBrakes(Expert::new())))
    });
    let out = scratch("halt");
    let mut cfg = config(&out, Shard::default(), 1);
    cfg.agent = "no-brakes".into();
    cfg.seeds = SeedRange { start: 0, end: 1 };
    cfg.protocol = Protocol::HaltOnCollision;
    evaluate(&suite, &cfg, &registry, &Scenario::default()).unwrap();
    cfg.protocol = Protocol::Leaderboard;
    evaluate(&suite, &cfg, &registry, &Scenario::default()).unwrap();
    let all = load_results(&out).unwrap();
    assert_eq!(all.len(), 2);
    let halt = all
        .iter()
        .find(|(_, r)| r.protocol == Protocol::HaltOnCollision)
        .unwrap();
    let lb = all
        .iter()
        .find(|(_, r)| r.protocol == Protocol::Leaderboard)
        .unwrap();
    assert!(
        halt.0.to_string_lossy().contains("regular-halt"),
        "{}",
        halt.0.display()
    );
    // Without brakes in traffic it hits a vehicle; the halt protocol stops right there, the
    // Leaderboard one drives on (and collects more penalties).
    assert!(halt.1.collided && lb.1.collided);
    assert_eq!(halt.1.end, tarmac_eval::EndReason::Collision);
    assert!(halt.1.steps < lb.1.steps);
    let first_hit = |r: &RouteResult| {
        r.infractions
            .iter()
            .find(|i| i.other.is_some())
            .map(|i| i.t)
            .unwrap()
    };
    assert_eq!(first_hit(&halt.1), first_hit(&lb.1));
    assert!((halt.1.sim_time_s - first_hit(&halt.1)).abs() < 1e-9);
    assert!(lb.1.end != tarmac_eval::EndReason::Collision);
    let report = merge_dir(&out).unwrap();
    assert_eq!(
        report.agents.keys().collect::<Vec<_>>(),
        vec!["no-brakes", "no-brakes+halt"]
    );
}

/// The expert's steering with the brakes cut and at least half throttle: follows the route
/// and runs into whatever stops ahead of it.
struct NoBrakes(Expert);

impl tarmac_sim::agent::Agent for NoBrakes {
    fn name(&self) -> &str {
        "no-brakes"
    }

    fn act(&mut self, obs: &tarmac_sim::agent::Observation<'_>) -> tarmac_sim::Control {
        let c = self.0.act(obs);
        tarmac_sim::Control {
            throttle: c.throttle.max(0.5),
            brake: 0.0,
            steer: c.steer,
            reverse: false,
        }
    }
}

/// Byte contents of every file under `dir`.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else {
                out.insert(p.clone(), fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, &mut out);
    out
}

#[test]
fn bad_input_gives_clear_errors_and_leaves_results_untouched() {
    let suite = small_suite();
    let scenario = Scenario::default();
    let (registry, count) = counting_registry();
    let out = scratch("bad");
    let mut cfg = config(&out, Shard { index: 0, count: 3 }, 2);
    evaluate(&suite, &cfg, &registry, &scenario).unwrap();
    merge_dir(&out).unwrap();
    let before = snapshot(&out);
    count.store(0, Ordering::SeqCst);

    // Unknown agent: the known ones are listed, nothing runs.
    cfg.agent = "mcp".into();
    cfg.shard = Shard::default();
    let e = evaluate(&suite, &cfg, &registry, &scenario).unwrap_err();
    assert!(matches!(
        e,
        EvalError::Driver(tarmac_drive::DriveError::UnknownDriver { .. })
    ));
    assert_eq!(e.to_string(), "unknown agent 'mcp' (available: expert)");
    cfg.agent = "expert".into();

    // A route file with a waypoint off the map: file, line and waypoint are named.
    let xml = out.join("offmap.xml");
    fs::write(
        &xml,
        "<routes>\n<route id=\"9\" town=\"Town01\">\n\
         <waypoint x=\"338.7\" y=\"226.75\" z=\"0\" yaw=\"270\" />\n\
         <waypoint x=\"5000\" y=\"5000\" z=\"0\" yaw=\"0\" />\n</route>\n</routes>\n",
    )
    .unwrap();
    let spec: SuiteSpec = xml.to_str().unwrap().parse().unwrap();
    let e = Suite::load(&spec, &assets()).unwrap_err().to_string();
    assert!(e.contains("offmap.xml:4"), "{e}");
    assert!(e.contains("waypoint 1") && e.contains("off the map"), "{e}");
    fs::remove_file(&xml).unwrap();

    // A corrupt result: named up front, not overwritten, nothing runs.
    let (victim, _) = load_results(&out).unwrap().into_iter().next().unwrap();
    fs::write(&victim, "{\"route_completion\": 5").unwrap();
    let e = evaluate(&suite, &cfg, &registry, &scenario)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("not a valid result file") && e.contains(victim.to_str().unwrap()),
        "{e}"
    );
    assert_eq!(
        fs::read_to_string(&victim).unwrap(),
        "{\"route_completion\": 5"
    );
    fs::write(&victim, &before[&victim]).unwrap();

    // An output directory that cannot be created (its parent is a file).
    let file = out.join("results.md");
    let mut bad = cfg.clone();
    bad.out = file.join("sub");
    let e = evaluate(&suite, &bad, &registry, &scenario)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("cannot create output directory") && e.contains("results.md/sub"),
        "{e}"
    );
    let e = merge_dir(&file).unwrap_err().to_string();
    assert!(e.contains("results.md"), "{e}");

    // A directory without write permission (only meaningful when not running as root, who
    // may write anywhere).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let locked = out.join("runs");
        let old = fs::metadata(&locked).unwrap().permissions();
        fs::set_permissions(&locked, fs::Permissions::from_mode(0o000)).unwrap();
        if fs::read_dir(&locked).is_err() {
            let r = evaluate(&suite, &cfg, &registry, &scenario);
            fs::set_permissions(&locked, old.clone()).unwrap();
            let e = r.unwrap_err().to_string();
            assert!(e.contains("runs"), "{e}");
        }
        fs::set_permissions(&locked, old).unwrap();
    }
    assert_eq!(count.load(Ordering::SeqCst), 0, "an episode ran");
    // Everything that was there is still there, byte for byte.
    let after = snapshot(&out);
    for (p, bytes) in &before {
        assert_eq!(after.get(p), Some(bytes), "{} changed", p.display());
    }
}

/// A stop set while an episode runs (here by the third agent's construction) keeps the episodes
/// written before it, writes no result for the one it interrupted, starts none after it, and a
/// later run resumes from what was written.
#[test]
fn a_stopped_run_keeps_only_whole_results_and_resumes() {
    use std::sync::atomic::AtomicBool;
    let suite = small_suite();
    let scenario = Scenario::default();
    let stop = Arc::new(AtomicBool::new(false));
    let built = Arc::new(AtomicUsize::new(0));
    let mut registry = Registry::new();
    let (s, b) = (Arc::clone(&stop), Arc::clone(&built));
    registry.register_privileged(
        "expert",
        "the expert, stopping the run at the third",
        move |_| {
            if b.fetch_add(1, Ordering::SeqCst) == 2 {
                s.store(true, Ordering::SeqCst);
            }
            Ok(Box::new(Expert::new()))
        },
    );
    let out = scratch("stopped");
    let err = tarmac_eval::evaluate_until(
        &suite,
        &config(&out, Shard::default(), 1),
        &registry,
        &scenario,
        &stop,
    )
    .unwrap_err();
    assert!(err.to_string().contains("the run was stopped"), "{err}");
    assert_eq!(
        built.load(Ordering::SeqCst),
        3,
        "nothing starts after the stop"
    );
    assert_eq!(results(&out).len(), 2);
    let (registry, count) = counting_registry();
    let s = evaluate(
        &suite,
        &config(&out, Shard::default(), 1),
        &registry,
        &scenario,
    )
    .unwrap();
    assert_eq!((s.skipped, s.ran), (2, 4));
    assert_eq!(count.load(Ordering::SeqCst), 4);
}
