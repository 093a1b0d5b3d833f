"""The command line: bad arguments answered in one line, before any work."""

from __future__ import annotations

import pytest

from evaluation.cli import main


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--preset", "tiny", "--models", "Bogus"], "unknown predictors ['Bogus']"),
        (["seeds", "--models", "Bogus"], "unknown predictors ['Bogus']"),
        (["plan", "--models", "Bogus", "--preset", "tiny"], "unknown models ['Bogus']"),
        (["report", "--table", "missing.csv"], "missing.csv"),
        (["project", "--preset", "huge"], "unknown preset 'huge'"),
    ],
)
def test_a_bad_argument_is_one_line_and_no_files(tmp_path, monkeypatch, capsys, args, message):
    monkeypatch.chdir(tmp_path)
    out = ["--out", str(tmp_path / "results")] if args[0] != "report" else []
    assert main([*args, *out]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert err.startswith(f"python -m evaluation {args[0]}: error: ") and message in err
    assert list(tmp_path.iterdir()) == []  # nothing collected, nothing written


def test_the_commands_explain_their_arguments(capsys):
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # as wrapped at any width
    for words in ("the object pushed", "the world of the training pushes", "the optimiser"):
        assert words in text
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "experiments P1 P1U P2 P3 P3B P1C" in " ".join(capsys.readouterr().out.split())


def test_a_full_disk_is_one_line_saying_the_stored_results_are_intact(monkeypatch, capsys):
    from evaluation import runner

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(runner, "run", full)
    assert main(["run", "--preset", "tiny"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "the disk is full" in err and "intact" in err
