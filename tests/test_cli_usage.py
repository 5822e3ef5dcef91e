"""How the command line is used: options in the right place, shipped files named, HIL
warnings that say what they count."""
from __future__ import annotations

import pytest

from cosim.cli import main

from fmu_helpers import assert_one_line_error


def test_an_option_before_the_command_is_refused_not_ignored(tmp_path, capsys):
    """``python -m cosim --out r run`` used to write to ./results: now one line and exit 2,
    before anything runs; --debug is taken before or after the command."""
    assert main(["--out", str(tmp_path / "r"), "run", "--scenario", "undisturbed"]) == 2
    line = assert_one_line_error(capsys, "--out", "run")
    assert "after the command" in line and not (tmp_path / "r").exists()
    # an option the command does not have is not suggested after it (build has no --fmu-dir)
    assert main(["--fmu-dir", str(tmp_path), "build"]) == 2
    line = assert_one_line_error(capsys, "--fmu-dir", "build")
    assert "'build' has no --fmu-dir" in line and "after the command" not in line
    for argv in (["--debug", "run", "--scenario", "nosuch"], ["run", "--scenario", "nosuch", "--debug"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback" in err and "unknown scenario 'nosuch'" in err.splitlines()[-1]


def test_shipped_files_are_listed_in_help_and_errors(capsys):
    """Every shipped scenario, study and tune file is named where a user looks for it; a
    tune file is not offered as a study, nor a study as a tune file."""
    from cosim.scenarios.scenario import shipped_scenarios
    from cosim.studies.file import shipped_names

    for argv, names in ((["run", "--help"], shipped_scenarios()),
                        (["study", "--help"], shipped_names("study")),
                        (["tune", "--help"], shipped_names("tune"))):
        with pytest.raises(SystemExit):
            main(argv)
        shown = " ".join(capsys.readouterr().out.split())
        assert all(name in shown for name in names), (argv, names)
    assert "realistic" in shipped_scenarios() and "tune_pid" in shipped_names("tune")
    assert main(["study", "tune_pid"]) == 2
    line = assert_one_line_error(capsys, "unknown study file 'tune_pid'")
    assert "noise_seeds" in line and "tune_" not in line.split(":", 2)[-1]
    assert main(["tune", "noise_seeds"]) == 2
    assert "tune_ipbsmc" in assert_one_line_error(capsys, "unknown tune file")


def test_hil_warnings_name_the_share_and_say_what_lost_means():
    from cosim.hil.report import WARN_SHARE, format_hil_report, hil_warnings

    report = {"steps": 1000, "step_s": 0.002, "lateness": None, "round_trip": None,
              "missed_deadlines": 70, "lost_packets": 5, "late_packets": 5}
    warnings = hil_warnings(report)
    assert len(warnings) == 1 and "70 of 1000 steps (7.0%)" in warnings[0]
    assert WARN_SHARE == 0.01 and hil_warnings({**report, "missed_deadlines": 10}) == []
    text = format_hil_report(report)
    assert "no reply within half a period" in text and "after their exchange had given up" in text


@pytest.mark.parametrize("argv, needle", [
    (["run", "--scenario", "undisturbed", "--bogus"], "unrecognized arguments: --bogus"),
    (["study", "noise_seeds", "--workers", "x"], "--workers: invalid int value: 'x'"),
    (["nosuchcommand"], "invalid choice: 'nosuchcommand'"),
    (["run"], "required: --scenario"),
])
def test_a_usage_error_is_one_line(capsys, argv, needle):
    """argparse's errors, like every other: one line and exit 2 (it printed the whole
    usage first, 4 to 14 lines); the line says where the usage is."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: python -m cosim") and needle in err[0]
    assert "--help" in err[0]
