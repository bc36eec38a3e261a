"""``tarmac.data`` and the ``tarmac.torch`` datasets on datasets the CLI collects: the arrays
equal the files' (read with NumPy alone), the frames unpack to what the world dataset stores,
and bad datasets raise ``TarmacError`` naming the file."""

import json
import os
import pathlib
import subprocess

import numpy as np
import pytest
import torch

import tarmac
from tarmac.data import EgoDataset, WorldDataset
from tarmac.torch import EgoTransitions, WorldFrames

ROOT = pathlib.Path(__file__).resolve().parents[2]


def tarmac_cli(*args):
    binary = os.environ.get("TARMAC_BIN", str(ROOT / "target" / "debug" / "tarmac"))
    if not os.path.exists(binary):
        subprocess.run(["cargo", "build", "-p", "tarmac"], cwd=ROOT, check=True)
    subprocess.run([binary, *args], cwd=ROOT, check=True, capture_output=True)


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    tarmac_cli("collect", "ego", "--episodes", "6", "--max-steps", "40", "--out", str(root / "ego"))
    tarmac_cli("collect", "world", "--episodes", "3", "--steps", "120", "--towns", "Town01",
               "--size", "32", "--straight-keep", "0", "--out", str(root / "world"))
    return root


def test_the_ego_dataset_reads_as_its_files(datasets):
    ds = EgoDataset(datasets / "ego")
    assert ds.manifest["format"] == "tarmac.ego-dataset.v1" and len(ds.episodes) == 6
    for ep in ds.episodes:
        raw = np.load(datasets / "ego" / ep["file"])
        for key in ("states", "actions", "controls"):
            np.testing.assert_array_equal(ep[key], raw[key])
    assert {e["split"] for e in ds.episodes} == {"train", "val", "test"}
    s, a, s1 = ds.transitions("train")
    train = ds.split("train")
    assert len(s) == sum(len(e["states"]) - 1 for e in train)
    np.testing.assert_array_equal(s1[0], train[0]["states"][1])
    items = EgoTransitions(datasets / "ego", "train")
    assert len(items) == len(s)
    state, action, following = items[3]
    assert state.dtype == torch.float32 and action.shape == (2,)
    np.testing.assert_allclose(following.numpy(), s1[3].astype(np.float32))


def test_the_world_dataset_unpacks_to_its_frames(datasets):
    ds = WorldDataset(datasets / "world")
    c, h, w = ds.frame_shape
    assert (h, w) == (32, 32) and c == len(ds.channels)
    ep = ds.episodes[0]
    raw = np.load(datasets / "world" / ep["file"])
    np.testing.assert_array_equal(ep["frames"], raw["frames"])
    np.testing.assert_array_equal(ep["ego"], raw["ego"])
    frames = ds.frames(0)
    assert frames.shape == (ep["shape"][0], c, h, w) and set(np.unique(frames)) <= {0, 1}
    road = ds.channels.index("road")
    assert frames[:, road].any(), "the expert drives on roads"
    np.testing.assert_array_equal(
        np.unpackbits(raw["frames"][5], axis=-1, count=h * w).reshape(c, h, w), frames[5])
    items = WorldFrames(datasets / "world", None)
    assert len(items) == sum(e["shape"][0] for e in ds.episodes)
    item = items[5]
    np.testing.assert_array_equal(item["bev"].numpy(), frames[5].astype(np.float32))
    np.testing.assert_allclose(item["action"].numpy(), ep["actions"][5].astype(np.float32))


def test_bad_datasets_raise_tarmac_errors_naming_the_file(datasets, tmp_path):
    with pytest.raises(tarmac.TarmacError, match="manifest.json"):
        EgoDataset(tmp_path)
    broken = tmp_path / "ego"
    broken.mkdir()
    for f in (datasets / "ego").iterdir():
        (broken / f.name).write_bytes(f.read_bytes())
    (broken / "episode_0002.npz").write_bytes(b"not a zip archive")
    with pytest.raises(tarmac.TarmacError, match="episode_0002.npz"):
        EgoDataset(broken)
    manifest = json.loads((datasets / "world" / "manifest.json").read_text())
    manifest["channel_table"] = 99
    world = tmp_path / "world"
    world.mkdir()
    for f in (datasets / "world").iterdir():
        (world / f.name).write_bytes(f.read_bytes())
    (world / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(tarmac.TarmacError, match="channel table version 99"):
        WorldDataset(world)
    with pytest.raises(ValueError, match="split 'training'"):
        EgoDataset(datasets / "ego").split("training")
