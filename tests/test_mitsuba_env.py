"""Finding a libLLVM for Dr.Jit, the variant, the doctor, and lazy imports."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vdinv.mitsuba_env as env

ROOT = Path(__file__).resolve().parents[1]


def fake_library(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"")
    return str(path)


def test_an_explicit_path_is_respected(tmp_path, monkeypatch):
    path = fake_library(tmp_path, "libLLVM-19.so")
    monkeypatch.setenv(env.ENV, path)
    choice = env.find_libllvm()
    assert (choice.path, choice.source, choice.version) == (path, "$DRJIT_LIBLLVM_PATH", 19)


@pytest.mark.parametrize("name, reason", [("libLLVM-15.so", "LLVM 15 < 16 crashes Dr.Jit"), (None, "no such file")])
def test_a_bad_explicit_path_is_passed_over(tmp_path, monkeypatch, name, reason):
    path = fake_library(tmp_path, name) if name else str(tmp_path / "missing.so")
    monkeypatch.setenv(env.ENV, path)
    monkeypatch.setattr(env, "_wheel_candidates", lambda: [fake_library(tmp_path, "libLLVM.so.23.1")])
    choice = env.find_libllvm()
    assert choice.source == "karellen-llvm-core wheel" and choice.version == 23
    assert any(reason in r for r in choice.rejected)


def test_nothing_found_says_what_to_install(monkeypatch):
    monkeypatch.delenv(env.ENV, raising=False)
    monkeypatch.setattr(env, "_wheel_candidates", lambda: [])
    monkeypatch.setattr(env, "DEBIAN_GLOBS", ())
    assert env.find_libllvm().path is None
    with pytest.raises(env.MitsubaUnavailable, match="karellen-llvm-core.*libllvm19"):
        env.mitsuba.__wrapped__()


def test_the_wheel_installed_with_vdinv_is_found(monkeypatch):
    monkeypatch.delenv(env.ENV, raising=False)
    choice = env.find_libllvm()
    assert choice.path is not None and choice.version >= env.MIN_LLVM


def test_doctor_renders():
    ok, lines = env.doctor()
    assert ok, lines
    assert any("variant" in line and "_ad_rgb" in line for line in lines)


def test_mitsuba_is_imported_lazily():
    code = ("import sys, vdinv.cli, vdinv.design_stage, vdinv.predict_stage, vdinv.heightfield, vdinv.ablation, "
            "vdinv.check_stage, vdinv.mitsuba_scene, vdinv.mitsuba_render, vdinv.materials; "
            "print('mitsuba' in sys.modules or 'drjit' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"


def test_a_script_that_imports_drjit_after_vdinv_gets_the_chosen_libllvm():
    """Dr.Jit reads DRJIT_LIBLLVM_PATH at its import; ``import vdinv`` sets it first. Without that,
    Dr.Jit falls back to the system's libLLVM 14 or 15, which abort on some kernels."""
    import os

    code = ("import vdinv, drjit as dr, os; dr.has_backend(dr.JitBackend.LLVM); "
            "maps = open('/proc/self/maps').read(); path = os.environ['DRJIT_LIBLLVM_PATH']; "
            "print(path in maps, os.path.realpath(path) in maps)")
    clean = {k: v for k, v in os.environ.items() if k != env.ENV}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=clean)
    assert "True" in out.stdout.split(), (out.stdout, out.stderr)


@pytest.mark.parametrize("given, rejected", [(None, ""), ("/nowhere/libLLVM-19.so", "/nowhere/libLLVM-19.so: no such file")])
def test_the_path_vdinv_sets_is_not_taken_for_the_users(given, rejected):
    """``import vdinv`` fills DRJIT_LIBLLVM_PATH; the doctor (and a child process, which inherits
    the variable) still reports where the library came from and what the user had set."""
    import os

    report = ("import os, vdinv, vdinv.mitsuba_env as e; c = e.find_libllvm(); "
              "print(c.source, '|', '; '.join(c.rejected), '|', os.environ[e.ENV] == c.path)")
    code = (f"import os, subprocess, sys; {report}; sys.stdout.flush(); "
            f"subprocess.run([sys.executable, '-c', {report!r}])")
    clean = {k: v for k, v in os.environ.items() if k not in (env.ENV, env.CHOSEN, env.GIVEN)}
    if given:
        clean[env.ENV] = given
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=clean)
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 2, (out.stdout, out.stderr)
    for line in lines:  # the process itself, then its child
        source, passed_over, used = (part.strip() for part in line.split("|"))
        assert source == "karellen-llvm-core wheel" and used == "True", line
        assert rejected in passed_over, line


def test_scene_building_sets_up_mitsuba_itself():
    """``mitsuba_scene.scene_dict`` is usable on its own, without a call to ``mitsuba()`` first."""
    code = ("import numpy as np; from vdinv.designs import Design; from vdinv.mitsuba_scene import scene_dict; "
            "from vdinv.printers import load_printer; from vdinv.scenes import load_scene; "
            "d = Design(np.ones((64, 64)), np.full((64, 64, 3), 0.5), 0.5); "
            "print(sorted(scene_dict(d, load_scene('scenes/figure1-rgb.toml'), load_printer('ideal'), 'albedo', spp=4)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert "'view_2'" in out.stdout, out.stderr


def test_a_missing_mitsuba_package_is_an_input_error_of_the_cli(tmp_path):
    """Where ``import mitsuba`` fails (here a package that shadows it and raises ImportError), the
    commands that render say so in one line and exit 2, as for a missing libLLVM (it was an
    internal error, exit 3)."""
    fake = tmp_path / "shadow" / "mitsuba"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no mitsuba here', name='mitsuba')\n")
    env_vars = {**os.environ, "PYTHONPATH": str(fake.parent)}
    run = subprocess.run([sys.executable, "-m", "vdinv", "doctor"], env=env_vars, capture_output=True, text=True)
    assert run.returncode == 1 and "cannot import mitsuba" in run.stdout
    design = tmp_path / "design.npz"
    np.savez(design, heights=np.zeros((4, 4)), colors=np.full((4, 4, 3), 0.5), pitch_mm=0.5)
    scene = tmp_path / "scene.toml"
    scene.write_text('name = "s"\n[grid]\nnx = 4\nny = 4\npitch_mm = 0.5\nmax_height_mm = 1.0\n'
                     '[[views]]\nazimuth_deg = 0.0\nelevation_deg = 45.0\nresolution = [8, 8]\nextent_mm = 3.0\n'
                     'target = { color = [0.5, 0.5, 0.5] }\n')
    run = subprocess.run([sys.executable, "-m", "vdinv", "check", str(design), str(scene), "--out", str(tmp_path / "c")],
                         env=env_vars, capture_output=True, text=True)
    assert run.returncode == 2, run.stderr
    assert run.stderr.count("\n") == 1 and "cannot import mitsuba" in run.stderr and "pip install" in run.stderr
