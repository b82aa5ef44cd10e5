"""The dataset store: acknowledged samples survive any crash; torn writes never show up."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dadagger.data as data
from dadagger.data import DatasetStore
from dadagger.errors import UserError


def _batch(start: int, n: int) -> dict[str, np.ndarray]:
    ids = np.arange(start, start + n)
    return {"obs": np.stack([ids, -ids], axis=1).astype(np.float32), "action": ids[:, None] * 0.5,
            "iteration": ids.astype(np.int32), "score": ids * 0.1, "source": (ids % 2).astype(np.uint8)}


class Crash(Exception):
    pass


OPS = st.lists(st.tuples(st.sampled_from(["append", "crash", "reopen"]), st.integers(1, 40),
                         st.floats(0.0, 1.0)), min_size=1, max_size=12)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=OPS)
def test_crashes_and_reopens_never_lose_or_invent_samples(tmp_path, monkeypatch, ops):
    path = tmp_path / "dataset.h5"
    path.unlink(missing_ok=True)
    store, acknowledged = DatasetStore(path), 0
    for op, n, cut in ops:
        if op == "append":
            store.append(**_batch(acknowledged, n))
            acknowledged += n  # append returned: acknowledged
        elif op == "crash":  # the process dies mid-write: the new file is torn at a random byte
            def torn(point, _cut=cut):
                tmp = path.with_name(path.name + ".tmp")
                tmp.write_bytes(tmp.read_bytes()[: int(_cut * tmp.stat().st_size)])
                raise Crash

            monkeypatch.setattr(data, "crash_point", torn)
            with pytest.raises(Crash):
                store.append(**_batch(acknowledged, n))
            monkeypatch.undo()
            store = DatasetStore(path)  # restart after the crash
        else:
            store = DatasetStore(path)
        expected = _batch(0, acknowledged)
        assert len(store) == acknowledged
        for name in expected if acknowledged else ():
            assert np.array_equal(store[name], expected[name])


def test_damage_to_a_committed_file_is_detected(tmp_path):
    path = tmp_path / "dataset.h5"
    DatasetStore(path).append(**_batch(0, 100))
    raw = bytearray(path.read_bytes())
    path.write_bytes(raw[: len(raw) // 2])  # truncated
    with pytest.raises(UserError, match="dataset.h5"):
        DatasetStore(path)
    offset = bytes(raw).find(_batch(0, 100)["obs"][50].tobytes())
    raw[offset] ^= 0xFF  # one flipped byte inside the observations
    path.write_bytes(bytes(raw))
    with pytest.raises(UserError, match="checksum"):
        DatasetStore(path)


def test_append_refuses_mismatched_columns(tmp_path):
    store = DatasetStore(tmp_path / "d.h5")
    store.append(**_batch(0, 3))
    with pytest.raises(ValueError):
        store.append(obs=np.zeros((2, 2), np.float32))
