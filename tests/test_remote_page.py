"""The labelling page in a real headless browser: a person labels a whole iteration, with the
keyboard on a laptop-sized window (PixelPoint: a picture, a slider) and by tapping on a
tablet-sized one (Chain: buttons), skipping and undoing on the way; the run completes. Then each
promise of the page on a queue filled by hand (no loop): the label stored is the one on screen
from any input, leases of a closed tab come back, a stopped server never freezes the page, the
run's state, the task's words, the pre-fill and multi-level undo, a tablet in portrait, the clip
before and after the state, a new batch's clean slate and why Undo is off, a reload's count and
a duplicated tab's own leases, a PointMass drawing that hides nothing."""

import json
import shutil
import sqlite3
import time
from contextlib import contextmanager

import numpy as np
import pytest

from dadagger.storage.data import DatasetStore
from tests.remote_helpers import call, cli_run, fill_queue, serving

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium binary (Debian: apt-get install chromium)"
)
ARGS = [
    "--rollout-episodes",
    "1",
    "--eval-episodes",
    "1",
    "--iterations",
    "1",
    "--initial-episodes",
    "0",
    "--method",
    "dagger",
    "--epochs",
    "2",
    "--hidden",
    "8",
    "--num-envs",
    "1",
    "--max-episode-steps",
    "6",
    "--expert",
    "remote",
]
FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-dev-shm-usage",
]


@contextmanager
def chromium():
    """Headless Chromium (the other page tests' modules share this)."""
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (the test extra)"
    )
    with sync_api.sync_playwright() as p:
        launched = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def browser():
    with chromium() as launched:
        yield launched


def _qid(page) -> str:
    return page.locator("#qid").text_content()


def _next(page, previous: str, timeout: float = 30) -> str:
    """Wait until the page shows another query (or none): by polling the DOM, as ``expect``
    does, since the page's CSP refuses the eval that ``wait_for_function`` needs."""
    from playwright.sync_api import expect

    expect(page.locator("#qid")).not_to_have_text(previous, timeout=timeout * 1000)
    return _qid(page)


@contextmanager
def labelling(tmp_path, env: str, *extra: str):
    """A server and a remote run waiting on it; on leaving, the run must have completed."""
    run_dir = tmp_path / "run"
    with serving(run_dir) as (base, token):
        loop = cli_run(
            ["--env", env, *ARGS, *extra],
            run_dir,
            background=True,
            env={"DADAGGER_UNDO_SECONDS": "1"},
        )
        try:
            yield run_dir, base, token
        except BaseException:
            loop.kill()
            raise
        finally:
            _, err = loop.communicate(timeout=180)
        assert loop.returncode == 0, err


def test_a_person_labels_an_iteration_with_the_keyboard(tmp_path, browser):
    with labelling(tmp_path, "dadagger/PixelPoint-v0", "--cnn-channels", "4", "4") as (
        run_dir,
        base,
        token,
    ):
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(f"{base}/?token={token}")
        _next(page, "", timeout=240)  # the run starting
        total = call(base, "GET", "/api/v1/status", token)[1]["remaining"]
        assert (
            page.locator("#frame").evaluate("img => img.naturalWidth") == 16
        )  # the observation, drawn
        assert page.locator(".slider").count() == 1
        assert "expert input" in page.locator("#expert-input-box").inner_text().lower()
        expected, presses, qid = {}, 0, _qid(page)
        if total > 1:  # skip the first: another comes, the skipped one comes back later
            page.keyboard.press("s")
            qid = _next(page, qid)
        undone = False
        while qid:
            presses = (presses + 3) % 8
            shown = float(page.locator("#number-0").input_value())  # as filled in
            for _ in range(presses):
                page.keyboard.press("ArrowRight")
            page.keyboard.press("ArrowLeft")
            page.keyboard.press("Enter")
            expected[qid] = min(1.0, max(-1.0, shown + (presses - 1) * 0.05))
            labelled, qid = qid, _next(page, qid)
            if not undone and qid:  # a wrong label: undo it, the page shows that state again
                page.keyboard.press("u")
                assert _next(page, qid) == labelled
                page.keyboard.press("Shift+ArrowLeft")  # from the undone label's value, 0.2 lower
                page.keyboard.press("Enter")
                expected[labelled], undone = max(-1.0, expected[labelled] - 0.2), True
                qid = _next(page, labelled)
            if not qid and len(expected) < total:  # the skipped one, back after 10 s
                qid = _next(page, "")
        assert len(expected) == total >= 3 and undone  # the skip and the undo were tried
        from playwright.sync_api import expect

        expect(page.locator("#progress")).to_contain_text("remaining 0", timeout=10_000)
        expect(page.locator("#runstate")).to_contain_text("finished", timeout=120_000)
        assert page.locator("#undo").is_disabled() and page.locator("#control").is_hidden()
    store = DatasetStore(run_dir / "dataset.h5")
    got = {
        qid: float(store["action"][int(qid.split("-")[1]), 0]) for qid in expected
    }  # id: 1-POSITION-digest
    assert got == pytest.approx(expected, abs=1e-6)
    assert len(store) == total and np.all(store["label_seconds"] > 0)


def test_a_person_labels_an_iteration_by_tapping_on_a_tablet(tmp_path, browser):
    with labelling(tmp_path, "dadagger/Chain-v0") as (run_dir, base, token):
        page = browser.new_page(
            viewport={"width": 768, "height": 1024}, has_touch=True, is_mobile=True
        )
        page.goto(f"{base}/?token={token}")
        _next(page, "", timeout=240)  # the run starting
        assert page.locator("#choices button").count() == 3 and page.locator("#frame").is_hidden()
        assert page.locator("#choices button").all_inner_texts() == ["0 left", "1 stay", "2 right"]
        assert "position" in page.locator("#obs").inner_text()  # a vector observation, named
        box = page.locator("#submit").bounding_box()
        assert box["x"] + box["width"] <= 768  # the controls fit the tablet's width
        expected, qid, k = {}, _qid(page), 0
        while qid:
            action = k % 3
            page.locator(f"#choices button[data-action='{action}']").tap()
            if k == 1:
                page.keyboard.press(str((action + 1) % 3))  # a number key chooses too
                action = (action + 1) % 3
            page.locator("#submit").tap()
            expected[qid], k = action, k + 1
            qid = _next(page, qid)
    store = DatasetStore(run_dir / "dataset.h5")
    assert store["action"].tolist() == [
        expected[q] for q in sorted(expected, key=lambda q: int(q.split("-")[1]))
    ]


# -- each promise on a queue filled by hand ------------------------------------------------------
CAR = {
    "task": "Steer the car along the road.",
    "actions": [{"name": "steering", "minus": "left", "plus": "right", "units": "full lock"}],
    "expert_input": ["cross_track", "heading_error"],
}
BOX1 = {"type": "box", "shape": [1], "dtype": "float32", "low": [-1.0], "high": [1.0]}


def _stored(run_dir) -> dict:
    with sqlite3.connect(run_dir / "queries.db") as con:
        rows = con.execute("SELECT id, action FROM queries WHERE action IS NOT NULL")
        return {qid: json.loads(action) for qid, action in rows}


def _wait_stored(run_dir, n: int, timeout: float = 20) -> dict:
    deadline = time.time() + timeout
    while len(stored := _stored(run_dir)) < n and time.time() < deadline:
        time.sleep(0.1)
    return stored


def _open(browser, base, token, **kw):
    page = browser.new_context(**kw).new_page()
    page.goto(f"{base}/?token={token}")
    return page


def _next_shown(page, previous: str, timeout: float = 20) -> str:
    """The next query shown (not "nothing" in between)."""
    deadline = time.time() + timeout
    while _qid(page) in ("", previous) and time.time() < deadline:
        page.wait_for_timeout(50)
    return _qid(page)


def _shown(page) -> str:
    from playwright.sync_api import expect

    expect(page.locator("#qid")).not_to_have_text("", timeout=20_000)
    return _qid(page)


def test_the_label_stored_is_the_one_on_screen_from_box_keys_slider_and_touch(tmp_path, browser):
    from playwright.sync_api import expect

    fill_queue(tmp_path, 5)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token, viewport={"width": 1280, "height": 800}, has_touch=True)
        expected = {}
        qid = _shown(page)  # 1. click the box, type, Enter (the high bug: it stored [0, 0])
        page.locator("#number-0").click()
        page.locator("#number-0").fill("0.5")
        page.keyboard.press("Enter")
        expected[qid] = [0.5, 0.0]
        qid = _next_shown(page, qid)  # 2. type without clicking: the highlighted box takes the keys
        for key in ["ArrowDown", "-", "0", ".", "3", "Enter"]:
            page.keyboard.press(key)
        expected[qid] = [0.0, -0.3]
        qid = _next_shown(page, qid)  # 3. a typed value out of range is refused, then fixed
        page.locator("#number-1").fill("7")
        page.keyboard.press("Enter")
        expect(page.locator(".dim .problem").nth(1)).to_have_text("out of range [-1, 1]")
        page.locator("#number-1").fill("1")
        page.keyboard.press("Enter")
        expected[qid] = [0.0, 1.0]
        qid = _next_shown(page, qid)  # 4. touch: tap the slider three quarters along, tap Submit
        box = page.locator(".slider").first.bounding_box()
        page.touchscreen.tap(box["x"] + 0.75 * box["width"], box["y"] + box["height"] / 2)
        on_screen = float(page.locator("#number-0").input_value())
        page.locator("#submit").tap()
        expected[qid] = [on_screen, 0.0]
        qid = _next_shown(page, qid)  # 5. arrow keys
        page.keyboard.press("Shift+ArrowLeft")
        page.keyboard.press("ArrowLeft")
        page.keyboard.press("Enter")
        expected[qid] = [-0.25, 0.0]
        stored = _wait_stored(tmp_path, 5)
    assert 0.4 < on_screen < 0.6
    assert stored.keys() == expected.keys()
    for q, action in expected.items():
        assert stored[q] == pytest.approx(action, abs=1e-4), q


def test_a_closed_tab_gives_its_queries_to_another_within_seconds_and_a_reload_keeps_them(
    tmp_path, browser
):
    from playwright.sync_api import expect

    fill_queue(tmp_path, 2)
    with serving(tmp_path) as (base, token):
        a = _open(browser, base, token)
        held = _shown(a)
        time.sleep(3)  # the prefetch: A holds both
        a.reload()
        assert _shown(a) == held  # a reload gets its queries back
        b = _open(browser, base, token)
        expect(b.locator("#runstate")).to_contain_text("2 held by other labellers", timeout=10_000)
        time.sleep(2.5)  # no promise of a time while their holder is alive: it renews them
        assert "free in" not in b.locator("#runstate").inner_text()
        start = time.time()
        a.context.close()  # pagehide: the leases go back after a 3 s grace (a reload's)
        got = _shown(b)
        assert time.time() - start < 10 and got in {"1-0-000000000000", "1-1-000000000000"}
        # Skip gives the query to others first: B skips, C (waiting) is offered it
        c = _open(browser, base, token)
        time.sleep(3)
        b.keyboard.press("s")
        expect(c.locator("#qid")).not_to_have_text("", timeout=10_000)


def test_a_tab_gone_without_a_word_frees_its_queries_when_its_lease_runs_out(
    tmp_path, browser, monkeypatch
):
    from playwright.sync_api import expect

    from dadagger.interfaces.remote import queue as queue_mod

    monkeypatch.setattr(queue_mod, "LEASE_SECONDS", 12.0)
    monkeypatch.setattr(queue_mod, "SILENT_SECONDS", 3.0)  # not renewed for 3 s: not heard from
    queue = fill_queue(tmp_path, 1)
    with serving(tmp_path) as (base, token):
        a = _open(browser, base, token)
        held = _shown(a)
        b = _open(browser, base, token)
        time.sleep(14)  # the heartbeat keeps the lease beyond its 12 s
        assert _qid(b) == ""
        start = time.time()
        a.context.set_offline(True)  # cut off: its release never arrives, nor its heartbeat
        a.context.close()
        queue.loop_seen()  # as a live loop does
        time.sleep(6)
        assert _qid(b) == ""  # not released: held until the lease runs out, and said so
        expect(b.locator("#runstate")).to_contain_text("not heard from for a while: free in")
        assert _shown(b) == held and time.time() - start < 12 + 2 + 3


def test_a_stopped_server_never_freezes_the_page_and_the_label_is_sent_again(tmp_path, browser):
    from playwright.sync_api import expect

    from dadagger.interfaces.remote.server import open_server

    fill_queue(tmp_path, 3)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        time.sleep(2.5)  # the next one prefetched
    # the server is stopped: press a label, Enter
    page.keyboard.press("Shift+ArrowRight")
    page.keyboard.press("Enter")
    expect(page.locator("#conn")).to_contain_text("Server unreachable, retrying", timeout=10_000)
    second = _next(page, first)  # the prefetched one is shown, its controls enabled
    assert page.locator("#submit").is_enabled() and page.locator("#skip").is_enabled()
    page.keyboard.press("Enter")
    port = int(base.rsplit(":", 1)[1])
    server = open_server(tmp_path, port=port)
    import threading

    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        stored = _wait_stored(tmp_path, 2)
        expect(page.locator("#conn")).to_be_hidden(timeout=10_000)
    finally:
        server.shutdown()
        server.server_close()
    assert stored == {first: [pytest.approx(0.2), 0.0], second: [0.0, 0.0]}


# records the message and the header's count each time either changes
RECORD_HEADER = """
window.__header = [];
new MutationObserver(() => {
  const m = document.getElementById("message"), p = document.getElementById("progress");
  if (!m || !p) return;
  const now = [m.textContent, p.textContent], last = window.__header[window.__header.length - 1];
  if (!last || last.join("|") !== now.join("|")) window.__header.push(now);
}).observe(document, {subtree: true, childList: true, characterData: true});
"""


def test_the_page_says_the_runs_state(tmp_path, browser):
    from playwright.sync_api import expect

    queue = fill_queue(tmp_path, 1)
    (tmp_path / "config.json").write_text('{"iterations": 1}')  # the run's last iteration
    with serving(tmp_path) as (base, token):
        page = browser.new_context().new_page()
        page.add_init_script(RECORD_HEADER)
        page.goto(f"{base}/?token={token}")
        _shown(page)
        page.keyboard.press("Enter")
        expect(page.locator("#runstate")).to_contain_text("all labelled", timeout=10_000)
        assert page.locator("#undo").is_enabled()
        # the header's count changed with the "stored" message, not up to 2 s after it
        seen = page.evaluate("() => window.__header")
        stored = [progress for message, progress in seen if "stored" in message]
        assert stored and all("labelled 1 of 1" in progress for progress in stored), seen
        queue.take(1)
        expect(page.locator("#runstate")).to_contain_text("Iteration 1 done", timeout=10_000)
        said = page.locator("#runstate").inner_text()
        assert "the last" in said and "next batch" not in said  # no next batch comes
        expect(page.locator("#undo")).to_be_disabled()
        expect(page.locator("#progress")).to_contain_text("labelled 1 of 1 · remaining 0")
        assert page.locator("#control").is_hidden() and page.locator("#message").inner_text()
        queue.loop_seen(closed=True)
        expect(page.locator("#runstate")).to_contain_text("The loop is not running", timeout=10_000)
        (tmp_path / "state.json").write_text('{"completed": 1}')
        expect(page.locator("#runstate")).to_contain_text("The run is finished", timeout=10_000)


def test_the_page_says_what_to_do_and_prefills_the_learners_action(tmp_path, browser):
    from playwright.sync_api import expect

    queue = fill_queue(tmp_path, 3, space=BOX1, task=CAR, learner=lambda j: [0.1 * (j + 1)])
    queue.db.execute("UPDATE queries SET expert_input = '[' || position || '.5, -0.25]'")
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        qid = _shown(page)
        expect(page.locator("#task")).to_have_text("Steer the car along the road.")
        assert page.locator(".dim .name").inner_text() == "steering (full lock): - left, + right"
        assert page.locator(".ticks").inner_text().split() == ["-1", "left", "0", "1", "right"]
        assert "cross_track\t0.500" in page.locator("#expert-input").inner_text()
        assert page.locator("#number-0").input_value() == "0.1"  # the learner's own action
        page.keyboard.press("Enter")  # accept as shown: one key
        qid2 = _next(page, qid)
        page.keyboard.press("ArrowRight")
        page.keyboard.press("Enter")
        qid3 = _next(page, qid2)
        assert _wait_stored(tmp_path, 2) == {qid: [pytest.approx(0.1)], qid2: [0.25]}
        # multi-level undo: two back, in reverse order, each shown with its label
        page.keyboard.press("u")
        assert _next(page, qid3) == qid2 and page.locator("#number-0").input_value() == "0.25"
        page.keyboard.press("u")
        assert _next(page, qid2) == qid and page.locator("#number-0").input_value() == "0.1"
        assert _wait_stored(tmp_path, 0) == {}
        # the user's words, next to the run's config, go over the env's
        (tmp_path / "labelling.json").write_text('{"task": "Keep to the left lane."}')
        page.reload()
        expect(page.locator("#task")).to_have_text("Keep to the left lane.")


def test_a_point_mass_state_is_drawn_and_sliders_fit_a_tablet_in_portrait(tmp_path, browser):
    from dadagger.interfaces.remote.describe import BUILT_IN

    fill_queue(tmp_path, 1, task=BUILT_IN["dadagger/PointMass-v0"])
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token, viewport={"width": 768, "height": 1024}, has_touch=True)
        _shown(page)
        assert page.locator("#plot").is_visible()
        widths = [s.bounding_box()["width"] for s in page.locator(".slider").all()]
        assert len(widths) == 2 and min(widths) > 0.75 * 768  # 0.3% of the range a pixel
        assert "x velocity: - left, + right" in page.locator("#sliders").inner_text()
        assert page.locator("#obs").inner_text().split() == ["x", "0", "y", "-0.500"]


def test_a_nearly_identical_state_is_filled_in_with_the_label_it_was_given(tmp_path, browser):
    from playwright.sync_api import expect

    queue = fill_queue(tmp_path, 3, learner=lambda j: [0.0, 0.0])
    queue.db.execute("UPDATE queries SET obs = '[0.5, -0.5]' WHERE position = 1")  # as 0's
    queue.db.execute("UPDATE queries SET obs = '[0.501, -0.5]' WHERE position = 0")
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        qid = _shown(page)
        for key in ["-", "0", ".", "7", "Enter"]:
            page.keyboard.press(key)
        nxt = _next(page, qid)
        expect(page.locator("#number-0")).to_have_value("-0.7")  # its twin's label
        assert "near-identical" in page.locator("#source").inner_text()
        page.keyboard.press("l")  # the learner's instead
        assert page.locator("#number-0").input_value() == "0"
        page.keyboard.press("Enter")
        third = _next(page, nxt)
        assert page.locator("#number-0").input_value() == "0"  # no twin: the learner's
        assert third and _wait_stored(tmp_path, 2) == {qid: [-0.7, 0.0], nxt: [0.0, 0.0]}


def test_an_idle_page_gives_its_queries_to_the_others_until_a_key(tmp_path, browser):
    from playwright.sync_api import expect

    fill_queue(tmp_path, 2)
    with serving(tmp_path) as (base, token):
        idle = browser.new_context().new_page()
        idle.goto(f"{base}/?token={token}&idle=4")  # away after 4 s without input
        _shown(idle)
        active = _open(browser, base, token)
        expect(active.locator("#qid")).not_to_have_text("", timeout=15_000)
        expect(idle.locator("#runstate")).to_contain_text("Paused", timeout=10_000)
        assert _qid(idle) == ""
        first = _qid(active)
        active.keyboard.press("Enter")  # the active labeller gets the idle one's share
        _next(active, first)
        active.keyboard.press("Enter")
        assert len(_wait_stored(tmp_path, 2)) == 2


def test_undo_of_a_label_still_on_its_way_undoes_it_on_the_server(tmp_path, browser):
    from playwright.sync_api import expect

    fill_queue(tmp_path, 3)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        qid = _shown(page)
        time.sleep(2.5)  # the next one prefetched

        held = []
        page.route("**/api/v1/labels", held.append)  # the label's request waits, unanswered
        page.keyboard.press("Enter")  # [0, 0] on its way
        _next(page, qid)
        page.keyboard.press("u")  # the label is still on its way
        deadline = time.time() + 10
        while not held and time.time() < deadline:
            page.wait_for_timeout(50)
        held[0].continue_()
        expect(page.locator("#qid")).to_have_text(qid, timeout=10_000)
        page.unroute("**/api/v1/labels")
        page.keyboard.press("ArrowRight")
        page.keyboard.press("Enter")
        deadline = time.time() + 10
        while _stored(tmp_path).get(qid) != [0.05, 0.0] and time.time() < deadline:
            time.sleep(0.1)
        assert _stored(tmp_path) == {qid: [0.05, 0.0]}


# records each picture the page shows (src, caption, mark) as it changes: the clip's 300 ms frames
# are too quick to poll for on a busy machine
RECORD_FRAMES = """
window.__frames = [];
new MutationObserver(() => {
  const img = document.getElementById("frame"), caption = document.getElementById("frame-caption");
  if (!img || !caption || img.hidden) return;
  const now = [img.getAttribute("src"), caption.textContent, img.className];
  const last = window.__frames[window.__frames.length - 1];
  if (!last || last.join("|") !== now.join("|")) window.__frames.push(now);
}).observe(document, {subtree: true, childList: true, characterData: true, attributes: true});
"""


def test_the_clip_plays_before_the_state_and_after_and_ends_on_it_keeping_the_value(
    tmp_path, browser
):
    """Before, the state, after, then the state again, each frame said; and the walk-through's
    bug: arrows, then P, then Enter stored the learner's value (the clip's end showed the query
    afresh, pre-fill and all)."""
    from playwright.sync_api import expect

    from dadagger.interfaces.remote.expert import _png_url

    queue = fill_queue(tmp_path, 2, space=BOX1, task=CAR, learner=lambda j: [0.1])
    urls = [_png_url(np.full((8, 8, 3), shade, np.uint8)) for shade in (40, 80, 120, 160, 200)]
    queue.db.execute(  # two before the state, the state, two after it
        "UPDATE queries SET frames = ?, frames_after = ?",
        (json.dumps(urls[:3]), json.dumps(urls[3:])),
    )
    with serving(tmp_path) as (base, token):
        page = browser.new_context().new_page()
        page.add_init_script(RECORD_FRAMES)
        page.goto(f"{base}/?token={token}")
        qid = _shown(page)
        expect(page.locator("#frame-caption")).to_have_text("the state being labelled")
        page.keyboard.press("ArrowLeft")
        page.keyboard.press("ArrowLeft")
        set_value = page.locator("#number-0").input_value()
        assert set_value != "0.1"
        page.keyboard.press("p")
        expect(page.locator("#clip")).to_contain_text("Playing: frame", timeout=5_000)
        expect(page.locator("#clip")).to_have_text(
            "Play the frames before and after (P)", timeout=5_000
        )
        expect(page.locator("#frame-caption")).to_have_text(
            "the state being labelled (frame 3 of 5)"
        )
        shown = page.evaluate("() => window.__frames")
        assert page.locator("#number-0").input_value() == set_value
        page.keyboard.press("Enter")
        assert _wait_stored(tmp_path, 1) == {qid: [pytest.approx(float(set_value))]}
    assert shown == [
        [urls[2], "the state being labelled", "state"],
        [urls[0], "frame 1 of 5: 2 before the state", "other"],
        [urls[1], "frame 2 of 5: 1 before the state", "other"],
        [urls[2], "frame 3 of 5: the state being labelled", "state"],
        [urls[3], "frame 4 of 5: 1 after the state", "other"],
        [urls[4], "frame 5 of 5: 2 after the state", "other"],
        [urls[2], "the state being labelled (frame 3 of 5)", "state"],
    ]


def test_a_new_batch_clears_the_last_message_and_undo_says_why_it_is_off(tmp_path, browser):
    from playwright.sync_api import expect

    from dadagger.interfaces.remote.queue import Query

    queue = fill_queue(tmp_path, 1)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        page.keyboard.press("Enter")
        expect(page.locator("#message")).to_contain_text("stored", timeout=10_000)
        queue.take(1)  # the loop takes the batch and asks the next at once
        queue.ask(
            2, [Query(j, f"{j + 1:064x}", f"[0.{j}, 0.3]", "null", "[]", "[]") for j in (0, 1)]
        )
        second = _next_shown(page, first)
        assert second.startswith("2-")
        assert page.locator("#message").inner_text() == ""  # the last batch's "stored" went with it
        note = "the loop has taken iteration 1's labels into its dataset"
        assert page.locator("#undo").is_disabled()
        assert note in page.locator("#undo-note").inner_text()
        page.keyboard.press("u")  # said once: the note is on screen already
        page.wait_for_timeout(300)
        assert page.locator("body").inner_text().count("can no longer be undone") == 1
        page.keyboard.press("Enter")  # a label of this batch: Undo on again, the note gone
        _next_shown(page, second)
        assert page.locator("#undo").is_enabled() and page.locator("#undo-note").is_hidden()


def test_a_reload_keeps_the_tabs_count_and_a_duplicated_tab_gets_leases_of_its_own(
    tmp_path, browser
):
    from playwright.sync_api import expect

    fill_queue(tmp_path, 6)
    with serving(tmp_path) as (base, token):
        context = browser.new_context()
        a = context.new_page()
        a.goto(f"{base}/?token={token}")
        qid = _shown(a)
        for _ in range(2):
            a.keyboard.press("Enter")
            qid = _next_shown(a, qid)
        expect(a.locator("#progress")).to_contain_text("by you 2", timeout=10_000)
        a.reload()
        assert _shown(a) == qid  # the same tab: its holder, its leases
        expect(a.locator("#progress")).to_contain_text("by you 2", timeout=10_000)
        # a duplicated tab starts with a copy of the tab's sessionStorage, its holder included
        storage = a.evaluate("() => JSON.stringify(Object.assign({}, sessionStorage))")
        b = context.new_page()
        b.add_init_script(
            f"try {{ for (const [k, v] of Object.entries({storage})) "
            "sessionStorage.setItem(k, v); } catch (e) {}"  # about:blank has no storage
        )
        b.goto(f"{base}/?token={token}")
        theirs = _shown(b)
        holders = [p.evaluate("() => sessionStorage.getItem('dadagger-holder')") for p in (a, b)]
        assert theirs != qid and holders[0] != holders[1] and holders[0] in storage
        expect(b.locator("#progress")).to_contain_text("by you 0", timeout=10_000)
        held = [  # disjoint leases: the 4 left, some each
            call(base, "GET", f"/api/v1/status?holder={h}", token)[1]["held_by_you"]
            for h in holders
        ]
        assert sum(held) == 4 and min(held) > 0
        assert _qid(a) == qid
        a.keyboard.press("Enter")
        b.keyboard.press("Enter")
        assert _wait_stored(tmp_path, 4).keys() >= {qid, theirs}


def test_a_point_on_its_target_and_a_tiny_action_stay_visible(tmp_path, browser):
    import base64
    import io

    from PIL import Image
    from playwright.sync_api import expect

    from dadagger.interfaces.remote.describe import BUILT_IN

    queue = fill_queue(
        tmp_path, 1, task=BUILT_IN["dadagger/PointMass-v0"], learner=lambda j: [0.0, 0.0]
    )
    queue.db.execute("UPDATE queries SET obs = '[0.0, 0.0]'")  # on the target

    def drawn():
        """The plot's green (the target) and red (the action) pixels; the point is at 160, 160."""
        url = page.locator("#plot").evaluate("canvas => canvas.toDataURL()")
        rgb = np.asarray(Image.open(io.BytesIO(base64.b64decode(url.split(",")[1]))).convert("RGB"))
        r, g, b = (rgb[..., k].astype(int) for k in range(3))
        return (g > r + 40) & (g > b + 20), (r > 150) & (g < 110) & (b < 110)

    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        _shown(page)
        green, red = drawn()
        assert green.sum() > 60 and red.sum() > 60  # the target around the point; a zero action
        assert "green ring: the target" in page.locator("#plot-legend").inner_text()
        page.keyboard.press("ArrowRight")
        page.keyboard.press("ArrowRight")
        expect(page.locator("#number-0")).to_have_value("0.1")  # 4 px: inside the point itself
        green, red = drawn()
        x = np.nonzero(red)[1]
        assert green.sum() > 60 and (x > 176).sum() > (x < 144).sum() + 3  # its head: to the right
