//! Paired comparison of two result directories: the same routes, seeds, traffic and protocol
//! driven twice (two agents, or one agent before and after a change). Each side is aggregated
//! on the pairs alone ([`aggregate`]), and the mean driving-score difference gets a bootstrap
//! 95 % interval over the pairs: how closed-loop changes are reported.

use std::collections::BTreeMap;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::EvalError;
use crate::merge::{Aggregate, aggregate, load_results};
use crate::result::{Protocol, RouteResult, traffic_name};

/// Bootstrap resamples of the mean difference.
pub const RESAMPLES: usize = 10_000;

/// The comparison of one suite × traffic × protocol.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// The suite.
    pub suite: String,
    /// The traffic level's name.
    pub traffic: String,
    /// The collision protocol.
    pub protocol: Protocol,
    /// Route × seed pairs present on both sides.
    pub pairs: usize,
    /// The first directory's runs of those pairs, aggregated.
    pub before: Aggregate,
    /// The second directory's.
    pub after: Aggregate,
    /// Mean of `after − before` driving score over the pairs.
    pub ds_difference: f64,
    /// Bootstrap 95 % interval of that mean (percentile, [`RESAMPLES`] resamples, seed 0).
    pub ds_difference_ci95: [f64; 2],
    /// Pairs whose episodes ended in the same state hash (unchanged by whatever differs).
    pub same_episode: usize,
}

/// Suite, traffic name, protocol.
type Group = (String, String, Protocol);

/// Compares the results under `before/runs/` with those under `after/runs/` ([`compare`]).
pub fn compare_dirs(before: &Path, after: &Path) -> Result<Vec<Comparison>, EvalError> {
    let load = |dir: &Path| -> Result<Vec<RouteResult>, EvalError> {
        Ok(load_results(dir)?.into_iter().map(|(_, r)| r).collect())
    };
    compare(&load(before)?, &load(after)?, before, after)
}

/// Pairs `before` with `after` by suite, traffic, protocol, route and seed, one comparison per
/// suite × traffic × protocol both hold, then, when there are several of one protocol, one over
/// all their pairs (suite and traffic [`POOLED`]). Each side must hold one agent per group (else it is
/// not clear what is compared); `before_dir` and `after_dir` name the sides in that error.
pub fn compare(
    before: &[RouteResult],
    after: &[RouteResult],
    before_dir: &Path,
    after_dir: &Path,
) -> Result<Vec<Comparison>, EvalError> {
    let index = |runs: &[RouteResult], dir: &Path| {
        let mut groups: BTreeMap<Group, BTreeMap<(String, u64), RouteResult>> = BTreeMap::new();
        for r in runs {
            let key = (
                r.suite.clone(),
                traffic_name(r.traffic).to_string(),
                r.protocol,
            );
            let group = groups.entry(key.clone()).or_default();
            if let Some(other) = group.values().find(|o| o.agent != r.agent) {
                return Err(EvalError::Compare {
                    dir: dir.to_path_buf(),
                    what: format!(
                        "suite `{}`, {} traffic holds two agents (`{}`, `{}`); compare \
                         directories of one agent each",
                        key.0, key.1, other.agent, r.agent
                    ),
                });
            }
            group.insert((r.route_id.clone(), r.seed), r.clone());
        }
        Ok(groups)
    };
    let (a, b) = (index(before, before_dir)?, index(after, after_dir)?);
    let mut out = Vec::new();
    let mut pooled: Vec<(RouteResult, RouteResult)> = Vec::new();
    for (key, runs_a) in &a {
        let Some(runs_b) = b.get(key) else { continue };
        let pairs: Vec<(RouteResult, RouteResult)> = runs_a
            .iter()
            .filter_map(|(k, ra)| runs_b.get(k).map(|rb| (ra.clone(), rb.clone())))
            .collect();
        if let Some(c) = paired(&key.0, &key.1, key.2, &pairs) {
            out.push(c);
            pooled.extend(pairs);
        }
    }
    // Several groups of one protocol: one more row over all their pairs.
    let protocols: std::collections::BTreeSet<Protocol> = out.iter().map(|c| c.protocol).collect();
    if out.len() > 1 && protocols.len() == 1 {
        // One suite and traffic label for the pooled runs, so that they aggregate as one group,
        // and route ids that keep the groups' routes apart.
        let label = pooled[0].0.traffic;
        for (ra, rb) in &mut pooled {
            for r in [ra, rb] {
                r.route_id = format!("{}/{}/{}", r.suite, traffic_name(r.traffic), r.route_id);
                r.suite = POOLED.into();
                r.traffic = label;
            }
        }
        if let Some(c) = paired(POOLED, POOLED, out[0].protocol, &pooled) {
            out.push(c);
        }
    }
    Ok(out)
}

/// The suite and traffic of the pooled row of [`compare`] (its aggregates carry the traffic
/// level of its first pair; their route ids are `suite/traffic/route`).
pub const POOLED: &str = "all";

/// The comparison of one group's pairs; `None` when there are none.
fn paired(
    suite: &str,
    traffic: &str,
    protocol: Protocol,
    pairs: &[(RouteResult, RouteResult)],
) -> Option<Comparison> {
    if pairs.is_empty() {
        return None;
    }
    let side = |pick: fn(&(RouteResult, RouteResult)) -> RouteResult| {
        let runs: Vec<RouteResult> = pairs.iter().map(pick).collect();
        aggregate(&runs).agents.into_values().next()
    };
    let (Some(agg_a), Some(agg_b)) = (side(|p| p.0.clone()), side(|p| p.1.clone())) else {
        return None;
    };
    let diffs: Vec<f64> = pairs
        .iter()
        .map(|(ra, rb)| rb.driving_score - ra.driving_score)
        .collect();
    Some(Comparison {
        suite: suite.to_string(),
        traffic: traffic.to_string(),
        protocol,
        pairs: pairs.len(),
        before: agg_a,
        after: agg_b,
        ds_difference: mean(&diffs),
        ds_difference_ci95: bootstrap_ci95(&diffs, RESAMPLES, 0),
        same_episode: pairs
            .iter()
            .filter(|(ra, rb)| ra.state_hash == rb.state_hash)
            .count(),
    })
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

/// The percentile bootstrap 95 % interval of the mean of `x`: `resamples` means of `x.len()`
/// draws with replacement (seeded with `seed`), their 2.5th and 97.5th percentiles.
pub fn bootstrap_ci95(x: &[f64], resamples: usize, seed: u64) -> [f64; 2] {
    if x.is_empty() || resamples == 0 {
        return [f64::NAN, f64::NAN];
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            (0..x.len())
                .map(|_| x[rng.random_range(0..x.len())])
                .sum::<f64>()
                / x.len() as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * resamples as f64) as usize).min(resamples - 1)];
    [at(0.025), at(0.975)]
}

/// The comparisons as a Markdown table.
pub fn markdown(comparisons: &[Comparison]) -> String {
    let mut md = String::from(
        "| suite | traffic | before | after | pairs | DS before | DS after | ΔDS [95 % CI] | \
         blocked | collisions / km | same episode |\n|---|---|---|---|---:|---:|---:|---|---|---|---:|\n",
    );
    for c in comparisons {
        let (a, b) = (&c.before, &c.after);
        md += &format!(
            "| {} | {}{} | {} | {} | {} | {:.2} | {:.2} | {:+.2} [{:+.2}, {:+.2}] | {:.1} % → {:.1} % \
             | {:.3} → {:.3} | {} |\n",
            c.suite,
            c.traffic,
            if c.protocol.tag().is_empty() {
                String::new()
            } else {
                format!(" ({})", c.protocol.tag())
            },
            a.agent,
            b.agent,
            c.pairs,
            a.driving_score,
            b.driving_score,
            c.ds_difference,
            c.ds_difference_ci95[0],
            c.ds_difference_ci95[1],
            100.0 * a.blocked_rate,
            100.0 * b.blocked_rate,
            a.collisions_per_km,
            b.collisions_per_km,
            c.same_episode
        );
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::EndReason;
    use crate::result::tests::result;

    #[test]
    fn the_bootstrap_interval_brackets_the_mean_and_shrinks_with_agreement() {
        let x: Vec<f64> = (0..200).map(|i| f64::from(i % 7) - 2.0).collect();
        let [lo, hi] = bootstrap_ci95(&x, 2000, 1);
        let m = mean(&x);
        assert!(lo < m && m < hi, "{lo} {m} {hi}");
        assert_eq!(bootstrap_ci95(&[3.0; 50], 500, 0), [3.0, 3.0]);
        assert!(bootstrap_ci95(&[], 10, 0)[0].is_nan());
    }

    #[test]
    fn pairs_by_route_and_seed_and_refuses_mixed_agents() {
        let before = vec![
            result("mpc", "0", 0, 50.0, vec![], 1000.0, EndReason::Blocked),
            result("mpc", "1", 0, 100.0, vec![], 1000.0, EndReason::Completed),
            result("mpc", "2", 0, 100.0, vec![], 1000.0, EndReason::Completed),
        ];
        // Route 2 is missing after: two pairs.
        let after = vec![
            result(
                "mpc-new",
                "0",
                0,
                100.0,
                vec![],
                1000.0,
                EndReason::Completed,
            ),
            result(
                "mpc-new",
                "1",
                0,
                100.0,
                vec![],
                1000.0,
                EndReason::Completed,
            ),
        ];
        let (a, b) = (Path::new("a"), Path::new("b"));
        let c = compare(&before, &after, a, b).unwrap();
        assert_eq!(c.len(), 1);
        let c = &c[0];
        assert_eq!(c.pairs, 2);
        assert_eq!(
            (c.before.agent.as_str(), c.after.agent.as_str()),
            ("mpc", "mpc-new")
        );
        assert!((c.ds_difference - 25.0).abs() < 1e-12);
        assert!((c.before.driving_score - 75.0).abs() < 1e-12);
        assert!((c.before.blocked_rate - 0.5).abs() < 1e-12 && c.after.blocked_rate == 0.0);
        assert_eq!(c.same_episode, 2, "the helper's hash is the seed's");
        assert!(
            markdown(std::slice::from_ref(c))
                .contains("| mpc | mpc-new | 2 | 75.00 | 100.00 | +25.00 [")
        );
        // A second suite: its own row, then the pooled one over all four pairs.
        let other = |runs: &[RouteResult]| -> Vec<RouteResult> {
            runs.iter()
                .map(|r| RouteResult {
                    suite: "other".into(),
                    driving_score: r.driving_score / 2.0,
                    ..r.clone()
                })
                .collect()
        };
        let two_before = [before.clone(), other(&before)].concat();
        let two_after = [after.clone(), other(&after)].concat();
        let c2 = compare(&two_before, &two_after, a, b).unwrap();
        assert_eq!(c2.len(), 3);
        let all = &c2[2];
        assert_eq!((all.suite.as_str(), all.traffic.as_str()), (POOLED, POOLED));
        assert_eq!(all.pairs, 4);
        assert!((all.ds_difference - (25.0 + 12.5) / 2.0).abs() < 1e-12);
        assert!((all.before.driving_score - (75.0 + 37.5) / 2.0).abs() < 1e-12);
        assert_eq!(all.after.agent, "mpc-new");
        assert_eq!(all.before.distinct_routes, 4);
        let mixed = vec![before[0].clone(), after[1].clone()];
        let e = compare(&mixed, &after, a, b).unwrap_err().to_string();
        assert!(
            e.starts_with("a: suite `hand`, regular traffic holds two agents"),
            "{e}"
        );
    }
}
