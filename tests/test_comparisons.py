"""The benchmark's paired, corrected test in the report (experiments/comparisons.py)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from dadagger.config import RunConfig
from dadagger.errors import UserError
from dadagger.experiments import comparisons, records, stats
from dadagger.experiments.report import write_report
from tests.test_report import _run, _write_run

HOP = "Hopper-v5"
# a seed's level varies a lot between seeds; kcenter is 60 above random in every seed (+-5)
LEVELS = [200.0, 900.0, 1500.0, 400.0, 1200.0, 700.0]
SHIFT = [60.0, 55.0, 65.0, 58.0, 62.0, 60.0]
AA = [10.0, -30.0, 25.0, -5.0, 0.0, -15.0]  # random with another stream: noise only


def _runs() -> list[dict]:
    runs = []
    for s, level in enumerate(LEVELS):

        def finals(final: float) -> list[tuple]:
            return [(100.0, None, 300), (final, None, 400)]

        runs.append(_run(f"kcenter-s{s}", "kcenter", 0.1, 10, finals(level + SHIFT[s]), env=HOP))
        runs.append(_run(f"random-s{s}", "random", 0.1, 1, finals(level), env=HOP))
        runs.append(
            _run(
                f"random-stream1-s{s}",
                "random",
                0.1,
                1,
                finals(level + AA[s]),
                env=HOP,
                rule_kwargs={"stream": 1},
            )
        )
        runs.append(_run(f"dagger-s{s}", "dagger", 1.0, 1, finals(level + 500), env=HOP))
    for run in runs:  # error capture: kcenter's selection holds 2x its share, random's 1x
        capture = 0.2 if run["config"]["method"] == "kcenter" else 0.1
        run["metrics"][1] |= {"error_capture": capture, "visited_states": 1000}
    return runs


def test_pairs_by_seed_against_random_and_corrects_over_the_family():
    confs = records.configurations(_runs())
    found = comparisons.compare(confs, {HOP: 1000.0}, {HOP: 400.0})
    by = {(f.conf.label, f.measure): f for f in found}
    # DAgger is no rule to test against random; kcenter and the A/A random on AUC, final return
    # and error capture (no success, no one-shot in these runs)
    assert sorted(by) == [
        (label, m)
        for label in ("kcenter", "random-stream1")
        for m in ("AUC", "error capture", "final return")
    ]
    final = by[("kcenter", "final return")].result
    diffs = np.array(SHIFT)
    assert final.n == 6 and final.mean == pytest.approx(diffs.mean())
    assert final.se == pytest.approx(diffs.std(ddof=1) / math.sqrt(6))
    assert final.p == pytest.approx(stats.t_two_sided_p(final.mean / final.se, 5))
    assert final.p_holm == pytest.approx(
        stats.holm([f.result.p for f in found])[found.index(by[("kcenter", "final return")])]
    )
    assert final.verdict() == "above"
    # the same numbers unpaired: the seeds' spread hides the shift from the 2-s.e. test
    kc = [lv + d for lv, d in zip(LEVELS, SHIFT, strict=True)]
    assert stats.versus(np.mean(kc), stats.se(kc), np.mean(LEVELS), stats.se(LEVELS)) == (
        "within the noise of"
    )
    # the A/A comparison: random against random is called no difference
    assert by[("random-stream1", "final return")].result.verdict() == "within the noise"
    assert comparisons.false_positive_rate(found) == (0, 3)
    # capture over the share queried: (100 queries of 1,000 states) -> 2.0 against random's 1.0
    assert by[("kcenter", "error capture")].result.mean == pytest.approx(1.0)


def test_the_smallest_detectable_difference_grows_with_the_family():
    found = comparisons.compare(records.configurations(_runs()), {HOP: 1000.0}, {HOP: 400.0})
    small = comparisons.smallest_detectable(found)
    sd = math.sqrt(np.mean([np.std(SHIFT, ddof=1) ** 2, np.std(AA, ddof=1) ** 2]))
    assert small[(HOP, "final return")] == pytest.approx(stats.detectable(sd, 6, len(found)))
    assert stats.detectable(sd, 6, len(found)) > stats.detectable(sd, 6, 1)


def test_a_paired_report_gives_its_verdicts_and_writes_comparisons_csv(tmp_path):
    for run in _runs():
        _write_run(tmp_path, run)
    (tmp_path / "sweep.yaml").write_text(
        f"report: {{test: paired, expert_return: {{{HOP}: 1000}}}}\n"
    )
    written = write_report(tmp_path)
    assert tmp_path / "comparisons.csv" in written
    with open(tmp_path / "comparisons.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and {r["measure"] for r in rows} == {
        "AUC",
        "final return",
        "error capture",
    }
    kcenter = next(
        r for r in rows if r["configuration"] == "kcenter" and r["measure"] == "final return"
    )
    assert kcenter["verdict"] == "above" and float(kcenter["difference"]) == pytest.approx(60.0)
    md = (tmp_path / "report.md").read_text()
    section = md.split("## Against random querying: paired by seed")[1]
    assert "over all 6 comparisons" in section
    assert "A/A: 0 of 3 comparisons of random against random called a difference" in section
    assert "| kcenter M=10 α=0.1 | final return | 6 | 60 ± 1 |" in section
    # the label-efficiency tables carry the paired verdict only: no unpaired word beside it
    efficiency = md.split("## Label efficiency")[1].split("## Against random")[0]
    assert "AUC vs DAgger" not in efficiency and "(random: " not in efficiency


def test_report_test_is_noise_or_paired(tmp_path):
    for run in _runs()[:4]:
        _write_run(tmp_path, run)
    (tmp_path / "sweep.yaml").write_text("report: {test: bootstrap}\n")
    with pytest.raises(UserError, match=r"report\.test: noise or paired"):
        write_report(tmp_path)
    (tmp_path / "sweep.yaml").write_text("report: {}\n")
    assert tmp_path / "comparisons.csv" not in write_report(tmp_path)


def test_one_shot_returns_at_fixed_labels_are_compared_and_recompute_from_committed_files(
    tmp_path,
):
    from dadagger.experiments.curves import read_curves, read_shots

    runs = _runs()
    for run in runs:
        level = run["metrics"][-1]["eval_return_mean"]
        run["shots"] = [
            {"labels": 350, "iteration": 1, "eval_return_mean": level / 2, "eval_success_rate": 0.5}
        ]
        _write_run(tmp_path, run)
        (tmp_path / "runs" / run["name"] / "shots.json").write_text(json.dumps(run["shots"]))
    (tmp_path / "sweep.yaml").write_text(
        f"report: {{test: paired, expert_return: {{{HOP}: 1000}}}}\n"
    )
    written = write_report(tmp_path)
    assert tmp_path / "shots.csv" in written
    with open(tmp_path / "comparisons.csv") as fh:
        committed = list(csv.DictReader(fh))
    shot = next(
        r
        for r in committed
        if r["configuration"] == "kcenter" and r["measure"] == "one-shot return at 350 labels"
    )
    assert float(shot["difference"]) == pytest.approx(np.mean(SHIFT) / 2, rel=1e-5)
    assert committed[0]["measure"] == "one-shot return at 350 labels"  # the primary measure first
    # from curves.csv, runs.csv and shots.csv alone, the same comparisons
    again = read_shots(
        (tmp_path / "shots.csv").read_text(),
        read_curves((tmp_path / "curves.csv").read_text(), (tmp_path / "runs.csv").read_text()),
    )
    for run in again:  # curves.csv's keys (those the sweep varies), the rest at their defaults
        run["config"] = RunConfig.from_dict(run["config"]).to_dict()
    found = comparisons.compare(records.configurations(again), {HOP: 1000.0}, {HOP: 400.0})
    assert len(found) == len(committed)
    for f, row in zip(found, committed, strict=True):
        assert (f.conf.label, f.measure, f.result.verdict()) == (
            row["configuration"],
            row["measure"],
            row["verdict"],
        )
        assert f.result.mean == pytest.approx(float(row["difference"]), rel=1e-5, abs=1e-9)
