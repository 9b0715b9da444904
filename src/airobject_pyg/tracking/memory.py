"""An object memory across videos: unit descriptors with metadata, cosine top-k queries, saved as one file.

Exact search by default (one matrix product); ``index="faiss"`` uses FAISS (`faiss-cpu`, the ``[tracking]``
extra) with an exact inner-product index (``IndexFlatIP`` on unit vectors: the same cosine), the form that scales
to large memories and that FAISS can swap for an approximate index. Entries are added, or updated in place as a
tracker follows an object further.

On disk a memory is one ``.npz`` file, written to a temporary file beside it and renamed into place
(`airobject_pyg.io.atomic_write`), so a reader finds the previous memory or the new one whole, whenever the writer
is stopped: ``descriptors`` (float32 ``[N, D]``) and ``record`` (JSON text: the format, the width ``dim``, the
``count``, the ``entries`` and ``built_with``, what the descriptors were computed with, e.g. the checkpoint's
SHA-1, which a query compares with its own). `ObjectMemory.load` checks that the two agree.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from airobject_pyg.io import atomic_write

INDEXES = ("exact", "faiss")
FORMAT = 2


class MemoryFileError(ValueError):
    """A memory file that cannot be read: the message names the file and the problem."""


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
        built_with: What the descriptors are computed with (JSON-able; saved with the memory): descriptors of
            another model are not comparable with them.
    """

    def __init__(self, dim: int, index: str = "exact", built_with: dict[str, Any] | None = None) -> None:
        if index not in INDEXES:
            raise ValueError(f"index must be one of {INDEXES}, got {index!r}")
        if index == "faiss":
            try:
                import faiss  # noqa: F401
            except ImportError as error:
                raise ImportError("index='faiss' needs faiss-cpu: pip install -e '.[tracking]'") from error
        self.dim, self.index = int(dim), index
        self.built_with = dict(built_with or {})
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
        ``k' = min(k, len(memory))``; cosine similarity.

        Raises:
            ValueError: ``k`` is not an integer >= 1, or the descriptors are not ``[Q, dim]``.
        """
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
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

    def save(self, path: str | os.PathLike) -> Path:
        """Write the memory as one file (atomically: the previous file stays whole until the new one replaces it)."""
        record = {
            "format": FORMAT,
            "dim": self.dim,
            "count": len(self),
            "built_with": self.built_with,
            "entries": self.entries,
        }
        text = np.array(json.dumps(record))
        return atomic_write(path, lambda f: np.savez(f, descriptors=self.descriptors, record=text))

    @classmethod
    def load(cls, path: str | os.PathLike, index: str = "exact") -> ObjectMemory:
        """Read a memory written by `save`.

        Raises:
            MemoryFileError: The file is missing, unreadable or not a memory, a folder of the earlier two-file
                layout (it records no checkpoint), or its record and descriptors disagree.
        """
        path = Path(path)
        if path.is_dir():
            old = " of the earlier layout (descriptors.npy + entries.json)" if (path / "entries.json").is_file() else ""
            raise MemoryFileError(
                f"memory {path} is a folder{old}; a memory is one file written by `memory command=build` and records "
                "the checkpoint it was built with: build it again"
            )
        if not path.is_file():
            raise MemoryFileError(f"memory {path} does not exist")
        with path.open("rb") as handle:
            if handle.read(4) != b"PK\x03\x04":
                raise MemoryFileError(f"memory {path} is not a memory file (not an .npz archive)")
        try:
            with np.load(path, allow_pickle=False) as npz:
                descriptors, record = npz["descriptors"], json.loads(str(npz["record"]))
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
            reason = f"{type(error).__name__}: {error}"
            raise MemoryFileError(f"memory {path}: cannot be read as a memory ({reason})") from None
        if record.get("format") != FORMAT or descriptors.shape != (record.get("count"), record.get("dim")):
            raise MemoryFileError(
                f"memory {path}: its record lists {record.get('count')} entries of dim {record.get('dim')} "
                f"(format {record.get('format')}, this version reads {FORMAT}), its descriptors are "
                f"{list(descriptors.shape)}"
            )
        memory = cls(record["dim"], index, record.get("built_with"))
        memory.descriptors = descriptors.astype(np.float32)
        memory.entries = list(record["entries"])
        return memory
