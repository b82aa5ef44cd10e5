"""The aggregated dataset: samples with provenance, kept as a directory of immutable HDF5 segments.

``dataset/part-000000.h5``, ``part-000001.h5``, ...: each append writes one new segment under a
temporary name, fsyncs it, renames it into place and fsyncs the directory, so an append costs the
same at any dataset size and a crash leaves only whole segments. Each append records the SHA-256
of its rows and the store's chained checksum up to it (``h_k = sha256(h_{k-1} || append sha)``),
so state.json pins a prefix of the dataset in O(1). Opening a store checks each segment's structure
(its format mark, its rows in every column, its appends adding up, its chain following the segment
before it), which reads no rows; every chunk carries a Fletcher-32 checksum, so a damaged byte is
refused when it is read, before it is used (the old single file has none: it is hashed on
opening). The full check, every append's rows hashed again (``check="contents"``, or
``check_contents``), is ``dadagger verify``'s, and a resume's for each segment written after its
``state.json``. Small appends (one per iteration of a long run) are
compacted: once the last ``_MERGE_COUNT`` segments are each under ``_SMALL_BYTES``, they are
rewritten as one file named after the first of them, which keeps each append's row count and
SHA-256, so checksums and prefixes are the same as before; the files it replaced are removed after
it is in place (a crash in between leaves them, covered by the compacted file's numbers, and they
are ignored). The number of files, which every read walks, stays bounded by the dataset's bytes.

Columns are read from disk on demand (``store.columns[name].take(rows)``), so a dataset larger
than memory can be fitted. A run of older versions holds one ``dataset.h5``: it is
read as a first, legacy segment (its checksum as before), so such runs resume as they are.

Columns: ``obs``, ``action`` (expert labels), ``iteration`` (0 = initial data), ``score``
(disagreement, NaN where not scored), ``source`` (0 initial expert episodes, 1 queried), and
``expert_input`` for experts that label from a privileged record.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Self, TypeVar

import h5py
import numpy as np

from dadagger.errors import UserError
from dadagger.storage.atomic import fsync, replacing

SOURCES = {"initial": 0, "queried": 1}
FORMAT = "dadagger-segment-1"
EMPTY_SHA256 = hashlib.sha256().hexdigest()  # the checksum of an empty store, before and now
_PART = re.compile(r"part-(\d+)\.h5")
_CHUNK_BYTES = 32 << 10  # about one 96x96x3 frame per HDF5 chunk: a random minibatch reads little
_READ_BYTES = 64 << 20  # rows hashed at a time, so opening a large store needs little memory
_SMALL_BYTES = 8 << 20  # segments under this are compacted ...
_MERGE_COUNT = 16  # ... once this many of them end the store
_T = TypeVar("_T")


@dataclass(frozen=True)
class Part:
    """One append held in a segment: its rows end at ``end`` (of the store), ``sha256`` of its
    rows, ``chain`` the store's checksum up to and including it."""

    end: int
    sha256: str
    chain: str


@dataclass(frozen=True)
class Segment:
    """One file of a store, ``part-{number}.h5``: rows ``start .. start + rows - 1``, the appends
    it holds (one, or several after compaction), and ``chain``, the store's checksum up to and
    including it. A compacted segment takes the numbers of the appends it holds."""

    path: Path
    number: int
    start: int
    rows: int
    parts: tuple[Part, ...]
    legacy: bool
    schema: dict[str, tuple[np.dtype, tuple[int, ...]]]

    @property
    def chain(self) -> str:
        return self.parts[-1].chain

    @property
    def nbytes(self) -> int:
        return sum(self.rows * math.prod(shape) * dt.itemsize for dt, shape in self.schema.values())


class DatasetStore:
    """The dataset of one run; ``append`` returns once the new rows are durable on disk.

    ``path`` is the segment directory (``RUN/dataset``); a path ending in ``.h5`` (the old
    single file, ``RUN/dataset.h5``) names the same store, and that file, where present, is
    its first segment.

    Examples:
        >>> import tempfile
        >>> store = DatasetStore(Path(tempfile.mkdtemp()) / "dataset")
        >>> store.append(obs=np.zeros((3, 2), np.float32), iteration=np.array([0, 1, 1]))
        >>> len(store), store.rows_of_iteration(1)["iteration"].tolist()
        (3, [1, 1])
    """

    def __init__(self, path: str | Path, *, check: str = "structure") -> None:
        if check not in ("structure", "contents"):
            raise ValueError(f"check must be 'structure' or 'contents', got {check!r}")
        self.path, self.legacy_path = _paths(path)
        self.segments, self._stale = _open_segments(
            self.path, self.legacy_path, contents=check == "contents"
        )

    def check_contents(self, newer_than: float | None = None) -> None:
        """Hash every append's rows again against its recorded SHA-256 (the segments modified at
        or after ``newer_than``, a ``st_mtime``, where given); a mismatch is a UserError."""
        for seg in self.segments:
            if newer_than is None or seg.path.stat().st_mtime >= newer_than:
                _read_verified(seg.path, _check_rows if not seg.legacy else _check_legacy_rows)

    @staticmethod
    def exists(path: str | Path) -> bool:
        """Whether a store (either layout) is at ``path``."""
        directory, legacy = _paths(path)
        return legacy.exists() or (directory.is_dir() and any(directory.glob("part-*.h5")))

    def __len__(self) -> int:
        return self.segments[-1].start + self.segments[-1].rows if self.segments else 0

    @property
    def columns(self) -> dict[str, Column]:
        """Lazy readers of the columns, by name (nothing is read until asked)."""
        return (
            {name: Column(self.segments, name) for name in self.segments[0].schema}
            if self.segments
            else {}
        )

    def __getitem__(self, name: str) -> np.ndarray:
        """A whole column in memory (small columns; ``columns[name]`` reads part of a large one)."""
        with self.columns[name] as column:
            return column.take(np.arange(len(self)))

    def rows_of_iteration(self, i: int) -> dict[str, np.ndarray] | None:
        """Every column's rows of iteration ``i``; None where it has none."""
        if not self.segments:
            return None
        rows = np.flatnonzero(self["iteration"] == i)
        if not len(rows):
            return None
        out = {}
        for name, column in self.columns.items():
            with column:
                out[name] = column.take(rows)
        return out

    def checksum(self) -> str:
        """The chained checksum of all rows, as state.json records it (O(1))."""
        return self.segments[-1].chain if self.segments else EMPTY_SHA256

    def verify_prefix(self, rows: int, sha256: str) -> bool:
        """Whether the first ``rows`` rows are those whose ``checksum()`` was ``sha256``: a
        segment boundary's chain, or (old runs) a hash of the first rows of the legacy file."""
        if rows == 0 and sha256 == EMPTY_SHA256:
            return True
        for seg in self.segments:
            for part in seg.parts:
                if part.end == rows:
                    return part.chain == sha256
                if part.end > rows:  # only an old run commits part of a segment
                    return seg.legacy and sha256 == _read_verified(
                        seg.path, lambda f: _content_sha256(f, 0, rows)
                    )
        return False

    def append(self, **batch: np.ndarray) -> None:
        """Write ``batch`` (columns of one length) as a new segment; returns once it is durable."""
        n = len(batch["obs"])
        if any(len(v) != n for v in batch.values()):
            raise ValueError("all columns of a batch need the same length")
        schema = self.segments[0].schema if self.segments else None
        if schema and set(batch) != set(schema):
            raise ValueError(
                f"batch columns {sorted(batch)} differ from the store's {sorted(schema)}"
            )
        batch = {k: np.ascontiguousarray(v) for k, v in batch.items()}
        for name, arr in batch.items():
            if schema and arr.shape[1:] != schema[name][1]:
                raise ValueError(
                    f"column {name}: rows of shape {arr.shape[1:]}, "
                    f"the store's are {schema[name][1]}"
                )
        if n == 0:
            return
        sha = content_sha256(batch)
        part = Part(len(self) + n, sha, _chain(self.checksum(), sha))
        last = self.segments[-1] if self.segments else None
        number = last.number + len(last.parts) if last else 0  # a legacy file is segment 0
        path = self.path / f"part-{number:06d}.h5"
        if not self.path.is_dir():
            self.path.mkdir(parents=True, exist_ok=True)
            fsync(self.path.parent)
        _write_segment(path, batch, (part,), len(self))
        schema = {k: (v.dtype, v.shape[1:]) for k, v in batch.items()}
        self.segments.append(Segment(path, number, len(self), n, (part,), False, schema))
        self._compact()

    def _compact(self) -> None:
        """Rewrite the last ``_MERGE_COUNT`` segments as one, where each is small (see above)."""
        for stale in self._stale:  # torn writes, and files a crashed compaction had not removed
            stale.unlink(missing_ok=True)
        self._stale = []
        tail = self.segments[-_MERGE_COUNT:]
        if len(tail) < _MERGE_COUNT or any(
            s.legacy or s.nbytes >= _SMALL_BYTES or s.schema != tail[0].schema for s in tail
        ):
            return
        batch = {}
        for name in tail[0].schema:
            with Column(tail, name) as column:
                batch[name] = column.take(np.arange(tail[0].start, tail[-1].start + tail[-1].rows))
        parts = tuple(p for s in tail for p in s.parts)
        _write_segment(tail[0].path, batch, parts, tail[0].start, crash="compact")
        merged = Segment(
            tail[0].path,
            tail[0].number,
            tail[0].start,
            len(batch["obs"]),
            parts,
            False,
            tail[0].schema,
        )
        self.segments[-_MERGE_COUNT:] = [merged]
        for s in tail[1:]:
            s.path.unlink()
        fsync(self.path)


class Column:
    """One column of a store, read from its segments on demand; a context manager that closes
    the files it opened. ``take(rows)`` returns those rows, in the order given.

    Its dtype is that of all segments together (``np.concatenate``'s promotion), as if the
    store were one array."""

    def __init__(self, segments: list[Segment], name: str) -> None:
        self.name, self.segments = name, list(segments)  # the store as it is now
        self.dtype = np.result_type(*(s.schema[name][0] for s in segments))
        self.row_shape = segments[0].schema[name][1]
        self._starts = np.array([s.start for s in segments], np.int64)
        self._files: dict[int, h5py.File] = {}

    def __len__(self) -> int:
        return self.segments[-1].start + self.segments[-1].rows

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self), *self.row_shape)

    @property
    def nbytes(self) -> int:
        return len(self) * math.prod(self.row_shape) * self.dtype.itemsize

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The rows ``rows`` (any order, repeats allowed) as one array
        ``(len(rows), *row_shape)``."""
        rows = np.asarray(rows, np.int64)
        out = np.empty((len(rows), *self.row_shape), self.dtype)
        if not len(rows):
            return out
        if rows.min() < 0 or rows.max() >= len(self):
            raise IndexError(f"rows outside 0..{len(self) - 1}")
        order = None if np.all(rows[1:] >= rows[:-1]) else np.argsort(rows, kind="stable")
        wanted = rows if order is None else rows[order]
        seg_of = np.searchsorted(self._starts, wanted, side="right") - 1
        cuts = [0, *(np.flatnonzero(np.diff(seg_of)) + 1).tolist(), len(wanted)]
        for a, b in itertools.pairwise(cuts):
            k = int(seg_of[a])
            part = self._read(k, wanted[a:b] - self.segments[k].start)
            out[slice(a, b) if order is None else order[a:b]] = part
        return out

    def _read(self, k: int, local: np.ndarray) -> np.ndarray:
        """Rows ``local`` (sorted, repeats allowed) of segment ``k``."""
        path = self.segments[k].path
        try:
            if k not in self._files:
                self._files[k] = h5py.File(path, "r")
            data = self._files[k][self.name]
            lo, hi = int(local[0]), int(local[-1]) + 1
            if np.all(np.diff(local) == 1):  # a run of rows (a whole column, say)
                return data[lo:hi]
            unique, inverse = np.unique(local, return_inverse=True)
            if hi - lo <= 2 * len(unique):  # dense: one read of the span
                return data[lo:hi][unique - lo][inverse]
            # sparse (a minibatch): one read per run of rows; h5py's fancy indexing is far slower
            starts = np.flatnonzero(np.diff(unique, prepend=-2) != 1)
            ends = [*starts[1:], len(unique)]
            return np.concatenate(
                [data[unique[a] : unique[a] + b - a] for a, b in zip(starts, ends, strict=True)]
            )[inverse]
        except (OSError, KeyError) as exc:  # e.g. a chunk that fails its Fletcher-32 checksum
            raise UserError(f"{path}: damaged, failed its checksum on reading ({exc})") from None

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()


def content_sha256(columns: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(columns):
        arr = np.ascontiguousarray(columns[name])
        h.update(f"{name}:{arr.dtype.str}:{arr.shape}".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _content_sha256(f: h5py.File, lo: int, hi: int) -> str:
    """``content_sha256`` of rows ``lo .. hi - 1`` of every column of ``f``, read in slices."""
    h = hashlib.sha256()
    for name in sorted(f):
        data = f[name]
        h.update(f"{name}:{data.dtype.str}:{(hi - lo, *data.shape[1:])}".encode())
        step = max(1, _READ_BYTES // max(1, math.prod(data.shape[1:]) * data.dtype.itemsize))
        for start in range(lo, hi, step):
            h.update(np.ascontiguousarray(data[start : min(start + step, hi)]).tobytes())
    return h.hexdigest()


def _paths(path: str | Path) -> tuple[Path, Path]:
    """(segment directory, old single file) of the store named ``RUN/dataset`` or
    ``RUN/dataset.h5``."""
    path = Path(path)
    directory = path.with_suffix("") if path.suffix == ".h5" else path
    return directory, directory.with_name(directory.name + ".h5")


def _chain(previous: str, segment_sha256: str) -> str:
    return hashlib.sha256(bytes.fromhex(previous) + bytes.fromhex(segment_sha256)).hexdigest()


def _write_segment(
    path: Path,
    batch: dict[str, np.ndarray],
    parts: tuple[Part, ...],
    start: int,
    crash: str = "write",
) -> None:
    """``batch``, rows ``start ..`` of the store, holding the appends ``parts``, as ``path``."""
    with replacing(path, crash=crash) as tmp, h5py.File(tmp, "w") as f:
        for name, arr in batch.items():
            if arr.size == 0:
                f.create_dataset(name, data=arr)
                continue
            rows = max(1, min(len(arr), _CHUNK_BYTES // (arr.itemsize * math.prod(arr.shape[1:]))))
            big = arr.ndim > 1 and arr.size > 1 << 16
            f.create_dataset(
                name,
                data=arr,
                chunks=(rows, *arr.shape[1:]),
                fletcher32=True,
                compression="lzf" if big else None,
            )
        f.attrs.update(
            format=FORMAT,
            rows=len(batch["obs"]),
            sha256=parts[0].sha256 if len(parts) == 1 else content_sha256(batch),
            chain=parts[-1].chain,
            sources="initial=0,queried=1",
        )
        if len(parts) > 1:  # a compacted segment: each append's rows and SHA-256
            f.attrs["part_rows"] = np.diff([start] + [p.end for p in parts])
            f.attrs["part_sha256"] = ",".join(p.sha256 for p in parts)


def _open_segments(
    directory: Path, legacy: Path, contents: bool
) -> tuple[list[Segment], list[Path]]:
    """Every segment, each checked for its structure and its predecessor's chain (and with
    ``contents``, its rows against their checksums); and the files a crashed compaction left,
    which the compacted segment before them covers."""
    segments = [_read_verified(legacy, _legacy)] if legacy.exists() else []
    files = sorted(
        (int(m.group(1)), p)
        for p in (directory.iterdir() if directory.is_dir() else [])
        if (m := _PART.fullmatch(p.name))
    )
    stale = sorted(directory.glob("part-*.h5.tmp")) if directory.is_dir() else []  # torn writes
    expected = len(segments)
    for number, path in files:
        if number < expected:  # held by the compacted segment before it
            stale.append(path)
            continue
        if number != expected:
            raise UserError(
                f"{directory / f'part-{expected:06d}.h5'}: segment missing "
                f"(the next is {path.name})"
            )
        start, previous = (
            (segments[-1].start + segments[-1].rows, segments[-1].chain)
            if segments
            else (0, EMPTY_SHA256)
        )
        seg = _read_verified(
            path,
            functools.partial(
                _segment, number=number, start=start, previous=previous, contents=contents
            ),
        )
        if segments and _row_shapes(seg) != _row_shapes(segments[0]):
            raise UserError(f"{path}: its columns differ from those of {segments[0].path.name}")
        segments.append(seg)
        expected = number + len(seg.parts)
    return segments, stale


def _segment(f: h5py.File, number: int, start: int, previous: str, contents: bool) -> Segment:
    path = Path(f.filename)
    attrs = dict(f.attrs)  # read once: each lookup in the file costs (a resume opens them all)
    if attrs.get("format") != FORMAT:
        raise UserError(f"{path}: not a dadagger dataset segment (no {FORMAT} mark)")
    shapes = _shapes(f)
    rows = _checked_rows(path, attrs, shapes)
    parts, lo, chain = [], 0, previous
    for size, sha in zip(*_appends(path, attrs), strict=True):
        lo, chain = lo + size, _chain(chain, sha)
        parts.append(Part(start + lo, sha, chain))
    if chain != str(attrs["chain"]):
        raise UserError(
            f"{path}: does not follow the segment before it (from another run, or renumbered)"
        )
    if contents:
        _check_rows(f)
    return Segment(path, number, start, rows, tuple(parts), False, _schema(shapes))


def _checked_rows(path: Path, attrs: dict, shapes: dict) -> int:
    """The segment's row count, once every column holds exactly that many rows."""
    rows = int(attrs["rows"])
    if not shapes or any(shape[0] != rows for _, shape in shapes.values()):
        raise UserError(f"{path}: damaged or not a dadagger dataset (columns of {rows} rows)")
    return rows


def _appends(path: Path, attrs: dict) -> tuple[list[int], list[str]]:
    """Each append's row count and SHA-256 as the segment records them (one, or several after
    compaction)."""
    rows = int(attrs["rows"])
    sizes = [int(r) for r in attrs.get("part_rows", [rows])]
    shas = str(attrs.get("part_sha256", attrs["sha256"])).split(",")
    if sum(sizes) != rows or len(shas) != len(sizes):
        raise UserError(f"{path}: damaged or not a dadagger dataset (its appends do not add up)")
    return sizes, shas


def _check_rows(f: h5py.File) -> None:
    """Every append's rows hashed again against the SHA-256 the segment records for it."""
    lo = 0
    for size, sha in zip(*_appends(Path(f.filename), dict(f.attrs)), strict=True):
        if _content_sha256(f, lo, lo + size) != sha:
            raise UserError(
                f"{f.filename}: contents do not match their checksum (the file was altered or "
                "damaged)"
            )
        lo += size


def _legacy(f: h5py.File) -> Segment:
    """The single ``dataset.h5`` of older versions: its checksum stays the store's, as it was.
    Its chunks carry no Fletcher-32 checksum, so its rows are always hashed on opening."""
    path, attrs, shapes = Path(f.filename), dict(f.attrs), _shapes(f)
    rows, sha = _checked_rows(path, attrs, shapes), str(attrs["sha256"])
    _check_legacy_rows(f)
    return Segment(path, 0, 0, rows, (Part(rows, sha, sha),), True, _schema(shapes))


def _check_legacy_rows(f: h5py.File) -> None:
    if _content_sha256(f, 0, int(f.attrs["rows"])) != str(f.attrs["sha256"]):
        raise UserError(
            f"{f.filename}: contents do not match their checksum (the file was altered or damaged)"
        )


def _read_verified(path: Path, read: Callable[[h5py.File], _T]) -> _T:
    """``read(f)`` of the opened file; any failure to open or read it is the file's damage."""
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"{path}: damaged or not a dadagger dataset ({exc})") from None
    with f:
        try:
            return read(f)
        except KeyError as exc:
            raise UserError(f"{path}: damaged or not a dadagger dataset (missing {exc})") from None
        except (OSError, ValueError) as exc:  # e.g. a chunk failing its Fletcher-32 checksum
            raise UserError(
                f"{path}: damaged, its contents fail their checksum or cannot be read ({exc})"
            ) from None


def _row_shapes(seg: Segment) -> dict[str, tuple[int, ...]]:
    return {name: shape for name, (_, shape) in seg.schema.items()}


def _shapes(f: h5py.File) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
    """Each column's dtype and whole shape, each column looked up once."""
    return {name: (d.dtype, d.shape) for name, d in ((n, f[n]) for n in f)}


def _schema(shapes: dict[str, tuple[np.dtype, tuple[int, ...]]]) -> dict:
    """Each column's dtype and row shape."""
    return {name: (dtype, shape[1:]) for name, (dtype, shape) in shapes.items()}
