"""``python -m push_envs``: help that explains, bad arguments refused before any work."""

from __future__ import annotations

import pytest

from push_envs.__main__ import main


def test_collect_refuses_a_bad_keyword_before_it_collects(tmp_path, capsys):
    out = tmp_path / "pushes.h5"
    args = ["collect", "PushBox-v0", "--pushes", "2", "--out", str(out)]
    assert main([*args, "--orientation", "bogus"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "error: unknown orientation 'bogus' for object 'box'; valid: ['default'] or a "
        "quaternion [x, y, z, w]"
    ]
    assert not out.exists()


def test_collect_says_the_world_and_side(tmp_path, capsys):
    out = tmp_path / "pushes.h5"
    args = ["collect", "PushBox-v0", "--pushes", "1", "--out", str(out), "--push-side", "any"]
    assert main(args) == 0
    assert "1 pushes of box (ideal world, any side)" in capsys.readouterr().out


def test_the_help_is_plain_text_and_explains_every_option(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "``" not in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["collect", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for words in ("how many pushes the file holds", "seed of the pushes", "processes;"):
        assert words in text
