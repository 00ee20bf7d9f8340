"""The console script end to end on a tiny horizon: files, keys, exit codes, bad input."""
import json

import pytest

from rise_cbf.harness.cli import main

REQUIRED_KEYS = {"case", "mode", "secondary_model", "beta", "step", "stop_time", "max_barrier", "t_max_barrier",
                 "safe", "dtilde0", "final_dtilde", "dtilde_floor", "worst_envelope_ratio", "settle_time", "c1",
                 "c2", "beta_required", "gain_condition_met", "qp_failures", "qp_max_residual", "steps", "wall_s"}


def test_paper_writes_summary_csv_and_plots(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["paper", "--out", str(out), "--stop-time", "0.2", "--step", "1e-3", "--cases", "rise,robust",
                 "--no-progress", "--workers", "2"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [s["case"] for s in summary] == ["rise", "robust"]
    for s in summary:
        assert REQUIRED_KEYS <= set(s), REQUIRED_KEYS - set(s)
        assert s["steps"] == 200 and s["step"] == 1e-3 and s["stop_time"] == 0.2
        assert s["safe"] is True and s["qp_failures"] == 0
        assert (out / f"{s['case']}.csv").stat().st_size > 0
        for png in s["plots"]:
            assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert summary[1]["gain_condition_met"] is None          # robust: no observer
    printed = capsys.readouterr().out
    assert "max B" in printed and "robust" in printed
    header = (out / "rise.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.x[1]" in header and "d_tilde_norm" in header


def test_build_writes_the_paper_fmus(tmp_path):
    assert main(["build", "--out", str(tmp_path), "--paper-only"]) == 0
    assert sorted(p.name for p in tmp_path.glob("*.fmu")) == ["PaperPlant.fmu", "RiseCbfController.fmu",
                                                               "SpiralTracker.fmu"]


def test_build_writes_every_fmu(tmp_path, capsys):
    from rise_cbf.scenarios.library import SCENARIOS

    assert main(["build", "--out", str(tmp_path)]) == 0
    library = sorted(p.name for p in (tmp_path / "library").glob("*.fmu"))
    # per scenario: controller and plant in FMI 2 and FMI 3 (+ the paper's tracker)
    assert len(library) == 4 * len(SCENARIOS) + 1
    assert "AccController_fmi3.fmu" in library and "AccPlantFmi3.fmu" in library


@pytest.mark.parametrize("argv, message", [
    (["paper", "--cases", "dnn,rise"], "case: got 'dnn', expected one of"),
    (["paper", "--stop-time", "0.00015", "--step", "1e-4"], "must be a multiple"),
])
def test_paper_bad_arguments(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_step_must_be_positive(capsys):
    with pytest.raises(SystemExit) as info:
        main(["paper", "--step", "-1"])
    assert info.value.code == 2
    assert "rise-cbf paper: error: argument --step: got -1.0, expected > 0" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["-1e-4", "-1E-4", "-.1e-3"])
def test_step_in_exponent_notation_is_parsed_and_refused(capsys, text):
    with pytest.raises(SystemExit) as info:
        main(["paper", "--step", text])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == "rise-cbf paper: error: argument --step: got -0.0001, expected > 0"
    assert "expected one argument" not in err
