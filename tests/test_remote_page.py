"""The labelling page in a real headless browser: a person labels a whole iteration, with the
keyboard on a laptop-sized window (PixelPoint: a picture, a slider) and by tapping on a
tablet-sized one (Chain: buttons), skipping and undoing on the way; the run completes."""

import shutil
from contextlib import contextmanager

import numpy as np
import pytest

from dadagger.data import DatasetStore
from tests.remote_helpers import call, cli_run, serving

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
    "--set",
    "epochs=2",
    "--set",
    "hidden=[8]",
    "--set",
    "num_envs=1",
    "--set",
    "max_episode_steps=6",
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


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright is not installed (the test extra)"
    )
    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield chromium
        chromium.close()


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
    with labelling(tmp_path, "dadagger/PixelPoint-v0", "--set", "cnn_channels=[4, 4]") as (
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
            presses = (presses + 3) % 20
            for _ in range(presses):
                page.keyboard.press("ArrowRight")
            page.keyboard.press("ArrowLeft")
            page.keyboard.press("Enter")
            expected[qid] = (presses - 1) * 0.05
            labelled, qid = qid, _next(page, qid)
            if not undone and qid:  # a wrong label: undo it, the page shows that state again
                page.keyboard.press("u")
                assert _next(page, qid) == labelled
                page.keyboard.press("Shift+ArrowLeft")  # from the undone label's value, 0.2 lower
                page.keyboard.press("Enter")
                expected[labelled], undone = expected[labelled] - 0.2, True
                qid = _next(page, labelled)
        assert len(expected) == total >= 3 and undone  # the skip and the undo were tried
        from playwright.sync_api import expect

        expect(page.locator("#progress")).to_contain_text("remaining 0", timeout=10_000)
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
        assert (
            page.locator("#choices button").count() == 3 and page.locator("#pictures").is_hidden()
        )
        assert (
            page.locator("#obs").inner_text().startswith("[")
        )  # the values of a vector observation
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
        box = page.locator("#submit").bounding_box()
        assert box["x"] + box["width"] <= 768  # the controls fit the tablet's width
    store = DatasetStore(run_dir / "dataset.h5")
    assert store["action"].tolist() == [
        expected[q] for q in sorted(expected, key=lambda q: int(q.split("-")[1]))
    ]
