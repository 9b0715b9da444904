"""An object memory across videos: unit descriptors with metadata, cosine top-k queries, saved to a folder.

Exact search by default (one matrix product); ``index="faiss"`` uses FAISS (`faiss-cpu`, the ``[tracking]``
extra) with an exact inner-product index (``IndexFlatIP`` on unit vectors: the same cosine), the form that scales
to large memories and that FAISS can swap for an approximate index. Entries are added, or updated in place as a
tracker follows an object further.

On disk: ``<dir>/descriptors.npy`` (float32 ``[N, D]``) and ``<dir>/entries.json`` (the metadata, the
dimension), each written atomically; `ObjectMemory.load` checks that they agree.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from airobject_pyg.io import atomic_write

INDEXES = ("exact", "faiss")
FORMAT = 1


class MemoryFolderError(ValueError):
    """A memory folder that cannot be read: the message names the file and the problem."""


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float32)
    if x.ndim == 1:
        x = x[None]
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(norm, 1e-12)


class ObjectMemory:
    """Known objects' descriptors and metadata (video, identity, frames, first and last seen, ...).

    Args:
        dim: Descriptor width.
        index: ``"exact"`` (numpy matrix product) or ``"faiss"`` (FAISS exact inner-product index).
    """

    def __init__(self, dim: int, index: str = "exact") -> None:
        if index not in INDEXES:
            raise ValueError(f"index must be one of {INDEXES}, got {index!r}")
        if index == "faiss":
            try:
                import faiss  # noqa: F401
            except ImportError as error:
                raise ImportError("index='faiss' needs faiss-cpu: pip install -e '.[tracking]'") from error
        self.dim, self.index = int(dim), index
        self.descriptors = np.zeros((0, self.dim), np.float32)
        self.entries: list[dict[str, Any]] = []
        self._faiss = None

    def __len__(self) -> int:
        return len(self.entries)

    def add(self, descriptors: np.ndarray, entries: list[dict[str, Any]]) -> list[int]:
        """Add objects; returns their keys (row numbers)."""
        rows = _unit(descriptors)
        if rows.shape[1] != self.dim or len(rows) != len(entries):
            raise ValueError(
                f"add: {len(entries)} entries need [{len(entries)}, {self.dim}] descriptors, got {rows.shape}"
            )
        start = len(self.entries)
        self.descriptors = np.concatenate([self.descriptors, rows])
        self.entries.extend(dict(e) for e in entries)
        self._faiss = None
        return list(range(start, start + len(entries)))

    def update(self, key: int, descriptor: np.ndarray, **metadata: Any) -> None:
        """Replace an object's descriptor (and update its metadata) as it is seen again."""
        if not 0 <= key < len(self):
            raise KeyError(f"no memory entry {key} (the memory holds {len(self)})")
        self.descriptors[key] = _unit(descriptor)[0]
        self.entries[key].update(metadata)
        self._faiss = None

    def query(self, descriptors: np.ndarray, k: int = 5) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` most similar entries of each query: ``(scores [Q, k'], keys [Q, k'])``, best first, with
        ``k' = min(k, len(memory))``; cosine similarity."""
        queries = _unit(descriptors)
        if queries.shape[1] != self.dim:
            raise ValueError(f"query descriptors must be [Q, {self.dim}], got {queries.shape}")
        k = min(int(k), len(self))
        if k == 0:
            return np.zeros((len(queries), 0), np.float32), np.zeros((len(queries), 0), np.int64)
        if self.index == "faiss":
            import faiss

            if self._faiss is None:
                self._faiss = faiss.IndexFlatIP(self.dim)
                self._faiss.add(self.descriptors)
            scores, keys = self._faiss.search(queries, k)
            return scores, keys.astype(np.int64)
        scores = queries @ self.descriptors.T
        keys = np.argsort(-scores, axis=1, kind="stable")[:, :k]
        return np.take_along_axis(scores, keys, axis=1), keys

    def save(self, folder: str | os.PathLike) -> Path:
        """Write the memory into ``folder`` (atomically, file by file)."""
        folder = Path(folder)
        atomic_write(folder / "descriptors.npy", lambda f: np.save(f, self.descriptors))
        record = {"format": FORMAT, "dim": self.dim, "count": len(self), "entries": self.entries}
        text = json.dumps(record, indent=1) + "\n"
        atomic_write(folder / "entries.json", lambda f: f.write(text.encode()))
        return folder

    @classmethod
    def load(cls, folder: str | os.PathLike, index: str = "exact") -> ObjectMemory:
        """Read a memory written by `save`.

        Raises:
            MemoryFolderError: A file is missing or unreadable, or the two disagree.
        """
        folder = Path(folder)
        try:
            record = json.loads((folder / "entries.json").read_text())
            descriptors = np.load(folder / "descriptors.npy", allow_pickle=False)
        except (OSError, ValueError) as error:
            raise MemoryFolderError(f"memory {folder}: cannot be read ({type(error).__name__}: {error})") from error
        if record.get("format") != FORMAT or descriptors.shape != (record.get("count"), record.get("dim")):
            raise MemoryFolderError(
                f"memory {folder}: entries.json lists {record.get('count')} entries of dim {record.get('dim')} "
                f"(format {record.get('format')}), descriptors.npy holds {list(descriptors.shape)}"
            )
        memory = cls(record["dim"], index)
        memory.descriptors = descriptors.astype(np.float32)
        memory.entries = list(record["entries"])
        return memory
