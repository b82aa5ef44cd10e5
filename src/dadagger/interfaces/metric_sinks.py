"""Where a run's per-iteration metrics go besides metrics.csv: TensorBoard and Weights & Biases,
under the tag names Stable-Baselines3 and CleanRL users know, against cumulative expert queries.

The loop writes one row per committed iteration, after state.json, so only committed rows are
ever logged; a resumed run logs its committed rows again (see each sink for how it avoids
showing them twice), which also fills in a sink added on resume.
"""

from __future__ import annotations

import math
import numbers
import os
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

from dadagger.config import LOG_SINKS
from dadagger.errors import UserError
from dadagger.storage.atomic import atomic_write_bytes

# metrics.csv column -> tags: eval/* as SB3's EvalCallback, train/loss as SB3's trainers, charts/*
# as CleanRL's scripts (their episodic return is the learner's return, here on the evaluation
# episodes). *_seconds go under time/, every other number under dadagger/ (queries,
# cumulative_queries, dataset_size, visited_states, mean_score, iteration, ...).
TAGS = {
    "eval_return_mean": ("eval/mean_reward", "charts/episodic_return"),
    "eval_return_std": ("eval/std_reward",),
    "eval_episode_length": ("eval/mean_ep_length", "charts/episodic_length"),
    "eval_success_rate": ("eval/success_rate",),
    "train_loss": ("train/loss",),
    "val_loss": ("train/val_loss",),
}
STEP = "cumulative_queries"  # the global step: the quantity this project exists to save


def scalars(row: dict[str, Any]) -> dict[str, float]:
    """One metrics row as ``{tag: value}``; None and NaN are left out, as metrics.csv leaves them
    empty.

    Examples:
        >>> for tag, value in scalars(
        ...     {"cumulative_queries": 40, "eval_return_mean": -1.5, "val_loss": None}
        ... ).items():
        ...     print(tag, value)
        dadagger/cumulative_queries 40.0
        eval/mean_reward -1.5
        charts/episodic_return -1.5
    """
    out = {}
    for key, value in row.items():
        if not isinstance(value, numbers.Real) or math.isnan(value):
            continue
        default = (f"time/{key}",) if key.endswith("_seconds") else (f"dadagger/{key}",)
        for tag in TAGS.get(key, default):
            out[tag] = float(value)
    return out


class Sink(Protocol):
    def write(self, row: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


class TensorBoardSink:
    """Event files in ``RUN_DIR/tb/`` (``tensorboard --logdir RUN_DIR/tb``), every tag at step =
    cumulative expert queries. A resumed run starts a new event file with a purge marker at
    step 0 and writes every committed row again, so TensorBoard's loader (which drops the earlier
    files' events at and after a purge marker) shows each iteration once, even if the crashed
    process had not logged its last commit; a reader that ignores the marker sees the same
    numbers twice, never different ones."""

    def __init__(self, log_dir: Path, history: list[dict[str, Any]]) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise UserError(_missing("tensorboard", "tensorboard", "log")) from None
        self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=0 if history else None)
        for row in history:
            self._add(row)
        self.writer.flush()

    def _add(self, row: dict[str, Any]) -> None:
        for tag, value in scalars(row).items():
            self.writer.add_scalar(tag, value, global_step=int(row[STEP]))

    def write(self, row: dict[str, Any]) -> None:
        self._add(row)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class WandbSink:
    """A Weights & Biases run (project ``$WANDB_PROJECT``, else dadagger) named after the run
    directory, with the run's config, plotted against ``dadagger/cumulative_queries``. Its id is
    kept in ``RUN_DIR/wandb_id``, so a resumed run continues the same W&B run and logs only the
    committed rows W&B does not have yet (by the last ``dadagger/iteration`` it holds)."""

    def __init__(
        self, run_dir: Path, config: dict[str, Any], history: list[dict[str, Any]]
    ) -> None:
        try:
            import wandb
        except ImportError:
            raise UserError(_missing("wandb", "wandb", None)) from None
        id_path = run_dir / "wandb_id"
        if not id_path.exists():
            atomic_write_bytes(id_path, uuid.uuid4().hex[:12].encode())
        self.run = wandb.init(
            project=os.environ.get("WANDB_PROJECT", "dadagger"),
            name=run_dir.name,
            id=id_path.read_text().strip(),
            resume="allow",
            dir=str(run_dir),
            config=config,
        )
        self.run.define_metric("dadagger/cumulative_queries")
        self.run.define_metric("*", step_metric="dadagger/cumulative_queries")
        logged = self.run.summary.get("dadagger/iteration")
        for row in history:
            if logged is None or row["iteration"] > logged:
                self.write(row)

    def write(self, row: dict[str, Any]) -> None:
        self.run.log(scalars(row))

    def close(self) -> None:
        self.run.finish()


class Sinks:
    """The sinks a run logs to (none: nothing happens); ``write`` once per committed row."""

    def __init__(self, sinks: list[Sink]) -> None:
        self.sinks = sinks

    def write(self, row: dict[str, Any]) -> None:
        for sink in self.sinks:
            sink.write(row)

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()
        self.sinks = []


def open_sinks(
    names: Sequence[str], run_dir: Path, config: dict[str, Any], history: list[dict[str, Any]]
) -> Sinks:
    """The sinks ``names`` (``csv`` is metrics.csv, always written by the run directory) for the
    run in ``run_dir``, given its committed rows ``history``."""
    opened: list[Sink] = []
    try:
        for name in dict.fromkeys(names):  # each once, in order
            if name == "tensorboard":
                opened.append(TensorBoardSink(run_dir / "tb", history))
            elif name == "wandb":
                opened.append(WandbSink(run_dir, config, history))
            elif name != "csv":
                raise UserError(f"log: unknown sink {name!r} ({', '.join(LOG_SINKS)})")
    except BaseException:
        Sinks(opened).close()
        raise
    return Sinks(opened)


def _missing(what: str, package: str, extra: str | None) -> str:
    also = f' (or pip install "dadagger[{extra}]")' if extra else ""
    return f"log={what} needs the {package} package: pip install {package}{also}"
