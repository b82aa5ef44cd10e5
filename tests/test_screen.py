"""The replay screen (experiments.screen, ``dadagger screen``): every rule's error capture on a
run's recorded roll-outs, checked against the loop's own online measure, random's expectation and
an oracle rule."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from dadagger.algorithm.loop import run
from dadagger.envs.toy import point_mass_expert
from dadagger.errors import UserError
from dadagger.experiments import screen_report
from dadagger.experiments.screen import capture, random_sd, screen
from dadagger.interfaces.cli import main
from tests.conftest import tiny

DIAGNOSED = {"diagnose_missed": True, "record_rollouts": True, "iterations": 3}
OWN = [
    "dadagger",
    "novelty",
    "calibrated",
    "predicted-error",
    "novel-error",
    "action-change",
    "failure-aware",
]

# A test-only rule given the true errors as its scores: the learner's action error on each
# state, computed by the test (not the screen) and saved in ``folder``.
ORACLE = """
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dadagger.algorithm.rules import AlphaRule
from dadagger.algorithm.selection import top_alpha


@dataclass(frozen=True, kw_only=True)
class Oracle(AlphaRule):
    '''the alpha fraction with the largest true action error'''

    name = "oracle"
    needs_scores = False
    folder: str = ""

    def _select(self, scores, context, rng):
        errors = np.load(Path(self.folder) / f"errors_{context.iteration}.npy")
        return top_alpha(errors, self.alpha, rng)
"""


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Runs of one seed with the expert asked about every state (diagnose_missed) and the
    roll-outs recorded, each driven by another rule: one that scores (dadagger), one that reads
    the labelled set and never scores (novelty), one that reads past scores (calibrated), and
    those that read the past learners' errors (predicted-error, novel-error), the last fit's change
    (action-change) and how the episodes ended (failure-aware)."""
    root = tmp_path_factory.mktemp("screen")
    return {
        method: run(tiny(method=method, **DIAGNOSED), root / method, progress=False)
        for method in OWN
    }


def _own_rows(result):
    return [r for r in result.rows if r["own_rule"]]


@pytest.mark.parametrize("method", OWN)
def test_screen_reproduces_the_runs_own_selection_and_online_capture(runs, method):
    result = screen([runs[method].path], methods=[method], draws=0)
    own = _own_rows(result)
    online = {m["iteration"]: m for m in runs[method].metrics}
    assert [r["iteration"] for r in own] == [1, 2, 3]
    for r in own:
        row = online[r["iteration"]]
        assert r["matches_run"]
        assert r["selected"] == row["queries"] and r["states"] == row["visited_states"]
        assert r["error_share"] == pytest.approx(row["error_capture"], rel=1e-12)
        assert r["capture"] == pytest.approx(r["online_capture"], rel=1e-12)
        assert r["capture"] == pytest.approx(
            row["error_capture"] * row["visited_states"] / row["queries"], rel=1e-12
        )


def test_scores_a_run_never_recorded_are_recomputed_as_the_loop_would_have_drawn_them(runs):
    """A novelty run scores nothing; its first roll-out is the dadagger run's (same seed, same
    start set and fit), so dadagger screened on it must select what the dadagger run did there."""
    result = screen([runs["novelty"].path], methods=["dadagger"], draws=0)
    first = next(r for r in result.rows if r["rule"] == "dadagger" and r["iteration"] == 1)
    row = runs["dadagger"].metrics[1]
    assert first["scores_source"] == "recomputed"
    assert first["error_share"] == pytest.approx(row["error_capture"], rel=1e-12)
    sources = {r["scores_source"] for r in _own_rows(screen([runs["dadagger"].path]))}
    assert sources == {"recorded (recomputed the same)"}


def test_random_capture_averages_to_one_with_the_exact_spread(runs):
    draws = 300
    result = screen([runs["dadagger"].path], methods=["random"], draws=draws)
    for i in (1, 2, 3):
        drawn = [r for r in result.rows if r["rule"] == "random" and r["iteration"] == i]
        expected = next(
            r for r in result.rows if r["rule"].endswith("(expectation)") and r["iteration"] == i
        )
        captures = np.array([r["capture"] for r in drawn])
        sd = expected["random_sd"]
        assert len(captures) == draws and expected["capture"] == 1.0
        assert abs(captures.mean() - 1.0) < 4 * sd / math.sqrt(draws)
        assert np.std(captures, ddof=1) == pytest.approx(sd, rel=0.25)
    together = next(
        s for s in screen_report.summarise(result.rows) if s["rule"] == f"random ({draws} draws)"
    )
    assert together["capture_mean"] == pytest.approx(1.0, abs=0.05)


def test_a_rule_given_the_true_errors_captures_more_than_any_rule(runs, tmp_path):
    path = runs["dadagger"].path
    (tmp_path / "oracle.py").write_text(ORACLE)
    for i in (1, 2, 3):  # the errors computed here, by hand, from the recorded roll-out
        with np.load(path / "rollouts" / f"iter_{i:04d}.npz") as rec:
            gap = (rec["actions"] - point_mass_expert(rec["obs"])) / 2.0  # the range is 2 wide
        np.save(tmp_path / f"errors_{i}.npy", np.linalg.norm(gap, axis=1))
    oracle = f"{tmp_path / 'oracle.py'}:Oracle"
    result = screen(
        [path],
        methods=[oracle, "dadagger", "kcenter", "novelty", "random"],
        overrides={"rule_kwargs": {"folder": str(tmp_path)}},
        draws=3,
    )
    for i in (1, 2, 3):
        rows = {(r["rule"], r["draw"]): r for r in result.rows if r["iteration"] == i}
        best = rows[(oracle, None)]
        errors = np.load(tmp_path / f"errors_{i}.npy")
        k = best["selected"]
        by_hand = np.sort(errors)[::-1][:k].sum() / errors.sum() / (k / len(errors))
        assert best["capture"] == pytest.approx(by_hand, rel=1e-6) and best["capture"] > 1
        assert best["ceiling"] == pytest.approx(by_hand, rel=1e-6)  # the screen's own ceiling
        for key, r in rows.items():  # no selection holds more than the ceiling at its size
            assert r["capture"] <= r["ceiling"] + 1e-9, key
            if r["selected"] == k:
                assert r["capture"] <= best["capture"] + 1e-9, key


def test_capture_is_random_share_relative():
    errors = np.array([1.0, 1.0, 1.0, 1.0])
    assert capture(errors, np.array([0, 1]))["capture"] == 1.0  # equal errors: every pick is chance
    assert random_sd(errors, 2) == 0.0
    assert math.isnan(capture(np.zeros(4), np.array([0]))["capture"])  # no error to capture
    assert math.isnan(capture(errors, np.zeros(0, int))["capture"])


def test_a_run_without_recorded_rollouts_is_a_one_line_error(tmp_path, capsys):
    run(tiny(iterations=1), tmp_path / "plain", progress=False)
    with pytest.raises(SystemExit) as exit_:
        main(["screen", str(tmp_path / "plain")])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.strip().splitlines()) == 1
    assert "record_rollouts is false" in err and "--record-rollouts" in err


def test_runs_of_two_configurations_are_refused(runs):
    with pytest.raises(UserError, match="dadagger in method; screen the runs of one configuration"):
        screen([runs["dadagger"].path, runs["novelty"].path])


def test_an_expert_that_answers_otherwise_is_refused(tmp_path):
    (tmp_path / "noisy.py").write_text(
        "import numpy as np\n"
        "uses_privileged = False\n"
        "def noisy(obs):\n"
        "    return np.clip(-2.5 * obs + np.random.normal(0, 0.1, obs.shape), -1, 1)\n"
    )
    spec = f"{tmp_path / 'noisy.py'}:noisy"
    run(tiny(expert=spec, **DIAGNOSED), tmp_path / "run", progress=False)
    with pytest.raises(UserError, match="answers the same again"):
        screen([tmp_path / "run"], methods=["random"], draws=1)
    # another, deterministic expert is the user's choice: no check against the run's labels
    result = screen(
        [tmp_path / "run"], methods=["random"], draws=1, overrides={"expert": "point-mass"}
    )
    assert len(result.rows) == 2 * 3  # random and its expectation, 3 iterations


def test_the_command_writes_its_files_and_prints_the_table(runs, tmp_path, capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        main(
            [
                "screen",
                str(runs["dadagger"].path),
                "--methods",
                "dadagger,random",
                "--random-draws",
                "2",
                "--alpha",
                "0.5",
                "--out",
                str(out),
            ]
        )
    printed = capsys.readouterr().out
    assert exit_.value.code == 0
    assert {p.name for p in out.iterdir()} == {
        "screen.csv",
        "screen_summary.csv",
        "screen.md",
        "screen.png",
    }
    assert "| dadagger |" in printed and "random (2 draws)" in printed
    # --alpha replaces the run's (0.2) for every rule: half the states, not the run's selection
    with (out / "screen_summary.csv").open() as f:
        summary = {row["rule"]: row for row in csv.DictReader(f)}
    assert float(summary["dadagger"]["selected_share_mean"]) == pytest.approx(0.5, abs=0.02)
    assert "reproduced" not in (out / "screen.md").read_text()


def test_a_recording_without_successes_still_screens_and_says_so(runs, tmp_path):
    """Recordings of versions before ``successes`` was a column: a terminated episode counts as
    failed, and the notes say so."""
    import hashlib
    import json
    import shutil

    path = tmp_path / "old"
    shutil.copytree(runs["failure-aware"].path, path)
    state = json.loads((path / "state.json").read_text())
    for entry in state["rollouts"]:
        with np.load(path / entry["file"]) as f:
            rec = {k: f[k] for k in f.files if k != "successes"}
        np.savez(path / entry["file"], **rec)
        entry["sha256"] = hashlib.sha256((path / entry["file"]).read_bytes()).hexdigest()
    (path / "state.json").write_text(json.dumps(state))
    result = screen([path], methods=["failure-aware"], draws=0)
    note = next(n for n in result.notes if n.startswith("episode ends"))
    assert "recorded before successes were" in note
    fresh = screen([runs["failure-aware"].path], methods=["failure-aware"], draws=0)
    assert "recorded before" not in next(n for n in fresh.notes if n.startswith("episode ends"))
    assert [r["capture"] for r in result.rows] == pytest.approx(
        [r["capture"] for r in fresh.rows], nan_ok=True
    )  # PointMass: a terminated episode never succeeded
