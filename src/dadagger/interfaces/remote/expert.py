"""``--expert remote``: the Expert protocol over the label queue, for a person (or a program)
labelling through ``dadagger serve``. Each batch is enqueued durably and awaited.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from PIL import Image
from tqdm.auto import tqdm

from dadagger.algorithm.rollout import Episodes
from dadagger.config import EXTENDABLE_KEYS
from dadagger.interfaces.remote.describe import describe_env
from dadagger.interfaces.remote.queue import UNDO_SECONDS, LabelQueue, Query, space_json

CONTEXT = 4  # observations before each queried state that travel with it
AFTER = 4  # states after it whose pictures travel with it: the page's clip plays on past it
MAX_SIDE = 320  # rendered pictures larger than this are downsampled by an integer stride
ALIVE_SECONDS = 2.0  # how often the loop tells the page it is alive


def is_remote(spec: str) -> bool:
    """``remote`` or ``remote:SPEC`` (SPEC: an expert whose module is imported, never called:
    it may register the env, and its ``uses_privileged`` says whether expert_input travels)."""
    return spec == "remote" or spec.startswith("remote:")


class RemoteExpert:
    """Asks the queue in ``run_dir`` and blocks, polling, until every query of the batch is
    answered; :meth:`describe` must give it the states (with their context) first. The queue is
    bound to the run's config ``run`` (``RunConfig.to_dict()``) but for the keys a resume may
    change: a queue of another run is refused."""

    def __init__(
        self,
        run_dir: str | Path,
        action_space: gym.spaces.Space,
        *,
        run: dict[str, Any],
        uses_privileged: bool,
        make_env: Callable[..., gym.Env],
        poll: float = 0.2,
        task: dict | None = None,
    ) -> None:
        self.dir, self.space, self.make_env, self.poll = Path(run_dir), action_space, make_env, poll
        self.uses_privileged = uses_privileged
        self.queue = LabelQueue(run_dir)
        bound = {k: v for k, v in run.items() if k not in EXTENDABLE_KEYS}
        self.queue.bind(bound, space_json(action_space))
        self.queue.set_meta("task", task or {})
        self._asked: tuple[int, list[Query]] | None = None
        self._seconds: tuple[int, np.ndarray] | None = None
        self._render_env: gym.Env | Literal[False] | None = None  # False: it cannot render
        self._stop = threading.Event()
        self._alive = threading.Thread(target=self._tell_alive, daemon=True)
        self._alive.start()

    def _tell_alive(self) -> None:
        """While the loop runs (rolling out, fitting, waiting), the page can say it is alive."""
        queue = LabelQueue(self.dir)
        try:
            while not self._stop.is_set():
                queue.loop_seen()
                self._stop.wait(ALIVE_SECONDS)
            queue.loop_seen(closed=True)
        except Exception:  # a page without this news still works; the loop must not fail
            pass
        finally:
            queue.close()

    @classmethod
    def open(
        cls,
        run_dir: str | Path,
        action_space: gym.spaces.Space,
        *,
        run: dict[str, Any],
        template: object | None,
        make_env: Callable[..., gym.Env],
    ) -> RemoteExpert:
        """With a template expert, its ``uses_privileged``; without, expert_input travels
        whenever the environment gives one."""
        if template is not None:
            privileged = bool(getattr(template, "uses_privileged", False))
        else:
            probe = make_env()
            privileged = "expert_input" in probe.reset(seed=0)[1]
            probe.close()
        probe = make_env()
        task = describe_env(run["env"], probe)
        probe.close()
        return cls(
            run_dir, action_space, run=run, uses_privileged=privileged, make_env=make_env, task=task
        )

    def close(self) -> None:
        self._stop.set()
        self._alive.join(10)
        self.queue.close()
        if self._render_env:
            self._render_env.close()

    def describe(
        self, iteration: int, eps: Episodes, picked: np.ndarray, seeds: np.ndarray
    ) -> None:
        """The states about to be asked: positions ``picked`` of ``eps`` (rolled out from
        ``seeds``)."""
        ends = np.cumsum(eps.lengths)
        episode = np.searchsorted(ends, picked, side="right")
        starts = ends - eps.lengths
        before = [
            np.arange(max(int(starts[e]), int(p) - CONTEXT), int(p))
            for p, e in zip(picked, episode, strict=True)
        ]
        after = [
            np.arange(int(p) + 1, min(int(ends[e]), int(p) + 1 + AFTER))
            for p, e in zip(picked, episode, strict=True)
        ]
        pictures = self._pictures(eps, picked, episode, starts, seeds, before, after)
        image = _is_image(eps.obs[0])
        queries = []
        for j, (p, ctx) in enumerate(zip(picked, before, strict=True)):
            obs = eps.obs[p]
            exp_in = None if eps.expert_input is None else eps.expert_input[p]
            queries.append(
                Query(
                    position=j,
                    digest=_digest(obs, exp_in),
                    obs=_json(obs),
                    expert_input=_json(exp_in),
                    context=_json(eps.obs[ctx]),
                    frames=json.dumps(pictures[j][0]),
                    frames_after=json.dumps(pictures[j][1]),
                    learner_action=_json(eps.actions[p]),  # the learner drove: its own action
                    obs_is_image=image,
                )
            )
        self._asked = (iteration, queries)

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        if self._asked is None or len(self._asked[1]) != len(inputs):
            raise RuntimeError("RemoteExpert: describe() the batch before asking it")
        iteration, queries = self._asked
        self.queue.ask(iteration, queries)
        self._wait(iteration, len(queries))
        answers = self.queue.take(iteration)
        self._seconds = (
            iteration,
            np.array([np.nan if s is None else s for _, s in answers], np.float64),
        )
        self._asked = None
        return np.array([a for a, _ in answers])

    def label_seconds(self, iteration: int, n: int) -> np.ndarray:
        """Seconds spent on each label of ``iteration``'s batch (NaN: recorded, not asked)."""
        if (
            self._seconds is not None
            and self._seconds[0] == iteration
            and len(self._seconds[1]) == n
        ):
            return self._seconds[1]
        return np.full(n, np.nan)

    def _wait(self, iteration: int, total: int) -> None:
        shown, shown_at = None, 0.0
        undo = float(os.environ.get("DADAGGER_UNDO_SECONDS", UNDO_SECONDS))
        while True:
            left, last_answer = self.queue.outstanding(iteration)
            if left == 0 and time.time() - last_answer >= undo:
                return
            if left and (left != shown or time.time() - shown_at > 60):
                tqdm.write(
                    f"iteration {iteration}: {left} of {total} labels outstanding "
                    f"(label them: dadagger serve {self.dir})",
                    file=sys.stderr,
                )
                shown, shown_at = left, time.time()
            time.sleep(self.poll)

    def _pictures(
        self, eps: Episodes, picked, episode, starts, seeds, before, after
    ) -> list[tuple[list[str], list[str]]]:
        """PNG data URLs of each state's context and itself, and of the states after it: the
        observation when it is an image, else the environment's rendering, replayed from the
        episode's seed and actions (none where the replay does not reach the state itself)."""
        if _is_image(eps.obs[0]):
            return [
                ([_png_url(eps.obs[t]) for t in [*ctx, p]], [_png_url(eps.obs[t]) for t in nxt])
                for p, ctx, nxt in zip(picked, before, after, strict=True)
            ]
        env = self._renderer()
        if env is None:
            return [([], []) for _ in picked]
        wanted: dict[int, set[int]] = {}
        for p, e, ctx, nxt in zip(picked, episode, before, after, strict=True):
            wanted.setdefault(int(e), set()).update(int(t) for t in [*ctx, p, *nxt])
        rendered: dict[int, str] = {}
        for e, steps in wanted.items():
            rendered |= _replay(env, int(seeds[e]), eps, int(starts[e]), steps)
        # the replay renders a prefix of the episode: without the state's own picture, none
        return [
            (
                [rendered[t] for t in [*ctx, p] if t in rendered],
                [rendered[t] for t in nxt if t in rendered],
            )
            if int(p) in rendered
            else ([], [])
            for p, ctx, nxt in zip(picked, before, after, strict=True)
        ]

    def _renderer(self) -> gym.Env | None:
        if self._render_env is None:
            try:
                probe = self.make_env()
                renders = "rgb_array" in probe.metadata.get("render_modes", [])
                probe.close()
                if not renders:
                    raise LookupError("no rgb_array rendering")
                env = self.make_env(render_mode="rgb_array")
                env.reset(seed=0)
                self._render_env = env if isinstance(env.render(), np.ndarray) else False
            except Exception:
                self._render_env = False
        return self._render_env or None


def _replay(env: gym.Env, seed: int, eps: Episodes, start: int, steps: set[int]) -> dict[int, str]:
    """Render the states ``steps`` (dataset positions) of one episode by replaying its actions;
    stop where the replay leaves the recorded observations (a nondeterministic env)."""
    out: dict[int, str] = {}
    try:
        obs, _ = env.reset(seed=seed)
        for t in range(start, max(steps) + 1):
            if not np.array_equal(np.asarray(obs), eps.obs[t]):
                break
            if t in steps:
                out[t] = _png_url(np.asarray(env.render()))
            obs, *_ = env.step(eps.actions[t])
    except Exception:
        pass
    return out


def _is_image(obs: np.ndarray) -> bool:
    return obs.dtype == np.uint8 and (
        obs.ndim == 2 or (obs.ndim == 3 and obs.shape[-1] in (1, 3, 4))
    )


def _digest(obs: np.ndarray, expert_input: np.ndarray | None) -> str:
    h = hashlib.sha256()
    for arr in (obs, expert_input):
        if arr is not None:
            arr = np.ascontiguousarray(arr)
            h.update(f"{arr.dtype.str}:{arr.shape}".encode())
            h.update(arr.tobytes())
    return h.hexdigest()


def _json(arr: np.ndarray | None) -> str:
    if arr is None:
        return "null"
    return (
        json.dumps(np.asarray(arr).tolist(), allow_nan=False)
        if np.all(np.isfinite(arr))
        else json.dumps(np.where(np.isfinite(arr), arr, np.array(None, dtype=object)).tolist())
    )


def _png_url(img: np.ndarray) -> str:
    return "data:image/png;base64," + base64.b64encode(png(img)).decode()


def png(img: np.ndarray) -> bytes:
    """A uint8 ``(H, W)`` or ``(H, W, 1|3|4)`` array as PNG bytes, larger sides than
    ``MAX_SIDE`` downsampled by an integer stride."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    if img.ndim == 3 and img.shape[-1] == 1:
        img = img[..., 0]
    stride = math.ceil(max(img.shape[:2]) / MAX_SIDE)
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(img[::stride, ::stride])).save(buf, "PNG", optimize=True)
    return buf.getvalue()
