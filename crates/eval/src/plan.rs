//! Work planning: the global seeds of a run, the per-route episode seed derived from them, and
//! shards (a deterministic subset of the route × seed tasks for one process of an array job).

use std::fmt;
use std::str::FromStr;

use tarmac_sim::hash::Fnv1a;

use crate::error::EvalError;

/// The environment variable that may hold a whole shard, `I/N` (used when `--shard` is absent).
pub const ENV_SHARD: &str = "TARMAC_SHARD";
/// The environment variable that gives the shard count next to Kubernetes'
/// `JOB_COMPLETION_INDEX` (set it to the Job's `completions`).
pub const ENV_SHARD_COUNT: &str = "TARMAC_SHARD_COUNT";
/// Slurm's 0-based (or `--array`-based) task id of an array job.
pub const ENV_SLURM_ID: &str = "SLURM_ARRAY_TASK_ID";
/// Slurm's number of tasks in the array.
pub const ENV_SLURM_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
/// Slurm's smallest task id of the array (subtracted from the id, so `--array=1-8` works).
pub const ENV_SLURM_MIN: &str = "SLURM_ARRAY_TASK_MIN";
/// Kubernetes' index of a pod in an Indexed Job (0-based).
pub const ENV_K8S_INDEX: &str = "JOB_COMPLETION_INDEX";

/// The seed of one episode, derived from the run's global seed and the route's key
/// (`SUITE/ROUTE_ID`): `splitmix64(fnv1a64(seed as 8 little-endian bytes ‖ key as UTF-8))`.
///
/// It depends on nothing else — not on the shard, the thread count or the order of the work —
/// so a route gets the same traffic whichever process of an array job runs it, and every agent
/// meets the same traffic on the same route and seed. FNV-1a (the simulator's state hash) mixes
/// the bytes; the SplitMix64 finaliser spreads its weak low bits over the whole word.
pub fn episode_seed(global_seed: u64, route_key: &str) -> u64 {
    let mut h = Fnv1a::new();
    h.u64(global_seed);
    h.bytes(route_key.as_bytes());
    splitmix64(h.finish())
}

/// The SplitMix64 output function (Steele, Lea & Flood 2014).
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The most global seeds one run may have (as [`crate::MAX_RANDOM_ROUTES`] bounds the routes):
/// the run's task list is routes × seeds, built before anything starts.
pub const MAX_SEEDS: u64 = 10_000;

/// The global seeds of a run: `A..B` (half-open, as in Rust: `0..3` is 0, 1, 2), `A..=B`
/// (inclusive) or a single `S`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeedRange {
    /// First seed.
    pub start: u64,
    /// One past the last seed.
    pub end: u64,
}

impl SeedRange {
    /// The seeds in order.
    pub fn iter(&self) -> std::ops::Range<u64> {
        self.start..self.end
    }

    /// How many seeds.
    pub fn len(&self) -> u64 {
        self.end - self.start
    }

    /// Never true for a parsed range (empty ranges are rejected); here for completeness of `len`.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

impl Default for SeedRange {
    /// Seed 0 only.
    fn default() -> Self {
        SeedRange { start: 0, end: 1 }
    }
}

impl FromStr for SeedRange {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self, EvalError> {
        let bad = |what: &str| EvalError::BadSeeds {
            value: s.to_string(),
            what: what.to_string(),
        };
        let num = |t: &str| {
            t.trim()
                .parse::<u64>()
                .map_err(|_| bad(&format!("'{}' is not a non-negative integer", t.trim())))
        };
        let (start, end) = if let Some((a, b)) = s.split_once("..=") {
            let (a, b) = (num(a)?, num(b)?);
            (a, b.checked_add(1).ok_or_else(|| bad("end too large"))?)
        } else if let Some((a, b)) = s.split_once("..") {
            (num(a)?, num(b)?)
        } else {
            let a = num(s)?;
            (a, a.checked_add(1).ok_or_else(|| bad("seed too large"))?)
        };
        if end <= start {
            return Err(bad(
                "the range is empty (A..B runs A up to B-1; use A..=B to include B)",
            ));
        }
        if end - start > MAX_SEEDS {
            return Err(bad(&format!(
                "{} seeds; at most {MAX_SEEDS} are allowed in one run",
                end - start
            )));
        }
        Ok(SeedRange { start, end })
    }
}

impl fmt::Display for SeedRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}..{}", self.start, self.end)
    }
}

/// One shard of a run: task number `k` (in the run's fixed task order) belongs to shard
/// `k mod count`. Shard `0/1` is the whole run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0..count`.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Default for Shard {
    /// The whole run.
    fn default() -> Self {
        Shard { index: 0, count: 1 }
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// Whether task number `k` belongs to this shard.
    pub fn owns(&self, k: usize) -> bool {
        k % self.count == self.index
    }

    /// Parses `I/N` (`0 ≤ I < N`); `source_name` names the flag or variable in errors.
    pub fn parse(value: &str, source_name: &str) -> Result<Shard, EvalError> {
        let bad = |what: String| EvalError::BadShard {
            source_name: source_name.to_string(),
            value: value.to_string(),
            what,
        };
        let (i, n) = value
            .split_once('/')
            .ok_or_else(|| bad("expected I/N, e.g. 0/4".into()))?;
        let i = parse_count(i).ok_or_else(|| bad(format!("'{i}' is not a shard index")))?;
        let n = parse_count(n).ok_or_else(|| bad(format!("'{n}' is not a shard count")))?;
        Shard::new(i, n).map_err(bad)
    }

    /// A checked shard.
    fn new(index: usize, count: usize) -> Result<Shard, String> {
        if count == 0 {
            Err("the shard count must be at least 1".into())
        } else if index >= count {
            Err(format!(
                "the index must be below the count {count} (indices are 0-based)"
            ))
        } else {
            Ok(Shard { index, count })
        }
    }

    /// The shard of this process: `--shard` if given, else from the environment, else `0/1`.
    ///
    /// The environment is read through `env` (pass `|k| std::env::var(k).ok()`), in this order:
    /// 1. [`ENV_SHARD`] = `I/N`;
    /// 2. Slurm array jobs: [`ENV_SLURM_ID`] and [`ENV_SLURM_COUNT`]; the index is the task id
    ///    minus [`ENV_SLURM_MIN`] when that is set (so `--array=1-8` gives shards 0..8). The array
    ///    must be contiguous (no `:step`);
    /// 3. Kubernetes Indexed Jobs: [`ENV_K8S_INDEX`] with the count from [`ENV_SHARD_COUNT`]
    ///    (Kubernetes does not tell a pod the Job's `completions`).
    ///
    /// With `--shard` given, the environment is ignored. `--shard N` (a bare count) takes the
    /// index from the Slurm or Kubernetes variables and the count from the flag.
    pub fn resolve(
        flag: Option<&str>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Shard, EvalError> {
        if let Some(flag) = flag {
            if flag.contains('/') {
                return Shard::parse(flag, "--shard");
            }
            let count = parse_count(flag).ok_or_else(|| EvalError::BadShard {
                source_name: "--shard".into(),
                value: flag.into(),
                what: "expected I/N, or a bare count N with the index from the environment".into(),
            })?;
            let index = env_index(&env)?.ok_or_else(|| EvalError::BadShard {
                source_name: "--shard".into(),
                value: flag.into(),
                what: format!(
                    "a bare count needs the index from {ENV_SLURM_ID} or {ENV_K8S_INDEX}, and neither is set"
                ),
            })?;
            return Shard::new(index.1, count).map_err(|what| EvalError::BadShard {
                source_name: index.0.into(),
                value: index.1.to_string(),
                what,
            });
        }
        if let Some(v) = env(ENV_SHARD) {
            return Shard::parse(&v, ENV_SHARD);
        }
        if let Some(id) = env(ENV_SLURM_ID) {
            let count = env(ENV_SLURM_COUNT).ok_or_else(|| EvalError::BadShard {
                source_name: ENV_SLURM_ID.into(),
                value: id.clone(),
                what: format!("{ENV_SLURM_COUNT} is not set (is this an array job?)"),
            })?;
            let n = parse_count(&count).ok_or_else(|| EvalError::BadShard {
                source_name: ENV_SLURM_COUNT.into(),
                value: count.clone(),
                what: "not a count".into(),
            })?;
            let (_, i) = env_index(&env)?.unwrap_or((ENV_SLURM_ID, 0));
            return Shard::new(i, n).map_err(|what| EvalError::BadShard {
                source_name: ENV_SLURM_ID.into(),
                value: id,
                what,
            });
        }
        if let Some(idx) = env(ENV_K8S_INDEX) {
            let count = env(ENV_SHARD_COUNT).ok_or_else(|| EvalError::BadShard {
                source_name: ENV_K8S_INDEX.into(),
                value: idx.clone(),
                what: format!(
                    "set {ENV_SHARD_COUNT} to the Job's completions, or pass --shard N or --shard I/N"
                ),
            })?;
            let n = parse_count(&count).ok_or_else(|| EvalError::BadShard {
                source_name: ENV_SHARD_COUNT.into(),
                value: count.clone(),
                what: "not a count".into(),
            })?;
            let (_, i) = env_index(&env)?.unwrap_or((ENV_K8S_INDEX, 0));
            return Shard::new(i, n).map_err(|what| EvalError::BadShard {
                source_name: ENV_K8S_INDEX.into(),
                value: idx,
                what,
            });
        }
        Ok(Shard::default())
    }
}

/// The 0-based array index from Slurm (id − min) or Kubernetes, with the variable it came from.
fn env_index(
    env: &impl Fn(&str) -> Option<String>,
) -> Result<Option<(&'static str, usize)>, EvalError> {
    let read = |name: &'static str| -> Result<Option<usize>, EvalError> {
        match env(name) {
            None => Ok(None),
            Some(v) => parse_count(&v).map(Some).ok_or(EvalError::BadShard {
                source_name: name.into(),
                value: v,
                what: "not a non-negative integer".into(),
            }),
        }
    };
    if let Some(id) = read(ENV_SLURM_ID)? {
        let min = read(ENV_SLURM_MIN)?.unwrap_or(0);
        let index = id.checked_sub(min).ok_or_else(|| EvalError::BadShard {
            source_name: ENV_SLURM_ID.into(),
            value: id.to_string(),
            what: format!("below {ENV_SLURM_MIN} = {min}"),
        })?;
        return Ok(Some((ENV_SLURM_ID, index)));
    }
    Ok(read(ENV_K8S_INDEX)?.map(|i| (ENV_K8S_INDEX, i)))
}

fn parse_count(s: &str) -> Option<usize> {
    s.trim().parse::<usize>().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| map.get(k).cloned()
    }

    #[test]
    fn seeds_parse_as_rust_ranges() {
        let r: SeedRange = "0..3".parse().unwrap();
        assert_eq!(r.iter().collect::<Vec<_>>(), vec![0, 1, 2]);
        let r: SeedRange = "2..=4".parse().unwrap();
        assert_eq!(r.iter().collect::<Vec<_>>(), vec![2, 3, 4]);
        let r: SeedRange = "7".parse().unwrap();
        assert_eq!((r.start, r.end, r.len()), (7, 8, 1));
        for bad in ["3..3", "5..2", "a..b", "-1..2", ""] {
            let e = bad.parse::<SeedRange>().unwrap_err().to_string();
            assert!(e.starts_with("bad --seeds"), "{bad}: {e}");
        }
    }

    #[test]
    fn episode_seeds_depend_on_seed_and_route_only() {
        let a = episode_seed(0, "lb1-devtest/0");
        assert_eq!(a, episode_seed(0, "lb1-devtest/0"));
        assert_ne!(a, episode_seed(1, "lb1-devtest/0"));
        assert_ne!(a, episode_seed(0, "lb1-devtest/1"));
        // Pinned so that published results stay reproducible: changing the derivation changes
        // every episode.
        let mut h = Fnv1a::new();
        h.u64(0);
        h.bytes(b"lb1-devtest/0");
        assert_eq!(a, splitmix64(h.finish()));
        assert_eq!(splitmix64(0), 0xe220_a839_7b1d_cdaf);
    }

    #[test]
    fn shards_partition_the_tasks() {
        let shards: Vec<Shard> = (0..3).map(|i| Shard { index: i, count: 3 }).collect();
        for k in 0..100 {
            assert_eq!(shards.iter().filter(|s| s.owns(k)).count(), 1);
        }
        assert!(Shard::default().owns(17));
    }

    #[test]
    fn shard_flags_and_environments() {
        let none = env(&[]);
        assert_eq!(Shard::resolve(None, &none).unwrap(), Shard::default());
        assert_eq!(
            Shard::resolve(Some("1/4"), &none).unwrap(),
            Shard { index: 1, count: 4 }
        );
        let slurm = env(&[
            (ENV_SLURM_ID, "3"),
            (ENV_SLURM_COUNT, "4"),
            (ENV_SLURM_MIN, "1"),
        ]);
        assert_eq!(
            Shard::resolve(None, &slurm).unwrap(),
            Shard { index: 2, count: 4 }
        );
        // The flag wins over the environment.
        assert_eq!(
            Shard::resolve(Some("0/2"), &slurm).unwrap(),
            Shard { index: 0, count: 2 }
        );
        let k8s = env(&[(ENV_K8S_INDEX, "5"), (ENV_SHARD_COUNT, "8")]);
        assert_eq!(
            Shard::resolve(None, &k8s).unwrap(),
            Shard { index: 5, count: 8 }
        );
        let k8s_bare = env(&[(ENV_K8S_INDEX, "5")]);
        assert_eq!(
            Shard::resolve(Some("6"), &k8s_bare).unwrap(),
            Shard { index: 5, count: 6 }
        );
        let e = Shard::resolve(None, &k8s_bare).unwrap_err().to_string();
        assert!(e.contains(ENV_SHARD_COUNT), "{e}");
        let whole = env(&[(ENV_SHARD, "2/3"), (ENV_SLURM_ID, "0")]);
        assert_eq!(
            Shard::resolve(None, &whole).unwrap(),
            Shard { index: 2, count: 3 }
        );
    }

    #[test]
    fn bad_shards_name_their_source() {
        let none = env(&[]);
        for (flag, needle) in [
            ("2/2", "below the count"),
            ("0/0", "at least 1"),
            ("x/2", "not a shard index"),
            ("1-2", "expected I/N"),
            ("4", "neither is set"),
        ] {
            let e = Shard::resolve(Some(flag), &none).unwrap_err().to_string();
            assert!(e.starts_with("bad shard --shard"), "{flag}: {e}");
            assert!(e.contains(needle), "{flag}: {e}");
        }
        let e = Shard::resolve(None, env(&[(ENV_SLURM_ID, "9"), (ENV_SLURM_COUNT, "4")]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(ENV_SLURM_ID) && e.contains("below the count"),
            "{e}"
        );
        let e = Shard::resolve(None, env(&[(ENV_SLURM_ID, "0")]))
            .unwrap_err()
            .to_string();
        assert!(e.contains(ENV_SLURM_COUNT), "{e}");
    }

    #[test]
    fn seed_ranges_past_the_limit_are_refused() {
        assert_eq!("0..10000".parse::<SeedRange>().unwrap().len(), MAX_SEEDS);
        let e = "0..100000000".parse::<SeedRange>().unwrap_err().to_string();
        assert!(e.contains("at most 10000"), "{e}");
        assert!("5..=10004".parse::<SeedRange>().is_ok());
        assert!("5..=10005".parse::<SeedRange>().is_err());
    }
}
