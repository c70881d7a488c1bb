"""Issue 10, link FEA: sizes are estimated before meshing and solving, work that would not fit is
refused with the estimate and how to coarsen it, progress goes to stderr, and a MemoryError that
happens all the same is a clear error (``pkmstiff.links.fea``, ``pkmstiff link-fea``).

Truth is independent of the estimator: node and element counts taken from the meshes gmsh makes
(and from a numpy count of their edges), the envelope of matrices whose profile is known in closed
form, the exact 1:8 split of a tetrahedral mesh. No test times anything except the bounded-time
check that the issue's command is refused before meshing (a generous bound, stated there).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest
import scipy.sparse as sp

from pkmstiff.cli import main
from pkmstiff.errors import InputError, PkmstiffError, ResourceLimitError
from pkmstiff.links import fea
from pkmstiff.links.fea import (Bar, Cylinder, LBracket, Tube, estimate_fea,
                                link_compliance_fea)

E, NU = 70000.0, 0.33
ISSUE = ["link-fea", "cylinder", "--length", "300", "--diameter", "20", "--E", "70000", "--nu",
         "0.33", "--size", "5", "--refine", "2"]


def _no_meshing(*args, **kwargs):
    raise AssertionError("the FEA started meshing although its estimate does not fit")


# -- the issue's command ------------------------------------------------------------------------
def test_issue_command_is_refused_before_meshing(monkeypatch, capsys):
    """The exact call of the issue (142 s, 5 GB, then a MemoryError traceback) on a machine with
    8 GB available: exit 2 at once, one line with the estimate and how to coarsen it."""
    monkeypatch.setattr(fea.guard, "available_memory", lambda: (8e9, "available memory"))
    monkeypatch.setattr(fea.mesh, "_generate", _no_meshing)
    start = time.perf_counter()
    rc = main(ISSUE)
    elapsed = time.perf_counter() - start
    out, err = capsys.readouterr()
    # the refusal is arithmetic plus imports (about 1 s here); 30 s is a generous bound, far
    # below the 142 s the run took before refusing
    assert elapsed < 30
    assert rc == 2 and out == ""
    assert err.startswith("pkmstiff: error: link FEA too large") and err.count("\n") == 1
    assert "Traceback" not in err and "MemoryError" not in err
    assert "estimate before meshing" in err and "mesh size 1.25 (mesh 3 of 3)" in err
    assert re.search(r"about [\d,]+ DOFs, [\d.]+ GB", err)
    # how to coarsen it: a larger size and fewer refinements, each with its own estimate
    m = re.search(r"--size ([\d.]+) \(mesh_size=[\d.]+\): about ([\d,]+) DOFs, ([\d.]+) (GB|MB)",
                  err)
    assert m and "--refine 1 (refine=1)" in err
    size = float(m.group(1))
    finest = estimate_fea(Cylinder(300, 20), mesh_size=size, refine=2)[-1]
    assert finest.memory <= 8e9 and size > 5


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="ulimit -v is read on Linux")
def test_issue_command_under_an_address_space_limit_exits_2_without_traceback():
    """The command as a user runs it, in a process limited to 3 GB of address space (as the
    issue's fuzzer limited its runs): refused from the limit it finds, no traceback."""
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30)); "
            "from pkmstiff.cli import main; sys.exit(main(sys.argv[1:]))")
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *ISSUE], capture_output=True, text=True,
                          timeout=120)
    # generous bound (10x the ~3 s it takes with the interpreter's start-up), see above
    assert time.perf_counter() - start < 30
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and "address-space limit" in proc.stderr
    assert "DOFs" in proc.stderr and "--refine 0" in proc.stderr   # 1 needs ~4 GB


# -- the estimate -------------------------------------------------------------------------------
def _gmsh_mesh(geometry, h, order):
    """Mesh the geometry as the FEA does; count its FE nodes with gmsh (the nodes its tetrahedra
    use) and, independently, with numpy (vertices + distinct edges for P2)."""
    with fea.mesh._Gmsh() as gmsh:
        geometry._build(gmsh)
        gmsh.model.occ.synchronize()
        fea.mesh._mesh_options(gmsh, h, order)
        fea.mesh._generate(gmsh, h, order, geometry.describe())
        etype = 11 if order == 2 else 4
        _, enodes = gmsh.model.mesh.getElementsByType(etype)
        gmsh_nodes = np.unique(enodes).size
        points, t, _, _ = fea.mesh._extract(gmsh)
    edges = np.unique(np.sort(t[:, fea.tetra.LOCAL_EDGES], axis=2).reshape(-1, 2), axis=0)
    numpy_nodes = points.shape[0] + (edges.shape[0] if order == 2 else 0)
    assert gmsh_nodes == numpy_nodes
    return numpy_nodes, t.shape[0], points, t


CASES = [(Cylinder(100, 12), 4.0, 2), (Bar(60, 10, 8), 3.0, 2), (Tube(80, 20, 14), 3.0, 2),
         (LBracket(40, 30, 8, 6), 3.0, 2), (Bar(80, 12, 10), 3.0, 1)]


@pytest.mark.slow
@pytest.mark.parametrize("geometry, h, order", CASES, ids=lambda v: getattr(v, "describe",
                                                                                lambda: str(v))())
def test_estimate_is_within_the_stated_factor_of_the_real_dofs(geometry, h, order):
    """The estimate before meshing is conservative: at least 0.9 and at most 1.6 times the DOFs
    of the mesh gmsh makes (calibration: 1.00-1.39 on 15 meshes, held-out 1.00-1.21), and the
    estimate after meshing, from the real vertex, element and boundary counts, is the exact DOF
    count of a solid without through-holes (Euler's formula for the edges)."""
    nodes, elements, points, t = _gmsh_mesh(geometry, h, order)
    est = estimate_fea(geometry, mesh_size=h, order=order)[0]
    assert est.source == "geometry"
    assert 0.9 <= est.dofs / (3 * nodes) <= 1.6
    assert 0.8 <= est.elements / elements <= 1.6
    nbf = fea.tetra._boundary_facets(t).shape[0]
    post = fea.estimate._estimate_counts(points.shape[0], t.shape[0], nbf, order, h, 1.0, h)
    # Euler characteristic: 1 for a solid ball, 0 for the tube (a solid torus), whose edges the
    # formula (written for chi = 1) counts one short
    chi = 0 if isinstance(geometry, Tube) else 1
    expected = 3 * (nodes - (1 - chi if order == 2 else 0))
    assert post.dofs == pytest.approx(expected, abs=0.5)


@pytest.mark.slow
def test_split_refinement_counts_are_exact():
    """A mesh file refined by 1:8 splits: each split multiplies the tetrahedra by exactly 8 and
    its vertices are the old vertices plus the edges; the plan from counts predicts both."""
    with fea.mesh._Gmsh() as gmsh:
        Cylinder(60, 10)._build(gmsh)
        gmsh.model.occ.synchronize()
        fea.mesh._mesh_options(gmsh, 4.0, 2)
        fea.mesh._generate(gmsh, 4.0, 2, "cylinder")
        points, t, mid, _ = fea.mesh._extract(gmsh)
    bnd = fea.tetra._boundary_facets(t)
    plan = fea.estimate._plan_counts(points.shape[0], t.shape[0], bnd.shape[0], 2, 4.0, 60.0, 2)
    p, tt, m, b = points, t, mid, [bnd]
    for level in (1, 2):
        p, tt, m, b = fea.tetra._split(p, tt, m, b)
        edges = np.unique(np.sort(tt[:, fea.tetra.LOCAL_EDGES], axis=2).reshape(-1, 2), axis=0)
        assert plan[level].elements == tt.shape[0] == 8**level * t.shape[0]
        assert plan[level].nodes == pytest.approx(p.shape[0] + edges.shape[0], abs=0.5)


def _box_files(tmp_path):
    """A 60 x 10 x 8 box as STEP, as a closed STL surface, and as a P2 .msh with groups."""
    import gmsh

    with fea.mesh._Gmsh():
        gmsh.model.occ.addBox(0, -5, -4, 60, 10, 8)
        gmsh.model.occ.synchronize()
        gmsh.write(str(tmp_path / "box.step"))
        gmsh.option.setNumber("Mesh.MeshSizeMax", 5.0)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "box.stl"))
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.setOrder(2)
        faces = {round(gmsh.model.occ.getCenterOfMass(2, tag)[0], 6): tag
                 for _, tag in gmsh.model.getEntities(2)}
        gmsh.model.addPhysicalGroup(3, [gmsh.model.getEntities(3)[0][1]], name="body")
        gmsh.model.addPhysicalGroup(2, [faces[0.0]], name="root")
        gmsh.model.addPhysicalGroup(2, [faces[60.0]], name="tip")
        gmsh.write(str(tmp_path / "box.msh"))
    return tmp_path / "box.step", tmp_path / "box.stl", tmp_path / "box.msh"


@pytest.mark.slow
def test_estimates_of_mesh_and_cad_files(tmp_path):
    """CAD and STL files are read (not meshed) for their volume and area; a .msh used as it is
    gives its real counts, so its estimate is the exact DOF count (a box: Euler characteristic 1),
    and its 1:8 split 8x the elements."""
    step, stl, msh = _box_files(tmp_path)
    for path in (step, stl):
        geometry = fea.MeshFile(path, "x=min", "x=max")
        est = estimate_fea(geometry, mesh_size=3.0)
        real = link_compliance_fea(geometry, E, NU, mesh_size=3.0).mesh["dofs"]
        assert len(est) == 1 and 0.9 <= est[0].dofs / real <= 1.6, path
    geometry = fea.MeshFile(msh, "root", "tip")
    est = estimate_fea(geometry, refine=1)
    r = link_compliance_fea(geometry, E, NU, refine=1)
    assert est[0].dofs == r.convergence[0]["nodes"] * 3
    assert est[1].dofs == r.mesh["dofs"] and est[1].elements == 8 * est[0].elements


def test_refinement_multiplies_the_estimated_dofs_by_about_eight():
    """Halving the size: 4x (surface term) to 8x (volume term) the DOFs, and the factor (DOFs
    times a band of one element layer, DOFs x h) r^2 / 2 for a DOF ratio r: 8x to 32x."""
    plan = estimate_fea(Cylinder(300, 20), mesh_size=5, refine=3)
    for a, b in zip(plan, plan[1:]):
        r = b.dofs / a.dofs
        assert 4.0 < r <= 8.0
        assert b.factor_entries / a.factor_entries == pytest.approx(r * r / 2, rel=1e-12)
        assert b.memory > a.memory
    assert plan[-1].dofs / plan[-2].dofs > plan[1].dofs / plan[0].dofs   # volume takes over
    assert [e.size for e in plan] == [5.0, 2.5, 1.25, 0.625]


@pytest.mark.parametrize("kwargs", [dict(mesh_size=1e-9), dict(mesh_size=5, refine=20),
                                    dict(mesh_size=1e300), dict(mesh_size=1e-320),
                                    dict(refine=2, refine_factor=1e300)])
def test_absurd_sizes_give_finite_estimates_and_a_clear_refusal(kwargs):
    """Sizes that underflow or overflow the arithmetic: finite estimates (capped at 1e300), a
    short message, no OverflowError or ZeroDivisionError."""
    est = estimate_fea(Bar(300, 15, 10), **kwargs)
    for e in est:
        for v in (e.elements, e.nodes, e.dofs, e.factor_entries, e.memory, e.seconds):
            assert np.isfinite(v) and v >= 0
    if est[-1].memory > 1e12:
        with pytest.raises(ResourceLimitError) as info:
            link_compliance_fea(Bar(300, 15, 10), E, NU, **kwargs)
        text = str(info.value)
        assert "nan" not in text and "inf " not in text and len(text) < 600


def test_refine_is_bounded():
    with pytest.raises(fea.FEAError, match="at most 20"):
        estimate_fea(Bar(300, 15, 10), refine=21)


@pytest.mark.parametrize("n", [1, 2, 7, 30])
def test_envelope_of_matrices_with_a_known_profile(n):
    """Envelope = sum over columns of (column - first stored row): tridiagonal n - 1, dense
    n (n - 1) / 2, arrow (first row and column full) n (n - 1) / 2, diagonal 0."""
    tri = sp.diags([np.ones(n - 1), 2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]).tocsc()
    assert fea.solve._envelope(tri) == n - 1
    assert fea.solve._envelope(sp.csc_matrix(np.ones((n, n)))) == n * (n - 1) // 2
    arrow = np.eye(n)
    arrow[0, :] = arrow[:, 0] = 1
    assert fea.solve._envelope(sp.csc_matrix(arrow)) == n * (n - 1) // 2
    assert fea.solve._envelope(sp.identity(n, format="csc")) == 0


# -- limits ---------------------------------------------------------------------------------------
def test_max_memory_refusal_api_and_cli(capsys):
    with pytest.raises(ResourceLimitError) as info:
        link_compliance_fea(Cylinder(300, 20), E, NU, mesh_size=2.5, max_memory="200M")
    exc = info.value
    assert isinstance(exc, PkmstiffError) and isinstance(exc, ValueError)
    assert exc.estimate > 200e6 and "max_memory = 200 MB" in str(exc)
    m = re.search(r"--size ([\d.]+) ", str(exc))
    assert m and estimate_fea(Cylinder(300, 20), mesh_size=float(m.group(1)))[0].memory <= 200e6
    rc = main(["link-fea", "cylinder", "--length", "300", "--diameter", "20", "--E", "70000",
               "--nu", "0.33", "--size", "2.5", "--max-memory", "200M"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and "200 MB" in err


@pytest.mark.parametrize("text, expected", [("8G", 8e9), ("8 GB", 8e9), ("1.5GiB", 1.5 * 2**30),
                                            ("500m", 5e8), ("2e3M", 2e9), (4e9, 4e9)])
def test_memory_sizes(text, expected):
    assert fea.options.parse_memory(text) == pytest.approx(expected)


@pytest.mark.parametrize("bad", ["12", "8 parsecs", "-1G", "G", "nanG", True, 0, -5.0,
                                 float("inf"), [8]])
def test_bad_memory_sizes_are_input_errors(bad, capsys):
    with pytest.raises(InputError, match="max_memory"):
        fea.options.parse_memory(bad)
    if isinstance(bad, str):
        rc = main(["link-fea", "bar", "--length", "100", "--width", "10", "--height", "10",
                   "--E", "70000", "--nu", "0.3", f"--max-memory={bad}"])
        err = capsys.readouterr().err
        assert rc == 2 and "--max-memory" in err and "Traceback" not in err


def test_checks_after_meshing_and_before_factorizing(monkeypatch):
    """The checks with real counts: a mesh larger than its estimate is refused after meshing,
    and an envelope larger than the room left is refused before the factorization."""
    guard = fea.guard._Guard(Cylinder(100, 12), 2, 0, 2.0, 4.0, 50e6, None)
    guard.plan = [estimate_fea(Cylinder(100, 12), mesh_size=4.0)[0]]
    points = np.random.default_rng(0).random((50_000, 3)) * [100, 12, 12]
    t = np.zeros((200_000, 4), dtype=np.int64)
    with pytest.raises(ResourceLimitError, match="after meshing"):
        guard.meshed(points, t, 20_000, 4.0, 1.0)
    with pytest.raises(ResourceLimitError, match="real envelope") as info:
        guard.before_factor(30_000, 2_000_000, 10_000_000, 5000)
    assert info.value.estimate > 50e6


@pytest.mark.slow        # meshes (a tiny mesh: well under a second)
def test_more_max_memory_than_available_overrides_the_check(monkeypatch):
    monkeypatch.setattr(fea.guard, "available_memory", lambda: (1e6, "available memory"))
    with pytest.raises(ResourceLimitError, match="1 MB of available memory"):
        link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10)
    r = link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10, max_memory="4G")
    assert np.all(np.isfinite(r.compliance)) and r.mesh["dofs"] > 0


def test_available_memory_reads_the_system(monkeypatch):
    room, where = fea.available_memory()
    assert room > 0 and isinstance(where, str)
    if sys.platform.startswith("linux"):
        with open("/proc/meminfo") as fh:
            avail = next(float(l.split()[1]) * 1024 for l in fh if l.startswith("MemAvailable"))
        monkeypatch.setitem(sys.modules, "psutil", None)   # the fallback without psutil
        room2, _ = fea.available_memory()
        # the smallest of the limits found: never above MemAvailable (read moments apart; 5%
        # allows for other processes allocating meanwhile)
        assert 0 < room2 <= 1.05 * avail


# -- out of memory all the same -------------------------------------------------------------------
@pytest.mark.slow        # meshes (a tiny mesh: well under a second)
def test_memory_error_in_the_factorization_is_a_resource_limit_error(monkeypatch, capsys):
    import scipy.sparse.linalg

    def splu(*args, **kwargs):
        raise MemoryError("Not enough memory to perform factorization.")

    monkeypatch.setattr(scipy.sparse.linalg, "splu", splu)
    with pytest.raises(ResourceLimitError, match=r"out of memory while factorizing the [\d,]+-DOF"):
        link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10)
    rc = main(["link-fea", "bar", "--length", "40", "--width", "10", "--height", "10", "--E",
               "70000", "--nu", "0.33", "--size", "10"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert "out of memory while factorizing" in err and "Coarsen it" in err


def test_gmsh_allocation_failure_while_meshing_is_a_resource_limit_error(monkeypatch):
    import gmsh

    def generate(dim):
        raise Exception("std::bad_alloc")

    monkeypatch.setattr(gmsh.model.mesh, "generate", generate)
    with pytest.raises(ResourceLimitError, match="out of memory while meshing bar 40 x 10 x 10"):
        link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10)
    with fea.mesh._Gmsh():       # gmsh was left clean for the next FEA
        pass


# -- progress -------------------------------------------------------------------------------------
@pytest.mark.slow        # meshes (a tiny mesh: well under a second)
def test_progress_lines_go_to_stderr_never_stdout(capsys):
    r = link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10, refine=1, progress=True)
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert [l.split(" ")[1] for l in lines if l.startswith("pkmstiff: ")] == \
        ["meshing", "meshed", "solving"] * 2
    assert "about" in lines[0] and "tetrahedra" in lines[0] and "(mesh 1 of 2)" in lines[0]
    n = r.convergence[0]["elements"]
    assert f"{n:,} tetrahedra" in lines[1]
    assert any(l.startswith("pkmstiff: solving 6 load cases") and "DOFs, ~" in l for l in lines)
    assert any("link-fea" in l and "100/100" in l for l in lines)     # the bar, finished
    # silent by default
    link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10)
    assert capsys.readouterr() == ("", "")


@pytest.mark.slow        # meshes (a tiny mesh: well under a second)
def test_progress_callable_and_bad_values():
    calls = []
    link_compliance_fea(Bar(40, 10, 10), E, NU, mesh_size=10, refine=1,
                        progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 2), (2, 2)]
    with pytest.raises(InputError, match="progress"):
        link_compliance_fea(Bar(40, 10, 10), E, NU, progress="loud")


@pytest.mark.slow        # meshes (a tiny mesh: well under a second)
def test_cli_progress_on_stderr_and_no_progress(monkeypatch, capsys):
    """The CLI's default shows progress when the FEA is expected to take more than ~1.5 s (here
    made 0 s so that a tiny FEA shows it); --no-progress silences it; stdout is the same."""
    monkeypatch.setattr(fea.guard, "_AUTO_PROGRESS_SECONDS", 0.0)
    args = ["link-fea", "bar", "--length", "40", "--width", "10", "--height", "10", "--E",
            "70000", "--nu", "0.33", "--size", "10", "--json"]
    assert main(args) == 0
    out1, err1 = capsys.readouterr()
    assert "pkmstiff: meshing bar 40 x 10 x 10" in err1 and "pkmstiff: solving" in err1
    assert main(args + ["--no-progress"]) == 0
    out2, err2 = capsys.readouterr()
    assert err2 == ""
    d1, d2 = json.loads(out1), json.loads(out2)
    d1.pop("timings"), d2.pop("timings")
    assert d1 == d2


def test_docs_example_commands_fit_a_small_machine():
    """Every ``pkmstiff link-fea`` example in docs/fea.md (but the one shown refused) is
    estimated to need less than 4 GB; the refused one is refused on an 8 GB machine."""
    from pathlib import Path

    from pkmstiff.cli import build_parser
    from pkmstiff.cli.fea import _geometry

    doc = Path(__file__).resolve().parents[1] / "docs" / "fea.md"
    text = doc.read_text(encoding="utf-8")
    commands = re.findall(r"^(?:\$ )?pkmstiff (link-fea [^\n#]*)", text, flags=re.M)
    assert len(commands) >= 4
    refused = 0
    for command in commands:
        args = build_parser().parse_args(command.split())
        if args.shape == "mesh":
            continue
        finest = estimate_fea(_geometry(args), mesh_size=args.size, order=args.order,
                              refine=args.refine, refine_factor=args.refine_factor)[-1]
        if command.split() == ISSUE:
            refused += 1
            assert finest.memory > 8e9
        else:
            assert finest.memory < 4e9, command
    assert refused == 1
    # the Python examples with a parametric solid
    calls = re.findall(r"link_compliance_fea\((Bar|Cylinder|Tube|LBracket)\(([\d., ]+)\), "
                       r"[^,]+, [^,)]+((?:, \w+=[\d.]+)*)\)", text)
    assert len(calls) >= 2
    for kind, args, kwargs in calls:
        geometry = getattr(fea, kind)(*map(float, args.split(",")))
        options = {k: (int(v) if k == "refine" else float(v))
                   for k, v in re.findall(r"(\w+)=([\d.]+)", kwargs)}
        assert estimate_fea(geometry, **options)[-1].memory < 4e9, (kind, args, kwargs)
