"""Files written whole or not at all (push_envs.files.atomic_write)."""

from __future__ import annotations

import pytest

from push_envs.files import atomic_write


def test_the_target_appears_only_when_the_block_ends(tmp_path):
    target = tmp_path / "deep" / "folder" / "a.txt"
    with atomic_write(target) as tmp:
        tmp.write_text("new")
        assert not target.exists() and tmp.parent == target.parent
    assert target.read_text() == "new"
    assert [p.name for p in target.parent.iterdir()] == ["a.txt"]


def test_an_exception_keeps_the_old_file_and_leaves_nothing(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="half written"), atomic_write(target) as tmp:
        tmp.write_text("ne")
        raise RuntimeError("half written")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def test_a_suffix_for_writers_that_insist_on_one(tmp_path):
    with atomic_write(tmp_path / "m.npz", suffix=".npz") as tmp:
        assert tmp.name.endswith(".npz")
        tmp.write_bytes(b"x")
    assert (tmp_path / "m.npz").read_bytes() == b"x"


def test_two_writers_of_one_file_never_share_a_temporary(tmp_path):
    target = tmp_path / "a.txt"
    with atomic_write(target) as first, atomic_write(target) as second:
        assert first != second
        first.write_text("1")
        second.write_text("2")
    assert target.read_text() == "1"  # the outer block ends last: its file wins
