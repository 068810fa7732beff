import json

import pytest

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
    # A nested command is named whole, as argparse names it.
    assert main(["eval", "planning", "--dump-x-min", "0.1", "--out", str(tmp_path / "p")]) == 2
    assert capsys.readouterr().err.startswith("rdmemory eval planning: error: --dump-x-min: dump_x_min must be")


def test_show_missing_episode(tmp_path, capsys):
    assert main(["show", str(tmp_path), "--episode", "4"]) == 2
    assert "has no episode 4" in capsys.readouterr().err
    assert main(["show", str(tmp_path), "--episode", "-1"]) == 2
    assert "--episode: episode must be >= 0, got -1" in capsys.readouterr().err


def test_train_then_eval_relations(tmp_path, capsys):
    data = tmp_path / "d"
    assert main(["generate", "--split", "train", "--episodes", "2", "--seed", "3", "--out", str(data)]) == 0
    run = tmp_path / "run"
    assert main(["train", "--model", "nomemory", "--data", str(data), "--out", str(run), "--epochs", "1",
                 "--val-fraction", "0.5", "--threads", "1"]) == 0
    assert "trained nomemory to epoch 1" in capsys.readouterr().out
    res = tmp_path / "res"
    assert main(["eval", "relations", "--checkpoints", f"nm={run}", "--data", str(data),
                 "--out", str(res)]) == 0
    md = (res / "relations.md").read_text()
    assert "| nm |" in md and (res / "relations.png").exists() and (res / "relations.json").exists()
    strict = json.loads((res / "relations.json").read_text(), parse_constant=lambda c: pytest.fail(f"bare {c}"))
    assert 0.0 <= strict["nm"]["train"]["all"] <= 1.0  # cells without pairs are null, not NaN
    assert json.loads((res / "run.json").read_text())["checkpoints"] == {"nm": str(run / "best")}  # what was read
    # A second train into the same run without --resume is refused, naming the fix.
    again = ["train", "--model", "nomemory", "--data", str(data), "--out", str(run), "--epochs", "1"]
    assert main(again) == 2
    assert "--resume" in capsys.readouterr().err


def test_eval_names_a_missing_checkpoint(tmp_path, capsys):
    data = tmp_path / "d"
    data.mkdir()
    (data / "dataset.json").write_text('{"split": "test-objects"}')
    assert main(["eval", "relations", "--checkpoints", str(tmp_path / "nope"), "--data", str(data)]) == 2
    assert "nope" in capsys.readouterr().err


def test_eval_tracking_writes_metrics_and_pictures(tmp_path, capsys, monkeypatch):
    import rdmemory.cli.provenance as prov
    import rdmemory.evaluation.tracking as tracking

    data = tmp_path / "d"
    assert main(["generate", "--split", "test-distractors", "--episodes", "1", "--seed", "4", "--out", str(data)]) == 0
    res = tmp_path / "res"
    head = {"commit": "abc1234"}  # what `git rev-parse HEAD` says; a commit lands while the evaluation runs
    monkeypatch.setattr(prov, "_git", lambda *a: head["commit"] if a[0] == "rev-parse" else "")
    real = tracking.evaluate_tracking

    def evaluate_then_commit(cfg):
        result = real(cfg)
        head["commit"] = "def5678"
        return result

    monkeypatch.setattr(tracking, "evaluate_tracking", evaluate_then_commit)
    assert main(["eval", "tracking", "--data", str(data), "--out", str(res), "--pictures", "1"]) == 0
    assert "IDF1" in capsys.readouterr().out
    assert "| test-distractors |" in (res / "tracking.md").read_text()
    assert list(res.glob("test-distractors_ep*.png"))
    record = json.loads((res / "run.json").read_text())  # how the result was made
    assert record["command"].startswith("rdmemory eval tracking --data") and record["seconds"] > 0
    assert {"commit", "date", "machine", "uncommitted_changes"} <= set(record)
    assert record["commit"] == "abc1234"  # the code that ran, not the commit at the end
    assert record["machine"]["packages"]["mujoco"]  # the physics release the result depends on


def test_export_replay_and_their_errors(tmp_path, capsys, tiny_config):
    import torch

    from rdmemory.models.checkpoint import save_checkpoint
    from rdmemory.models.relational import RelationalDynamics

    torch.manual_seed(0)
    save_checkpoint(tmp_path / "run" / "best", RelationalDynamics(tiny_config("loom")))
    assert main(["export", str(tmp_path / "run"), str(tmp_path / "shipped")]) == 0
    assert "float16" in capsys.readouterr().out
    assert main(["export", str(tmp_path / "nope"), str(tmp_path / "x")]) == 2
    assert "nope" in capsys.readouterr().err
    seq = tmp_path / "seq"
    assert main(["sample-sequence", str(seq)]) == 0
    (seq / "color" / "000002.png").unlink()
    assert main(["replay", "--sequence", str(seq), "--model", str(tmp_path / "shipped")]) == 2
    assert "colour missing for ['000002.png']" in capsys.readouterr().err
    assert main(["demo", "--checkpoints", f"doom={tmp_path / 'nope'}"]) == 2
    assert "nope: no such directory" in capsys.readouterr().err


def _subcommands(parser):
    import argparse

    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                inner = list(_subcommands(sub))
                yield from inner or [(name, sub)]


def test_every_flag_of_every_subcommand_says_what_it_does():
    from rdmemory.cli.main import build_parser

    missing = []
    for name, sub in _subcommands(build_parser()):
        for action in sub._actions:
            if action.dest == "help":
                continue
            text = (action.help or "").split("(default:")[0].strip()
            if len(text) < 8:
                missing.append(f"{name} {action.option_strings or action.dest}")
    assert not missing, f"flags without help: {missing}"


def test_every_subcommand_prints_its_help():
    # argparse %-formats help text: a "%" in a field's comment must not break --help
    from rdmemory.cli.main import build_parser

    for name, sub in _subcommands(build_parser()):
        assert "--" in sub.format_help() or name == "export", name


def test_nested_flags_reach_the_nested_config():
    from rdmemory.cli.args import from_args
    from rdmemory.cli.main import build_parser
    from rdmemory.evaluation.planning import EvalPlanningConfig

    args = build_parser().parse_args(["eval", "planning", "--trials", "2", "--max-steps", "4", "--camera", "train",
                                      "--no-follow-containers"])
    cfg = from_args(EvalPlanningConfig, args)
    assert (cfg.trials, cfg.run.max_steps, cfg.run.camera) == (2, 4, "train")
    assert not cfg.run.agent.follow_containers and cfg.run.agent.follow_placements
    with pytest.raises(SystemExit):  # per-trial fields of the nested RunConfig are not flags
        build_parser().parse_args(["eval", "planning", "--scenario", "shelf"])


def test_run_defaults_to_a_shipped_checkpoint():
    from pathlib import Path

    from rdmemory.evaluation.closed_loop import RunConfig

    root = Path(__file__).resolve().parents[2]
    assert (root / RunConfig().model / "model.json").exists()


def test_config_file_sets_flags_and_the_command_line_overrides_it(tmp_path, capsys):
    from rdmemory.cli.args import apply_config, from_args
    from rdmemory.cli.main import build_parser
    from rdmemory.evaluation.planning import EvalPlanningConfig

    toml = tmp_path / "eval.toml"
    toml.write_text('trials = 2\nmax_steps = 4\nfollow_containers = false\ncheckpoints = ["doom=checkpoints/doom"]\n')
    argv = ["eval", "planning", "--config", str(toml), "--trials", "3"]
    parser = build_parser()
    apply_config(parser.parse_args(argv).subparser, str(toml))
    cfg = from_args(EvalPlanningConfig, parser.parse_args(argv))
    assert (cfg.trials, cfg.run.max_steps, cfg.run.agent.follow_containers) == (3, 4, False)
    assert cfg.checkpoints == ("doom=checkpoints/doom",)
    for text, fault in [("trails = 2\n", "'trails' is not a flag"), ("trials = [2]\n", "trials must be a single"),
                        ("follow_containers = 1\n", "follow_containers must be true or false"),
                        ("trials = \"two\"\n", "trials = 'two' is not a valid value"),
                        ("trials = \n", "not a readable")]:
        toml.write_text(text)
        assert main(["eval", "planning", "--config", str(toml)]) == 2
        assert fault in capsys.readouterr().err, text


@pytest.mark.parametrize("preset", [
    "data/train", "data/train-carry", "data/train-near", "data/train-contained", "data/train-pushed", "data/train-edge",
    "data/test-objects", "data/test-distractors", "data/test-carry", "data/tune-objects", "data/tune-distractors",
    "train", "refit", "refit-contained", "eval-relations", "eval-tracking", "eval-planning"])
def test_recipe_presets_are_valid_configs(preset):
    from pathlib import Path

    from rdmemory.cli.args import apply_config, from_args
    from rdmemory.cli.main import build_parser

    path = Path(__file__).resolve().parents[2] / "configs" / f"{preset}.toml"
    command = ({"data": ["generate"], "train": ["train"]}.get(preset.split("/")[0])
               or (["refit", "runs/M", "runs/M-refit"] if preset.startswith("refit") else preset.split("-", 1)))
    argv = [*command, "--config", str(path)]
    parser = build_parser()
    args = parser.parse_args(argv)
    apply_config(args.subparser, str(path))
    args = parser.parse_args(argv)
    cfg = from_args(args.config_cls, args)  # validated on construction
    if preset.startswith("data/"):  # each split's preset writes where training and evaluation read it
        name = preset.removeprefix("data/")
        assert cfg.out == preset and cfg.split == name.replace("tune-", "test-")  # a tuning split: a test one's scenes
    if preset.startswith(("train", "refit")):  # every dataset it reads is one the recipe's data stage writes
        made = {f"data/{p.stem}" for p in (path.parent / "data").glob("*.toml")}
        assert {cfg.data, *cfg.extra_data} <= made, cfg


def test_the_cli_works_outside_the_repository(tmp_path, monkeypatch, capsys):
    # The shipped checkpoints' defaults are relative to the repository; a subcommand that does not use them
    # must not fail on them (building the parser once checked the demo's defaults from the working directory).
    monkeypatch.chdir(tmp_path)
    assert main(["generate", "--split", "train", "--episodes", "1", "--workers", "1", "--out", "d"]) == 0
    assert (tmp_path / "d" / "ep_000000.h5").exists()
    assert main(["demo", "--out", "x"]) == 2
    assert "checkpoints/doom" in capsys.readouterr().err  # names what is missing


def test_a_bad_option_is_named_by_its_flag(tmp_path, capsys):
    assert main(["train", "--model", "doom", "--data", str(tmp_path), "--lr-schedule", "bogus",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "--lr-schedule: lr_schedule must be one of" in err and "'bogus'" in err
    assert not (tmp_path / "run").exists()  # refused before anything was written


def test_a_record_names_the_program_that_ran_with_its_arguments_quoted():
    from rdmemory.cli.provenance import provenance

    assert provenance(["eval", "planning", "--goal", "left(a, b)"], 1.0)["command"] == \
        "rdmemory eval planning --goal 'left(a, b)'"
    script = provenance(["--data", "data/x y"], 1.0, program="python benchmarks/box_probe.py")
    assert script["command"] == "python benchmarks/box_probe.py --data 'data/x y'"
    assert provenance([], 1.0)["command"] == "rdmemory"


def test_a_benchmark_writes_its_table_data_and_the_command_that_made_them(tmp_path, monkeypatch):
    import json
    import time

    from rdmemory.cli.provenance import write_benchmark

    monkeypatch.setattr("sys.argv", ["benchmarks/skill_reliability.py", "--trials", "3"])
    out = write_benchmark(tmp_path / "new" / "skills", "skills", "| a |", time.perf_counter() - 2.0,
                          data=[{"skill": "push", "status": float("nan")}], script="skill_reliability")
    assert (out / "skills.md").read_text() == "| a |\n"
    assert json.loads((out / "skills.json").read_text()) == [{"skill": "push", "status": None}]
    record = json.loads((out / "run.json").read_text())
    assert record["command"] == "python benchmarks/skill_reliability.py --trials 3"
    assert record["seconds"] >= 2.0
    write_benchmark(out, "more", "x\n", time.perf_counter())  # no data: no json; the script is named by the table
    assert not (out / "more.json").exists()
    assert json.loads((out / "run.json").read_text())["command"] == "python benchmarks/more.py --trials 3"
