"""The command line and the applications (maps, identify, paper, sweep) under hostile arguments
(issue 10): every bad value is a usage error or one line ``pkmstiff: error: ...`` with exit status
2 (3 for numerical failures), never a traceback; sizes are checked before anything large is
allocated; progress goes to stderr only; Dask workers that do not come up end the run with a clear
error within a bounded time.

Most runs call :func:`pkmstiff.cli.main` in-process (fast; argparse usage errors then raise
``SystemExit(2)``), two run the installed ``pkmstiff`` in a subprocess to prove the exit status and
that no traceback reaches the user. Expected values are independent of the code under test: byte
counts from the array shapes, change ratios and condition numbers constructed in closed form, the
fitted value that generated noise-free data.
"""

from __future__ import annotations

import io
import math
import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import maps
from pkmstiff.cli import main
from pkmstiff.cli.analyze import _change_threshold, _relative_change
from pkmstiff.errors import InputError, PkmstiffError, ResourceLimitError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
PUU = str(EXAMPLES / "orthoglide_3puu.yaml")
GOUGH = str(EXAMPLES / "gough_stewart_6ups.yaml")
STUDY = str(EXAMPLES / "study_leg_diameter.yaml")


def run(argv, capsys):
    """main(argv) in-process: (exit status, stdout, stderr); a usage error's SystemExit gives its
    code."""
    out = io.StringIO()
    try:
        code = main([str(a) for a in argv], out=out)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, out.getvalue(), err


def one_line_error(err: str) -> bool:
    return err.count("\n") == 1 and err.startswith("pkmstiff: error: ")


# == usage errors: counts, NaN, huge values ========================================================
@pytest.mark.parametrize("argv, option", [
    (["analyze", PUU, "--at", 0, 0, 0, "--displacement", .5, .5, .5, 0, 0, 0, "--steps", -1],
     "--steps"),
    (["analyze", PUU, "--at", 0, 0, 0, "--displacement", .5, .5, .5, 0, 0, 0, "--steps", 0],
     "--steps"),
    (["analyze", PUU, "--at", 0, 0, 0, "--wrench", 0, 0, 1, 0, 0, 0, "--steps", 2.5], "--steps"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", 0], "--n"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", 3, -2, 3], "--n"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--chunk", 0], "--chunk"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--wrench", 0, 0, 1, 0, 0, 0, "--loaded",
      "--steps", 0], "--steps"),
    (["sweep", STUDY, "--workers", 0], "--workers"),
    (["sweep", STUDY, "--chunk", -4], "--chunk"),
    (["sweep", STUDY, "--worker-timeout", 0], "--worker-timeout"),
    (["identify", PUU, PUU, "-p", "springs.leg.scale", "--max-evaluations", 0],
     "--max-evaluations"),
])
def test_non_positive_counts_are_usage_errors(argv, option, capsys):
    code, out, err = run(argv, capsys)
    assert code == 2 and out == ""
    assert f"argument {option}" in err and any(t in err for t in ("at least", "positive",
                                                             "not an integer")), err


@pytest.mark.parametrize("argv, option", [
    (["analyze", PUU, "--at", "nan", 0, 0], "--at"),
    (["map", PUU, "--box", 0, 1, 0, "inf", 0, 1], "--box"),
    (["map", PUU, "--plane", "z=0", "--extent", 0, 1, "nan", 1], "--extent"),
    (["sweep", STUDY, "--worker-timeout", "nan"], "--worker-timeout"),
    (["report", PUU, "--point", 0, "nan", 0], "--point"),
])
def test_nan_arguments_are_usage_errors(argv, option, capsys):
    code, _, err = run(argv, capsys)
    assert code == 2 and f"argument {option}" in err and "finite" in err, err


def test_huge_counts_are_clear_errors(capsys):
    # a count with more digits than anyone means: a usage error, not int() of 10^35
    code, _, err = run(["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", "9" * 35], capsys)
    assert code == 2 and "too large" in err
    # --steps above the loaded mode's documented maximum: one line from the library
    from pkmstiff.loaded import MAX_STEPS

    code, _, err = run(["analyze", PUU, "--at", 0, 0, 0, "--displacement", .5, .5, .5, 0, 0, 0,
                        "--steps", 99999999], capsys)
    assert code == 2 and one_line_error(err) and str(MAX_STEPS) in err, err
    # more local worker processes than the per-core cap: before any process is started
    code, _, err = run(["sweep", STUDY, "--workers", 100000], capsys)
    assert code == 2 and one_line_error(err) and "100000 worker processes" in err, err


# == files that are not there, directories, devices ================================================
@pytest.mark.parametrize("argv, text", [
    (["analyze", "{tmp}/missing.yaml", "--at", 0, 0, 0], "No such file"),
    (["analyze", "{tmp}", "--at", 0, 0, 0], "directory"),
    (["map", PUU, "--points", "{tmp}/missing.csv"], "not found"),
    (["map", PUU, "--points", "{tmp}"], "directory"),
    (["map", PUU, "--points", "/dev/zero"], "not a regular file"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "-o", "{tmp}/sub.npz"], "directory"),
    (["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--csv", "{tmp}/nofolder/m.csv"], "no directory"),
    (["fit-actuator", "/dev/zero"], "not a regular file"),
    (["fit-actuator", "{tmp}/load.csv", "--plot", "{tmp}"], "directory"),
    (["identify", PUU, "/dev/zero", "-p", "springs.leg.scale"], "device"),
    (["identify", PUU, "{tmp}/m.yaml", "-p", "springs.leg.scale", "-o", "{tmp}"], "directory"),
    (["sweep", "{tmp}", "--quiet"], "directory"),
    (["sweep", STUDY, "-o", "{tmp}", "--quiet"], "directory"),
    (["sweep", STUDY, "--csv", "{tmp}/nofolder/r.csv", "--quiet"], "no directory"),
    (["paper", "--identify", "--write", "{tmp}/load.csv"], "not a folder"),
    (["report", PUU, "--points", "/dev/zero"], "not a regular file"),
    (["report", PUU, "--points", "{tmp}"], "directory"),
])
def test_missing_files_directories_and_devices(argv, text, tmp_path, capsys):
    (tmp_path / "sub.npz").mkdir()
    (tmp_path / "load.csv").write_text("load,deflection\n1,2\n2,4\n3,7\n")
    (tmp_path / "m.yaml").write_text("format: pkmstiff-measurements/1\nmeasurements: []\n")
    argv = [str(a).replace("{tmp}", str(tmp_path)) for a in argv]
    t0 = time.perf_counter()
    code, _, err = run(argv, capsys)
    assert code == 2 and one_line_error(err) and text in err, err
    # refused before any work: generous bound (each is a file check, well under a second)
    assert time.perf_counter() - t0 < 30


# == map: sizes before allocation, the plane grammar, points files =================================
def test_map_too_large_for_memory_is_refused_before_allocating(tmp_path, capsys):
    """The issue's reproducer, in-process: it used to die allocating 603 GiB for the positions."""
    code, _, err = run(["map", PUU, "--box", -1, 1, -1, 1, -1, 1, "--n", 3000, "-o",
                        tmp_path / "out.npz", "--no-progress"], capsys)
    assert code == 2 and one_line_error(err)
    assert "27,000,000,000 points" in err and "of memory" in err and "available" in err
    assert not list(tmp_path.iterdir())           # nothing written, not even a temporary
    # without -o the results would be held: the message offers streaming and smaller storage
    code, _, err = run(["map", PUU, "--box", -1, 1, -1, 1, -1, 1, "--n", 3000, "--no-progress"],
                       capsys)
    assert code == 2 and "-o OUT.npz" in err and "--store indices" in err and "--float32" in err


def test_map_resource_estimate_matches_the_array_shapes(puu):
    """map_resources against byte counts written out from the arrays a map keeps (independent of
    storage_per_point): float64 compliance and stiffness (N, 6, 6) each, the (N, 3) points and
    c_tran_max_dir, the masks and rank, one float per scalar index."""
    n = 1000
    names, vectors = maps.index_names(None, False)
    per_point = 8 * 3 + 3 + 1 + 8 * len(names) + 8 * 3 * len(vectors) + 2 * 36 * 8
    need = maps.map_resources(n, robot=puu, chunk=10**6)
    assert need["results"] == n * per_point
    assert need["work"] == n * maps.work_per_point(puu)      # chunk capped at the point count
    streamed = maps.map_resources(n, robot=puu, chunk=100, out=True)
    assert streamed["disk"] >= n * per_point and streamed["memory"] < need["memory"]


def test_library_refuses_before_any_work(puu, monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(maps.run, "_evaluate_chunk", lambda *a, **k: calls.append(1))
    for module in (maps.points, maps.resources):        # where maps read the memory available
        monkeypatch.setattr(module, "available_memory", lambda: 10**6)   # 1 MB "available"
    with pytest.raises(ResourceLimitError, match="box grid of 100 x 100 x 100") as exc:
        maps.box_grid(0, 1, 0, 1, 0, 1, 100)           # 24 MB of positions
    assert exc.value.estimate == 100**3 * 24 and isinstance(exc.value, ValueError)
    pts = np.zeros((2000, 3))                           # small enough to exist, results not
    with pytest.raises(ResourceLimitError, match="2,000 points needs about") as exc:
        maps.stiffness_map(puu, pts)
    assert exc.value.estimate >= 2000 * 2 * 36 * 8      # at least the two kept matrices
    assert calls == []
    # streamed: the disk is checked against its folder's free space
    for module in (maps.points, maps.resources):        # unknown: no memory check
        monkeypatch.setattr(module, "available_memory", lambda: None)
    usage = type("usage", (), {"free": 1000})
    monkeypatch.setattr(maps.shutil, "disk_usage", lambda p: usage)
    with pytest.raises(ResourceLimitError, match=r"needs .* GB and .* GB free"):
        maps.stiffness_map(puu, pts, out=tmp_path / "m.npz")
    assert calls == [] and not list(tmp_path.iterdir())


def test_map_disk_check_on_the_command_line(tmp_path, monkeypatch, capsys):
    usage = type("usage", (), {"free": 10**6})
    monkeypatch.setattr(maps.shutil, "disk_usage", lambda p: usage)
    code, _, err = run(["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", 40, "-o",
                        tmp_path / "m.npz", "--no-progress"], capsys)
    assert code == 2 and one_line_error(err) and "GB free" in err and "64,000 points" in err


def test_map_csv_disk_check(tmp_path, monkeypatch, capsys):
    usage = type("usage", (), {"free": 10**6})
    monkeypatch.setattr("pkmstiff.cli.map.shutil.disk_usage", lambda p: usage)
    code, _, err = run(["map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", 40, "--csv",
                        tmp_path / "m.csv", "--no-progress"], capsys)
    assert code == 2 and one_line_error(err) and "cannot write CSV" in err and "1 MB free" in err


def test_report_map_grid_is_checked_before_any_work(tmp_path, capsys):
    out = tmp_path / "r.html"
    code, _, err = run(["report", PUU, "--map-n", 100000, "--no-loaded", "-o", out], capsys)
    assert code == 2 and one_line_error(err) and "--map-n" in err and "10,000,000,000" in err
    assert not out.exists()
    code, _, err = run(["report", PUU, "--map-n", 10**12, "-o", out], capsys)
    assert code == 2 and one_line_error(err) and "use a smaller --map-n" in err


def test_study_too_large_for_memory(tmp_path, monkeypatch):
    from pkmstiff import sweep

    monkeypatch.setattr(sweep.memory, "available_memory", lambda: 10**6)  # 1 MB "available"
    data = yaml.safe_load(Path(STUDY).read_text())
    data["robot"] = PUU
    big = dict(data, points={"box": [-1, 1, -1, 1, -1, 1], "n": 100})   # 10^6 points x 72 B
    with pytest.raises(ResourceLimitError, match=r"points\.n: a box grid of 100 x 100 x 100"):
        sweep.study_from_dict(big, source="big.yaml")
    many = yaml.safe_load(Path(STUDY).read_text())
    many["robot"] = PUU
    many["variables"][1]["values"] = {"linspace": [1000, 2000, 10**6]}
    with pytest.raises(ResourceLimitError, match=r"linspace\[2\]: 1,000,000 values"):
        sweep.study_from_dict(many, source="many.yaml")
    # the results (V, P, k) float64 are checked before they are allocated
    ok = sweep.study_from_dict(dict(data, points={"box": [-1, 1, -1, 1, -1, 1], "n": 20}),
                               source="ok.yaml")                          # 8,000 points
    V, P, k = ok.n_variants, ok.n_points, len(ok.indices)
    with pytest.raises(ResourceLimitError, match="need about") as exc:
        sweep.run_study(ok, check=False)
    assert exc.value.estimate >= V * P * k * 8


@pytest.mark.parametrize("n", [2.5, 0, -1, True, float("nan"), "3", (2, 3), [[2, 2, 2]]])
def test_grid_counts_must_be_positive_integers(n):
    with pytest.raises(InputError, match="n must be one positive integer"):
        maps.box_grid(0, 1, 0, 1, 0, 1, n)


def test_grid_beyond_the_index_space_is_refused():
    with pytest.raises(ResourceLimitError, match="more than|exceeds the most a map can index"):
        maps.plane_grid("z=0", (0, 1, 0, 1), 10**9)      # 10^18 points > MAX_POINTS
    assert maps.MAX_POINTS * 36 * 8 <= np.iinfo(np.intp).max


@pytest.mark.parametrize("spec", ["=0", "z", "z=", "xy=1", "z=1=2", "z=nan", "z=inf", "w=1",
                                  "z=0x10", "z = 1 2", ("w", 1.0), ("z",), 3])
def test_bad_planes_are_refused_with_the_accepted_forms(spec, capsys):
    with pytest.raises(InputError, match="x, y or z"):
        maps.parse_plane(spec)
    if isinstance(spec, str):
        code, _, err = run(["map", PUU, "--plane", spec, "--n", 2, "--no-progress"], capsys)
        assert code == 2 and one_line_error(err) and "e.g. z=0" in err


@pytest.mark.parametrize("spec, expected", [("z=0", ("z", 0.0)), (" X = -12.5 ", ("x", -12.5)),
                                            ("y=+3e2", ("y", 300.0)), (("Y", 2), ("y", 2.0))])
def test_good_planes(spec, expected):
    assert maps.parse_plane(spec) == expected


@pytest.mark.parametrize("text, where", [
    ("x,y,z\n1,2,3\n4,foo,6\n", "line 3, column 2 (y): cannot read 'foo' as a number"),
    ("# comment\n\nx, y, z\n1, 2, 3\n\n# more\n4, 5, 6e\n", "line 7, column 3 (z)"),
    ("1 2 3\n4 5 6\n7 8\n", "line 3: cannot read the points: expected 3 columns, found 2"),
    ("1;2;3\n4;5;--\n", "line 2, column 3: cannot read '--' as a number"),
])
def test_bad_points_csv_names_file_line_and_column(text, where, tmp_path, capsys):
    path = tmp_path / "pts.csv"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        maps.load_points(path)
    assert str(exc.value) == f"{path}, {where}" or str(exc.value).startswith(f"{path}, {where}")
    assert "float64" not in str(exc.value)                 # no numpy message
    code, _, err = run(["map", PUU, "--points", path, "--no-progress"], capsys)
    assert code == 2 and one_line_error(err) and where in err


def test_good_points_csv_still_reads(tmp_path):
    path = tmp_path / "pts.csv"
    path.write_text("# a header with units\nx [mm], y [mm], z [mm], note\n1, 2, 3, 0\n\n"
                    "4, 5, 6, 1\n")
    ps = maps.load_points(path)
    assert ps.points.tolist() == [[1, 2, 3], [4, 5, 6]] and ps.rotation is None


# == analyze: the loaded "relative change" columns =================================================
def test_relative_change_hides_round_off_entries():
    """An entry at 1e-12 of its block's largest whose 'change' would be +1e8 % prints '-'; the
    others print their exact change ratio (constructed: x 1.5 is +50.00 %, x 0.9 is -10.00 %)."""
    before = np.array([[1.0, 1e-12, 0.2], [1e-12, 2.0, 0.0], [0.2, 0.0, 4.0]])
    after = np.array([[1.5, 1e-4, 0.18], [1e-4, 3.0, 1e-3], [0.18, 1e-3, 6.0]])
    rows = [r.split() for r in _relative_change(before, after, 1e-6)]
    assert rows == [["+50.00%", "-", "-10.00%"], ["-", "+50.00%", "-"], ["-10.00%", "-", "+50.00%"]]


def test_change_threshold_follows_the_conditioning():
    # an equilibrated 2x2 compliance [[1, r], [r, 1]] has condition number (1 + r) / (1 - r)
    assert _change_threshold(np.eye(6)) == 1e-6                      # the floor
    r = (1e4 - 1) / (1e4 + 1)                                        # condition number 1e4
    D = np.diag([3.0, 1e-4])                                         # any diagonal scaling
    C = D @ np.array([[1.0, r], [r, 1.0]]) @ D
    assert _change_threshold(C) == pytest.approx(100 * 1e4 * 1e-10, rel=1e-6)
    assert _change_threshold(np.diag([1.0, np.nan])) == math.inf     # nothing significant
    assert all(set(r.split()) == {"-"} for r in _relative_change(np.eye(3), 2 * np.eye(3), np.inf))


def test_analyze_prints_no_change_for_entries_zero_by_symmetry(capsys):
    """The Gough-Stewart example at (0, 0, 600): its x-z coupling comes out at ~4e-9 of the
    block's largest entry (it used to print +14,920,000 %); every entry printed with a change is
    at least 1e-6 of its block's largest (checked on the library's own compliance)."""
    code, out, err = run(["analyze", GOUGH, "--at", 0, 0, 600, "--displacement", .5, .5, .5, 0,
                          0, 0], capsys)
    assert code == 0 and err == ""
    robot = pkmstiff.load(GOUGH)
    C0 = robot.stiffness(robot.posture(np.array([0.0, 0.0, 600.0]))).compliance.reshape(6, 6)
    lines = out.splitlines()
    for title, b in (("k_tran", slice(0, 3)), ("k_rot", slice(3, 6))):
        start = next(i for i, ln in enumerate(lines) if ln.strip().startswith(title)
                     and "unloaded" in lines[i + 1])
        block = np.abs(C0[b, b])
        for i, line in enumerate(lines[start + 2:start + 5]):
            changes = line.split()[-3:]
            for j, text in enumerate(changes):
                significant = block[i, j] >= 1e-6 * block.max()
                assert (text != "-") == significant, (title, i, j, text, block[i, j] / block.max())
                if text != "-":
                    assert abs(float(text.rstrip("%"))) < 100     # a plausible change


# == progress on stderr, results on stdout unchanged ===============================================
@pytest.fixture(scope="module")
def measurements(tmp_path_factory):
    """Noise-free compliances of the 3-PUU example at two poses: a fit of springs.leg.scale from
    a start of 2 must come back to the value that generated them, 1."""
    robot = pkmstiff.load(PUU)
    items = []
    for p in ([0.0, 0.0, 0.0], [-40.0, 30.0, 20.0]):
        C = robot.stiffness(robot.posture(np.array(p))).compliance.reshape(6, 6)
        items.append({"at": p, "compliance": {"translational": C[:3, :3].tolist(),
                                              "rotational": C[3:, 3:].tolist()}})
    path = tmp_path_factory.mktemp("meas") / "meas.yaml"
    path.write_text(yaml.safe_dump({"format": "pkmstiff-measurements/1", "measurements": items}))
    return path


def test_identify_reports_progress_through_a_callback(measurements):
    from pkmstiff.identify import identify

    lines = []
    fit = identify(PUU, ["springs.leg.scale"], measurements, initial={"springs.leg.scale": 2.0},
                   progress=lines.append)
    quiet = identify(PUU, ["springs.leg.scale"], measurements, initial={"springs.leg.scale": 2.0})
    assert fit.values["springs.leg.scale"] == pytest.approx(1.0, rel=1e-6)
    assert fit.values == quiet.values and fit.nfev == quiet.nfev   # progress changes nothing
    assert lines[0].startswith("identify: fitting 1 parameter to ")
    assert any("Jacobian at the optimum" in ln for ln in lines)
    assert lines[-1].startswith(f"identify: done: {fit.evaluations} model evaluations")
    with pytest.raises(InputError, match="progress must be"):
        identify(PUU, ["springs.leg.scale"], measurements, progress="yes")


def test_identify_progress_on_stderr_only(measurements, capsys, monkeypatch):
    argv = ["identify", PUU, measurements, "-p", "springs.leg.scale", "--initial",
            "springs.leg.scale", 2]
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)   # as on a terminal
    code, out, err = run(argv, capsys)
    assert code == 0 and "pkmstiff: identify: fitting 1 parameter" in err and "done:" in err
    code, quiet_out, quiet_err = run(argv + ["--no-progress"], capsys)
    assert code == 0 and quiet_err == "" and quiet_out == out              # stdout byte-identical


def test_progress_off_a_terminal_only_for_long_fits(capsys):
    """Not on a terminal (a log): nothing in the first 10 s, then a line per 10 s and the rest of
    the stages. Driven by a fake clock, not by waiting."""
    from pkmstiff.identify import _Reporter

    now = [0.0]
    r = _Reporter(True, "identify")          # capsys: stderr is not a terminal
    r.clock = lambda: now[0]
    r.start = r.last = 0.0
    r.stage("fitting")
    now[0] = 5.0
    r.tick(10, 0.5)
    assert capsys.readouterr().err == ""     # a fit of 5 s leaves no noise
    now[0] = 10.5
    r.tick(20, 0.25)
    r.stage("done")
    assert capsys.readouterr().err.splitlines() == [
        "pkmstiff: identify: fitting", "pkmstiff: identify: 20 model evaluations, rms relative "
        "residual 0.25, 10 s", "pkmstiff: identify: done"]


def test_paper_identify_passes_progress_on(monkeypatch, capsys):
    """paper --identify hands its progress to identify() (the fit itself is tested in
    test_paper.py; here a stand-in records what it is given, so the test stays fast)."""
    seen = {}

    class Stop(PkmstiffError):
        pass

    def fake(*args, **kw):
        seen.update(kw)
        raise Stop("stopped here")

    monkeypatch.setattr("pkmstiff.identify.identify", fake)
    code, _, err = run(["paper", "--identify"], capsys)
    assert code == 2 and seen["progress"] is True and "paper --identify" in seen["progress_label"]
    code, _, err = run(["paper", "--identify", "--no-progress"], capsys)
    assert code == 2 and seen["progress"] is None


# == sweep: Dask workers that do not come up =======================================================
@pytest.fixture()
def small_study(tmp_path):
    data = yaml.safe_load(Path(STUDY).read_text())
    data["robot"] = PUU
    data["points"] = {"list": [[0.0, 0.0, 0.0]]}
    data["variables"] = data["variables"][:1]
    data["variables"][0]["values"] = [12.0]
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _dask():
    return pytest.importorskip("dask.distributed")


def test_scheduler_without_workers_is_a_clear_error(small_study, capsys):
    dd = _dask()
    from pkmstiff.sweep import WorkersUnavailableError, run_study

    with dd.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        lines = []
        t0 = time.perf_counter()
        with pytest.raises(WorkersUnavailableError, match=f"no Dask worker joined the scheduler "
                                                          f"at {address} within 1 s"):
            run_study(small_study, scheduler=address, worker_timeout=1, report=lines.append)
        # it used to wait without end; 1 s timeout, 30 s bound for a loaded machine
        assert time.perf_counter() - t0 < 30
        assert any("waiting for a Dask worker" in ln and "up to 1 s" in ln for ln in lines)
        code, _, err = run(["sweep", small_study, "--scheduler", address, "--worker-timeout", 1],
                           capsys)
    assert code == 2 and f"pkmstiff: error: no Dask worker joined the scheduler at {address}" in err
    assert "pkmstiff: sweep: waiting for a Dask worker" in err     # the progress line before it


SITECUSTOMIZE = """\
import sys, time
if any("spawn_main" in a for a in getattr(sys, "orig_argv", [])):
    time.sleep(600)   # a worker process that hangs while starting
"""


@pytest.mark.slow
def test_local_workers_that_hang_at_start_are_a_clear_error(small_study, tmp_path, monkeypatch):
    """Worker processes whose start hangs (here a sitecustomize that sleeps in spawned children
    only) used to be waited for without end; now the run stops after worker_timeout, names the
    local cluster and the timeout, and kills the stuck processes so that the caller can exit."""
    _dask()
    from pkmstiff.sweep import WorkersUnavailableError, run_study

    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(site),
                                                                   os.environ.get("PYTHONPATH")])))
    t0 = time.perf_counter()
    with pytest.raises(WorkersUnavailableError, match="local Dask cluster of 1 worker process.* "
                                                      "did not start within 3 s"):
        run_study(small_study, workers=1, worker_timeout=3)
    assert time.perf_counter() - t0 < 60                 # 3 s timeout; generous bound
    stuck = [p for p in multiprocessing.active_children() if p.name.startswith("Dask Worker")]
    assert stuck == []


# == subprocesses: the real exit status, no traceback ==============================================
@pytest.mark.parametrize("argv", [
    ["analyze", PUU, "--at", "0", "0", "0", "--displacement", "0.5", "0.5", "0.5", "0", "0", "0",
     "--steps", "-1"],
    ["map", PUU, "--box", "-1", "1", "-1", "1", "-1", "1", "--n", "3000", "-o", "{tmp}/out.npz"],
])
def test_subprocess_exit_status_and_no_traceback(argv, tmp_path):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    env = dict(os.environ, PKMSTIFF_BACKEND="numpy")
    exe = shutil.which("pkmstiff")
    command = [exe] if exe else [sys.executable, "-c", "import sys; from pkmstiff.cli import main; "
                                                       "sys.exit(main())"]
    done = subprocess.run([*command, *argv], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert done.stderr.strip().splitlines()[-1].startswith(("pkmstiff: error:", "usage:",
                                                            "pkmstiff analyze: error:"))
