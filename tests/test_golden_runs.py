"""Fixed-seed runs of the original rules (dadagger, random, dagger, threshold, and an ensemble) on
PointMass are pinned: ``tests/data/golden_runs.json`` (labels bought, final return, hashes) and
``golden_runs.npz`` (the dataset columns behind the hashes).

Bitwise results are promised on one machine, not across: torch's CPU kernels (AVX2, AVX-512, the
plain ones) round the fits' floats differently. So where this machine's kernels round as the
recording machine's did (``_fingerprint``: a tiny fixed fit), a run must equal its recording bit
for bit; elsewhere it is compared with stated tolerances, and passes with a warning, never a
skip: the labels bought per iteration, the dataset's iterations and sources and the start set's
rows exactly; the states and labels within ``STATE_TOL``, the disagreement scores within
``SCORE_RTOL`` relative, the final return within ``RETURN_TOL``. (Measured when recorded: on the
recording machine with torch's plain kernels, ``ATEN_CPU_CAPABILITY=default``, every hash
differs, and every count, every state and the final returns agree within these tolerances.)

The counts and returns were first recorded with the if-chain loop, before rules became objects
(commit d813405, another machine); at the re-recording in this format the counts were unchanged
and the final returns within 2e-6.
Re-record (``python -m tests.test_golden_runs --write``) only for an intended change of results,
and say why in the commit.
"""

from __future__ import annotations

import hashlib
import json
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from dadagger import RunConfig, run
from dadagger.storage.data import DatasetStore
from tests.conftest import machine

FIXTURE = Path(__file__).parent / "data" / "golden_runs.json"
ARRAYS = FIXTURE.with_suffix(".npz")
COLUMNS = ("obs", "action", "iteration", "score", "source")
STATE_TOL = 1e-4
SCORE_RTOL = 1e-3
RETURN_TOL = 1e-3
BASE = {
    "env": "dadagger/PointMass-v0",
    "expert": "point-mass",
    "iterations": 2,
    "initial_episodes": 1,
    "rollout_episodes": 1,
    "eval_episodes": 2,
    "epochs": 3,
    "hidden": [16, 16],
    "activation": "tanh",  # the recipe the goldens were recorded with
    "lr_schedule": "constant",
    "num_envs": 2,
    "seed": 3,
}
CASES = {
    "dadagger": {"method": "dadagger", "members": 4, "alpha": 0.2},
    "random": {"method": "random", "alpha": 0.2, "members": 1},
    "dagger": {"method": "dagger", "alpha": 1.0, "members": 1},
    "threshold": {"method": "threshold", "members": 4, "alpha": 1.0, "threshold": 0.01},
    "ensemble": {"method": "dadagger", "uncertainty": "ensemble", "members": 3, "alpha": 0.3},
}


def platform_fingerprint() -> str:
    """A tiny fixed fit: equal hashes mean this machine's CPU kernels round as the recording
    machine's did."""
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 16), torch.nn.Tanh(), torch.nn.Linear(16, 2))
    opt = torch.optim.Adam(net.parameters(), 1e-2)
    x, y = torch.randn(64, 4), torch.randn(64, 2)
    for _ in range(20):
        loss = ((net(x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return hashlib.sha256(
        b"".join(p.detach().numpy().tobytes() for p in net.parameters())
    ).hexdigest()


def columns_sha(columns) -> str:
    """One hash of the dataset's columns (``columns[name]``: a dict of arrays, or a store)."""
    h = hashlib.sha256()
    for k in COLUMNS:
        h.update(k.encode())
        h.update(np.ascontiguousarray(columns[k]).tobytes())
    return h.hexdigest()


def run_case(case: str, out: Path) -> tuple[dict, dict[str, np.ndarray]]:
    result = run(RunConfig(**BASE, **CASES[case]), out, progress=False)
    store = DatasetStore(out / "dataset.h5")
    columns = {k: np.asarray(store[k]) for k in COLUMNS}
    summary = {
        "rows": len(store),
        "queries": [row["queries"] for row in result.metrics],
        "final_return": result.metrics[-1]["eval_return_mean"],
        "columns_sha256": columns_sha(columns),
    }
    return summary, columns


def tolerant_differences(want: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> list[str]:
    """What is beyond the tolerances between two runs' dataset columns; empty where they agree."""
    out = []
    for k in COLUMNS:
        a, b = want[k], got[k]
        if a.shape != b.shape:
            out.append(f"{k}: shape {b.shape}, recorded {a.shape}")
        elif k in ("iteration", "source"):
            if not np.array_equal(a, b):
                out.append(f"{k} differs")
        elif k == "score":
            if not np.allclose(b, a, rtol=SCORE_RTOL, atol=1e-9, equal_nan=True):
                out.append(f"score differs by up to {np.nanmax(np.abs(a - b)):.3g}")
        else:
            gap = float(np.max(np.abs(a.astype(np.float64) - b))) if a.size else 0.0
            if not gap <= STATE_TOL:
                out.append(f"{k} differs by up to {gap:.3g} (tolerance {STATE_TOL})")
    start = want["source"] == 0
    for k in ("obs", "action"):  # the start set comes from the expert alone: exact everywhere
        if want[k].shape == got[k].shape and not np.array_equal(want[k][start], got[k][start]):
            out.append(f"the start set's {k} differs")
    return out


@pytest.fixture(scope="module")
def recorded() -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(ARRAYS) as npz:
        return json.loads(FIXTURE.read_text()), dict(npz)


@pytest.mark.parametrize("case", list(CASES))
def test_original_rules_reproduce_their_runs(tmp_path, case, recorded):
    fixture, arrays = recorded
    want = fixture[case]
    got, columns = run_case(case, tmp_path)
    assert (got["rows"], got["queries"]) == (want["rows"], want["queries"])
    if platform_fingerprint() == fixture["_fingerprint"]:
        assert got == want  # this machine rounds as the recording machine: bit for bit
        return
    ref = {k: arrays[f"{case}/{k}"] for k in COLUMNS}
    assert tolerant_differences(ref, columns) == []
    assert got["final_return"] == pytest.approx(want["final_return"], abs=RETURN_TOL)
    warnings.warn(
        f"{case}: this CPU's kernels round differently from the recording machine's "
        f"({fixture['_recorded_on']}); the run equals its recording within the stated tolerances",
        stacklevel=1,
    )


def test_the_tolerant_comparison_catches_a_changed_run(recorded):
    """Guard of the comparison itself: two different rules' runs are told apart, and a last-bit
    perturbation of the scores is not."""
    _, arrays = recorded
    dadagger, random = ({k: arrays[f"{c}/{k}"] for k in COLUMNS} for c in ("dadagger", "random"))
    assert tolerant_differences(dadagger, random) != []
    nudged = dict(dadagger, score=np.nextafter(dadagger["score"], np.inf))
    assert tolerant_differences(dadagger, nudged) == []


if __name__ == "__main__":
    import tempfile

    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python -m tests.test_golden_runs --write  (rewrites the fixture)")
    fixture: dict = {
        "_fingerprint": platform_fingerprint(),
        "_recorded_on": f"{machine()}, torch {torch.__version__} "
        f"({torch.backends.cpu.get_cpu_capability()} kernels)",
    }
    saved: dict[str, np.ndarray] = {}
    for name in CASES:
        with tempfile.TemporaryDirectory() as out:
            fixture[name], columns = run_case(name, Path(out))
        saved |= {f"{name}/{k}": v for k, v in columns.items()}
    FIXTURE.write_text(json.dumps(fixture, indent=1) + "\n")
    np.savez_compressed(ARRAYS, **saved)
