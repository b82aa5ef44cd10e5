"""The dataset store: acknowledged samples survive any crash; torn writes never show up; damage,
a missing segment or one from another store is refused; old single-file datasets still read."""

import os
import shutil
import signal
import subprocess
import sys

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dadagger.errors import UserError
from dadagger.storage import atomic, data
from dadagger.storage.data import EMPTY_SHA256, DatasetStore, content_sha256


def _batch(start: int, n: int) -> dict[str, np.ndarray]:
    ids = np.arange(start, start + n)
    return {
        "obs": np.stack([ids, -ids], axis=1).astype(np.float32),
        "action": ids[:, None] * 0.5,
        "iteration": ids.astype(np.int32),
        "score": ids * 0.1,
        "source": (ids % 2).astype(np.uint8),
    }


def write_old_dataset(path, columns: dict[str, np.ndarray]) -> None:
    """A dataset.h5 exactly as versions before segments wrote it (their ``_write_atomic``)."""
    with h5py.File(path, "w") as f:
        for name, arr in columns.items():
            big = arr.ndim > 1 and arr.size > 1 << 16
            f.create_dataset(name, data=arr, compression="lzf" if big else None)
        f.attrs["rows"] = len(columns["obs"])
        f.attrs["sha256"] = content_sha256(columns)
        f.attrs["sources"] = "initial=0,queried=1"


def _assert_holds(store: DatasetStore, n: int) -> None:
    expected = _batch(0, n)
    assert len(store) == n
    for name in expected if n else ():
        assert (
            np.array_equal(store[name], expected[name])
            and store[name].dtype == expected[name].dtype
        )


class Crash(Exception):
    pass


OPS = st.lists(
    st.tuples(
        st.sampled_from(["append", "crash", "reopen"]), st.integers(1, 40), st.floats(0.0, 1.0)
    ),
    min_size=1,
    max_size=12,
)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(ops=OPS)
def test_crashes_and_reopens_never_lose_or_invent_samples(tmp_path, monkeypatch, ops):
    path = tmp_path / "dataset"
    shutil.rmtree(path, ignore_errors=True)
    store, acknowledged = DatasetStore(path), 0
    for op, n, cut in ops:
        if op == "append":
            store.append(**_batch(acknowledged, n))
            acknowledged += n  # append returned: acknowledged
        elif op == "crash":  # the process dies mid-write: the new segment is torn at a random byte

            def torn(point, _cut=cut):
                (tmp,) = path.glob("*.tmp")
                tmp.write_bytes(tmp.read_bytes()[: int(_cut * tmp.stat().st_size)])
                raise Crash

            monkeypatch.setattr(atomic, "crash_point", torn)
            with pytest.raises(Crash):
                store.append(**_batch(acknowledged, n))
            monkeypatch.undo()
            store = DatasetStore(path)  # restart after the crash
        else:
            store = DatasetStore(path)
        _assert_holds(store, acknowledged)
        assert store.verify_prefix(acknowledged, store.checksum())


APPENDER = """
import sys
import numpy as np
from dadagger.storage.data import DatasetStore
store, batches, size = DatasetStore(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
for k in range(batches):
    ids = np.arange(size * k, size * k + size)
    store.append(obs=np.stack([ids, -ids], axis=1).astype(np.float32), action=ids[:, None] * 0.5,
                 iteration=ids.astype(np.int32), score=ids * 0.1, source=(ids % 2).astype(np.uint8))
    print(len(store), flush=True)
"""  # argv: store path, number of appends, rows per append


def test_sigkill_between_write_and_rename_keeps_the_acknowledged_segments(tmp_path):
    path = tmp_path / "dataset"
    env = os.environ | {"DADAGGER_CRASH_AT": "write:3"}
    killed = subprocess.run(
        [sys.executable, "-c", APPENDER, str(path), "4", "10"],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert killed.stdout.split() == ["10", "20"]  # acknowledged before the kill
    assert [p.name for p in sorted(path.iterdir())] == [
        "part-000000.h5",
        "part-000001.h5",
        "part-000002.h5.tmp",
    ]
    store = DatasetStore(path)
    _assert_holds(store, 20)
    store.append(**_batch(20, 5))  # the next append takes the crashed one's place
    assert max(p.name for p in path.iterdir()) == "part-000002.h5"
    _assert_holds(DatasetStore(path), 25)


def test_append_writes_one_new_file_and_reads_none(tmp_path, monkeypatch):
    store = DatasetStore(tmp_path / "dataset")
    for k in range(3):
        store.append(**_batch(10 * k, 10))
    opened = []
    real = h5py.File
    monkeypatch.setattr(
        data.h5py,
        "File",
        lambda name, mode="r", **kw: opened.append((str(name), mode)) or real(name, mode, **kw),
    )
    store.append(**_batch(30, 10))
    assert opened == [(str(tmp_path / "dataset" / "part-000003.h5.tmp"), "w")]


def test_checksum_chains_segments_and_pins_prefixes(tmp_path):
    store = DatasetStore(tmp_path / "dataset")
    assert store.checksum() == EMPTY_SHA256 and store.verify_prefix(0, EMPTY_SHA256)
    sums = []
    for k in range(3):
        store.append(**_batch(10 * k, 10))
        sums.append(store.checksum())
    assert len(set(sums)) == 3
    reopened = DatasetStore(tmp_path / "dataset")
    assert reopened.checksum() == sums[-1]
    assert (
        reopened.verify_prefix(10, sums[0])
        and reopened.verify_prefix(20, sums[1])
        and reopened.verify_prefix(30, sums[2])
    )
    assert not reopened.verify_prefix(20, sums[0]) and not reopened.verify_prefix(15, sums[1])
    assert not reopened.verify_prefix(40, sums[2])
    other = DatasetStore(tmp_path / "other")  # same rows in other segments: another history
    other.append(**_batch(0, 20))
    assert not reopened.verify_prefix(20, other.checksum())


def test_lazy_columns_read_any_rows_in_the_order_asked(tmp_path):
    store = DatasetStore(tmp_path / "dataset")
    for start, n in ((0, 7), (7, 1), (8, 30)):
        store.append(**_batch(start, n))
    full = _batch(0, 38)
    rows = np.random.default_rng(0).integers(0, 38, 100)  # unsorted, with repeats
    for name, column in store.columns.items():
        with column:
            assert column.shape == full[name].shape and column.nbytes == full[name].nbytes
            assert np.array_equal(column.take(rows), full[name][rows])
            assert np.array_equal(column.take(np.arange(5, 30)), full[name][5:30])
            assert column.take(np.array([], int)).shape == (0, *full[name].shape[1:])
    assert {k: v.tolist() for k, v in store.rows_of_iteration(9).items()} == {
        k: v[9:10].tolist() for k, v in full.items()
    }
    assert store.rows_of_iteration(99) is None


def test_rows_of_iteration_are_all_its_rows_across_segments_in_order(tmp_path):
    """What a resumed iteration re-uses as its paid labels (the old store's ``find``)."""
    store = DatasetStore(tmp_path / "dataset")
    first, second = _batch(0, 6), _batch(6, 4)
    first["iteration"] = np.array([0, 0, 1, 1, 1, 2], np.int32)
    second["iteration"] = np.array([2, 2, 3, 3], np.int32)  # iteration 2 spans both segments
    store.append(**first)
    store.append(**second)
    full = {name: np.concatenate([first[name], second[name]]) for name in first}
    for i, rows in ((1, [2, 3, 4]), (2, [5, 6, 7]), (3, [8, 9])):
        got = DatasetStore(tmp_path / "dataset").rows_of_iteration(i)
        assert got is not None and got.keys() == full.keys()
        for name, column in got.items():
            assert np.array_equal(column, full[name][rows]) and column.dtype == full[name].dtype
    assert store.rows_of_iteration(4) is None
    assert DatasetStore(tmp_path / "empty").rows_of_iteration(0) is None


def test_columns_promote_across_segments_as_one_array_would(tmp_path):
    store = DatasetStore(tmp_path / "dataset")
    store.append(**_batch(0, 3))
    later = _batch(3, 2) | {"action": np.ones((2, 1), np.float32), "score": np.ones(2, np.float32)}
    store.append(**later)
    for name in ("action", "score"):
        assert np.array_equal(store[name], np.concatenate([_batch(0, 3)[name], later[name]]))
        assert store[name].dtype == np.float64


def test_damage_to_a_segment_is_refused_naming_the_file(tmp_path):
    path = tmp_path / "dataset"
    store = DatasetStore(path)
    for k in range(3):
        store.append(**_batch(100 * k, 100))
    segment = path / "part-000001.h5"
    raw = bytearray(segment.read_bytes())
    segment.write_bytes(raw[: len(raw) // 2])  # truncated
    with pytest.raises(UserError, match=r"part-000001\.h5: damaged"):
        DatasetStore(path)
    offset = bytes(raw).find(_batch(100, 100)["obs"][50].tobytes())
    raw[offset] ^= 0xFF  # one flipped byte inside the observations
    segment.write_bytes(bytes(raw))
    opened = DatasetStore(path)  # its structure is whole: opening reads no rows ...
    with pytest.raises(UserError, match=r"part-000001\.h5: damaged, failed its checksum"):
        opened["obs"]  # ... and the first read of the damaged chunk refuses it, before any use
    with pytest.raises(UserError, match=r"part-000001\.h5: .*checksum"):
        DatasetStore(path, check="contents")


def test_a_rewritten_segment_is_caught_by_the_full_check(tmp_path):
    """A segment rewritten whole (valid chunks, the old attributes: no structure check sees it)
    fails the contents check that `dadagger verify` and a resume make."""
    path = tmp_path / "dataset"
    store = DatasetStore(path)
    for k in range(3):
        store.append(**_batch(100 * k, 100))
    segment = path / "part-000001.h5"
    with h5py.File(segment, "r+") as f:
        f["obs"][7] = f["obs"][7] + 1
    opened = DatasetStore(path)
    assert len(opened) == 300
    before = segment.stat().st_mtime
    opened.check_contents(newer_than=before + 1)  # older than the mark: not hashed
    with pytest.raises(UserError, match=r"part-000001\.h5: contents do not match"):
        opened.check_contents(newer_than=before)
    with pytest.raises(UserError, match=r"part-000001\.h5: contents do not match"):
        DatasetStore(path, check="contents")
    with pytest.raises(ValueError, match="check must be"):
        DatasetStore(path, check="none")


def test_a_column_of_the_wrong_length_is_refused_on_opening(tmp_path):
    path = tmp_path / "dataset"
    store = DatasetStore(path)
    store.append(**_batch(0, 10))
    with h5py.File(path / "part-000000.h5", "r+") as f:
        del f["score"]
        f["score"] = np.zeros(9, np.float32)
    with pytest.raises(UserError, match=r"part-000000\.h5: damaged .*columns of 10 rows"):
        DatasetStore(path)


def test_a_missing_or_foreign_segment_is_refused(tmp_path):
    path, other = tmp_path / "dataset", tmp_path / "other"
    store, foreign = DatasetStore(path), DatasetStore(other)
    for k in range(3):
        store.append(**_batch(10 * k, 10))
        foreign.append(**_batch(10 * k + 1, 10))
    shutil.copy(other / "part-000001.h5", path / "part-000001.h5")
    with pytest.raises(UserError, match=r"part-000001\.h5: does not follow"):
        DatasetStore(path)
    (path / "part-000001.h5").unlink()
    with pytest.raises(UserError, match=r"part-000001\.h5: segment missing"):
        DatasetStore(path)


def test_an_old_single_file_dataset_reads_as_the_first_segment(tmp_path):
    old = _batch(0, 30)
    write_old_dataset(tmp_path / "dataset.h5", old)
    store = DatasetStore(tmp_path / "dataset")
    _assert_holds(store, 30)
    assert store.checksum() == content_sha256(old)  # what state.json of an old run records
    assert store.verify_prefix(30, content_sha256(old))
    assert store.verify_prefix(
        12, content_sha256({k: v[:12] for k, v in old.items()})
    )  # crashed before commit
    assert not store.verify_prefix(12, content_sha256(old))
    store.append(**_batch(30, 5))
    assert (tmp_path / "dataset" / "part-000001.h5").exists()
    reopened = DatasetStore(tmp_path / "dataset.h5")  # the old name: the same store
    _assert_holds(reopened, 35)
    assert reopened.verify_prefix(30, content_sha256(old)) and reopened.verify_prefix(
        35, store.checksum()
    )
    raw = bytearray((tmp_path / "dataset.h5").read_bytes())
    raw[bytes(raw).find(old["obs"][20].tobytes())] ^= 0xFF
    (tmp_path / "dataset.h5").write_bytes(bytes(raw))
    with pytest.raises(UserError, match=r"dataset\.h5: contents do not match their checksum"):
        DatasetStore(tmp_path / "dataset")  # no Fletcher-32 in the old files: hashed on opening


def test_append_refuses_mismatched_columns(tmp_path):
    store = DatasetStore(tmp_path / "d")
    store.append(**_batch(0, 3))
    with pytest.raises(ValueError):
        store.append(obs=np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="column obs"):
        store.append(**_batch(3, 2) | {"obs": np.zeros((2, 3), np.float32)})
    assert len(DatasetStore(tmp_path / "d")) == 3


def test_small_appends_are_compacted_keeping_every_checksum_and_prefix(tmp_path):
    path = tmp_path / "dataset"
    store, sums, ends = DatasetStore(path), [], []
    for k in range(40):
        store.append(**_batch(3 * k, 3))
        sums.append(store.checksum())
        ends.append(3 * k + 3)
        assert len(list(path.glob("part-*.h5"))) < data._MERGE_COUNT + 1
    # 40 appends: 0-15 and 15-30 merged (the first merged file takes part of the second merge)
    assert sorted(p.name for p in path.iterdir()) == [
        "part-000000.h5",
        *(f"part-{k:06d}.h5" for k in range(31, 40)),
    ]
    for reader in (store, DatasetStore(path)):
        _assert_holds(reader, 120)
        assert reader.checksum() == sums[-1]
        assert all(reader.verify_prefix(e, s) for e, s in zip(ends, sums, strict=True))
        assert not reader.verify_prefix(4, sums[0]) and not reader.verify_prefix(6, sums[0])
    uncompacted = tmp_path / "uncompacted"
    other = DatasetStore(uncompacted)
    for k in range(10):
        other.append(**_batch(3 * k, 3))
    assert other.checksum() == sums[9]  # the same appends, not compacted: the same checksum
    raw = bytearray((path / "part-000000.h5").read_bytes())
    raw[bytes(raw).find(_batch(0, 120)["obs"][40].tobytes())] ^= 0xFF
    (path / "part-000000.h5").write_bytes(bytes(raw))
    with pytest.raises(UserError, match=r"part-000000\.h5: .*checksum"):
        DatasetStore(path, check="contents")


def test_a_large_append_is_never_rewritten(tmp_path, monkeypatch):
    monkeypatch.setattr(data, "_SMALL_BYTES", 100)  # each 10-row batch is 250 bytes
    store = DatasetStore(tmp_path / "dataset")
    for k in range(20):
        store.append(**_batch(10 * k, 10))
    assert len(list((tmp_path / "dataset").glob("part-*.h5"))) == 20


def test_a_crash_inside_compaction_loses_nothing(tmp_path):
    path = tmp_path / "dataset"
    env = os.environ | {"DADAGGER_CRASH_AT": "compact:1"}
    killed = subprocess.run(
        [sys.executable, "-c", APPENDER, str(path), "20", "3"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert killed.stdout.split() == [str(3 * k) for k in range(1, 16)]  # the 16th not returned
    assert len(list(path.glob("part-*.h5"))) == 16 and (path / "part-000000.h5.tmp").exists()
    store = DatasetStore(path)
    _assert_holds(store, 48)  # the interrupted append's segment was whole: it stays
    store.append(**_batch(48, 3))
    # the last 16 merged into part-000001 (part-000000 stays alone), the torn file removed
    assert sorted(p.name for p in path.iterdir()) == ["part-000000.h5", "part-000001.h5"]
    _assert_holds(DatasetStore(path), 51)


def test_files_a_crashed_compaction_left_behind_are_ignored_then_removed(tmp_path):
    path, backup = tmp_path / "dataset", tmp_path / "backup"
    store = DatasetStore(path)
    for k in range(15):
        store.append(**_batch(3 * k, 3))
    shutil.copytree(path, backup)
    store.append(**_batch(45, 3))  # the 16th: compacted into part-000000
    sums = store.checksum()
    for old in sorted(backup.iterdir())[1:]:  # as if killed before removing the merged files
        shutil.copy(old, path / old.name)
    reopened = DatasetStore(path)
    _assert_holds(reopened, 48)
    assert reopened.checksum() == sums
    reopened.append(**_batch(48, 3))
    assert sorted(p.name for p in path.iterdir()) == ["part-000000.h5", "part-000016.h5"]
    _assert_holds(DatasetStore(path), 51)
