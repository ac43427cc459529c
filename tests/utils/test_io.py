from __future__ import annotations

import pytest

from globaldiff.utils import atomic_output


def test_atomic_output_replaces_only_on_success(tmp_path):
    target = tmp_path / "sub" / "table.csv"
    with atomic_output(target) as tmp:
        assert tmp.suffix == ".csv" and tmp.parent == target.parent
        tmp.write_text("new")
    assert target.read_text() == "new"
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash mid-write")
    assert target.read_text() == "new"
    assert [p.name for p in target.parent.iterdir()] == ["table.csv"]


def test_atomic_directory_publishes_whole_folders(tmp_path):
    from globaldiff.utils import atomic_directory

    target = tmp_path / "corpus"
    with atomic_directory(target) as staging:
        (staging / "a.txt").write_text("1")
        assert not target.exists()
    assert (target / "a.txt").read_text() == "1"
    with pytest.raises(FileExistsError), atomic_directory(target) as staging:
        (staging / "b.txt").write_text("2")
    with atomic_directory(target, replace=True) as staging:
        (staging / "b.txt").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == ["b.txt"]
    with pytest.raises(RuntimeError), atomic_directory(target, replace=True) as staging:
        (staging / "c.txt").write_text("3")
        raise RuntimeError("crash")
    assert sorted(p.name for p in target.iterdir()) == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["corpus"]  # no staging left behind


def test_file_lock_gives_up_after_its_timeout_and_names_the_holder(tmp_path):
    import os
    import time

    from globaldiff.utils.io import file_lock

    path = tmp_path / "x.lock"
    with file_lock(path):  # flock: a second open file of the same process is another holder
        start = time.monotonic()
        with pytest.raises(TimeoutError) as error, file_lock(path, timeout=0.3):
            pass
        assert time.monotonic() - start >= 0.3
    assert error.value.holder["pid"] == os.getpid() and str(path) in str(error.value)
    with file_lock(path, timeout=0.3):  # free again: taken at once
        pass
