from rdmemory.cli.main import main


def test_generate_and_show(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["generate", "--split", "train", "--episodes", "1", "--out", str(out)]) == 0
    assert "skill executions" in capsys.readouterr().out
    png = tmp_path / "ep.png"
    assert main(["show", str(out), "--episode", "0", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_arguments_give_a_clear_error(tmp_path, capsys):
    assert main(["generate", "--split", "nope", "--out", str(tmp_path)]) == 2
    assert "split must be one of" in capsys.readouterr().err
    assert main(["show", str(tmp_path / "missing")]) == 2
    assert "no such dataset directory" in capsys.readouterr().err


def test_show_missing_episode(tmp_path, capsys):
    assert main(["show", str(tmp_path), "--episode", "4"]) == 2
    assert "has no episode 4" in capsys.readouterr().err
