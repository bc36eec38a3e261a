"""``tarmac.data``: the datasets ``tarmac collect`` writes, as NumPy arrays.

Both readers go through the Rust readers ``tarmac train`` uses, so a dataset is validated the
same way (format tag, channel-table version, shapes, finite values, the manifest's counts) and a
bad one raises ``tarmac.TarmacError`` naming the file and the array.

- :class:`EgoDataset` (``tarmac collect ego``): per episode ``states [N, 4]`` (``x, y, yaw, v``
  before each step), ``actions [N, 2]``, ``controls [N, 3]``; transition ``t`` is
  ``(states[t], actions[t]) -> states[t + 1]``.
- :class:`WorldDataset` (``tarmac collect world``): per episode the BEV frames (kept bit-packed
  in memory, unpacked on request), ``ego``, the expert's ``actions``, ``light``, ``turning``,
  ``radar`` and, when recorded, the planners' ``target``.

Splits are the manifest's (``train``, ``val``, ``test``, by episode or drive). PyTorch datasets
over them are in ``tarmac.torch``.
"""

from __future__ import annotations

import os

import numpy as np

from tarmac import _native

SPLITS = ("train", "val", "test")


def _check_split(split: str | None) -> None:
    if split is not None and split not in SPLITS:
        raise ValueError(f"split {split!r}: expected one of {', '.join(SPLITS)} or None")


class EgoDataset:
    """An ego dataset directory (module docs): ``manifest`` (dict) and ``episodes`` (list of
    dicts of arrays, each with its ``file``, ``split``, ``seed`` and ``town``)."""

    def __init__(self, path: str | os.PathLike):
        raw = _native.read_ego_dataset(os.fspath(path))
        self.path = os.fspath(path)
        self.manifest: dict = raw["manifest"]
        self.episodes: list[dict] = raw["episodes"]

    def split(self, split: str | None) -> list[dict]:
        """The episodes of ``split`` (all for ``None``)."""
        _check_split(split)
        return [e for e in self.episodes if split is None or e["split"] == split]

    def transitions(self, split: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every transition of ``split``: ``(states [M, 4], actions [M, 2], next_states [M, 4])``."""
        eps = [e for e in self.split(split) if len(e["states"]) > 1]
        if not eps:
            empty = np.zeros((0, 4)), np.zeros((0, 2)), np.zeros((0, 4))
            return empty
        states = np.concatenate([e["states"][:-1] for e in eps])
        actions = np.concatenate([e["actions"][:-1] for e in eps])
        following = np.concatenate([e["states"][1:] for e in eps])
        return states, actions, following


class WorldDataset:
    """A world dataset directory (module docs): ``manifest`` (dict), ``episodes`` (list of dicts
    of arrays, frames bit-packed), ``channels`` (the frames' channel names) and ``frame_shape``
    ``(C, H, W)``."""

    def __init__(self, path: str | os.PathLike):
        raw = _native.read_world_dataset(os.fspath(path))
        self.path = os.fspath(path)
        self.manifest: dict = raw["manifest"]
        self.episodes: list[dict] = raw["episodes"]
        frame = self.manifest["frame"]
        self.channels: list[str] = list(frame["channels"])
        self.frame_shape = (len(self.channels), int(frame["height"]), int(frame["width"]))
        self.meters_per_pixel = float(frame["meters_per_pixel"])

    def split(self, split: str | None) -> list[int]:
        """The indices of the episodes of ``split`` (all for ``None``)."""
        _check_split(split)
        return [i for i, e in enumerate(self.episodes) if split is None or e["split"] == split]

    def frames(self, episode: int, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Frames ``start:stop`` of episode ``episode`` unpacked, ``uint8 [n, C, H, W]`` (0/1)."""
        ep = self.episodes[episode]
        c, h, w = self.frame_shape
        packed = ep["frames"][start:stop]
        bits = np.unpackbits(packed, axis=-1, count=h * w)
        return bits.reshape(len(packed), c, h, w)
