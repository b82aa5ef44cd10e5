"""``--initial-data PATH``: iteration 0's labels from recorded demonstrations instead of
expert-driven episodes: every row of a run's dataset or of its Parquet export, checked against
the env's spaces.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np

from dadagger.algorithm.rollout import Episodes
from dadagger.errors import UserError
from dadagger.storage.data import DatasetStore


def load_initial(
    path: str | Path,
    obs_space: gym.spaces.Space,
    action_space: gym.spaces.Space,
    *,
    expert_input: bool,
) -> Episodes:
    """The file's ``obs``, ``action`` (and, when ``expert_input``, ``expert_input``) as the
    episodes of iteration 0, in the spaces' dtypes; returns/lengths are empty (nothing was run)."""
    path = Path(path)
    columns = _read(path, ["obs", "action"] + (["expert_input"] if expert_input else []))
    n = len(columns["obs"])
    if any(len(v) != n for v in columns.values()):
        raise UserError(f"--initial-data {path}: its columns have different lengths")
    obs = _exact(path, "obs", columns["obs"], obs_space.shape, obs_space.dtype)
    if isinstance(action_space, gym.spaces.Discrete):
        labels = columns["action"]
        labels = labels.reshape(n) if labels.shape[1:] == (1,) else labels
        actions = _exact(path, "action", labels, (), np.int64)
        if n and not all(action_space.contains(a) for a in actions):
            raise UserError(f"--initial-data {path}: an action is outside {action_space}")
    else:
        actions = _exact(path, "action", columns["action"], action_space.shape, action_space.dtype)
        if not np.all(np.isfinite(actions)):
            raise UserError(f"--initial-data {path}: an action is NaN or infinite")
    return Episodes(obs, columns.get("expert_input"), actions, np.empty(0), np.empty(0, int), [])


def _read(path: Path, names: list[str]) -> dict[str, np.ndarray]:
    """The columns ``names`` of a Parquet export, a run's dataset (``dataset.h5`` or its
    ``dataset/`` directory) or a run directory holding one."""
    if path.suffix == ".parquet":
        try:
            from dadagger.storage.export import read_parquet_dataset
        except ImportError:
            raise UserError(
                f"--initial-data {path}: this version reads no Parquet; give a dataset.h5"
            ) from None
        columns = read_parquet_dataset(path)
    else:
        where = path / "dataset.h5" if path.is_dir() and path.name != "dataset" else path
        if not (where.exists() or where.with_suffix("").is_dir()):
            raise UserError(
                f"--initial-data {path}: no dataset there "
                "(a run's dataset.h5, or a .parquet export)"
            )
        store = DatasetStore(where)
        columns = {name: store[name] for name in names if name in store.columns}
    missing = [name for name in names if name not in columns]
    if missing:
        raise UserError(
            f"--initial-data {path}: no {', '.join(missing)} column"
            + (" (the expert labels from a privileged record)" if "expert_input" in missing else "")
        )
    return {name: columns[name] for name in names}


def _exact(
    path: Path, name: str, arr: np.ndarray, shape: tuple[int, ...] | None, dtype
) -> np.ndarray:
    """``arr`` in ``dtype``, refused where its rows have another shape or the cast changes a
    value."""
    if shape is None:
        raise UserError(f"--initial-data {path}: the env's {name} space has no fixed shape")
    if arr.shape[1:] != tuple(shape):
        raise UserError(
            f"--initial-data {path}: {name} rows have shape {arr.shape[1:]}, "
            f"the env's {tuple(shape)}"
        )
    cast = arr.astype(dtype)
    if not np.array_equal(cast, arr, equal_nan=np.issubdtype(cast.dtype, np.floating)):
        raise UserError(
            f"--initial-data {path}: {name} ({arr.dtype}) does not fit the env's "
            f"{np.dtype(dtype)} exactly"
        )
    return cast
