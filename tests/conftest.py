"""Shared fixtures: tiny configurations that run in a second or two."""

from __future__ import annotations

import os
import platform
import re
import tomllib
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from dadagger import RunConfig


def tiny(**changes) -> RunConfig:
    base = {
        "env": "dadagger/PointMass-v0",
        "expert": "point-mass",
        "iterations": 2,
        "initial_episodes": 1,
        "rollout_episodes": 2,
        "eval_episodes": 2,
        "num_envs": 2,
        "epochs": 3,
        "hidden": [16, 16],
        "activation": "tanh",
        "lr_schedule": "constant",
        "members": 5,
        "alpha": 0.2,
    }
    return RunConfig(**(base | changes))


def learner_of(cfg: RunConfig, obs_space: gym.spaces.Space, action_space: gym.spaces.Space):
    """The learner a run of ``cfg`` builds: from its network and scoring parts."""
    from dadagger.config import NetConfig, ScoringConfig
    from dadagger.learner.model import Learner

    return Learner(cfg.part(NetConfig), cfg.part(ScoringConfig), obs_space, action_space)


class SpyExpert:
    """Records every batch it is asked to label; labels like the point-mass expert."""

    uses_privileged = False

    def __init__(self) -> None:
        self.batches: list[np.ndarray] = []

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        self.batches.append(np.array(inputs))
        return np.clip(-2.5 * inputs, -1, 1)


@pytest.fixture
def spy(monkeypatch):
    """Replace expert loading so the loop's expert is a SpyExpert (returned)."""
    expert = SpyExpert()
    monkeypatch.setattr("dadagger.algorithm.labelling.open_expert", lambda spec, **_: expert)
    return expert


def machine() -> str:
    """The architecture and CPU model, as a golden fixture names the machine that recorded it."""
    cpuinfo = Path("/proc/cpuinfo")
    models = [
        line.split(":", 1)[1].strip()
        for line in (cpuinfo.read_text().splitlines() if cpuinfo.exists() else [])
        if line.startswith("model name")
    ]
    return f"{platform.machine()}, {models[0] if models else platform.processor()}"


ALLOWED_SKIPS = Path(__file__).with_name("allowed_skips.toml")


def _skip_reason(report: pytest.TestReport | pytest.CollectReport) -> str:
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
    return reason.removeprefix("Skipped: ")


def unexpected_skips(reports: list) -> list[tuple[str, str]]:
    """(test, reason) of each skip whose reason no entry of tests/allowed_skips.toml allows."""
    allowed = [entry["reason"] for entry in tomllib.loads(ALLOWED_SKIPS.read_text())["allowed"]]
    found = []
    for report in reports:
        if hasattr(report, "wasxfail"):
            continue
        reason = _skip_reason(report)
        if not any(re.search(pattern, reason) for pattern in allowed):
            found.append((report.nodeid, reason))
    return found


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Skips not on the allowed list: listed always, and a failure under DADAGGER_STRICT_SKIPS=1
    (CI), so a test that stops running (a missing package, a changed platform) is seen."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is None:
        return
    found = unexpected_skips(reporter.stats.get("skipped", []))
    if not found:
        return
    strict = os.environ.get("DADAGGER_STRICT_SKIPS") == "1"
    reporter.ensure_newline()
    reporter.write_sep("=", "skips not on tests/allowed_skips.toml", red=strict, yellow=not strict)
    for nodeid, reason in found:
        reporter.write_line(f"{nodeid}: {reason}")
    if strict:
        reporter.write_line("DADAGGER_STRICT_SKIPS=1: an unexpected skip fails the run")
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
