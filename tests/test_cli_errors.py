"""The command line's user errors: one ``rise-cbf CMD: error: ...`` line and an exit code
(2 bad input, 1 a failed run), no traceback; negative numbers read as values; a help text,
with its default, on every option; ``train-model`` never writes the shipped model by default."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

import pytest

import rise_cbf.harness.cli as cli
import rise_cbf.harness.commands.build as build_command
import rise_cbf.harness.commands.paper as paper_command
import rise_cbf.harness.commands.ssp as ssp_command
import rise_cbf.harness.training.secondary_model as secondary_model
from rise_cbf.harness.cli import main, make_parser
from rise_cbf.harness.commands.user_errors import user_error
from rise_cbf.rise_cbf_filter.secondary_model import DEFAULT_WEIGHTS_PATH

ROBOT = Path(__file__).resolve().parents[1] / "scenarios" / "descriptions" / "robot.py"
#: A short training for main(): a few seconds, not the minutes of the defaults.
SHORT = ["--epochs", "3", "--samples", "50"]


def _one_error_line(capsys) -> str:
    """The only line on stderr (failing when there is a traceback or more)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# --------------------------------------------------------------------------- help texts
def _options_lacking_help(parser: argparse.ArgumentParser) -> list[str]:
    """Options without a help text, or with a default their help does not state."""
    lacking = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = "/".join(action.option_strings) or action.dest
        if not (action.help or "").strip():
            lacking.append(f"{name}: no help")
        elif action.default not in (None, False, [], argparse.SUPPRESS) and "default" not in action.help.lower():
            lacking.append(f"{name}: default {action.default!r} not stated")
    return lacking


def _subcommands():
    sub = next(a for a in make_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_subcommand_is_checked():
    assert set(_subcommands()) == {"build", "paper", "run", "matrix", "ssp", "cross-check", "sweep", "train-model"}


@pytest.mark.parametrize("command", ["build", "paper", "run", "matrix", "ssp", "cross-check", "sweep"])
def test_every_option_has_a_help_text_stating_its_default(command):
    assert _options_lacking_help(_subcommands()[command]) == []


def test_every_train_model_option_has_a_help_text_stating_its_default():
    assert _options_lacking_help(secondary_model.make_parser()) == []


def test_negative_control_the_help_check_finds_what_lacks():
    parser = argparse.ArgumentParser()
    parser.add_argument("--modes", default="rise,robust")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--tool", default="fmpy", help="the engine")
    parser.add_argument("--out", default="x", help="folder (default: ./x)")
    assert _options_lacking_help(parser) == ["--modes: no help", "--no-progress: no help",
                                             "--tool: default 'fmpy' not stated"]


def test_matrix_help_names_modes_and_variants(capsys):
    with pytest.raises(SystemExit) as info:
        main(["matrix", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "comma-separated controller modes: rise, robust, model (default: all three)" in " ".join(out.split())
    assert "fmi2-cs, fmi3-cs, fmi3-me" in out


# ----------------------------------------------------------------------- negative numbers
@pytest.mark.parametrize("argv, message", [
    (["paper", "--step", "-1e-4"], "argument --step: got -0.0001, expected > 0"),
    (["paper", "--stop-time", "-5E1"], "argument --stop-time: got -50.0, expected > 0"),
    (["paper", "--tracker-gain", "-1."], "argument --tracker-gain: got -1.0, expected > 0"),
    (["paper", "--csv-interval", "-.5e-2"], "argument --csv-interval: got -0.005, expected > 0"),
    (["run", "robot", "--step", "-2e-3"], "argument --step: got -0.002, expected > 0"),
    (["matrix", "--paper-stop-time", "-inf"], "argument --paper-stop-time: got -inf, expected a finite number > 0"),
    (["ssp", "x.ssp", "--tolerance", "-1e-2"], "argument --tolerance: got -0.01, expected > 0"),
    (["paper", "--sensor-noise", "-1e-3"], "argument --sensor-noise: got '-1e-3', expected a finite number >= 0"),
    (["paper", "--step", "-1"], "argument --step: got -1.0, expected > 0"),
])
def test_negative_numbers_are_read_as_values_and_refused(capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == f"rise-cbf {argv[0]}: error: {message}"
    assert "expected one argument" not in err


def test_positive_numbers_and_the_equals_form_still_parse():
    assert make_parser().parse_args(["paper", "--step", "1e-4"]).step == 1e-4
    assert make_parser().parse_args(["run", "robot", "--stop-time", "2E-1"]).stop_time == 0.2
    with pytest.raises(SystemExit):
        make_parser().parse_args(["paper", "--step=-1e-4"])


def test_negative_control_plain_argparse_misreads_an_exponent(capsys):
    parser = argparse.ArgumentParser(prog="plain")
    parser.add_argument("--step", type=float)
    with pytest.raises(SystemExit):
        parser.parse_args(["--step", "-1e-4"])
    assert "argument --step: expected one argument" in capsys.readouterr().err
    assert cli.NEGATIVE_NUMBER.match("-1e-4") and not cli.NEGATIVE_NUMBER.match("-x") \
        and not cli.NEGATIVE_NUMBER.match("--step")


def test_train_model_reads_negative_numbers_with_the_same_pattern(capsys):
    assert secondary_model._NEGATIVE_NUMBER.pattern == cli.NEGATIVE_NUMBER.pattern
    assert secondary_model._NEGATIVE_NUMBER.flags == cli.NEGATIVE_NUMBER.flags
    with pytest.raises(SystemExit) as info:      # --noise-mean read both numbers, then --epochs 0 is refused
        main(["train-model", "--noise-mean", "-5e-1", "-2.5E-1", "--epochs", "0"])
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == \
        "rise-cbf train-model: error: epochs: got 0, expected >= 1"
    args = secondary_model.make_parser().parse_args(["--noise-mean", "-5e-1", "-2.5E-1"])
    assert args.noise_mean == [-0.5, -0.25]


# ------------------------------------------------------------------ description failures
@pytest.fixture
def bad_description(tmp_path):
    path = tmp_path / "bad.py"
    path.write_text("def describe(resources):\n    return {}['x']\n")
    return path


@pytest.fixture
def not_an_fmu(tmp_path):
    path = tmp_path / "P.fmu"
    path.write_text("not a zip\n")
    return path


def test_build_of_a_description_raising_keyerror(tmp_path, capsys, bad_description):
    assert main(["build", "--system", str(bad_description), "--out", str(tmp_path / "o")]) == 2
    assert _one_error_line(capsys) == (f"rise-cbf build: error: the system description {bad_description} failed: "
                                       "KeyError: 'x' (line 2, in describe)")


def test_run_of_a_description_raising_keyerror(tmp_path, capsys, bad_description, not_an_fmu):
    assert main(["run", "--system", str(bad_description), "--plant", str(not_an_fmu), "--out",
                 str(tmp_path / "o"), "--no-progress"]) == 2
    assert _one_error_line(capsys) == (f"rise-cbf run: error: the system description {bad_description} failed: "
                                       "KeyError: 'x' (line 2, in describe)")


def test_a_valueerror_of_the_description_is_named_with_its_file(tmp_path, capsys, not_an_fmu):
    path = tmp_path / "val.py"
    path.write_text("def describe(resources):\n    x = 1\n    raise ValueError('gain too large')\n")
    for command in (["run", "--plant", str(not_an_fmu)], ["matrix", "--plant", str(not_an_fmu)], ["build"]):
        assert main(command + ["--system", str(path), "--out", str(tmp_path / "o")]) == 2
        assert _one_error_line(capsys) == (f"rise-cbf {command[0]}: error: the system description {path} failed: "
                                           "ValueError: gain too large (line 3, in describe)")


def test_a_description_that_does_not_compile(tmp_path, capsys):
    path = tmp_path / "syntax.py"
    path.write_text("def describe(resources)\n    return 1\n")
    assert main(["build", "--system", str(path), "--out", str(tmp_path / "o")]) == 2
    line = _one_error_line(capsys)
    assert line.startswith(f"rise-cbf build: error: the system description {path} does not compile: ")
    assert line.endswith("(line 1)")


def test_negative_control_a_bug_of_ours_keeps_its_traceback(monkeypatch, tmp_path):
    def broken(args):
        return {}["x"]                           # a KeyError in the harness, not in a description

    monkeypatch.setattr(build_command, "main", broken)
    with pytest.raises(KeyError):
        main(["build", "--out", str(tmp_path)])
    assert user_error(KeyError("x")) is None and user_error(ValueError("x")) is None


def test_a_project_error_raised_anywhere_is_one_line(monkeypatch, tmp_path, capsys):
    from rise_cbf.harness.runs.loop_settings import SettingError

    def refuses(args):
        raise SettingError("--set beta: got 'x', expected a number")

    monkeypatch.setattr(paper_command, "main", refuses)
    assert main(["paper", "--out", str(tmp_path)]) == 2
    assert _one_error_line(capsys) == "rise-cbf paper: error: --set beta: got 'x', expected a number"


def test_a_file_the_run_cannot_write_fails_the_run_in_one_line(monkeypatch, tmp_path, capsys):
    def denied(args):
        raise PermissionError(13, "Permission denied", "/results/summary.json")

    monkeypatch.setattr(ssp_command, "main", denied)
    assert main(["ssp", "x.ssp", "--out", str(tmp_path)]) == 1
    assert _one_error_line(capsys) == "rise-cbf ssp: error: /results/summary.json: Permission denied"


# ------------------------------------------------------------------------- files and folders
@pytest.mark.parametrize("command", [["build", "--paper-only"], ["paper"], ["run", "robot"],
                                     ["matrix", "--scenarios", "robot"], ["ssp", "x.ssp"],
                                     ["cross-check", "--scenarios", "robot"], ["sweep"]])
def test_out_under_a_file(tmp_path, capsys, command):
    afile = tmp_path / "somefile.txt"
    afile.write_text("x\n")
    out = afile / "sub"
    assert main(command + ["--out", str(out)]) == 2
    assert _one_error_line(capsys) == (f"rise-cbf {command[0]}: error: --out {out}: {afile} is a file, expected a "
                                       "folder (the output folder cannot be created under a file)")
    assert afile.read_text() == "x\n"


def test_out_that_is_a_file(tmp_path, capsys):
    afile = tmp_path / "somefile.txt"
    afile.write_text("x\n")
    assert main(["run", "robot", "--out", str(afile)]) == 2
    assert _one_error_line(capsys) == f"rise-cbf run: error: --out {afile}: got a file, expected a folder (new or " \
                                      "existing)"


@pytest.mark.parametrize("make_argv, code, message", [
    (lambda t: ["run", "--system", str(t / "nonexistent.py"), "--plant", str(t / "P.fmu")], 2,
     lambda t: f"rise-cbf run: --system {t / 'nonexistent.py'}: no such file"),
    (lambda t: ["run", "--system", str(ROBOT), "--plant", str(t / "P.fmu")], 2,
     lambda t: f"rise-cbf run: --plant {t / 'P.fmu'}: not a readable FMU: File is not a zip file"),
    (lambda t: ["run", "--system", str(ROBOT), "--plant", str(t)], 2,
     lambda t: f"rise-cbf run: error: --plant {t}: got a folder, expected a file"),
    (lambda t: ["run", "nosuch"], 2,
     lambda t: "rise-cbf run: scenario: got 'nosuch', expected one of paper, acc, robot, timevarying, linear, "
               "pendulum, swarm (or --system DESC.py --plant PLANT.fmu for your own)"),
    (lambda t: ["build", "--system", str(t / "P.fmu")], 2,
     lambda t: f"rise-cbf build: error: --system {t / 'P.fmu'}: got a .fmu file, expected a Python system "
               "description (.py) defining describe(resources)"),
    (lambda t: ["ssp", str(t / "P.fmu")], 2,
     lambda t: f"rise-cbf ssp: {t / 'P.fmu'}: not an SSP archive (not a zip file)"),
])
def test_other_user_errors_are_one_line(tmp_path, capsys, not_an_fmu, make_argv, code, message):
    assert main(make_argv(tmp_path) + ["--out", str(tmp_path / "o")]) == code
    assert _one_error_line(capsys) == message(tmp_path)


# ------------------------------------------------------------------------------ train-model
def test_train_model_usage_names_the_command(capsys):
    with pytest.raises(SystemExit) as info:
        main(["train-model", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: rise-cbf train-model ")
    flat = " ".join(out.split())
    assert "(default: ./secondary_model.npz in the current folder)" in flat
    assert "--overwrite-shipped is given" in flat
    # argparse wraps the long path anywhere: compared without white space
    assert "".join(f"({DEFAULT_WEIGHTS_PATH}) is refused unless".split()) in "".join(out.split())


def _snapshot(path: Path):
    return path.read_bytes(), path.stat().st_mtime_ns


@pytest.mark.parametrize("name", [lambda p: p, lambda p: p.parent / ".." / p.parent.name / p.name])
def test_train_model_refuses_the_shipped_model_before_training(capsys, name):
    shipped = Path(DEFAULT_WEIGHTS_PATH)
    before = _snapshot(shipped)
    with pytest.raises(SystemExit) as info:
        main(["train-model", "--out", str(name(shipped))] + SHORT)
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"rise-cbf train-model: error: --out {name(shipped)}: got the model shipped with the package ({shipped}), "
        "expected another file; pass --overwrite-shipped to replace it")
    assert _snapshot(shipped) == before


def test_train_model_out_under_a_file_is_refused_before_training(tmp_path, capsys):
    afile = tmp_path / "somefile.txt"
    afile.write_text("x\n")
    with pytest.raises(SystemExit) as info:
        main(["train-model", "--out", str(afile / "m.npz")] + SHORT)
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == \
        f"rise-cbf train-model: error: --out {afile / 'm.npz'}: {afile} is a file, expected a folder"


def test_train_model_default_writes_the_current_folder_not_the_shipped_model(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torch")
    from rise_cbf.rise_cbf_filter.secondary_model import MlpModel

    shipped = Path(DEFAULT_WEIGHTS_PATH)
    before = _snapshot(shipped)
    monkeypatch.chdir(tmp_path)
    try:
        assert main(["train-model"] + SHORT) == 0
        after = _snapshot(shipped)
    finally:  # a regression must not leave the shipped model retrained
        if shipped.read_bytes() != before[0]:
            shipped.write_bytes(before[0])
            os.utime(shipped, ns=(before[1], before[1]))
    assert after == before
    assert MlpModel.load(tmp_path / "secondary_model.npz").metadata["setting_epochs"] == 3
    assert "wrote secondary_model.npz" in capsys.readouterr().out


def test_negative_control_overwrite_shipped_does_write_it(tmp_path, monkeypatch, capsys):
    """With the shipped path pointed at a copy: refused without the flag, replaced with it;
    the snapshot comparison of the test above sees a replaced file."""
    pytest.importorskip("torch")
    copy = tmp_path / "shipped.npz"
    copy.write_bytes(Path(DEFAULT_WEIGHTS_PATH).read_bytes())
    os.utime(copy, ns=(1, 1))
    monkeypatch.setattr(secondary_model, "DEFAULT_WEIGHTS_PATH", copy)
    before = _snapshot(copy)
    with pytest.raises(SystemExit):
        main(["train-model", "--out", str(copy)] + SHORT)
    assert _snapshot(copy) == before
    assert main(["train-model", "--out", str(copy), "--overwrite-shipped"] + SHORT) == 0
    assert _snapshot(copy) != before
