"""--expert remote and dadagger serve: the queue, the API's contract and its refusals, a run
labelled through the API equal to the same run labelled directly, and crashes on either side."""

import base64
import dataclasses
import io
import json
import os
import signal
import socket
import stat
import time

import numpy as np
import pytest

from dadagger.errors import UserError
from dadagger.experts import load_expert
from dadagger.interfaces.remote import queue as queue_mod
from dadagger.interfaces.remote.expert import png
from dadagger.interfaces.remote.queue import LabelQueue, Query, check_action
from dadagger.storage.data import DatasetStore
from tests.remote_helpers import Labeller, call, cli_run, serving

BASE = [
    "--iterations",
    "2",
    "--rollout-episodes",
    "2",
    "--eval-episodes",
    "2",
    "--alpha",
    "0.2",
    "--members",
    "4",
    "--epochs",
    "3",
    "--hidden",
    "16",
    "--num-envs",
    "2",
]
ENVS = {
    "point-mass": "dadagger/PointMass-v0",
    "chain": "dadagger/Chain-v0",
    "pixel-point": "dadagger/PixelPoint-v0",
}


def _args(expert: str, label_with: str, *extra: str) -> list[str]:
    pixels = ["--cnn-channels", "4", "4"] if label_with == "pixel-point" else []
    return BASE + pixels + ["--env", ENVS[label_with], "--expert", expert, *extra]


def _outcome(path):
    rows = (path / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    keep = [i for i, name in enumerate(header) if not name.endswith("_seconds")]
    store = DatasetStore(path / "dataset.h5")
    return [[r.split(",")[i] for i in keep] for r in rows], {k: store[k] for k in store.columns}


def _same_dataset(remote: dict, direct: dict) -> None:
    assert set(remote) == set(direct) | {"label_seconds"}
    for name, column in direct.items():
        assert remote[name].dtype == column.dtype and remote[name].tobytes() == column.tobytes(), (
            name
        )


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Recorded demonstrations (--initial-data): a short direct run's dataset, per env."""
    made: dict[str, object] = {}

    def make(expert: str):
        if expert not in made:
            out = tmp_path_factory.mktemp("demos") / expert
            done = cli_run(
                _args(expert, expert, "--initial-episodes", "1", "--iterations", "1"), out
            )
            assert done.returncode == 0, done.stderr
            made[expert] = out / "dataset.h5"
        return made[expert]

    return make


ONE_ITERATION = ["--initial-episodes", "0", "--iterations", "1"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The outcome of a one-iteration empty-start PointMass run labelled directly."""
    out = tmp_path_factory.mktemp("reference") / "direct"
    done = cli_run(_args("point-mass", "point-mass", *ONE_ITERATION), out)
    assert done.returncode == 0, done.stderr
    return _outcome(out)


@pytest.mark.parametrize(
    "expert, start",
    [("point-mass", "initial-data"), ("chain", "empty"), ("pixel-point", "initial-data")],
)
def test_run_labelled_through_the_api_equals_the_run_labelled_directly(
    tmp_path, demos, expert, start
):
    extra = (
        ["--initial-data", str(demos(expert))]
        if start == "initial-data"
        else ["--initial-episodes", "0"]
    )
    direct = cli_run(_args(expert, expert, *extra), tmp_path / "direct")
    assert direct.returncode == 0, direct.stderr
    with serving(tmp_path / "remote") as (base, token), Labeller(base, token, expert) as labeller:
        done = cli_run(_args("remote", expert, *extra), tmp_path / "remote")
    assert done.returncode == 0, done.stderr
    (metrics, data), (ref_metrics, ref_data) = (
        _outcome(tmp_path / "remote"),
        _outcome(tmp_path / "direct"),
    )
    assert metrics == ref_metrics
    _same_dataset(data, ref_data)
    queried = data["source"] == 1
    assert len(labeller.answered) == len(set(labeller.answered)) == queried.sum() > 0
    assert (
        np.all(data["label_seconds"][queried] >= 0)
        and np.isnan(data["label_seconds"][~queried]).all()
    )
    assert ("expert_input" in data) == (
        expert == "pixel-point"
    )  # privileged inputs travel with the query


def _wait_for(predicate, timeout: float = 120.0) -> None:
    end = time.time() + timeout
    while not predicate():
        assert time.time() < end, "timed out"
        time.sleep(0.1)


@pytest.mark.parametrize(
    "crash", ["loop-killed-while-waiting", "loop-killed-after-taking", "server-restarted"]
)
def test_either_side_killed_loses_no_accepted_label_and_asks_none_twice(tmp_path, reference, crash):
    args = _args("remote", "point-mass", *ONE_ITERATION)
    run_dir, answered = tmp_path / "remote", []
    with serving(run_dir) as (base, token):
        env = {"DADAGGER_CRASH_AT": "write:1"} if crash == "loop-killed-after-taking" else {}
        loop = cli_run(args, run_dir, env=env, background=True)
        _wait_for(lambda: call(base, "GET", "/api/v1/status", token)[1]["remaining"] > 0)
        total = call(base, "GET", "/api/v1/status", token)[1]["remaining"]
        budget = total if crash == "loop-killed-after-taking" else total // 2
        with Labeller(base, token, "point-mass", budget=budget) as first:
            _wait_for(lambda: len(first.answered) == budget)
        answered += first.answered
        if crash == "loop-killed-while-waiting":
            loop.send_signal(signal.SIGKILL)
        if crash != "server-restarted":
            loop.communicate(timeout=120)
            assert loop.returncode == -signal.SIGKILL
        assert (
            call(base, "GET", "/api/v1/status", token)[1]["labelled"] == budget
        )  # durable once accepted
    with serving(run_dir) as (base, token):  # a new server on the same directory: the same queue
        with Labeller(base, token, "point-mass") as rest:
            if crash == "server-restarted":  # the loop waited through the server's absence
                stderr = loop.communicate(timeout=120)[1]
                returncode = loop.returncode
            else:
                resumed = cli_run(args, run_dir, resume=True)
                stderr, returncode = resumed.stderr, resumed.returncode
        answered += rest.answered
    assert returncode == 0, stderr
    assert len(answered) == len(set(answered)) == total  # each state asked (and answered) once
    (metrics, data), (ref_metrics, ref_data) = _outcome(run_dir), reference
    assert metrics == ref_metrics
    _same_dataset(data, ref_data)


@pytest.fixture
def api(tmp_path):
    """A queue with three PointMass queries of iteration 1 and a server on it."""
    q = LabelQueue(tmp_path)
    space = {
        "type": "box",
        "shape": [2],
        "dtype": "float32",
        "low": [-1.0, -1.0],
        "high": [1.0, 1.0],
    }
    q.bind({"run": 1}, space)
    q.ask(
        1, [Query(j, f"{j:064x}", json.dumps([0.1 * j, 0.2]), "null", "[]", "[]") for j in range(3)]
    )
    with serving(tmp_path) as (base, token):
        yield base, token, q


def _ids(base, token) -> list[str]:
    status, body = call(base, "GET", "/api/v1/queries?limit=10", token)
    assert status == 200
    return [q["id"] for q in body["queries"]]


def test_every_request_without_the_right_token_gets_401(api):
    base, token, _ = api
    for path in ["/", "/api/v1/status", "/api/v1/queries", "/nowhere", "/../../etc/passwd"]:
        for bad in [None, "", token[:-1] + ("x" if token[-1] != "x" else "y"), token + "x"]:
            assert call(base, "GET", path, bad)[0] == 401
    assert call(base, "POST", "/api/v1/labels", None, {"labels": []})[0] == 401
    assert call(base, "GET", f"/api/v1/status?token={token}", None)[0] == 200  # the page's address


def test_serve_json_holds_the_token_readable_by_the_owner_only(api, tmp_path):
    base, token, _ = api
    info = json.loads((tmp_path / "serve.json").read_text())
    assert info["token"] == token and info["url"].startswith(base) and token in info["url"]
    assert stat.S_IMODE(os.stat(tmp_path / "serve.json").st_mode) == 0o600
    assert base.startswith("http://127.0.0.1:")


def test_queries_are_leased_so_two_labellers_never_get_the_same_state(api, monkeypatch):
    base, token, _ = api
    monkeypatch.setattr(queue_mod, "LEASE_SECONDS", 1.0)
    status, body = call(base, "GET", "/api/v1/queries?limit=2", token)
    assert status == 200 and body["remaining"] == 3
    first = [q["id"] for q in body["queries"]]
    assert (
        body["queries"][0]["action_space"]["type"] == "box"
        and body["queries"][0]["expert_input"] is None
    )
    second = _ids(base, token)
    assert len(first) == 2 and len(second) == 1 and not set(first) & set(second)
    assert _ids(base, token) == []
    assert call(base, "DELETE", f"/api/v1/labels/{first[0]}", token)[0] == 409  # nothing to undo
    time.sleep(1.1)  # the leases expired: back in the queue
    assert set(_ids(base, token)) == set(first + second)


@pytest.mark.parametrize(
    "label, status, words",
    [
        ({"action": [0.1]}, 400, "shape"),
        ({"action": [[0.1, 0.2]]}, 400, "shape"),
        ({"action": [0.1, 2.0]}, 400, "outside"),
        ({"action": [float("nan"), 0.0]}, 400, "NaN"),
        ({"action": [1e999, 0.0]}, 400, "NaN or infinite"),
        ({"action": ["0.1", 0.0]}, 400, "numbers"),
        ({"action": [True, 0.0]}, 400, "numbers"),
        ({"action": [0.1, 0.1], "seconds": -1}, 400, "seconds"),
        ({"action": [0.1, 0.1], "extra": 1}, 400, "unknown field"),
        ({"id": "1-0-nonexistent", "action": [0.1, 0.1]}, 404, "unknown query id"),
    ],
)
def test_a_bad_label_is_refused_by_name_and_nothing_of_its_request_is_stored(
    api, label, status, words
):
    base, token, q = api
    ids = _ids(base, token)
    good = {"id": ids[0], "action": [0.5, -0.5]}
    bad = {"id": ids[1], **label}
    raw = json.dumps({"labels": [good, bad]}).encode()  # NaN / Infinity as JSON numbers, as sent
    code, body = call(base, "POST", "/api/v1/labels", token, raw=raw)
    assert (
        code == status
        and words in body["error"]
        and "nothing of this request was stored" in body["error"]
    )
    assert body["problems"][0]["index"] == 1
    assert q.status()["labelled"] == 0


def test_labels_are_answered_once_resent_idempotently_and_an_undo_reopens_one(api):
    base, token, q = api
    ids = _ids(base, token)
    label = {"labels": [{"id": ids[0], "action": [0.5, -0.5]}]}
    assert call(base, "POST", "/api/v1/labels", token, label) == (
        200,
        {"accepted": 1, "already": 0},
    )
    # the same label again (a client that did not get the answer resends): accepted, once
    assert call(base, "POST", "/api/v1/labels", token, label) == (
        200,
        {"accepted": 0, "already": 1},
    )
    other = {"labels": [{"id": ids[0], "action": [0.25, -0.5]}]}
    code, body = call(base, "POST", "/api/v1/labels", token, other)
    assert code == 409 and "already answered, with another label" in body["error"]
    assert q.status()["labelled"] == 1
    dup = {"labels": [{"id": ids[1], "action": [0, 0]}, {"id": ids[1], "action": [0, 0]}]}
    assert call(base, "POST", "/api/v1/labels", token, dup)[0] == 400
    assert call(base, "DELETE", f"/api/v1/labels/{ids[0]}", token) == (200, {"retracted": 1})
    status = call(base, "GET", "/api/v1/status", token)[1]
    assert {k: status[k] for k in ("iteration", "asked", "labelled", "remaining", "leased")} == {
        "iteration": 1,
        "asked": 3,
        "labelled": 0,
        "remaining": 3,
        "leased": 3,
    }
    labels = [{"id": i, "action": [0.25, 0.5], "seconds": 1.5} for i in ids]
    assert call(base, "POST", "/api/v1/labels", token, {"labels": labels}) == (
        200,
        {"accepted": 3, "already": 0},
    )
    assert q.outstanding(1)[0] == 0
    assert q.take(1) == [([0.25, 0.5], 1.5)] * 3
    code, body = call(base, "DELETE", f"/api/v1/labels/{ids[0]}", token)
    assert code == 409 and "already in the dataset" in body["error"]
    assert call(base, "GET", "/api/v1/status", token)[1]["taken"] == 1


@pytest.mark.parametrize(
    "path",
    [
        "/api/v1/queries?limit=0",
        "/api/v1/queries?limit=101",
        "/api/v1/queries?limit=ten",
        "/api/v1/queries?limit=-1",
        "/api/v1/queries?context=2",
    ],
)
def test_limit_is_bounded(api, path):
    base, token, _ = api
    code, body = call(base, "GET", path, token)
    assert code == 400 and "must be an integer" in body["error"]


@pytest.mark.parametrize(
    "raw, status",
    [
        (b"{", 400),
        (b"\xff\xfe", 400),
        (b"[]", 400),
        (b'{"labels": 3}', 400),
        (b'{"labels": []}', 400),
        (b'{"labels": [], "x": 1}', 400),
        (b'{"labels": ' + b"[" * 100_000, 400),
    ],
)
def test_malformed_bodies_get_a_4xx_and_the_server_goes_on(api, raw, status):
    base, token, _ = api
    assert call(base, "POST", "/api/v1/labels", token, raw=raw)[0] == status
    assert call(base, "GET", "/api/v1/status", token)[0] == 200


def test_a_body_over_the_limit_gets_413_unread(api):
    base, token, _ = api
    host, port = base.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=5) as s:
        s.sendall(
            f"POST /api/v1/labels HTTP/1.1\r\nAuthorization: Bearer {token}\r\n"
            f"Content-Length: {(1 << 20) + 1}\r\n\r\n{{".encode()
        )
        assert s.recv(1000).startswith(b"HTTP/1.0 413")
    assert call(base, "GET", "/api/v1/status", token)[0] == 200


def test_garbage_on_the_socket_and_unknown_routes_never_stop_the_server(api):
    base, token, _ = api
    host, port = base.removeprefix("http://").split(":")
    for junk in [
        b"\x00\x01garbage\r\n\r\n",
        b"GET\r\n\r\n",
        b"POST /api/v1/labels HTTP/1.1\r\nContent-Length: 99\r\n\r\n{",
        b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n",
    ]:
        with socket.create_connection((host, int(port)), timeout=5) as s:
            s.sendall(junk)
            s.shutdown(socket.SHUT_WR)
            s.recv(1000)
    assert call(base, "GET", "/api/v1/nothing", token)[0] == 404
    assert call(base, "PUT", "/api/v1/labels", token, {})[0] == 405
    assert call(base, "GET", "/api/v1/labels/%2e%2e%2fstate.json", token)[0] == 405
    assert call(base, "DELETE", "/api/v1/labels/..%2f..%2fconfig.json", token)[0] == 404
    assert call(base, "GET", "/api/v1/status", token)[0] == 200


def test_the_page_is_served_with_a_strict_content_policy(api):
    import urllib.request

    base, token, _ = api
    with urllib.request.urlopen(f"{base}/?token={token}") as page:
        html = page.read().decode()
        policy = page.headers["Content-Security-Policy"]
    assert "default-src 'none'" in policy and page.headers["Referrer-Policy"] == "no-referrer"
    assert "innerHTML" not in html and "/api/v1/queries" in html


def test_a_resumed_ask_keeps_answers_and_refuses_a_changed_state(tmp_path):
    q = LabelQueue(tmp_path)
    q.bind({"run": 1}, {"type": "discrete", "n": 3})
    batch = [Query(j, f"{j:064x}", "[0]", "null", "[]", "[]") for j in range(2)]
    q.ask(4, batch)
    (leased, _), first = q.lease(1, context=False), batch[0].id(4)
    assert json.loads(leased[0])["id"] == first
    assert q.answer([{"id": first, "action": 2}]) == (1, 0)
    q.ask(4, batch)  # the loop resumed: the same states, nothing asked again
    assert q.outstanding(4)[0] == 1 and q.status()["labelled"] == 1
    with pytest.raises(UserError, match="differs from the state asked before"):
        q.ask(4, [Query(0, "f" * 64, "[1]", "null", "[]", "[]"), batch[1]])
    with pytest.raises(UserError, match="another config"):
        LabelQueue(tmp_path).bind({"run": 2}, {"type": "discrete", "n": 3})


@pytest.mark.parametrize(
    "space, action, expected",
    [
        ({"type": "discrete", "n": 3}, 2, 2),
        ({"type": "discrete", "n": 3}, [1], 1),
        ({"type": "discrete", "n": 3}, 2.0, 2),
        (
            {"type": "box", "shape": [1], "dtype": "float32", "low": [-1.0], "high": [1.0]},
            [1.0],
            [1.0],
        ),
    ],
)
def test_check_action_accepts(space, action, expected):
    assert check_action(space, action) == expected


@pytest.mark.parametrize("action", [3, -1, 1.5, True, "1", None, [1, 2], float("nan")])
def test_check_action_refuses_discrete(action):
    with pytest.raises(ValueError):
        check_action({"type": "discrete", "n": 3}, action)


def test_png_round_trips():
    from matplotlib.image import imread

    img = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    assert np.array_equal(
        (imread(io.BytesIO(png(img)), format="png") * 255).round().astype(np.uint8), img
    )


def test_remote_is_no_expert_outside_a_run():
    with pytest.raises(UserError, match="dadagger serve"):
        load_expert("remote")


def test_initial_data_must_carry_what_the_expert_reads(tmp_path, demos):
    point_mass = demos("point-mass")
    done = cli_run(
        _args("pixel-point", "pixel-point", "--initial-data", str(point_mass)), tmp_path / "a"
    )
    assert done.returncode == 2 and "expert_input" in done.stderr, done.stderr
    done = cli_run(_args("chain", "chain", "--initial-data", str(point_mass)), tmp_path / "b")
    assert done.returncode == 2 and "--initial-data" in done.stderr, done.stderr


def test_a_vector_state_travels_with_its_replayed_picture_and_the_frames_around_it(tmp_path):
    from matplotlib.image import imread

    from dadagger import RunConfig
    from dadagger.algorithm.rollout import run_episodes
    from dadagger.envs import make_env
    from dadagger.interfaces.remote.expert import MAX_SIDE, RemoteExpert

    cfg = RunConfig(env="Pendulum-v1", expert="remote", max_episode_steps=12)
    envs = [make_env("Pendulum-v1", max_episode_steps=12) for _ in range(2)]
    rng = np.random.default_rng(0)
    eps = run_episodes(
        envs,
        lambda obs, _: rng.uniform(-2, 2, (len(obs), 1)).astype(np.float32),
        [5, 6],
        record_expert_input=False,
    )
    remote = RemoteExpert.open(
        tmp_path,
        envs[0].action_space,
        run=cfg.to_dict(),
        template=None,
        make_env=lambda **kw: make_env("Pendulum-v1", max_episode_steps=12, **kw),
    )
    assert not remote.uses_privileged  # Pendulum gives no expert_input
    picked = np.array([2, 11, 12 + 7])  # episode 0, steps 2 and 11 (its last); episode 1, step 7
    remote.describe(1, eps, picked, np.array([5, 6]))
    _, queries = remote._asked
    frames = [json.loads(q.frames) for q in queries]
    after = [json.loads(q.frames_after) for q in queries]
    # the state and up to 4 before it, up to 4 after it, within its episode
    assert [len(f) for f in frames] == [3, 5, 5] and [len(f) for f in after] == [4, 0, 4]
    assert json.loads(queries[2].context) == eps.obs[12 + 3 : 12 + 7].tolist()
    env = make_env("Pendulum-v1", render_mode="rgb_array", max_episode_steps=12)
    env.reset(seed=6)
    stride = -(-500 // MAX_SIDE)
    renders = {}
    for t in range(12):
        renders[t] = env.render()[::stride, ::stride]
        env.step(eps.actions[12 + t])
    for t, url in [(7, frames[2][-1]), (8, after[2][0]), (11, after[2][-1])]:
        picture = imread(io.BytesIO(base64.b64decode(url.split(",", 1)[1])), format="png")
        assert np.array_equal((picture * 255).round().astype(np.uint8), renders[t]), t
    # a replay that leaves the recorded states before the state: no picture at all, rather than
    # an earlier state's shown as its own
    obs = eps.obs.copy()
    obs[12 + 5] += 1.0
    remote.describe(1, dataclasses.replace(eps, obs=obs), picked[2:], np.array([5, 6]))
    assert [(q.frames, q.frames_after) for q in remote._asked[1]] == [("[]", "[]")]
    remote.close()


OUTSIDE = '''
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Drift(gym.Env):
    """A state that drifts; only the privileged record says how fast."""

    def __init__(self):
        self.observation_space = spaces.Box(-5, 5, (3,), np.float32)
        self.action_space = spaces.Box(-1, 1, (2,), np.float32)

    def _info(self):
        return {"expert_input": np.array([self.drift, self.x[0]], np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        self.drift = np.float32(self.np_random.uniform(-0.1, 0.1))
        return self.x.copy(), self._info()

    def step(self, a):
        push = 0.3 * np.array([a[0], a[1], a[0] - a[1]], np.float32)
        self.x = np.clip(self.x + push + self.drift, -5, 5).astype(np.float32)
        reward, terminated = -float(np.abs(self.x).sum()), bool(np.abs(self.x).max() > 4)
        return self.x.copy(), reward, terminated, False, self._info()


gym.register("outside/Drift-v0", entry_point=Drift, max_episode_steps=15)


def answer(expert_input):
    drift, x = expert_input[..., 0], expert_input[..., 1]
    return np.clip(np.stack([-3 * x - drift, 10 * drift], axis=-1), -1, 1).astype(np.float32)


class Expert:
    uses_privileged = True

    def __call__(self, inputs):
        return answer(np.asarray(inputs, np.float32))
'''


def test_an_env_and_expert_from_outside_the_package_labelled_through_the_api(tmp_path):
    import importlib.util

    (tmp_path / "outside.py").write_text(OUTSIDE)
    spec = importlib.util.spec_from_file_location("outside_answers", tmp_path / "outside.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    args = [*BASE, "--env", "outside/Drift-v0", "--initial-episodes", "0", "--method", "dagger"]
    direct = cli_run([*args, "--expert", f"{tmp_path / 'outside.py'}:Expert"], tmp_path / "direct")
    assert direct.returncode == 0, direct.stderr

    def program(q):
        return module.answer(np.asarray(q["expert_input"], np.float32)).tolist()

    with serving(tmp_path / "remote") as (base, token), Labeller(base, token, program) as labeller:
        done = cli_run(
            [*args, "--expert", f"remote:{tmp_path / 'outside.py'}:Expert"], tmp_path / "remote"
        )
    assert done.returncode == 0, done.stderr
    (metrics, data), (ref_metrics, ref_data) = (
        _outcome(tmp_path / "remote"),
        _outcome(tmp_path / "direct"),
    )
    assert metrics == ref_metrics and len(labeller.answered) == len(data["obs"]) > 0
    _same_dataset(data, ref_data)


def test_initial_data_reads_a_parquet_export_as_the_dataset_it_came_from(tmp_path, demos):
    pytest.importorskip("pyarrow")  # the export extra
    from dadagger.envs import make_env
    from dadagger.interfaces.remote.initial import load_initial
    from dadagger.storage import export

    h5 = demos("pixel-point")
    parquet = export.export_parquet(h5.parent, tmp_path / "demos.parquet")
    env = make_env("dadagger/PixelPoint-v0")
    a, b = (
        load_initial(p, env.observation_space, env.action_space, expert_input=True)
        for p in (h5, parquet)
    )
    for name in ("obs", "expert_input", "actions"):
        assert (
            getattr(a, name).tobytes() == getattr(b, name).tobytes() and len(getattr(a, name)) > 0
        )
