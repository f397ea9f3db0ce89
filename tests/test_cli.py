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
    (["--workers", "0"], "error: --workers: 0 is outside the valid range [1, 256]"),
    (["--workers", "100000"], "error: --workers: 100000 is outside the valid range [1, 256]"),
    (["--scheduler", "local:\u00b2"], "error: --scheduler: expected tcp://HOST:PORT"),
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
    assert proc.stderr.strip() == f"vdinv ablation: error: {setup}: colour: unknown key; valid keys: bands, elevation_left_deg, " \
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


def _stops_with(monkeypatch, action):
    """``vdinv printers`` with its work replaced by ``action``."""
    import vdinv.cli as cli

    monkeypatch.setattr(cli, "_printers", lambda args: action())
    return main(["printers"])


def test_an_interrupt_that_a_renderer_wrapped_still_stops_with_130(monkeypatch, capsys):
    """Dr.Jit reraises a Ctrl-C inside a render as a RuntimeError whose cause is the interrupt."""
    def render():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as err:
            raise RuntimeError("dr.while_loop(): encountered an exception (see above).") from err

    assert _stops_with(monkeypatch, render) == 130
    assert capsys.readouterr().err.strip() == "vdinv printers: interrupted; rerun the same command"


def test_sigterm_stops_like_ctrl_c_with_143(monkeypatch, capsys):
    import os
    import signal
    import time

    def work():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the signal arrives first
        return 0

    before = signal.getsignal(signal.SIGTERM)
    assert _stops_with(monkeypatch, work) == 143
    assert capsys.readouterr().err.strip() == "vdinv printers: terminated; rerun the same command"
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("terminated", [False, True])
def test_an_interrupt_that_a_callback_from_c_swallowed_still_stops_the_command(monkeypatch, capsys, terminated):
    """numba compiles through llvmlite, whose callbacks from C print an exception raised in them
    and return: a Ctrl-C or SIGTERM that landed there was lost, and the command ran on to exit 0
    (or failed on the half-compiled kernel). The signal is sent again, and stops the command."""
    import ctypes
    import signal
    import time

    import vdinv.cli as cli

    def raiser():
        raise cli.Terminated() if terminated else KeyboardInterrupt()

    callback = ctypes.CFUNCTYPE(None)(raiser)
    finished = []

    def work():
        callback()  # ctypes reports the interrupt to sys.unraisablehook and returns
        time.sleep(5)
        finished.append(True)
        return 0

    before = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's own Ctrl-C handler
    hook = sys.unraisablehook
    try:
        assert _stops_with(monkeypatch, work) == (143 if terminated else 130)
    finally:
        signal.signal(signal.SIGINT, before)
        sys.unraisablehook = hook  # (a stopped command leaves the process a silent one)
    assert not finished
    err = capsys.readouterr().err
    assert err.strip() == f"vdinv printers: {'terminated' if terminated else 'interrupted'}; rerun the same command"


def test_an_interrupt_lost_as_a_command_ends_is_not_sent_to_its_caller(monkeypatch, capsys):
    """A command that returns before the lost interrupt is sent again (``main`` called from a
    script or a test) leaves its caller alone."""
    import ctypes
    import signal
    import time

    import vdinv.cli as cli

    def raiser():
        raise KeyboardInterrupt()

    callback = ctypes.CFUNCTYPE(None)(raiser)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert _stops_with(monkeypatch, lambda: callback() or 0) == 0
        try:
            time.sleep(4 * cli.REDELIVER_S)
        except KeyboardInterrupt:
            pytest.fail("the command's lost interrupt reached its caller")
    finally:
        signal.signal(signal.SIGINT, before)


def test_commands_with_a_scene_take_its_printer_unless_told(tmp_path):
    """A gamut-mode scene's colours are designed in its printer's palette: run, check and finetune
    take that printer by default; --printer still chooses."""
    from dataclasses import replace

    from vdinv.cli import _printer_of, parser
    from vdinv.scenes import load_scene

    scene = load_scene("scenes/figure1-rgb.toml")
    gamut = replace(scene, design=replace(scene.design, printer="fdm-4color"))
    for command in (["run", "s.toml"], ["check", "d", "s.toml", "--out", "o"], ["finetune", "d", "s.toml", "--out", "o"]):
        args = parser().parse_args(command)
        assert (_printer_of(args, gamut).name, _printer_of(args, scene).name) == ("fdm-4color", "polyjet-j850")
        assert _printer_of(parser().parse_args([*command, "--printer", "ideal"]), gamut).name == "ideal"


def test_a_file_where_a_folder_belongs_and_a_step_count_past_the_cap_are_one_line(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text("name = 'x'\n")
    for args, message in ((["design", "scenes/figure1-rgb.toml", "--out", str(tmp_path / "o"), "--steps", "1000000000"],
                           "vdinv design: error: --steps: 1000000000 is outside the valid range [1, 1000000]"),
                          (["report", str(scene)], f"vdinv report: error: {scene}: a file, not a run folder"),
                          (["suite", str(scene), "--out", str(tmp_path / "o")],
                           f"vdinv suite: error: {scene}: a file, not a folder of scenes")):
        assert main(args) == 2
        assert capsys.readouterr().err.strip() == message
