"""The label server's API beyond the queue's contract: leases that belong to a page, released and
renewed; every method answered as documented; labellers' own tokens; TLS; the page's lean form of
an image query; a queue of the first version opened by this one."""

import base64
import json
import sqlite3
import ssl
import subprocess
import threading
import time
import urllib.request

import numpy as np
import pytest

from dadagger.interfaces.remote import queue as queue_mod
from dadagger.interfaces.remote import schema
from dadagger.interfaces.remote.expert import _png_url
from dadagger.interfaces.remote.queue import LabelQueue, Query
from dadagger.interfaces.remote.server import (
    add_labellers,
    labeller_report,
    open_server,
    read_labellers,
    revoke_labellers,
)
from tests.remote_helpers import call, fill_queue, serving


@pytest.fixture
def api(tmp_path):
    fill_queue(tmp_path, 3)
    with serving(tmp_path) as (base, token):
        yield base, token, tmp_path


def _lease(base, token, holder, limit=2):
    status, body = call(base, "GET", f"/api/v1/queries?limit={limit}&holder={holder}", token)
    assert status == 200
    return [q["id"] for q in body["queries"]]


def test_a_page_gets_its_own_leases_back_and_others_see_who_holds_them(api):
    base, token, _ = api
    mine = _lease(base, token, "tab-a")
    assert len(mine) == 2 and _lease(base, token, "tab-a") == mine  # a reload: the same ones
    assert _lease(base, token, "tab-b") == ["1-2-000000000000"]
    status = call(base, "GET", "/api/v1/status?holder=tab-c", token)[1]
    assert status["held_by_others"] == 3 and status["held_by_you"] == 0
    assert 0 < status["free_in"] <= queue_mod.LEASE_SECONDS
    assert _lease(base, token, "tab-c") == []


def test_a_heartbeat_renews_a_lease_and_a_silent_holder_loses_it(api, monkeypatch):
    base, token, _ = api
    monkeypatch.setattr(queue_mod, "LEASE_SECONDS", 1.0)
    a = _lease(base, token, "tab-a", limit=1)
    _lease(base, token, "tab-b", limit=1)
    for _ in range(3):  # a beating page keeps its lease past its length
        time.sleep(0.5)
        status, body = call(base, "POST", "/api/v1/heartbeat", token, {"holder": "tab-a"})
        assert status == 200 and body["held_by_you"] == 1
    got = _lease(base, token, "tab-c", limit=3)
    assert a[0] not in got and "1-1-000000000000" in got  # b's went silent: free again


def test_release_gives_back_at_once_after_a_grace_or_as_a_skip(api):
    base, token, _ = api
    a = _lease(base, token, "tab-a", limit=3)
    body = {"holder": "tab-a", "ids": [a[0]], "skipped": True}
    assert call(base, "POST", "/api/v1/release", token, body) == (200, {"released": 1})
    assert _lease(base, token, "tab-a", limit=3) == a[1:]  # not back to its skipper at once
    assert _lease(base, token, "tab-b", limit=3) == [a[0]]  # the others get it first
    grace = {"holder": "tab-a", "after_seconds": 10}  # a closing page: maybe a reload
    assert call(base, "POST", "/api/v1/release", token, grace) == (200, {"released": 2})
    assert _lease(base, token, "tab-c") == [] and _lease(base, token, "tab-a") == a[1:]
    assert call(base, "POST", "/api/v1/release", token, {"holder": "tab-a"})[1]["released"] == 2
    assert _lease(base, token, "tab-c") == a[1:]
    for bad in [
        {},
        {"holder": "a b"},
        {"holder": "a", "after_seconds": 11},
        {"holder": "a", "x": 1},
    ]:
        assert call(base, "POST", "/api/v1/release", token, bad)[0] == 400


@pytest.mark.parametrize("method", ["PATCH", "OPTIONS", "PUT", "TRACE"])
def test_every_method_gets_the_token_check_then_a_405_in_json(api, method):
    base, token, _ = api
    assert call(base, method, "/api/v1/labels", None) == (
        401,
        {"error": "missing or wrong token: send 'Authorization: Bearer TOKEN' (see serve.json)"},
    )
    status, body = call(base, method, "/api/v1/labels", token)
    assert status == 405 and body["error"].endswith("use GET or POST")
    request = urllib.request.Request(
        base + "/api/v1/status", method="HEAD", headers={"Authorization": f"Bearer {token}"}
    )
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(request, timeout=10)
    assert err.value.code == 405


def test_a_huge_integer_gets_a_plain_message(api):
    base, token, _ = api
    raw = b'{"labels": [{"id": "1-0-000000000000", "action": [' + b"9" * 5000 + b", 0]}]}"
    status, body = call(base, "POST", "/api/v1/labels", token, raw=raw)
    assert status == 400 and body["error"] == "body has an integer of over 4300 digits"
    assert "sys." not in body["error"]


def test_each_labeller_has_a_revocable_token_and_their_labels_carry_their_name(api):
    base, token, run_dir = api
    tokens = add_labellers(run_dir, ["ana", "ben"])
    assert add_labellers(run_dir, ["ana"]) == tokens  # kept across restarts
    ids = _lease(base, token, "x", limit=3)
    for name, qid in [("ana", ids[0]), ("ana", ids[1]), ("ben", ids[2])]:
        label = {"labels": [{"id": qid, "action": [0.0, 0.0], "seconds": 2.0 + len(name)}]}
        assert call(base, "POST", "/api/v1/labels", tokens[name], label)[0] == 200
    body = call(base, "GET", "/api/v1/labellers", tokens["ben"])[1]
    assert body["labellers"] == [
        {"labeller": "ana", "labels": 2, "median_seconds": 5.0},
        {"labeller": "ben", "labels": 1, "median_seconds": 5.0},
    ]
    assert call(base, "GET", "/api/v1/status", tokens["ana"])[1]["labeller"] == "ana"
    assert revoke_labellers(run_dir, ["ben", "carl"]) == ["carl"]
    assert call(base, "GET", "/api/v1/status", tokens["ben"])[0] == 401  # at once
    assert list(read_labellers(run_dir)) == ["ana"]
    report = labeller_report(run_dir).splitlines()
    assert report[1].split() == ["ana", "2", "5.00"] and report[2].split() == ["ben", "1", "5.00"]


def test_serve_over_tls(tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj",
         "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
         "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True,
    )  # fmt: skip
    fill_queue(tmp_path / "run", 1)
    server = open_server(tmp_path / "run", port=0, certfile=cert, keyfile=key)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        assert server.url.startswith("https://127.0.0.1:")
        context = ssl.create_default_context(cafile=str(cert))
        request = urllib.request.Request(
            server.url.replace("/?token=", "/api/v1/status?token="), method="GET"
        )
        with urllib.request.urlopen(request, context=context, timeout=10) as r:
            assert json.loads(r.read())["asked"] == 1
        plain = server.url.replace("https://", "http://")
        with pytest.raises(OSError):
            urllib.request.urlopen(plain, timeout=5)
    finally:
        server.shutdown()
        server.server_close()


def test_an_image_query_reaches_the_page_as_one_png_not_a_pixel_array(tmp_path):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (96, 96, 3), dtype=np.uint8) for _ in range(7)]
    queue = LabelQueue(tmp_path)
    queue.bind({"run": 1}, {"type": "discrete", "n": 3})
    obs = json.dumps(frames[4].tolist())  # 4 before the state, 2 after
    urls = [_png_url(f) for f in frames]
    before, after = json.dumps(urls[:5]), json.dumps(urls[5:])
    query = Query(0, "0" * 64, obs, "[0.5]", "[]", before, "2", True, frames_after=after)
    queue.ask(1, [query])
    with serving(tmp_path) as (base, token):
        status, body = call(base, "GET", "/api/v1/queries?view=page&context=1&holder=p", token)
        query = body["queries"][0]
        assert query["obs"] is None and query["obs_is_image"] and query["picture"] == urls[4]
        assert query["frames_before"] == 4 and query["frames_after"] == 2
        assert query["learner_action"] == 2 and query["context"] == []
        png = base64.b64decode(query["picture"].split(",")[1])
        assert png.startswith(b"\x89PNG") and len(png) < 96 * 96 * 3 + 1000  # noise: raw-sized
        status, full = call(base, "GET", f"/api/v1/queries/{query['id']}?context=1", token)
        assert status == 200 and full["frames"] == urls[:5] and full["frames_after"] == urls[5:]
        assert full["obs"][0][0] == list(frames[4][0, 0])
        # the clip the page plays: the frames only, no pixel array
        status, clip = call(base, "GET", f"/api/v1/queries/{query['id']}?view=clip", token)
        assert (status, clip) == (
            200,
            {"id": query["id"], "frames": urls[:5], "frames_after": urls[5:]},
        )
        assert call(base, "GET", "/api/v1/queries/nope", token)[0] == 404
        assert call(base, "GET", f"/api/v1/queries/{query['id']}?view=page", token)[0] == 400
        assert call(base, "GET", "/api/v1/queries?view=huge", token)[0] == 400


def test_a_queue_of_the_first_version_opens_with_its_answers(tmp_path):
    frame = "data:image/png;base64,iVBORw0KGgo="
    with sqlite3.connect(tmp_path / "queries.db") as con:
        con.executescript(schema.SCHEMA)
        con.execute(
            "INSERT INTO queries (id, iteration, position, digest, obs, expert_input, context, "
            "frames, asked_at, action) VALUES ('1-0-x', 1, 0, 'x', '[0]', 'null', '[]', ?, 0, "
            "'1')",
            (json.dumps([frame]),),
        )
    queue = LabelQueue(tmp_path)
    assert queue.status()["labelled_total"] == 1
    assert queue.labellers() == [{"labeller": None, "labels": 1, "median_seconds": None}]
    clip = json.loads(queue.query("1-0-x", context=False, clip=True))
    assert clip == {"id": "1-0-x", "frames": [frame], "frames_after": []}  # none recorded then


def test_the_latest_label_of_a_near_identical_state_is_offered_with_its_labeller(tmp_path):
    from dadagger.interfaces.remote.similar import batch_features, similar_labels

    batch = batch_features([(q, "null", "[0.5, 1.0]") for q in "abc"])
    answered = [("b", "[0.3]", "ana"), ("a", "[-0.7]", None)]  # the latest first
    assert similar_labels(batch, answered, ["c"]) == {"c": {"label": [0.3], "by": "ana"}}
    queue = fill_queue(tmp_path, 3)
    queue.db.execute("UPDATE queries SET obs = '[0.5, -0.5]'")
    ids = [f"1-{j}-000000000000" for j in range(3)]
    queue.answer([{"id": ids[1], "action": [0.3, 0.0]}], "ana")
    time.sleep(0.01)
    queue.answer([{"id": ids[0], "action": [-0.7, 0.0]}], "ben")
    (page,), _ = queue.lease(1, context=True, holder="p", page=True)
    assert json.loads(page)["similar_label"] == [-0.7, 0.0]  # ben's: the latest, not position 0's
    assert json.loads(page)["similar_by"] == "ben"


def test_a_holders_labels_of_a_batch_not_taken_come_back_for_its_undo(api):
    base, token, run_dir = api
    ids = _lease(base, token, "tab-a", limit=3)
    for qid, x in [(ids[1], 0.5), (ids[0], 0.25)]:
        body = {"labels": [{"id": qid, "action": [x, 0.0], "seconds": 1.5}], "holder": "tab-a"}
        assert call(base, "POST", "/api/v1/labels", token, body)[0] == 200
    label = {"labels": [{"id": ids[2], "action": [0.0, 0.0]}], "holder": "tab-b"}
    assert call(base, "POST", "/api/v1/labels", token, label)[0] == 200
    status, body = call(base, "GET", "/api/v1/labels?holder=tab-a", token)
    assert status == 200 and [(x["id"], x["action"]) for x in body["labels"]] == [
        (ids[1], [0.5, 0.0]),
        (ids[0], [0.25, 0.0]),
    ]  # oldest first, each with its query in the page's form
    assert (
        body["labels"][0]["query"]["id"] == ids[1] and "similar_label" in body["labels"][0]["query"]
    )
    assert call(base, "DELETE", f"/api/v1/labels/{ids[0]}?holder=tab-a", token)[0] == 200
    assert [
        x["id"] for x in call(base, "GET", "/api/v1/labels?holder=tab-a", token)[1]["labels"]
    ] == [ids[1]]
    again = {"labels": [{"id": ids[0], "action": [0.0, 0.0]}], "holder": "tab-b"}
    assert call(base, "POST", "/api/v1/labels", token, again)[0] == 200
    LabelQueue(run_dir).take(1)  # once the loop took the batch: nothing to undo
    assert call(base, "GET", "/api/v1/labels?holder=tab-a", token)[1]["labels"] == []
    assert call(base, "GET", "/api/v1/labels", token)[0] == 400  # a holder is needed
    bad = {"labels": [{"id": ids[0], "action": [0.0, 0.0]}], "holder": "a b"}
    assert call(base, "POST", "/api/v1/labels", token, bad)[0] == 400


def test_status_says_what_a_holder_skipped_and_which_leases_went_silent(api, monkeypatch):
    base, token, _ = api
    _lease(base, token, "tab-b", limit=1)  # tab-b's, alive
    a = _lease(base, token, "tab-a", limit=2)
    skip = {"holder": "tab-a", "ids": [a[0]], "skipped": True}
    assert call(base, "POST", "/api/v1/release", token, skip)[0] == 200
    status = call(base, "GET", "/api/v1/status?holder=tab-a", token)[1]
    assert status["skipped_by_you"] == 1 and 0 < status["back_in"] <= queue_mod.SKIP_SECONDS
    assert status["held_by_others"] == 1 and status["held_by_others_silent"] == 0
    assert status["silent_free_in"] is None
    monkeypatch.setattr(queue_mod, "SILENT_SECONDS", 0.0)  # tab-b not heard from since
    time.sleep(0.05)
    status = call(base, "GET", "/api/v1/status?holder=tab-a", token)[1]
    assert status["held_by_others_silent"] == 1
    assert 0 < status["silent_free_in"] <= queue_mod.LEASE_SECONDS


def test_a_wrong_token_on_the_page_reads_as_a_page(api):
    base, _, _ = api
    request = urllib.request.Request(base + "/?token=wrong", headers={"Accept": "text/html"})
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(request, timeout=10)
    assert err.value.code == 401 and err.value.headers["Content-Type"].startswith("text/html")
    assert b"ask the run's owner" in err.value.read()
    assert call(base, "GET", "/api/v1/status", "wrong")[0] == 401  # the API's stays JSON


def test_serve_on_every_interface_prints_addresses_a_tablet_can_open(tmp_path):
    fill_queue(tmp_path, 1)
    server = open_server(tmp_path, host="0.0.0.0", port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        urls = server.urls
        assert urls and not any("0.0.0.0" in u for u in urls) and server.url == urls[0]
        for url in urls:  # each one this machine's own, each one answering
            status_url = url.replace("/?token=", "/api/v1/status?token=")
            with urllib.request.urlopen(status_url, timeout=10) as r:
                assert json.loads(r.read())["asked"] == 1
    finally:
        server.shutdown()
        server.server_close()


def test_a_second_serve_of_a_run_is_refused_in_one_line(tmp_path):
    import sys

    fill_queue(tmp_path, 1).close()
    command = [
        sys.executable,
        "-m",
        "dadagger.interfaces.cli",
        "serve",
        str(tmp_path),
        "--port",
        "0",
    ]
    started = [
        subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]  # at the same moment
    try:
        time.sleep(1)
        deadline = time.time() + 30
        while sum(p.poll() is None for p in started) > 1 and time.time() < deadline:
            time.sleep(0.1)
        live = [p for p in started if p.poll() is None]
        assert len(live) == 1
        refused = next(p for p in started if p.poll() is not None)
        err = refused.communicate()[1]
        assert refused.returncode == 2 and len(err.strip().splitlines()) == 1, err
        assert "is served already" in err and "Traceback" not in err
        with pytest.raises(Exception, match="is served already"):
            open_server(tmp_path, port=0)
    finally:
        for p in started:
            p.kill()
            p.communicate()
    server = open_server(tmp_path, port=0)  # its server gone: serving again is fine
    server.server_close()
