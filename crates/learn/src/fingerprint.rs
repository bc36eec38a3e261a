//! Test support: a fingerprint of a training run's output directory that two equal runs share bit
//! for bit, so that tests can compare an interrupted and resumed run with an uninterrupted one,
//! and a change to the trainers can be checked against the fingerprints of the code before it.
//!
//! Safetensors files are fingerprinted by their tensors (names sorted, dtype, shape, data) and
//! metadata, because the order of their JSON header varies between equal writes; JSON files by
//! their parsed value without the wall-time figures and without the checksums of safetensors
//! bytes (for the same reason), and with the run's directory in paths replaced by `<run>` and
//! the directory holding it (and its data) by `<dir>`.
//! Optimiser state (`.bpk`) and figures (`.png`) are left out.

use std::path::Path;

use crate::train::fnv1a;

/// JSON keys whose values differ between equal runs.
const VARYING: &[&str] = &[
    "windows_per_s",
    "samples_per_s",
    "seconds",
    "model_fnv1a",
    "optim_fnv1a",
    "best_fnv1a",
    "weights_fnv1a",
    "world_model_fnv1a",
];

/// The fingerprint of every safetensors and JSON file under `dir`: `(relative path, hash)`,
/// sorted by path.
pub(crate) fn run_fingerprint(dir: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

fn walk(root: &Path, dir: &Path, out: &mut Vec<(String, String)>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            walk(root, &path, out);
            continue;
        }
        let rel = path
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let bytes = std::fs::read(&path).unwrap();
        let hash = match path.extension().and_then(|e| e.to_str()) {
            Some("safetensors") => tensors_hash(&bytes),
            Some("json") => json_hash(&bytes, root),
            _ => continue,
        };
        out.push((rel, hash));
    }
}

fn tensors_hash(bytes: &[u8]) -> String {
    let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).unwrap();
    let st = safetensors::SafeTensors::deserialize(bytes).unwrap();
    let mut canon: Vec<u8> = Vec::new();
    let mut extra: Vec<_> = meta.metadata().iter().flatten().collect();
    extra.sort();
    canon.extend(format!("{extra:?}").bytes());
    let mut tensors = st.tensors();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, view) in tensors {
        canon.extend(format!("{name}:{:?}:{:?};", view.dtype(), view.shape()).bytes());
        canon.extend_from_slice(view.data());
    }
    fnv1a(&canon)
}

fn json_hash(bytes: &[u8], root: &Path) -> String {
    let mut value: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    let run = root.to_string_lossy();
    let dir = root.parent().unwrap().to_string_lossy();
    strip(&mut value, &[(&run, "<run>"), (&dir, "<dir>")]);
    fnv1a(value.to_string().as_bytes())
}

fn strip(value: &mut serde_json::Value, paths: &[(&str, &str); 2]) {
    match value {
        serde_json::Value::Object(map) => {
            map.retain(|k, _| !VARYING.contains(&k.as_str()));
            map.values_mut().for_each(|v| strip(v, paths));
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(|v| strip(v, paths)),
        serde_json::Value::String(text) => {
            for (path, name) in paths {
                *text = text.replace(path, name);
            }
        }
        _ => {}
    }
}

/// Asserts that the runs in `a` and `b` have equal fingerprints, and prints `a`'s under `tag`
/// (the record to compare a change of the trainers against).
pub(crate) fn assert_same_run(tag: &str, a: &Path, b: &Path) {
    let (fa, fb) = (run_fingerprint(a), run_fingerprint(b));
    for (file, hash) in &fa {
        eprintln!("fingerprint {tag} {file} {hash}");
    }
    assert_eq!(fa, fb, "{tag}: {} and {} differ", a.display(), b.display());
}
