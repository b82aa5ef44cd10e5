"""The labelling page's input in headless Chromium, as a new user's walk-through found it: arrows
in a number box act as the help says (never the box's own step), a value typed is never
overwritten by the page's heartbeat, a box out of range or without a number is refused by name,
Backspace never undoes, Undo stays on screen for a touch user at the end of a batch, and a
reload keeps the undo stack while the loop has not taken the batch."""

import pytest

from dadagger.interfaces.remote.describe import BUILT_IN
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


POINT_MASS = BUILT_IN["dadagger/PointMass-v0"]


def _boxes(page) -> list[str]:
    return [page.locator(f"#number-{k}").input_value() for k in range(2)]


def _press(page, *keys: str) -> None:
    for key in keys:
        page.keyboard.press(key)


def test_arrows_in_a_box_take_the_number_typed_and_pick_or_nudge_never_step_it(tmp_path, browser):
    """The walk-through's high bug: type 0.5 (no click), down, type 0.2, Enter stored [0.4502,
    0.2524] (the box's own step); and left/right in a box moved its text cursor, against the
    help. In a box too, up/down pick the other dimension, left/right nudge from the number
    typed; the page's heartbeat never overwrites a number half typed."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 3, task=POINT_MASS)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token, viewport={"width": 1280, "height": 800})
        first = _shown(page)
        _press(page, "0", ".", "5", "ArrowDown", "0", ".", "2")
        assert _boxes(page) == ["0.5", "0.2"]  # on screen before Enter: what must be stored
        page.keyboard.press("Enter")
        second = _next_shown(page, first)
        # down (outside a box), 0.4 in box 1, right: 0.4 taken and nudged; up: back to box 0
        _press(page, "ArrowDown", "0", ".", "4", "ArrowRight", "ArrowUp", "-", "0", ".", "3")
        _press(page, "Shift+ArrowLeft")  # -0.3 taken, 1/10 of the range lower
        assert _boxes(page) == ["-0.5", "0.45"]
        page.keyboard.press("Enter")
        third = _next_shown(page, second)
        _press(page, "0", ".")
        page.wait_for_timeout(2600)  # a heartbeat (every 2 s) repaints the page meanwhile
        _press(page, "7", "ArrowUp")
        expect(page.locator(".dim.focused")).to_have_attribute("data-dim", "1")
        assert _boxes(page) == ["0.7", "0"]
        assert "in a box too" in page.locator("#help").inner_text()  # what the help says
        page.keyboard.press("Enter")
        stored = _wait_stored(tmp_path, 3)
    assert stored == {
        first: [0.5, 0.2],
        second: [pytest.approx(-0.5), pytest.approx(0.45)],
        third: [0.7, 0.0],
    }


def test_backspace_outside_a_box_clears_the_highlighted_box_and_never_undoes(tmp_path, browser):
    """Backspace undid the last label silently (a person clearing the pre-filled number hits
    it); now it clears the highlighted box to type in, and only U or the button undoes."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 3, learner=lambda j: [0.1, 0.2])
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        page.keyboard.press("Enter")
        second = _next_shown(page, first)
        assert _wait_stored(tmp_path, 1) == {first: [0.1, 0.2]}
        page.keyboard.press("Backspace")
        expect(page.locator("#number-0")).to_be_focused()
        assert page.locator("#number-0").input_value() == ""
        page.wait_for_timeout(1500)
        assert _qid(page) == second and _stored(tmp_path) == {first: [0.1, 0.2]}
        _press(page, "0", ".", "3", "Enter")
        assert _wait_stored(tmp_path, 2) == {first: [0.1, 0.2], second: [0.3, 0.2]}
        assert "Backspace" in page.locator("#help").inner_text()


def test_a_box_out_of_range_or_without_a_number_is_refused_by_name(tmp_path, browser):
    """2 in a box of [-1, 1] stored 1.0 (the box showing 2); '-' alone or an empty box stored
    the slider's last value: each is refused, by name, and nothing is stored until the box
    holds a number in range; a box left (Tab) with one keeps it, marked, and Submit refuses."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 2, learner=lambda j: [0.1, 0.2])
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        problem = page.locator(".dim .problem").first  # said beside the box, until it is fixed
        _press(page, "2", "Enter")
        expect(problem).to_have_text("out of range [-1, 1]")
        assert page.locator("#number-0").input_value() == "2" and _qid(page) == first
        _press(page, "Backspace")
        expect(problem).to_have_text("")  # being edited
        _press(page, "-", "Enter")
        expect(problem).to_have_text("enter a number")
        _press(page, "Backspace")
        expect(problem).to_have_text("")
        _press(page, "Enter")  # the box empty
        expect(problem).to_have_text("enter a number")
        _press(page, "7", "Tab")  # out of the box: kept as typed, marked, refused
        expect(problem).to_have_text("out of range [-1, 1]")
        assert "bad" in page.locator("#number-0").get_attribute("class")
        assert page.locator("#number-0").input_value() == "7"
        page.locator("#message").evaluate("m => { m.textContent = ''; }")
        page.locator("#submit").click()
        expect(page.locator("#message")).to_contain_text("out of range [-1, 1]")
        page.wait_for_timeout(1000)
        assert _stored(tmp_path) == {} and _qid(page) == first
        page.locator("#number-0").fill("-1")
        page.keyboard.press("Enter")
        assert _wait_stored(tmp_path, 1) == {first: [-1.0, 0.2]}


def test_undo_stays_on_screen_at_the_end_of_a_batch_for_a_touch_user(tmp_path, browser):
    """The controls hid once the batch was labelled, Undo with them: only the U key undid."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 1)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token, viewport={"width": 768, "height": 1024}, has_touch=True)
        qid = _shown(page)
        page.locator("#submit").tap()
        expect(page.locator("#qid")).to_have_text("")
        assert _wait_stored(tmp_path, 1) == {qid: [0.0, 0.0]}
        expect(page.locator("#undo")).to_be_visible()
        expect(page.locator("#undo")).to_be_enabled()
        assert page.locator("#submit").is_hidden() and page.locator(".slider").first.is_hidden()
        page.locator("#undo").tap()
        expect(page.locator("#qid")).to_have_text(qid)
        assert _wait_stored(tmp_path, 0) == {}


def test_a_reload_keeps_the_undo_stack_until_the_loop_takes_the_batch(tmp_path, browser):
    """A reload lost the undo stack although the server held this tab's labels of the batch."""
    from playwright.sync_api import expect

    fill_queue(tmp_path, 3)
    with serving(tmp_path) as (base, token):
        page = _open(browser, base, token)
        first = _shown(page)
        page.keyboard.press("Enter")
        second = _next_shown(page, first)
        _press(page, "ArrowRight", "Enter")
        third = _next_shown(page, second)
        assert _wait_stored(tmp_path, 2) == {first: [0.0, 0.0], second: [0.05, 0.0]}
        page.reload()
        assert _shown(page) == third
        expect(page.locator("#undo")).to_be_enabled(timeout=10_000)
        page.keyboard.press("u")
        expect(page.locator("#qid")).to_have_text(second, timeout=10_000)
        assert _boxes(page) == ["0.05", "0"]  # its label, to correct
        page.keyboard.press("u")
        expect(page.locator("#qid")).to_have_text(first, timeout=10_000)
        assert _wait_stored(tmp_path, 0) == {}
