"""The labelling page measured in headless Chromium: key presses per label of a scripted labeller
that answers like the built-in expert, how long the queries of a closed tab stay locked, and
the bytes of a query as the page gets it, and of its clip. Runs against whichever dadagger is
first on the path (so that the code before a change can be measured with the same script).

    PYTHONPATH=src python results/labelling/measure.py presses --env point-mass --out X.json
    PYTHONPATH=src python results/labelling/measure.py presses --env car-racing --out X.json
    PYTHONPATH=src python results/labelling/measure.py lease --out X.json
    PYTHONPATH=src python results/labelling/measure.py payload --out X.json

The labeller reads the right answer from the queue (the built-in expert applied to the queried
state: what a person who knows the task would want), then reaches it on the page with the fewest
inputs its controls allow: arrow presses (small step 1/40 of the range, Shift 1/10), or, where the
page lets one type into the highlighted box without clicking it, typing the value (and, where its
help says the arrows act in a box too, going on with arrows without leaving the box first); a
value counts as reached within half a small step (1/80 of the range). Every key press, click or
tap counts. Enter submits. It reads the page 0.3 s after a query shows (a quick person's
reaction).
"""

from __future__ import annotations

import argparse
import base64
import itertools
import json
import os
import shutil
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REACTION = 0.3  # seconds from a query's showing to the first key: a person's, at the quickest
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"]
ENVS = {
    "point-mass": {
        "env": "dadagger/PointMass-v0",
        "expert": "point-mass",
        "args": ["--hidden", "32", "--epochs", "30", "--max-episode-steps", "30"],
    },
    "car-racing": {
        "env": "dadagger/CarRacing-v0",
        "expert": "car-racing-pid",
        "args": [
            "--env-kwargs",
            "obs_size=48",
            "action_repeat=3",
            "--cnn-channels",
            "8",
            "16",
            "--hidden",
            "32",
            "--epochs",
            "10",
            "--max-episode-steps",
            "40",
        ],
    },
}


def dadagger(*args: str, **kw) -> subprocess.CompletedProcess | subprocess.Popen:
    command = [sys.executable, "-m", "dadagger.interfaces.cli", *args]
    env = os.environ | {"DADAGGER_UNDO_SECONDS": "1"}
    if kw.get("background"):
        return subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    return subprocess.run(command, env=env, capture_output=True, text=True, check=True)


def serving(run_dir: Path):
    from dadagger.interfaces.remote.server import open_server

    server = open_server(run_dir, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    host, port = server.server_address[:2]
    return server, f"http://{host}:{port}/?token={server.token}"


def browser(p):
    return p.chromium.launch(executable_path=shutil.which("chromium"), args=FLAGS)


def target_of(name: str, db: Path, qid: str) -> np.ndarray:
    """The built-in expert's answer to the queried state."""
    with sqlite3.connect(db) as con:
        obs, exp_in = con.execute(
            "SELECT obs, expert_input FROM queries WHERE id = ?", (qid,)
        ).fetchone()
    if name == "point-mass":
        from dadagger.envs.toy import point_mass_expert

        return point_mass_expert(np.array(json.loads(obs), np.float32)).reshape(-1)
    from dadagger.experts.car_racing_pid import CarRacingPID

    return CarRacingPID()(np.array([json.loads(exp_in)], np.float32)).reshape(-1)


def arrow_plan(shown: float, target: float, low: float, high: float) -> list[str] | None:
    """The fewest arrow presses from ``shown`` to within 1/80 of the range of ``target``."""
    small, fast, tol = (high - low) / 40, (high - low) / 10, (high - low) / 80
    best = None
    for n_fast, n_small in itertools.product(range(-20, 21), range(-4, 5)):
        v = shown
        for _ in range(abs(n_fast)):
            v = min(high, max(low, v + np.sign(n_fast) * fast))
        for _ in range(abs(n_small)):
            v = min(high, max(low, v + np.sign(n_small) * small))
        if abs(v - target) <= tol + 1e-9 and (
            best is None or abs(n_fast) + abs(n_small) < len(best)
        ):
            best = ["Shift+Arrow" + ("Right" if n_fast > 0 else "Left")] * abs(n_fast) + [
                "Arrow" + ("Right" if n_small > 0 else "Left")
            ] * abs(n_small)
    return best


def typed(target: float, low: float, high: float) -> str:
    tol = (high - low) / 80
    for digits in range(4):
        text = f"{target:.{digits}f}"
        if abs(float(text) - target) <= tol:
            return (
                "0" if float(text) == 0 else text.rstrip("0").rstrip(".") if "." in text else text
            )
    return f"{target:.3f}"


def plan(
    shown: list[float], target: np.ndarray, low, high, can_type: bool, arrows_in_box: bool = False
) -> list[str]:
    """The shortest key sequence over the dimensions, each left, nudged or typed;
    ``arrows_in_box``: the arrows act in a box too (take its number, then pick or nudge), else
    Escape leaves the box first."""
    best: list[str] | None = None
    target = np.clip(target, low, high)  # a value out of range is typed as the range's end
    for methods in itertools.product(
        ("arrows", "type") if can_type else ("arrows",), repeat=len(shown)
    ):
        keys, focus, in_box = [], 0, False
        for k, method in enumerate(methods):
            if abs(shown[k] - target[k]) <= (high[k] - low[k]) / 80 + 1e-9:
                continue
            if method == "arrows":
                if in_box and not arrows_in_box:
                    keys.append("Escape")
                in_box = False
                keys += ["ArrowDown" if k > focus else "ArrowUp"] * abs(k - focus)
                keys += arrow_plan(shown[k], float(target[k]), low[k], high[k]) or ["?"] * 99
            else:
                keys += (["Tab"] if in_box else ["ArrowDown"]) * abs(k - focus) if k > focus else []
                keys += list(typed(float(target[k]), low[k], high[k]))
                in_box = True
            focus = k
        keys.append("Enter")
        if best is None or len(keys) < len(best):
            best = keys
    assert best is not None
    return best


def remote_run(spec: dict, args: list[str], work: Path, suffix: str):
    """One episode of the built-in expert as demonstrations (``work/demo{suffix}``), then a
    remote run from it (``work/person{suffix}``) served and started in the background: the run
    directory, the server, its URL and the loop's process."""
    common = ["--env", spec["env"], *args, "--quiet", "--eval-episodes", "1"]
    demo = work / f"demo{suffix}"
    dadagger(
        "run", *common, "--expert", spec["expert"], "--initial-episodes", "1",
        "--iterations", "1", "--rollout-episodes", "1", "--method", "dagger", "--out", str(demo),
    )  # fmt: skip
    run_dir = work / f"person{suffix}"
    server, url = serving(run_dir)
    loop = dadagger(
        "run", *common, "--expert", "remote", "--initial-data", str(demo / "dataset"),
        "--iterations", "1", "--rollout-episodes", "1", "--method", "dagger", "--out",
        str(run_dir), background=True,
    )  # fmt: skip
    return run_dir, server, url, loop


def presses(name: str, work: Path) -> dict:
    from playwright.sync_api import sync_playwright

    spec = ENVS[name]
    run_dir, server, url, loop = remote_run(spec, spec["args"], work, "")
    db = run_dir / "queries.db"
    records, previous = [], ""
    with sync_playwright() as p:
        chromium = browser(p)
        page = chromium.new_page(viewport={"width": 1280, "height": 900})
        page.goto(url)
        can_type = arrows_in_box = None  # from the help, once a query shows it
        deadline = time.time() + 900
        while time.time() < deadline:
            qid = page.locator("#qid").text_content() or ""
            if not qid or qid == previous:
                if loop.poll() is not None:
                    break
                time.sleep(0.1)
                continue
            time.sleep(REACTION)
            if can_type is None:
                words = page.locator("#help").text_content() or ""
                can_type, arrows_in_box = "typing a number" in words, "in a box too" in words
            boxes = page.locator(".dim input[type=number]")
            shown = [float(boxes.nth(k).input_value()) for k in range(boxes.count())]
            low = [float(boxes.nth(k).get_attribute("min")) for k in range(boxes.count())]
            high = [float(boxes.nth(k).get_attribute("max")) for k in range(boxes.count())]
            target = target_of(name, db, qid)
            keys = plan(shown, target, low, high, bool(can_type), bool(arrows_in_box))
            for key in keys:
                page.keyboard.press(key)
            records.append(
                {"id": qid, "presses": len(keys), "keys": keys, "target": target.tolist()}
            )
            previous = qid
        chromium.close()
    _, err = loop.communicate(timeout=600)
    server.shutdown()
    server.server_close()
    assert loop.returncode == 0, err.decode()[-2000:]
    with sqlite3.connect(db) as con:
        stored = dict(con.execute("SELECT id, action FROM queries"))
    errors = [
        float(np.max(np.abs(np.array(json.loads(stored[r["id"]])) - r["target"]))) for r in records
    ]
    counts = [r["presses"] for r in records]
    ids = [r["id"] for r in records]
    return {
        "env": name,
        "labels": len(records),
        "shown_again": len(ids) - len(set(ids)),  # a page defect: a labelled query shown again
        "median_presses": statistics.median(counts),
        "mean_presses": round(statistics.mean(counts), 2),
        "max_presses": max(counts),
        "accept_as_shown": sum(c == 1 for c in counts),
        "max_label_error": round(max(errors), 4),
        "page_lets_one_type": can_type,
        "arrows_act_in_a_box": arrows_in_box,
        "labels_detail": records,
    }


def lease(work: Path, block_release: bool) -> dict:
    """Tab A holds both queries of a batch, tab B waits; A closes (or, with ``block_release``,
    loses the network first: no release arrives): seconds until B is shown one of them."""
    from playwright.sync_api import expect, sync_playwright

    from dadagger.interfaces.remote.queue import LabelQueue, Query

    run_dir = work / ("lease-blocked" if block_release else "lease")
    run_dir.mkdir()
    queue = LabelQueue(run_dir)
    queue.bind({"run": 1}, {"type": "discrete", "n": 3})
    queue.ask(1, [Query(j, f"{j:064x}", "[0.5, 0.5]", "null", "[]", "[]") for j in range(2)])
    if hasattr(queue, "loop_seen"):
        queue.loop_seen()  # as a live loop does
    server, url = serving(run_dir)
    with sync_playwright() as p:
        chromium = browser(p)
        a = chromium.new_context().new_page()
        a.goto(url)
        expect(a.locator("#qid")).not_to_have_text("", timeout=30_000)
        time.sleep(4)  # A has leased both (prefetch)
        b = chromium.new_context().new_page()
        b.goto(url)
        time.sleep(4)
        waiting_text = (
            b.locator("#runstate").text_content()
            if b.locator("#runstate").count()
            else b.locator("#waiting").text_content()
        )
        assert (b.locator("#qid").text_content() or "") == "", "B got a query while A held both"
        start = time.time()
        if block_release:  # cut off, then gone: no release arrives, no heartbeat
            a.context.set_offline(True)
        a.context.close()
        try:
            expect(b.locator("#qid")).not_to_have_text("", timeout=330_000)
            seconds = round(time.time() - start, 1)
        except AssertionError:
            seconds = None
        chromium.close()
    server.shutdown()
    server.server_close()
    return {
        "closed_tab": "cut off, then closed: no release" if block_release else "closed",
        "seconds_until_offered_to_another_tab": seconds,
        "waiting_tab_said": (waiting_text or "").strip(),
    }


def payload(work: Path) -> dict:
    """Bytes of one 96x96 Car Racing query as the page fetches it, and of its clip."""
    import urllib.error
    import urllib.request

    spec = ENVS["car-racing"]
    args = [a if a != "obs_size=48" else "obs_size=96" for a in spec["args"]]
    _, server, url, loop = remote_run(spec, args, work, "96")
    base, token = url.split("/?token=")
    auth = {"Authorization": f"Bearer {token}"}

    def get(path: str) -> bytes | None:
        try:
            with urllib.request.urlopen(urllib.request.Request(base + path, headers=auth)) as r:
                return r.read()
        except urllib.error.HTTPError:
            return None

    # the same queries in both forms (one holder), each form's bytes per query
    forms = {
        "api_with_context": "/api/v1/queries?limit=100&context=1&holder=measure",
        "page": "/api/v1/queries?limit=100&context=1&view=page&holder=measure",
    }
    deadline, sizes = time.time() + 600, {}
    while time.time() < deadline and not sizes:
        time.sleep(1)
        first = get(forms["api_with_context"]) or b'{"queries": []}'
        if not json.loads(first)["queries"]:
            continue
        for key, path in forms.items():
            body = first if key == "api_with_context" else get(path)
            if body is None:  # an older server: no page form
                continue
            queries = json.loads(body)["queries"]
            if not queries or ("picture" not in queries[0] and key == "page"):
                continue  # an older server: "view" unknown, the queries leased already
            sizes[key] = {"queries": len(queries), "bytes_per_query": len(body) // len(queries)}
            if key == "page":
                pngs = [len(base64.b64decode(q["picture"].split(",")[-1])) for q in queries]
                sizes[key]["median_png_bytes"] = int(np.median(pngs))
                sizes[key]["max_bytes_of_one_query"] = max(len(json.dumps(q)) for q in queries)
                sizes["clip"] = clip_sizes(get, [q["id"] for q in queries])
    loop.kill()
    loop.communicate()
    server.shutdown()
    server.server_close()
    return {"env": "dadagger/CarRacing-v0 obs_size=96", "forms": sizes}


def clip_sizes(get, ids: list[str]) -> dict:
    """Bytes the page fetches to play each query's clip (P): ``view=clip``, or, from a server
    without it (the code before the frames after the state), the API's form with context, as
    that page fetched it."""
    sizes, frames = [], []
    for qid in ids:
        body = get(f"/api/v1/queries/{qid}?view=clip") or b"{}"
        if b'"frames_after"' not in body:
            body = get(f"/api/v1/queries/{qid}?context=1") or b"{}"
        clip = json.loads(body)
        sizes.append(len(body))
        frames.append(len(clip.get("frames", [])) + len(clip.get("frames_after", [])))
    return {
        "form": "view=clip" if b'"frames_after"' in body else "context=1",
        "queries": len(ids),
        "bytes_per_clip": int(np.mean(sizes)),
        "max_bytes_of_one_clip": max(sizes),
        "frames_per_clip": round(float(np.mean(frames)), 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("what", choices=["presses", "lease", "payload"])
    parser.add_argument("--env", choices=list(ENVS), default="point-mass")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--closed-only", action="store_true", help="lease: only the closed tab (old code)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.what == "presses":
            result = presses(args.env, work)
        elif args.what == "lease":
            result = {"closed": lease(work, False)}
            if not args.closed_only:
                result["killed"] = lease(work, True)
        else:
            result = payload(work)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k != "labels_detail"}, indent=1))


if __name__ == "__main__":
    main()
