"""Printability checks and the printability command."""

import numpy as np
import pytest

from vdinv.cli import main
from vdinv.designs import Design, save
from vdinv.errors import InputError
from vdinv.printability import HEIGHT_RESOLUTION_MM, check, printed_heights, snap_heights
from vdinv.printers import load_printer


def design(n=8, pitch=0.5, top=3.0, rows=None):
    rng = np.random.default_rng(0)
    shape = (rows or n, n)
    return Design(rng.uniform(0, top, shape), rng.uniform(0, 1, shape + (3,)), pitch)


def test_snapping_to_layers():
    np.testing.assert_allclose(snap_heights(np.array([0.0, 0.013, 0.021, 1.0]), 0.014), [0.0, 0.014, 0.028, 0.994])
    # without layers: on a 0.1 micron grid, so that bars 1e-9 mm apart are one height (no wall of zero area)
    assert HEIGHT_RESOLUTION_MM == 1e-4
    np.testing.assert_allclose(snap_heights(np.array([0.12345678, 3.0 + 1e-9, 3.0]), 0.0), [0.1235, 3.0, 3.0],
                               rtol=0, atol=1e-12)
    fine = Design(np.array([[0.12345678, 1.0]]), np.full((1, 2, 3), 0.5), 0.5)
    (layers,) = [f for f in check(fine, load_printer("ideal")) if f.check == "layers"]
    assert layers.message == "heights snap to 0.1 micron steps (no layers), moving by up to 0.0000 mm"


def test_snapped_bars_stay_within_the_printer_height_and_the_volume_counts_them_snapped():
    """10.1 mm bars on 0.3 mm layers round to 10.2 mm, above a 10.1 mm maximum: they print at 9.9."""
    from dataclasses import replace

    from vdinv.exports import printable_mesh

    printer = replace(load_printer("polyjet-j850"), layer_height_mm=0.3, max_height_mm=10.1,
                      build_volume_mm=(490.0, 390.0, 11.1), base_thickness_mm=0.9)
    tall = Design(np.full((4, 4), 10.1), np.full((4, 4, 3), 0.5), 0.5)
    assert not any(f.fatal for f in check(tall, printer))
    mesh = printable_mesh(tall, printer)
    assert np.ptp(mesh.vertices[:, 2]) == pytest.approx(9.9 + 0.9)
    np.testing.assert_allclose(snap_heights(np.array([10.1, 10.2, 9.0]), 0.3, 10.1), [9.9, 10.2, 9.0])
    with pytest.raises(InputError, match=r"max_height_mm: 10.1 mm is outside the valid range \[0.3, 9.6\] mm"):
        replace(printer, build_volume_mm=(490.0, 390.0, 10.5))  # 10.1 mm of bars on the 0.9 mm plate: too tall
    barely = replace(printer, build_volume_mm=(1.996, 390.0, 11.1))  # 4 microns short: the message shows them
    assert check(tall, barely)[1].message == "2.000 x 2.000 x 10.800 mm in 1.996 x 390 x 11.1 mm: does not fit"
    # a lower limit of the caller's (fine-tuning keeps the scene's) holds too: 2 mm bars round to 2.1, print at 1.8
    np.testing.assert_allclose(printed_heights(np.array([2.0, 1.0]), printer, max_mm=2.0), [1.8, 0.9])


def test_a_fitting_design_is_printable_and_the_findings_are_complete():
    findings = check(design(), load_printer("polyjet-j850"))
    assert [f.check for f in findings] == ["height", "build volume", "feature size", "addressability", "layers",
                                           "gamut"]
    assert not any(f.fatal for f in findings)
    quick = check(design(), load_printer("polyjet-j850"), gamut=False)  # what the export asks: no gamut search
    assert [f.check for f in quick] == [f.check for f in findings][:-1]


@pytest.mark.parametrize("d, printer, failing", [
    (design(n=1200, rows=1), "fdm-4color", ["build volume"]),
    (design(pitch=0.2), "fdm-4color", ["feature size"]),
    (design(top=300.0), "polyjet-j850", ["height", "build volume"]),  # the height names the cause
])
def test_unprintable_designs(d, printer, failing):
    assert [f.check for f in check(d, load_printer(printer)) if f.fatal] == failing


def test_printability_command_exit_codes(tmp_path, capsys):
    good, bad = tmp_path / "good.npz", tmp_path / "bad.npz"
    save(design(), good)
    save(design(pitch=0.2), bad)
    assert main(["printability", str(good), "--printer", "polyjet-j850"]) == 0
    assert "printable on polyjet-j850" in capsys.readouterr().out
    assert main(["printability", str(bad), "--printer", "fdm-4color"]) == 1
    assert "PROBLEM  feature size" in capsys.readouterr().out
    # printable, but visibly off the design: 0.5 mm bars on a 0.4 mm extrusion grid, colours out of gamut
    assert main(["printability", str(good), "--printer", "fdm-4color"]) == 0
    out = capsys.readouterr().out
    assert "   warn  addressability  a bar is 1.25 printer pixels wide; edges move by up to 0.2000 mm, 40% of a bar" in out
    assert "   warn  gamut" in out and "printable on fdm-4color" in out
    assert "     ok  gamut" in main_output(good, "polyjet-j850", capsys)  # inside the nominal PolyJet gamut
    assert main(["printability", str(good), "--printer", "nope"]) == 2
    assert "unknown printer 'nope'" in capsys.readouterr().err


def main_output(path, printer, capsys):
    assert main(["printability", str(path), "--printer", printer]) == 0
    return capsys.readouterr().out


def test_a_design_that_fills_the_tray_exactly_fits():
    """875 bars of 0.56 mm are 490 mm, the PolyJet tray's length, though their product in floating
    point is 490 + 6e-14; the widest frame is then 0, and one micron more does not fit."""
    exact = Design(np.zeros((1, 875)), np.full((1, 875, 3), 0.5), 0.56)
    printer = load_printer("polyjet-j850")
    assert check(exact, printer, gamut=False)[1].message == \
        "490.000 x 0.560 x 1.008 mm in 490 x 390 x 200 mm: fits"
    from vdinv.printability import widest_border_mm

    assert widest_border_mm(exact, printer) == 0.0
    over = Design(np.zeros((1, 875)), np.full((1, 875, 3), 0.5), 0.56 + 2e-6)
    assert check(over, printer, gamut=False)[1].fatal and widest_border_mm(over, printer) < 0


def test_layer_snapping_warns_where_heights_move_visibly_or_bars_vanish(tmp_path, capsys):
    """On 0.2 mm layers heights move by up to 0.1 mm, 20% of a 0.5 mm bar (a warning); a 0.09 mm bar
    snaps to 0 and is gone. On 14 micron layers neither happens."""
    heights = np.array([[0.1, 0.29, 0.31, 0.09], [1.0, 2.0, 3.0, 0.3]])
    d = Design(heights, np.full((2, 4, 3), 0.5), 0.5)
    layers = {p: next(f for f in check(d, load_printer(p), gamut=False) if f.check == "layers")
              for p in ("fdm-4color", "polyjet-j850")}
    assert layers["fdm-4color"].warn and layers["fdm-4color"].message == (
        "heights snap to 0.2 mm layers, moving by up to 0.1000 mm, 20% of a bar; 2 bars lower than half a layer vanish")
    assert not layers["polyjet-j850"].warn and "vanish" not in layers["polyjet-j850"].message
    path = tmp_path / "d.npz"
    save(d, path)
    assert main(["printability", str(path), "--printer", "fdm-4color"]) == 0
    assert "   warn  layers" in capsys.readouterr().out


def test_the_printability_command_checks_a_frame(tmp_path, capsys):
    """``--border-mm`` as export takes it: a frame that does not fit the tray is unprintable, a
    negative one is bad input naming the flag."""
    path = tmp_path / "d.npz"
    save(design(), path)
    assert main(["printability", str(path), "--printer", "polyjet-j850", "--border-mm", "2"]) == 0
    assert "8.000 x 8.000 x" in capsys.readouterr().out
    assert main(["printability", str(path), "--printer", "polyjet-j850", "--border-mm", "200"]) == 1
    assert "does not fit; a frame fits up to 193.00 mm wide" in capsys.readouterr().out
    assert main(["printability", str(path), "--printer", "polyjet-j850", "--border-mm", "-1"]) == 2
    assert "--border-mm" in capsys.readouterr().err
    for command in (["printability", str(path)], ["export", str(path), "--format", "ply", "--out", str(tmp_path / "e")]):
        # not a frame's size printed with 300 digits
        assert main(command + ["--printer", "polyjet-j850", "--border-mm", "1e300"]) == 2
        assert capsys.readouterr().err.strip().endswith("--border-mm: 1e+300 is outside the valid range [0, 10000]")
