"""Hostile outputs: files written whole or not at all (``atomic_open``, ``output_dir``), the
``jaxlattice run`` command line with bad scenes, options and output folders, and the numbers a
solve puts out at numerical extremes (spring-constant ratios 1e-6..1e6, loads 1e-9..1e9, full
springs far beyond their range, float32 below its precision).

Every case asserts the exact outcome: an exit code and the message on stderr, the file's
content, the status, or the values.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import stat
import subprocess
import sys
import types
import warnings

import numpy as np
import pytest

import jaxlattice as jl
from jaxlattice._files import atomic_open, output_dir
from jaxlattice.app.cli import main
from jaxlattice.solvers import UnphysicalWarning, _progress

SCENE = jl.load_scene({"lattice": {"width": 5, "layers": 3}})            # linear: direct
FULL = jl.load_scene({"lattice": {"width": 5, "layers": 3}, "springs": {"linear": False}})
SCENE_TOML = "[lattice]\nwidth = 5\nlayers = 3\n"


# -- atomic_open ------------------------------------------------------------------------------

class Boom(Exception):
    pass


def _listing(folder):
    return sorted(os.listdir(folder))


@pytest.mark.parametrize("error", [Boom, RuntimeError, OSError, KeyboardInterrupt, MemoryError])
@pytest.mark.parametrize("mode, first, partial", [("w", "first content\n", "half of the sec"),
                                                  ("wb", b"\x00first\xff", b"\x01half")],
                         ids=["text", "binary"])
def test_atomic_open_keeps_previous_file(tmp_path, mode, first, partial, error):
    path = tmp_path / "result.json"
    with atomic_open(path, mode) as fh:
        fh.write(first)
    with pytest.raises(error), atomic_open(path, mode) as fh:
        fh.write(partial)
        fh.flush()
        raise error("half-way")
    assert (path.read_bytes() if mode == "wb" else path.read_text()) == first
    assert _listing(tmp_path) == ["result.json"]  # no temporary file left


def test_atomic_open_json_dump_failing_half_way(tmp_path):
    path = tmp_path / "result.json"
    with atomic_open(path) as fh:
        json.dump({"status": "converged"}, fh)
    with pytest.raises(TypeError, match="not JSON serializable"), atomic_open(path) as fh:
        json.dump({"status": "max_steps", "bad": object()}, fh)  # writes a prefix, then fails
    assert json.loads(path.read_text()) == {"status": "converged"}
    assert _listing(tmp_path) == ["result.json"]


def test_atomic_open_new_file_failing_leaves_nothing(tmp_path):
    path = tmp_path / "new.json"
    with pytest.raises(Boom), atomic_open(path) as fh:
        fh.write("partial")
        raise Boom
    assert _listing(tmp_path) == []


def test_atomic_open_success_replaces(tmp_path):
    path = tmp_path / "f.txt"
    path.write_text("old")
    with atomic_open(path) as fh:
        fh.write("new")
    assert path.read_text() == "new"
    assert _listing(tmp_path) == ["f.txt"]


@pytest.mark.parametrize("mode", ["r", "a", "r+", "w+", "ab", "rb"])
def test_atomic_open_refuses_reading_or_appending(tmp_path, mode):
    path = tmp_path / "f.txt"
    path.write_text("keep")
    with pytest.raises(ValueError, match=rf"atomic_open writes new files only; mode "
                                         rf"'{mode.replace('+', '[+]')}' is not allowed"):
        with atomic_open(path, mode):
            pass
    assert path.read_text() == "keep"
    assert _listing(tmp_path) == ["f.txt"]


def test_atomic_open_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError), atomic_open(tmp_path / "no" / "f.txt") as fh:
        fh.write("x")
    assert _listing(tmp_path) == []


# -- output_dir -------------------------------------------------------------------------------

@pytest.mark.parametrize("option", ["--out", "--dir"])
def test_output_dir_existing_file(tmp_path, option):
    f = tmp_path / "afile"
    f.write_text("mine")
    with pytest.raises(ValueError, match=rf"{option} {re.escape(repr(str(f)))} exists and is a "
                                         rf"file, not a folder; give a folder name"):
        output_dir(f, option)
    assert f.read_text() == "mine"


def test_output_dir_under_a_file(tmp_path):
    f = tmp_path / "afile"
    f.write_text("mine")
    with pytest.raises(ValueError, match=rf"--out {re.escape(repr(str(f / 'sub')))}: cannot "
                                         rf"create the folder \(\[Errno 20\] Not a directory"):
        output_dir(f / "sub")


def test_output_dir_creates_nested(tmp_path):
    target = tmp_path / "a" / "b"
    assert output_dir(target) == str(target)
    assert target.is_dir()


# -- jaxlattice run ----------------------------------------------------------------------------

@pytest.fixture
def cli(tmp_path, monkeypatch, capsys):
    """Run ``jaxlattice ARGS`` in tmp_path: (exit code, stdout, stderr); argparse's exits are
    returned as their code."""
    monkeypatch.setenv("JAXLATTICE_CACHE_DIR", "none")  # no persistent cache from tests
    monkeypatch.chdir(tmp_path)
    (tmp_path / "s.toml").write_text(SCENE_TOML)

    def run(*argv):
        try:
            code = main(list(argv))
        except SystemExit as exit_:
            code = exit_.code
        out, err = capsys.readouterr()
        return code, out, err

    return run


def _error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.startswith("jaxlattice: error: ")]
    assert len(lines) == 1, err
    return lines[0]


def test_run_directory(cli, tmp_path):
    (tmp_path / "d.toml").mkdir()
    code, _, err = cli("run", "d.toml", "--out", "o")
    assert code == 1
    assert _error_line(err) == ("jaxlattice: error: scene 'd.toml' is a directory; give a scene "
                                "file (.toml) or a built-in scene name")
    assert not (tmp_path / "o" / "result.json").exists()


@pytest.mark.parametrize("name", ["missing.toml", "miss[1].toml", "a=b.toml"])
def test_run_missing_scene(cli, name):
    code, _, err = cli("run", name, "--out", "o")
    assert code == 1
    assert _error_line(err).startswith(f"jaxlattice: error: scene {name!r}: no such file or "
                                       f"built-in scene")


@pytest.mark.parametrize("tol, what", [("0", "must be > 0, got 0"), ("-1", "must be > 0, got -1"),
                                       ("nan", "must be finite, got nan"),
                                       ("inf", "must be finite, got inf"),
                                       ("-0.0", "must be > 0, got -0")])
def test_run_bad_tol(cli, tmp_path, tol, what):
    code, _, err = cli("run", "s.toml", "--tol", tol, "--out", "o")
    assert code == 1
    assert _error_line(err) == f"jaxlattice: error: [solver] tol {what}"
    assert not (tmp_path / "o" / "result.json").exists()


@pytest.mark.parametrize("argv, line", [
    (("run", "s.toml", "--tol", "abc"),
     "jaxlattice run: error: argument --tol: invalid float value: 'abc'"),
    (("run", "s.toml", "--method", "bogus"),
     "jaxlattice run: error: argument --method: invalid choice: 'bogus' (choose from 'auto', "
     "'lbfgs', 'linear', 'cg')"),
    (("run", "s.toml", "--bogus"), "jaxlattice: error: unrecognized arguments: --bogus"),
    (("bogus",), "jaxlattice: error: argument command: invalid choice: 'bogus' (choose from "
                 "'run', 'scenes', 'fit', 'reproduce')"),
    ((), "jaxlattice: error: the following arguments are required: command"),
], ids=["tol-text", "method", "option", "command", "none"])
def test_argparse_errors_exit_1(cli, argv, line):
    """A usage error is bad input: exit 1 as documented (argparse's own 2 is the code of an
    unconverged run here)."""
    code, out, err = cli(*argv)
    assert code == 1
    assert out == ""
    assert err.splitlines()[0].startswith("usage: jaxlattice")
    assert err.splitlines()[-1] == line


def test_help_exits_0(cli):
    code, out, _ = cli("run", "--help")
    assert code == 0
    assert out.startswith("usage: jaxlattice run")


def test_run_out_is_a_file(cli, tmp_path):
    (tmp_path / "afile").write_text("keep me")
    code, _, err = cli("run", "s.toml", "--out", "afile")
    assert code == 1
    assert _error_line(err) == ("jaxlattice: error: --out 'afile' exists and is a file, not a "
                                "folder; give a folder name")
    assert (tmp_path / "afile").read_text() == "keep me"


def test_run_out_under_a_file(cli, tmp_path):
    (tmp_path / "afile").write_text("keep me")
    code, _, err = cli("run", "s.toml", "--out", "afile/sub")
    assert code == 1
    assert _error_line(err) == ("jaxlattice: error: --out 'afile/sub': cannot create the "
                                "folder: 'afile' is a file, not a folder")
    assert (tmp_path / "afile").read_text() == "keep me"


@pytest.mark.parametrize("text, line", [
    ("[lattice]\nwidth = 9.0\n", "[lattice] width must be an integer >= 1, got 9.0"),
    ('[springs]\nlinear = false\n[solver]\nmethod = "linear"\n',
     "[solver] method = 'linear' needs a linear scene"),
    ("[lattice\nwidth = 5\n", "scene file bad.toml: invalid TOML: Expected ']'"),
    ('[lattice]\nkind = "network"\nfile = "gone.npz"\n', "[lattice] file '"),
    ("[lattice]\nwidth = 100000000\nlayers = 100000000\n", "[lattice] 1e+16 particles (width "
                                                           "x layers) need at least ~1e+10 GB"),
], ids=["width-float", "linear-on-full", "toml", "network-file", "huge"])
def test_run_bad_scene_file(cli, tmp_path, text, line):
    (tmp_path / "bad.toml").write_text(text)
    code, _, err = cli("run", "bad.toml", "--out", "o")
    assert code == 1
    assert _error_line(err).startswith("jaxlattice: error: " + line)


def test_run_method_linear_on_full_scene(cli, tmp_path):
    (tmp_path / "full.toml").write_text(SCENE_TOML + "[springs]\nlinear = false\n")
    code, _, err = cli("run", "full.toml", "--method", "linear", "--out", "o")
    assert code == 1
    assert _error_line(err).startswith("jaxlattice: error: [solver] method = 'linear' needs a "
                                       "linear scene")


def test_run_good_scene_writes_result(cli, tmp_path):
    code, out, err = cli("run", "s.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    result = json.loads((tmp_path / "o" / "result.json").read_text())
    assert result["status"] == "converged"
    assert result["sum_reaction_z"] == pytest.approx(1.0, abs=1e-12)
    assert _listing(tmp_path / "o") == ["result.json"]
    assert "status converged" in out


def _unwritable_run(cli, tmp_path):
    code, _, err = cli("run", "s.toml", "--out", "ro", "--no-figures")
    assert code == 1, err
    line = _error_line(err)
    assert "--out 'ro'" in line
    assert _listing(tmp_path / "ro") == []


def test_run_unwritable_out_chmod(cli, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(stat.S_IRUSR | stat.S_IXUSR)  # 0o500
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as root: chmod does not make the folder unwritable")
        _unwritable_run(cli, tmp_path)
    finally:
        ro.chmod(0o700)


def test_run_unwritable_out_immutable(cli, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    chattr = shutil.which("chattr")
    if chattr is None or subprocess.run([chattr, "+i", str(ro)],
                                        capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        if os.access(ro, os.W_OK) and _can_create(ro):
            pytest.skip("chattr +i did not make the folder unwritable")
        _unwritable_run(cli, tmp_path)
    finally:
        subprocess.run([chattr, "-i", str(ro)], capture_output=True)


def _can_create(folder) -> bool:
    try:
        with open(os.path.join(folder, ".probe"), "w"):
            pass
    except OSError:
        return False
    os.remove(os.path.join(folder, ".probe"))
    return True


# -- jaxlattice run: outputs as a set, Ctrl-C, the summary ------------------------------------

def _snapshot(folder):
    """{name: bytes} of every file in ``folder``."""
    return {n: (folder / n).read_bytes() for n in sorted(os.listdir(folder))}


@pytest.fixture
def earlier(cli, tmp_path):
    """Folder ``o`` holding an earlier run (result.json and its csv and npz exports) and a
    file of the user's; its content."""
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures", "--format", "csv", "npz")
    assert code == 0, err
    (tmp_path / "o" / "notes.txt").write_text("mine")
    return _snapshot(tmp_path / "o")


def _no_staging_left(tmp_path):
    left = [n for n in os.listdir(tmp_path) if ".partial-" in n]
    left += [n for n in os.listdir(tmp_path / "o") if ".partial-" in n or n.endswith(".tmp")]
    assert left == []


@pytest.mark.parametrize("argv, line", [
    (("--format", "vtu", "--stress-grid", "0", "0"),
     "--stress-grid must be 2 positive integers (NX NZ) for this 2D scene, got 0 0"),
    (("--format", "vtu", "--stress-grid", "4", "4", "4"),
     "--stress-grid must be 2 positive integers (NX NZ) for this 2D scene, got 4 4 4"),
    (("--stress-grid", "4", "4"),
     "--stress-grid sets the grid of the vtu export's stress file (result_stress.vtu); add "
     "--format vtu, or leave --stress-grid out"),
    (("--format", "csv", "--stress-grid", "4", "4"),
     "--stress-grid sets the grid of the vtu export's stress file (result_stress.vtu); add "
     "--format vtu, or leave --stress-grid out"),
    (("--format", "xls"), "unknown export format 'xls'; the formats are vtu, csv, npz"),
    (("--tol", "0"), "[solver] tol must be > 0, got 0"),
], ids=["grid-zero", "grid-3-in-2d", "grid-without-vtu", "grid-with-csv", "format", "tol"])
def test_bad_argument_leaves_an_earlier_run_intact(cli, tmp_path, earlier, argv, line):
    """Every argument is checked before anything is written: the earlier run's files stay
    as they were, byte for byte (issue 30: --stress-grid 0 0 rewrote result.json first)."""
    code, out, err = cli("run", "s.toml", "--out", "o", "--no-figures", *argv)
    assert code == 1
    assert out == ""
    assert _error_line(err) == "jaxlattice: error: " + line
    assert _snapshot(tmp_path / "o") == earlier
    _no_staging_left(tmp_path)


def test_new_run_replaces_the_earlier_set(cli, tmp_path, earlier):
    """A new run's files replace the earlier run's as a set: the exports it does not write
    again are removed (they belong to the other run), the user's own file stays."""
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures", "--tol", "1e-9")
    assert code == 0, err
    assert _listing(tmp_path / "o") == ["notes.txt", "result.json"]
    assert (tmp_path / "o" / "notes.txt").read_text() == "mine"
    assert json.loads((tmp_path / "o" / "result.json").read_text())["scene"]["solver"][
        "tol"] == 1e-9
    _no_staging_left(tmp_path)


def test_a_new_output_folder_has_the_permissions_of_makedirs(cli, tmp_path):
    """The temporary folder (made 0700) becomes --out with what os.makedirs would give."""
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    os.makedirs(tmp_path / "plain")
    mode = lambda p: os.stat(p).st_mode & 0o777
    assert mode(tmp_path / "o") == mode(tmp_path / "plain")


def test_run_without_figures_removes_the_earlier_runs_figures(cli, tmp_path):
    """The figures of an earlier run are not left beside a new run's result.json."""
    code, _, err = cli("run", "s.toml", "--out", "o")
    assert code == 0, err
    figures = [n for n in _listing(tmp_path / "o") if n.endswith((".png", ".pdf"))]
    assert "force_chains.png" in figures and "floor_profile.pdf" in figures
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    assert _listing(tmp_path / "o") == ["result.json"]


def test_run_into_a_new_folder_moves_the_set_in_place(cli, tmp_path):
    code, out, err = cli("run", "s.toml", "--out", "new/run", "--no-figures", "--format", "csv")
    assert code == 0, err
    assert _listing(tmp_path / "new" / "run") == ["result.json", "result_bonds.csv",
                                                  "result_floor.csv"]
    assert _listing(tmp_path / "new") == ["run"]  # no staging folder left beside it
    assert out.splitlines()[-1] == ("wrote       new/run/result.json, new/run/result_bonds.csv, "
                                    "new/run/result_floor.csv")


@pytest.mark.parametrize("where", ["solve", "write"])
def test_keyboard_interrupt_exits_130_with_one_line(cli, tmp_path, earlier, monkeypatch, where):
    """Ctrl-C during the solve or half-way through the writes: one line on stderr, exit
    130, the earlier run's files as they were, no temporary folder left."""
    import jaxlattice.app.cli as cli_module

    def interrupt(*args, **kwargs):
        if where == "write":  # result.json is written, then Ctrl-C
            with atomic_open(os.path.join(args[1], "result.json")) as fh:
                fh.write("{}")
        raise KeyboardInterrupt

    monkeypatch.setattr(jl, "solve", interrupt) if where == "solve" else \
        monkeypatch.setattr(cli_module, "_write_run", interrupt)
    code, out, err = cli("run", "s.toml", "--out", "o", "--no-figures")
    assert code == 130
    assert err == "jaxlattice: interrupted (Ctrl-C); 'o' is as it was\n"
    assert _snapshot(tmp_path / "o") == earlier
    _no_staging_left(tmp_path)


def test_keyboard_interrupt_into_a_new_folder_leaves_nothing(cli, tmp_path, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(jl, "solve", interrupt)
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures")
    assert code == 130
    assert err == "jaxlattice: interrupted (Ctrl-C); 'o' is as it was\n"
    assert _listing(tmp_path) == ["s.toml"]


def test_failing_write_leaves_an_earlier_run_intact(cli, tmp_path, earlier, monkeypatch):
    import jaxlattice.app.export as export_module

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(export_module, "_write_npz", full_disk)
    code, _, err = cli("run", "s.toml", "--out", "o", "--no-figures", "--format", "csv", "npz")
    assert code == 1
    assert _error_line(err) == "jaxlattice: error: [Errno 28] No space left on device"
    assert _snapshot(tmp_path / "o") == earlier
    _no_staging_left(tmp_path)


SLOW_SOLVE = """
import sys, threading, jaxlattice as jl
from jaxlattice.app.cli import main
solve = jl.solve
def waiting(*args, **kwargs):
    print("solving", flush=True)
    threading.Event().wait(120)  # Ctrl-C arrives here
def solving(scene, **kwargs):  # real solves, one after the other, until Ctrl-C
    solve(scene, method="cg")
    print("solving", flush=True)
    while True:
        solve(scene, method="cg")
jl.solve = waiting if sys.argv[1] == "wait" else solving
sys.exit(main(["run", "s.toml", "--out", "o", "--no-figures"]))
"""


@pytest.mark.parametrize("how", ["wait", "jax"])
def test_sigint_in_a_subprocess(tmp_path, earlier, how):
    """A real SIGINT (Ctrl-C at the terminal) during the solve of `jaxlattice run`: in a
    wait, or amid JAX's dispatch and the solver's host code."""
    import signal
    import sys

    env = {**os.environ, "JAXLATTICE_CACHE_DIR": "none"}
    proc = subprocess.Popen([sys.executable, "-c", SLOW_SOLVE, how], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "solving\n"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err == "jaxlattice: interrupted (Ctrl-C); 'o' is as it was\n"
    assert _snapshot(tmp_path / "o") == earlier
    _no_staging_left(tmp_path)


def test_unconverged_run_exits_2_and_writes(cli, tmp_path):
    (tmp_path / "short.toml").write_text(SCENE_TOML + '[solver]\nmethod = "cg"\nmax_steps = 1\n')
    code, out, _ = cli("run", "short.toml", "--out", "o", "--no-figures")
    assert code == 2
    assert json.loads((tmp_path / "o" / "result.json").read_text())["status"] == "max_steps"
    assert "status max_steps" in out


def _summary_line(out, key):
    return next(ln for ln in out.splitlines() if ln.startswith(key))


@pytest.mark.parametrize("toml, line", [
    ("", "solver      linear (auto), status converged"),
    ('[solver]\nmethod = "cg"\n', "solver      cg, precondition jacobi, status converged"),
    ('[solver]\nmethod = "lbfgs"\n', "solver      lbfgs (optax), status converged"),
    ('[solver]\nmethod = "lbfgs"\nprecondition = "jacobi"\n',
     "solver      lbfgs (optax), precondition jacobi, status converged"),
], ids=["direct", "cg", "lbfgs", "lbfgs-jacobi"])
def test_summary_names_the_solver_that_ran(cli, tmp_path, toml, line):
    """No L-BFGS backend after a direct or CG solve (issue 30: 'linear (auto) (optax)')."""
    (tmp_path / "m.toml").write_text(SCENE_TOML + toml)
    code, out, err = cli("run", "m.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    assert _summary_line(out, "solver ").startswith(line + ": ")


def test_summary_of_a_network_counts_particles(cli, tmp_path):
    """A network has no width x layers (issue 30: 'network 41x2' for 18 particles)."""
    rows = ["id,x,z,radius", *(f"{3 * r + c},{c + 0.5 * (r % 2)},{0.866 * r},0.5"
                                for r in range(6) for c in range(3))]
    (tmp_path / "net.csv").write_text("\n".join(rows) + "\n")
    (tmp_path / "n.toml").write_text('[lattice]\nkind = "network"\nfile = "net.csv"\n'
                                     'contact_tolerance = 0.05\nfloor_below = 0.1\n')
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # floppy corner particles are dropped
        code, out, err = cli("run", "n.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    n = json.loads((tmp_path / "o" / "result.json").read_text())["n_particles"]
    assert _summary_line(out, "scene ") == (f"scene       n: network of {n} particles (2D), "
                                            f"harmonic (linearised), floor rough, walls free")


# -- jaxlattice run: warnings and progress on stderr --------------------------------------------

CONSOLE = """import sys
from jaxlattice.app.cli import main
if __name__ == "__main__":
    sys.exit(main())
"""  # what pip's console script `jaxlattice` holds


def _dangling_network(path):
    """A 5 x 3 triangular network (file ids 101, 102, ...) with one particle hanging on a
    single bond: floppy, dropped with a FloppyWarning."""
    from jaxlattice.network import _io

    tri = jl.triangular(5, 3)
    pos = np.vstack([tri.positions, tri.positions[-1] + [0.0, 1.0]])
    bonds = np.vstack([tri.bonds, [[len(pos) - 1, len(pos) - 2]]]).astype(np.int64)
    _io.write_npz(path, _io.NetworkData(positions=pos, ids=101 + np.arange(len(pos)),
                                        bonds=bonds, floor=np.r_[tri.row == 0, False]))
    return 101 + len(pos) - 1


def test_cli_prints_a_library_warning_as_one_line(tmp_path):
    """Issue 30: the floppy warning showed `.../bin/jaxlattice:6: FloppyWarning: ...` and the
    console script's source line `sys.exit(main())`. Through a copy of the console script,
    in a fresh interpreter with Python's own warning display: one line, no source line."""
    dangling = _dangling_network(tmp_path / "net.npz")
    (tmp_path / "d.toml").write_text('[lattice]\nkind = "network"\nfile = "net.npz"\n'
                                     '[solver]\nmethod = "linear"\n')
    (tmp_path / "jaxlattice_script.py").write_text(CONSOLE)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    env["JAXLATTICE_CACHE_DIR"] = "none"
    proc = subprocess.run([sys.executable, "jaxlattice_script.py", "run", "d.toml", "--out",
                           "o", "--no-figures"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "status converged" in proc.stdout
    floppy = [ln for ln in proc.stderr.splitlines() if "FloppyWarning" in ln]
    assert len(floppy) == 1, proc.stderr
    assert floppy[0].startswith("jaxlattice: warning: dropping 1 particle(s) of ")
    assert floppy[0].endswith(f"[{dangling}] (FloppyWarning)")
    assert "sys.exit(main())" not in proc.stderr
    assert not re.search(r"\.py:\d+: ", proc.stderr), proc.stderr


def test_cli_warning_format_only_inside_main(cli, monkeypatch):
    """The one-line form is the command line's, installed by main and put back after it:
    a library warning is one line, another warning keeps Python's form, and after main
    (even one ended by an error) warnings.formatwarning is what it was."""
    import jaxlattice.app.cli as cli_module

    before = warnings.formatwarning
    seen = {}

    def scenes(args):
        seen["floppy"] = warnings.formatwarning("dropping 1 particle(s)",
                                                jl.FloppyWarning, "x.py", 3, "code()")
        seen["user"] = warnings.formatwarning("other", UserWarning, "x.py", 3, "code()")
        raise ValueError("bad")

    monkeypatch.setattr(cli_module, "cmd_scenes", scenes)
    code, _, err = cli("scenes")
    assert code == 1 and err == "jaxlattice: error: bad\n"
    assert seen["floppy"] == "jaxlattice: warning: dropping 1 particle(s) (FloppyWarning)\n"
    assert seen["user"] == before("other", UserWarning, "x.py", 3, "code()")
    assert warnings.formatwarning is before


def test_run_progress_into_a_pipe_is_plain_lines(cli, tmp_path, monkeypatch):
    """`jaxlattice run` whose stderr is not a terminal (here pytest's capture): the progress
    of an iterative solve is newline-terminated lines, no carriage return (the delay set to
    0 so that this short solve reports)."""
    init = _progress.Report.__init__

    def no_delay(self, tol, delay=_progress.DELAY, *args, **kwargs):
        init(self, tol, 0.0, *args, **kwargs)

    monkeypatch.setattr(_progress.Report, "__init__", no_delay)
    (tmp_path / "cg.toml").write_text(SCENE_TOML + '[solver]\nmethod = "cg"\n')
    code, out, err = cli("run", "cg.toml", "--out", "o", "--no-figures")
    assert code == 0, err
    assert "status converged" in out
    assert "\r" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("iteration ")]
    assert lines and lines[0].startswith("iteration 0, residual ")
    assert "(tol 1e-08)" in lines[0]
    assert err.endswith("\n")


class _Stream(io.StringIO):
    def __init__(self, tty: bool):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


class _NotebookStream(_Stream):
    """Stands for ipykernel's output stream (a notebook: not a terminal, renders \\r)."""


_NotebookStream.__module__ = "ipykernel.iostream"


@pytest.mark.parametrize("stream_type, tty, plain", [(_Stream, False, True),
                                                     (_Stream, True, False),
                                                     (_NotebookStream, False, False)],
                         ids=["pipe", "terminal", "notebook"])
def test_progress_plain_lines_unless_a_terminal(monkeypatch, stream_type, tty, plain):
    """One rule for the command line and Python: a stream that is neither a terminal nor a
    notebook (a log file, a pipe, a script's redirected stderr) gets one plain line every
    PLAIN_EVERY seconds (on a clock set by the test); a terminal and a notebook (which
    render the carriage return), one line rewritten in place and closed when the solve
    ends."""
    clock = [100.0]
    monkeypatch.setattr(_progress, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    stream = stream_type(tty)
    rep = _progress.Report(1e-8, delay=0.0, stream=stream)
    assert rep.plain is plain
    with rep:
        for it, res in ((0, 1.0), (25, 1e-2), (50, 1e-3)):  # 0 s, 0 s, PLAIN_EVERY s
            rep.show(it, res)
            clock[0] += _progress.PLAIN_EVERY / 2
    text = stream.getvalue()
    if plain:
        assert "\r" not in text
        assert [ln.split(",")[0] for ln in text.splitlines()] == ["iteration 0", "iteration 50"]
        assert text.endswith(" s left\n")
    else:
        parts = text.split("\r")
        assert parts[0] == "" and len(parts) == 4
        assert [p.split(",")[0] for p in parts[1:]] == ["iteration 0", "iteration 25",
                                                        "iteration 50"]
        assert text.endswith("\n") and text.count("\n") == 1


# -- numerical extremes ------------------------------------------------------------------------

RATIOS = [1e-6, 1e-4, 1e-2, 1.0, 1e2, 1e4, 1e6]


@pytest.mark.parametrize("family", ["k_oblique", "k_horizontal"])
@pytest.mark.parametrize("ratio", RATIOS)
def test_stiffness_ratio_direct_path(ratio, family):
    params = {"k_horizontal": 1.0, "k_oblique": 1.0, family: ratio}
    eq = jl.equilibrium(SCENE, params)
    assert eq.status == "converged"
    R = np.asarray(eq.floor_reaction_z)
    assert np.all(np.isfinite(R)) and np.all(np.isfinite(np.asarray(eq.bond_force)))
    assert abs(R.sum() - 1.0) < 1e-9
    assert float(eq.residual) <= 1e-8


@pytest.mark.parametrize("force", [1e-9, 1e9])
def test_load_scales_reactions_exactly(force):
    ref = jl.equilibrium(SCENE)
    eq = jl.equilibrium(jl.replace(SCENE, load={"force": force}))
    assert eq.status == "converged"
    np.testing.assert_allclose(np.asarray(eq.floor_reaction_z) / force,
                               np.asarray(ref.floor_reaction_z), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(np.asarray(eq.bond_force) / force, np.asarray(ref.bond_force),
                               rtol=1e-12, atol=1e-15)
    assert float(np.sum(eq.floor_reaction_z)) == pytest.approx(force, rel=1e-12)


@pytest.mark.parametrize("load", [1e2, 1e3, 1e4, 1e6])
def test_full_springs_beyond_range_are_flagged(load):
    # the solution depends on load / k only: k = 1 / load with a unit load is the scene's
    # springs under the load `load` (one compile for every load)
    with pytest.warns(UnphysicalWarning, match=r"particle\(s\) moved below the floor"):
        eq = jl.solve(FULL, {"k_horizontal": 1.0 / load, "k_oblique": 1.0 / load})
    bad = eq.unphysical
    assert bad["below_floor"] > 0 and bad["inverted_bonds"] > 0
    assert f"but {bad['below_floor']} particle(s) moved below the floor" in eq.message
    assert "lower the load or use linearised springs" in eq.message


def test_linear_springs_never_flagged():
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnphysicalWarning)
        eq = jl.equilibrium(SCENE, {"k_horizontal": 1e-6, "k_oblique": 1e-6})
    assert eq.unphysical == {"below_floor": 0, "inverted_bonds": 0}
    assert "below the floor" not in eq.message


@pytest.mark.parametrize("method, message", [
    ("linear", "the direct solve's residual"),
    ("cg", "stopped improving the true residual"),
], ids=["linear", "cg"])  # (L-BFGS stalls the same way; left out: its float32 compile is ~10 s)
def test_float32_below_precision_stalls(method, message):
    scene = jl.replace(SCENE, solver={"dtype": "float32", "tol": 1e-12, "method": method})
    eq = jl.equilibrium(scene)
    assert eq.status == "stalled"
    assert message in eq.message
    assert 1e-12 < float(eq.residual) < 1e-5
    assert np.asarray(eq.floor_reaction_z).dtype == np.float32
    assert float(np.sum(eq.floor_reaction_z)) == pytest.approx(1.0, abs=1e-5)


def test_divergence_bound_reports_diverged():
    eq = jl.equilibrium(SCENE, divergence_bound=1e-6)
    assert eq.status == "diverged"
    assert eq.message.startswith("the displacements grew without bound")
    with pytest.raises(jl.UnconvergedError, match=r"the displacements grew without bound"):
        jl.floor_reaction_z(SCENE, divergence_bound=1e-6, throw=True)
    with pytest.warns(jl.UnconvergedWarning, match=r"the displacements grew without bound"):
        assert math.isnan(float(jl.floor_reaction_z(SCENE, divergence_bound=1e-6)[0]))


def test_atomic_open_gives_the_permissions_of_a_plain_open(tmp_path):
    """The temporary file is created 0600; the finished file has what open() would give."""
    with atomic_open(tmp_path / "a.json") as fh:
        fh.write("{}")
    with open(tmp_path / "b.json", "w") as fh:
        fh.write("{}")
    mode = lambda p: os.stat(p).st_mode & 0o777
    assert mode(tmp_path / "a.json") == mode(tmp_path / "b.json")
