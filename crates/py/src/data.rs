//! The datasets of `tarmac collect` from Python: the ego dataset (`collect ego`) and the world
//! dataset (`collect world`) read and validated by the learning crate's own readers (so a bad
//! file gets the same error, naming the file and the array, as `tarmac train` gives), returned as
//! the manifest and one dict of numpy arrays per episode.

use std::path::PathBuf;

use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use tarmac_learn::data::{Dataset, Split};
use tarmac_learn::world::data::WorldDataset;

use crate::env::json_to_py;
use crate::tarmac_err;

/// `{"manifest": manifest, "episodes": episodes}`, the readers' answer.
fn dataset_dict<'py>(
    py: Python<'py>,
    manifest: &impl serde::Serialize,
    episodes: Bound<'py, PyList>,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let manifest = serde_json::to_value(manifest).map_err(tarmac_err)?;
    out.set_item("manifest", json_to_py(py, &manifest)?)?;
    out.set_item("episodes", episodes)?;
    Ok(out)
}

/// An episode's manifest entry into its dict.
fn entry_items(
    d: &Bound<'_, PyDict>,
    file: &str,
    split: Split,
    seed: u64,
    town: &str,
) -> PyResult<()> {
    d.set_item("file", file)?;
    d.set_item("split", split.name())?;
    d.set_item("seed", seed)?;
    d.set_item("town", town)
}

/// The ego dataset in `dir`: `{"manifest": dict, "episodes": [dict]}`, each episode with
/// `states [N, 4]`, `actions [N, 2]`, `controls [N, 3]` (float64), `collided`, and its manifest
/// entry's `file`, `split`, `seed` and `town`.
#[pyfunction]
pub fn read_ego_dataset(py: Python<'_>, dir: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    crate::guard(|| {
        let ds = py.detach(|| Dataset::load(&dir)).map_err(tarmac_err)?;
        let episodes = PyList::empty(py);
        for (entry, ep) in ds.manifest.episodes.iter().zip(ds.episodes) {
            let d = PyDict::new(py);
            d.set_item("states", ep.states.into_pyarray(py))?;
            d.set_item("actions", ep.actions.into_pyarray(py))?;
            d.set_item("controls", ep.controls.into_pyarray(py))?;
            d.set_item("collided", ep.collided)?;
            entry_items(&d, &entry.file, entry.split, entry.seed, &entry.town)?;
            episodes.append(d)?;
        }
        dataset_dict(py, &ds.manifest, episodes)
    })
}

/// The world dataset in `dir`: `{"manifest": dict, "episodes": [dict]}`, each episode with
/// `frames` (bit-packed `uint8 [N, C, ⌈H·W/8⌉]`, the file's layout), `shape` `(N, C, H, W)`,
/// `ego [N, 4]`, `actions [N, 2]` (float64), `light`, `turning` (`uint8 [N]`), `radar`
/// (`float32 [N, 8]`), `target` (`float64 [N, 4]` or `None`), and its manifest entry's `file`,
/// `split`, `seed` and `town`.
#[pyfunction]
pub fn read_world_dataset(py: Python<'_>, dir: PathBuf) -> PyResult<Bound<'_, PyDict>> {
    crate::guard(|| {
        let ds = py.detach(|| WorldDataset::load(&dir)).map_err(tarmac_err)?;
        let episodes = PyList::empty(py);
        for (entry, ep) in ds.manifest.episodes.iter().zip(&ds.episodes) {
            let d = PyDict::new(py);
            d.set_item("frames", ep.packed_frames().clone().into_pyarray(py))?;
            d.set_item("shape", ep.shape.to_vec())?;
            d.set_item("ego", ep.ego.clone().into_pyarray(py))?;
            d.set_item("actions", ep.actions.clone().into_pyarray(py))?;
            d.set_item("light", ep.light.clone().into_pyarray(py))?;
            let turning: Vec<u8> = ep.turning.iter().map(|&t| u8::from(t)).collect();
            d.set_item("turning", turning.into_pyarray(py))?;
            d.set_item("radar", ep.radar.clone().into_pyarray(py))?;
            match &ep.target {
                Some(t) => d.set_item("target", t.clone().into_pyarray(py))?,
                None => d.set_item("target", py.None())?,
            }
            entry_items(&d, &entry.file, entry.split, entry.seed, &entry.town)?;
            episodes.append(d)?;
        }
        dataset_dict(py, &ds.manifest, episodes)
    })
}
