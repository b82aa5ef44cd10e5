"""What the labelling page says, in headless Chromium, as a new user's walk-through found it
lacking: a skipped last query's return, a revoked labeller's access, a dead loop while a query
is on screen, whose label a pre-fill is (the latest near-identical one), a phone in portrait
seeing the whole picture, names that do not fit the observation."""

import time

import pytest

from dadagger.interfaces.remote import queue as queue_mod
from dadagger.interfaces.remote.describe import BUILT_IN
from dadagger.interfaces.remote.server import add_labellers, revoke_labellers
from tests.remote_helpers import fill_queue, serving
from tests.test_remote_page import (
    _next_shown,
    _open,
    _qid,
    _shown,
    _stored,
    _wait_stored,
    browser,
    pytestmark,
)

__all__ = ["browser", "pytestmark"]  # the module-scoped browser; the chromium binary's skip


def test_a_skipped_last_query_says_when_it_comes_back(tmp_path, browser, monkeypatch):
    """Skipping the last free query said "Waiting for queries from the loop..." until it came
    back."""
    from playwright.sync_api import expect

    monkeypatch.setattr(queue_mod, "SKIP_SECONDS", 8.0)
    fill_queue(tmp_path, 1)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        qid = _shown(page)
        page.keyboard.press("s")
        expect(page.locator("#runstate")).to_contain_text(
            "Skipped; it comes back in", timeout=5_000
        )
        assert "Waiting" not in page.locator("#runstate").inner_text()
        expect(page.locator("#qid")).to_have_text(qid, timeout=15_000)


def test_a_revoked_labeller_is_told_so_offered_nothing_and_a_reload_reads_why(tmp_path, browser):
    """A revoked labeller's page kept offering queries and enabled Undo for a label never
    stored; a reload showed raw 401 JSON."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 3)
    tokens = add_labellers(tmp_path, ["ana"])
    with serving(tmp_path) as (base, _):
        page = _open(browser, base, tokens["ana"])
        _shown(page)
        revoke_labellers(tmp_path, ["ana"])
        page.keyboard.press("Enter")
        said = "your access was revoked (or the token is wrong): ask the run's owner"
        expect(page.locator("#conn")).to_contain_text(said, timeout=10_000)
        page.wait_for_timeout(2500)  # a heartbeat: still nothing offered
        assert _qid(page) == "" and page.locator("#control").is_hidden()
        assert (
            page.locator("#undo").is_disabled() and said in page.locator("#runstate").inner_text()
        )
        assert _stored(tmp_path) == {}
        response = page.reload()
        assert response.status == 401 and response.headers["content-type"].startswith("text/html")
        text = page.locator("body").inner_text()
        assert "revoked" in text and "ask the run's owner" in text and "{" not in text


def test_a_dead_loop_shows_in_the_header_while_a_query_is_on_screen(tmp_path, browser):
    from playwright.sync_api import expect

    queue = fill_queue(tmp_path, 2)
    queue.set_meta("loop_seen", time.time() - 100)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        _shown(page)
        expect(page.locator("#loop")).to_contain_text("loop not seen for 10", timeout=5_000)
        queue.loop_seen()
        expect(page.locator("#loop")).to_be_hidden(timeout=5_000)
        queue.loop_seen(closed=True)
        expect(page.locator("#loop")).to_contain_text("loop stopped", timeout=5_000)


def test_the_prefill_is_the_latest_label_of_a_near_identical_state_and_says_whose(
    tmp_path, browser
):
    """The earliest labelled neighbour was filled in, not the latest, and the page said "your
    label" whoever gave it."""
    from playwright.sync_api import expect

    queue = fill_queue(tmp_path, 3, learner=lambda j: [0.0, 0.0])
    queue.db.execute("UPDATE queries SET obs = '[0.5, -0.5]'")  # three near-identical states
    tokens = add_labellers(tmp_path, ["ana"])
    with serving(tmp_path) as (base, _):
        page = _open(browser, base, tokens["ana"])
        first = _shown(page)
        for key in ["-", "0", ".", "7", "Enter"]:
            page.keyboard.press(key)
        second = _next_shown(page, first)
        expect(page.locator("#number-0")).to_have_value("-0.7")
        page.locator("#number-0").fill("0.3")
        page.keyboard.press("Enter")
        third = _next_shown(page, second)
        expect(page.locator("#number-0")).to_have_value("0.3", timeout=10_000)  # the latest
        expect(page.locator("#source")).to_have_text(
            "Filled in: the label given to a near-identical state by ana (you) (L: the learner's)"
        )
        page.keyboard.press("l")
        expect(page.locator("#source")).to_have_text("Filled in: the learner's action")
        assert third and _wait_stored(tmp_path, 2) == {first: [-0.7, 0.0], second: [0.3, 0.0]}


def test_a_discrete_preselection_says_whose_it_is(tmp_path, browser):
    from playwright.sync_api import expect

    queue = fill_queue(
        tmp_path,
        2,
        space={"type": "discrete", "n": 3},
        task={"actions": ["left", "stay", "right"]},
        learner=lambda j: 1,
    )
    queue.db.execute("UPDATE queries SET obs = '[0.5, -0.5]'")
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        expect(page.locator("#source")).to_have_text("Pre-selected: the learner's action")
        page.keyboard.press("2")
        page.keyboard.press("Enter")
        _next_shown(page, first)
        expect(page.locator("#choices button[aria-pressed=true]")).to_have_text(
            "2 right", timeout=10_000
        )
        expect(page.locator("#source")).to_contain_text(
            "Pre-selected: the label given to a near-identical state with the run's own token"
        )


def test_a_phone_in_portrait_sees_the_whole_picture_above_the_controls(tmp_path, browser):
    """The sticky controls covered the bottom ~17% of the PointMass plot at 390x844."""
    fill_queue(tmp_path, 1, task=BUILT_IN["dadagger/PointMass-v0"])
    with serving(tmp_path) as (base, token):
        page = _open(
            browser,
            base,
            token,
            viewport={"width": 390, "height": 844},
            is_mobile=True,
            has_touch=True,
        )
        _shown(page)
        page.wait_for_timeout(500)
        plot, control = (page.locator(s).bounding_box() for s in ("#plot", "#control"))
        assert plot["y"] >= 0 and plot["y"] + plot["height"] <= control["y"] + 0.5
        assert plot["height"] > 200  # still a picture
        page.mouse.wheel(0, 2000)  # at the end: the controls in their place, under the table
        page.wait_for_timeout(300)
        obs, control = (page.locator(s).bounding_box() for s in ("#obs", "#control"))
        assert obs["y"] + obs["height"] <= control["y"] + 0.5


def test_names_that_do_not_fit_the_observation_are_named(tmp_path, browser):
    """An observation list of the wrong length in labelling.json fell back silently."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 1)
    (tmp_path / "labelling.json").write_text('{"observation": ["a", "b", "c"]}')
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        _shown(page)
        expect(page.locator("#task")).to_contain_text("3 observation names for 2 values")


@pytest.mark.parametrize("clip", [False, True])
def test_the_help_names_the_clip_only_where_there_is_one(tmp_path, browser, clip):
    """The help offered P (the clip) on PointMass, which has none."""
    import json

    queue = fill_queue(tmp_path, 1, task=BUILT_IN["dadagger/PointMass-v0"])
    if clip:
        import numpy as np

        from dadagger.interfaces.remote.expert import _png_url

        urls = [_png_url(np.full((4, 4, 3), s, np.uint8)) for s in (50, 100)]
        queue.db.execute("UPDATE queries SET frames = ?", (json.dumps(urls),))
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        _shown(page)
        assert ("P plays" in page.locator("#help").inner_text()) == clip
