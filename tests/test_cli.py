"""The command line: help, and one clear line with exit code 2 on bad input."""

import subprocess
import sys

import pytest

from vdinv.cli import main


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "ablation" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--setup", "missing.toml"], "error: missing.toml: file not found"),
    (["--workers", "0"], "error: --workers: 0 is outside the valid range [1, inf]"),
])
def test_bad_input_gives_one_line_and_exit_code_2(tmp_path, capsys, args, message):
    assert main(["ablation", "--quick", "--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("args, message", [
    (["predict", "d.npz", "s.toml", "--out", "x", "--step", "foo"],
     "vdinv predict: error: argument --step: invalid choice: 'foo' (choose from 'hard', 'logistic', 'box')"),
    (["check", "d.npz", "s.toml", "--out", "x", "--tier", "foo"], "vdinv check: error: argument --tier: invalid choice"),
    (["design", "s.toml"], "vdinv design: error: the following arguments are required: --out"),
    (["bogus"], "vdinv: error: argument COMMAND: invalid choice: 'bogus'"),
])
def test_usage_errors_are_one_line_with_exit_code_2(capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.strip().endswith("--help)") and len(err.strip().splitlines()) == 1


def test_bad_setup_file_through_the_console_script(tmp_path):
    setup = tmp_path / "setup.toml"
    setup.write_text("strips = 128\ncolour = 'red'\n")
    proc = subprocess.run([sys.executable, "-m", "vdinv.cli", "ablation", "--setup", str(setup), "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "vdinv ablation: error: colour: unknown key; valid keys: bands, elevation_left_deg, " \
        "elevation_right_deg, max_height_mm, optimizer, rays, seed, stripe_colors, strips, target_seed, total_width_mm"
    assert "Traceback" not in proc.stderr


def test_design_arguments_take_a_file_a_design_folder_or_a_run_folder(tmp_path):
    from vdinv.cli import _design_path

    run, design = tmp_path / "run", tmp_path / "design_out"
    (run / "design").mkdir(parents=True)
    design.mkdir()
    (run / "design" / "design.npz").touch()
    (design / "design.npz").touch()
    assert _design_path(str(run)) == run / "design" / "design.npz"
    assert _design_path(str(design)) == design / "design.npz"
    assert _design_path(str(tmp_path / "x.npz")) == tmp_path / "x.npz"
    assert _design_path(str(tmp_path)) == tmp_path / "design.npz"  # neither: the loader names the missing file
