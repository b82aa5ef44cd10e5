"""A finished (or running) run's data in other libraries' formats: its labelled states as Parquet,
its recorded roll-out episodes as a Minari dataset. Only what state.json has committed is exported.

Parquet: one row per labelled state, columns ``obs``, ``action``, ``expert_input`` (where present;
fixed-size lists, an image flattened in C order), ``iteration``, ``score``, ``source`` and
``source_name``; the schema's ``dadagger`` metadata holds each column's dtype and shape, the
source codes and the run's config, and ``read_parquet_dataset`` turns the file back into the
store's columns exactly. Minari: one episode per recorded roll-out episode, ending on its final
observation, with the expert's answer where it was asked in ``infos`` (see ``export_minari``).
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.storage.atomic import replacing
from dadagger.storage.data import SOURCES, DatasetStore
from dadagger.storage.runstate import RunState

PARQUET_FORMAT = "dadagger-parquet-1"
_COLUMNS = ("obs", "action", "expert_input", "iteration", "score", "source")
_ROWS_PER_GROUP_BYTES = 64 << 20


def read_run(run_dir: str | Path) -> tuple[RunConfig, RunState]:
    """The config and committed state of the run in ``run_dir`` (a clear error if there is none)."""
    run_dir = Path(run_dir)
    if not (run_dir / "state.json").is_file() or not (run_dir / "config.json").is_file():
        raise UserError(
            f"{run_dir}: not a run directory (no config.json and state.json), or no "
            "iteration of it has finished yet"
        )
    try:
        config = json.loads((run_dir / "config.json").read_text())
        state = RunState.from_json(json.loads((run_dir / "state.json").read_bytes()))
    except ValueError as exc:
        raise UserError(f"{run_dir}: damaged config.json or state.json ({exc})") from None
    return RunConfig.from_dict(config, str(run_dir / "config.json")), state


def export_parquet(run_dir: str | Path, out: str | Path) -> Path:
    """Write the run's committed labelled states to the Parquet file ``out`` (a directory:
    ``out/<run-name>.parquet``); returns its path."""
    pa, pq = _import_pyarrow()
    run_dir, out = Path(run_dir), Path(out)
    out = out / f"{run_dir.resolve().name}.parquet" if out.is_dir() else out
    cfg, state = read_run(run_dir)
    store = DatasetStore(run_dir / "dataset.h5")  # either layout of the store
    n = state.dataset_rows
    if n == 0:
        raise UserError(f"{run_dir}: no labelled states yet")
    meta = {
        "format": PARQUET_FORMAT,
        "rows": n,
        "sources": SOURCES,
        "run": run_dir.name,
        "config": cfg.to_dict(),
    }
    with ExitStack() as opened:  # the segment files a column reads, closed at the end
        readers = store.columns
        columns = {
            name: opened.enter_context(readers[name]) for name in _COLUMNS if name in readers
        }
        _write_parquet(pa, pq, columns, n, out, meta)
    return out


def _write_parquet(
    pa, pq, columns: dict[str, Any], n: int, out: Path, meta: dict[str, Any]
) -> None:
    """The first ``n`` rows of ``columns`` (the store's lazy readers) to ``out``, atomically."""
    layout = {
        name: {"dtype": c.dtype.str, "shape": list(c.row_shape)} for name, c in columns.items()
    }
    meta = {**meta, "columns": layout}
    fields = [(name, _arrow_type(pa, c.dtype, c.row_shape)) for name, c in columns.items()]
    schema = pa.schema(
        [*fields, ("source_name", pa.string())], metadata={"dadagger": json.dumps(meta)}
    )
    row_bytes = sum(np.dtype(c["dtype"]).itemsize * math.prod(c["shape"]) for c in layout.values())
    step = max(1, _ROWS_PER_GROUP_BYTES // max(1, row_bytes))
    out.parent.mkdir(parents=True, exist_ok=True)
    source_names = {code: name for name, code in SOURCES.items()}
    with replacing(out) as tmp, pq.ParquetWriter(tmp, schema) as writer:
        for start in range(0, n, step):
            rows = np.arange(start, min(n, start + step))
            batch = {name: column.take(rows) for name, column in columns.items()}
            names = [source_names.get(int(code), str(code)) for code in batch["source"]]
            arrays = [_to_arrow(pa, v) for v in batch.values()] + [pa.array(names, pa.string())]
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))


def read_parquet_dataset(path: str | Path) -> dict[str, np.ndarray]:
    """The store's columns (``obs``, ``action``, ``iteration``, ``score``, ``source``, and
    ``expert_input`` where present) from a Parquet file of ``export_parquet``: the same dtypes,
    shapes and values, bitwise. A Parquet file from elsewhere needs at least ``obs`` and
    ``action`` (numbers, or equal-length lists of numbers); its columns come back as they are."""
    pa, pq = _import_pyarrow()
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise UserError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(b"dadagger")
    layout = (
        json.loads(raw)["columns"]
        if raw
        else dict.fromkeys(c for c in _COLUMNS if c in table.column_names)
    )
    missing = {"obs", "action"} - set(layout)
    if missing:
        raise UserError(
            f"{path}: no {' or '.join(sorted(missing))} column "
            f"(columns: {', '.join(table.column_names)})"
        )
    out = {}
    for name, spec in layout.items():
        column = _from_arrow(pa, table.column(name), path, name)
        if spec is not None:
            column = column.astype(np.dtype(spec["dtype"]), copy=False).reshape(
                len(table), *spec["shape"]
            )
        out[name] = column
    return out


def export_minari(run_dir: str | Path, root: str | Path, dataset_id: str | None = None) -> str:
    """Write the run's committed recorded roll-outs as the Minari dataset ``dataset_id`` (default
    ``dadagger/<run-name>-v0``) under the Minari root ``root`` (``MINARI_DATASETS_PATH``);
    returns the id. Load it with ``MINARI_DATASETS_PATH=root`` and ``minari.load_dataset(id)``.

    Each episode's ``infos`` are aligned with its observations (entry t belongs to observation
    t; the last, the final observation, was never asked about): ``queried`` (bool),
    ``expert_action`` (the expert's label, NaN where not asked), ``score`` (disagreement, NaN
    where not scored), ``iteration``, and ``expert_input`` (a privileged expert's record, NaN
    at the end) where present. An episode cut short by a start-set step limit ends truncated.
    Images are stored losslessly (no JPEG)."""
    minari, EpisodeBuffer = _import_minari()
    run_dir, root = Path(run_dir), Path(root)
    cfg, state = read_run(run_dir)
    if not cfg.record_rollouts:
        raise UserError(
            f"{run_dir}: its roll-outs were not recorded (record_rollouts is false); a run "
            "started with --record-rollouts (record_rollouts: true) can be exported to Minari"
        )
    dataset_id = (
        dataset_id or f"dadagger/{re.sub(r'[^A-Za-z0-9_.:]+', '-', run_dir.name).strip('-')}-v0"
    )
    buffers = [EpisodeBuffer(id=k, **ep) for k, ep in enumerate(_episodes(run_dir, state))]
    if not buffers:
        raise UserError(f"{run_dir}: no recorded roll-out episodes yet")
    env = _make_env(cfg)
    with _minari_root(root), warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message=r".*(set to None|is None).*", category=UserWarning
        )
        try:
            minari.create_dataset_from_buffers(
                dataset_id,
                buffers,
                env=env,
                algorithm_name=f"dadagger:{cfg.method}",
                description=(
                    f"Roll-outs of the dadagger run {run_dir.name} ({cfg.method}, {cfg.env}, "
                    f"seed {cfg.seed}); infos hold the expert's label on the queried steps."
                ),
                jpeg_encoding=False,
            )
        except ValueError as exc:
            raise UserError(f"--out {root}: {exc}") from None
    return dataset_id


def _episodes(run_dir: Path, state: RunState) -> Iterator[dict[str, Any]]:
    """The committed recorded episodes, in iteration order, as EpisodeBuffer fields."""
    from dadagger.storage.rundir import sha256_file

    for entry in state.committed_rollouts():
        path = run_dir / entry["file"]
        if not path.exists() or sha256_file(path) != entry["sha256"]:
            raise UserError(f"{path}: missing, or does not match its checksum in state.json")
        with np.load(path, allow_pickle=False) as f:
            rec = dict(f)
        ends = np.cumsum(rec["lengths"])
        for e, (start, end) in enumerate(zip(ends - rec["lengths"], ends, strict=True)):
            steps = slice(int(start), int(end))
            truncations = rec["truncated"][steps].copy()
            truncations[-1] |= not rec["terminated"][steps][-1]  # cut short: truncated
            yield {
                "seed": int(rec["seeds"][e]),
                "observations": np.concatenate([rec["obs"][steps], rec["final_obs"][e : e + 1]]),
                "actions": rec["actions"][steps],
                "rewards": rec["rewards"][steps],
                "terminations": rec["terminated"][steps],
                "truncations": truncations,
                "infos": _infos(rec, steps, entry["iteration"]),
            }


def _infos(rec: dict[str, np.ndarray], steps: slice, iteration: int) -> dict[str, np.ndarray]:
    """Per-observation infos, one entry more than the steps (the final observation's)."""

    def padded(column: np.ndarray, fill: Any) -> np.ndarray:
        return np.concatenate([column[steps], np.full((1, *column.shape[1:]), fill, column.dtype)])

    n = steps.stop - steps.start + 1
    infos = {
        "queried": padded(rec["queried"], False),
        "expert_action": padded(rec["expert_action"], np.nan),
        "score": padded(rec["scores"], np.nan),
        "iteration": np.full(n, iteration, np.int32),
    }
    if "expert_input" in rec and np.issubdtype(rec["expert_input"].dtype, np.floating):
        infos["expert_input"] = padded(rec["expert_input"], np.nan)
    return infos


def _make_env(cfg: RunConfig):
    """The run's environment (its spec goes in the dataset, so that Minari can recreate it)."""
    from dadagger.envs import make_env

    limit = {"max_episode_steps": cfg.max_episode_steps} if cfg.max_episode_steps else {}
    kwargs = {**cfg.env_kwargs, **limit}
    try:
        return make_env(cfg.env, **kwargs)
    except UserError:  # an env that the run's expert module registers
        from dadagger.experts import load_expert

        load_expert(cfg.expert)
        return make_env(cfg.env, **kwargs)


@contextmanager
def _minari_root(root: Path) -> Iterator[None]:
    """Minari reads its root from MINARI_DATASETS_PATH at each call: point it at ``root``."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root.resolve())
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _arrow_type(pa, dtype: np.dtype, shape: tuple[int, ...]):
    scalar = pa.from_numpy_dtype(dtype)
    return pa.list_(scalar, math.prod(shape)) if shape else scalar


def _to_arrow(pa, arr: np.ndarray):
    flat = pa.array(np.ascontiguousarray(arr).reshape(-1))
    return (
        pa.FixedSizeListArray.from_arrays(flat, math.prod(arr.shape[1:])) if arr.ndim > 1 else flat
    )


def _from_arrow(pa, column, path: Path, name: str) -> np.ndarray:
    arr = column.combine_chunks() if column.num_chunks != 1 else column.chunk(0)
    if arr.null_count:
        raise UserError(f"{path}: column {name} has missing values")
    if pa.types.is_fixed_size_list(arr.type):
        return arr.flatten().to_numpy(zero_copy_only=False).reshape(len(arr), -1)
    if pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type):  # e.g. pandas' lists
        lengths = np.asarray(arr.value_lengths())
        if len(lengths) and (lengths != lengths[0]).any():
            raise UserError(f"{path}: column {name} holds lists of different lengths")
        return arr.flatten().to_numpy(zero_copy_only=False).reshape(len(arr), -1)
    return arr.to_numpy(zero_copy_only=False)


def _import_pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise UserError(
            f"--format parquet needs pyarrow: pip install pyarrow (or pip install "
            f'"dadagger[export]"); {exc}'
        ) from None
    return pa, pq


def _import_minari():
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as exc:
        raise UserError(
            f"--format minari needs minari: pip install minari (or pip install "
            f'"dadagger[export]"); {exc}'
        ) from None
    return minari, EpisodeBuffer
