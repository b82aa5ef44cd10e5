"""A label server in a thread, HTTP calls against it, and a program that labels like an expert."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from contextlib import contextmanager

import numpy as np

from dadagger.envs import toy
from dadagger.interfaces.remote.server import open_server

# the built-in experts, answering one query of the API (obs or expert_input as JSON)
ANSWER = {
    "point-mass": lambda q: toy.point_mass_expert(np.asarray(q["obs"], np.float32)).tolist(),
    "chain": lambda q: toy.chain_expert(np.asarray(q["obs"], np.float32)),
    "pixel-point": lambda q: toy.pixel_point_expert(
        np.asarray(q["expert_input"], np.float32)
    ).tolist(),
}


@contextmanager
def serving(run_dir):
    """(base URL, token) of a server on a free port, stopped afterwards."""
    server = open_server(run_dir, port=0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address[:2]
        yield f"http://{host}:{port}", server.token
    finally:
        server.shutdown()
        server.server_close()


def call(
    base: str,
    method: str,
    path: str,
    token: str | None,
    body: object = None,
    raw: bytes | None = None,
) -> tuple[int, dict]:
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
    request = urllib.request.Request(base + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.loads(response.read() or b"null")
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read() or b"null")


class Labeller:
    """Polls the API and answers every query like the built-in ``expert``; ``budget`` stops it
    after that many answers (a person who walks away)."""

    def __init__(self, base: str, token: str, expert, budget: int | None = None) -> None:
        self.base, self.token, self.budget = base, token, budget
        self.answer = ANSWER[expert] if isinstance(expert, str) else expert
        self.answered: list[str] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> Labeller:
        self.thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop.set()
        self.thread.join(10)

    def _run(self) -> None:
        while not self.stop.is_set():
            left = None if self.budget is None else self.budget - len(self.answered)
            if left == 0:
                return
            status, body = call(
                self.base, "GET", f"/api/v1/queries?limit={min(left or 100, 100)}", self.token
            )
            assert status == 200, body
            if body["queries"]:
                labels = [{"id": q["id"], "action": self.answer(q)} for q in body["queries"]]
                status, reply = call(
                    self.base, "POST", "/api/v1/labels", self.token, {"labels": labels}
                )
                assert status == 200 and reply["accepted"] == len(labels), reply
                self.answered += [q["id"] for q in body["queries"]]
            time.sleep(0.05)


def cli_run(
    args: list[str], out, *, resume: bool = False, env: dict | None = None, background: bool = False
):
    """``dadagger run`` in a fresh process (torch's default seed, as any run starts with)."""
    command = [
        sys.executable,
        "-m",
        "dadagger.interfaces.cli",
        "run",
        *args,
        "--out",
        str(out),
        "--quiet",
        *(["--resume"] if resume else []),
    ]
    environ = os.environ | {"DADAGGER_UNDO_SECONDS": "0.2"} | (env or {})
    if background:
        return subprocess.Popen(
            command, env=environ, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
    return subprocess.run(
        command, check=False, env=environ, capture_output=True, text=True, timeout=300
    )


BOX2 = {"type": "box", "shape": [2], "dtype": "float32", "low": [-1.0, -1.0], "high": [1.0, 1.0]}


def fill_queue(run_dir, n: int, *, space: dict = BOX2, task: dict | None = None, learner=None):
    """A queue holding one iteration of ``n`` made-up queries (no loop): the page's tests."""
    from dadagger.interfaces.remote.queue import LabelQueue, Query

    os.makedirs(run_dir, exist_ok=True)
    queue = LabelQueue(run_dir)
    queue.bind({"run": 1}, space)
    queue.set_meta("task", task or {})
    queue.loop_seen()
    queue.ask(
        1,
        [
            Query(
                j,
                f"{j:064x}",
                json.dumps([round(0.1 * j, 2), -0.5]),
                "null",
                "[]",
                "[]",
                learner_action=json.dumps(learner(j) if learner else None),
            )
            for j in range(n)
        ],
    )
    return queue
