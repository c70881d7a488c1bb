"""FEA-based link identification (paper 4.3): pkmstiff.links.fea and ``pkmstiff link-fea``.

Truth is independent of the code under test: beam-theory closed forms written out here (with the
exact Saint-Venant series for the torsion constant of a rectangle), rigid-body kinematics, static
equilibrium, mesh geometry computed with numpy. Meshes are coarse where the check allows it; the
two slender-link accuracy studies (marked slow) use the refinement the 2% tolerance needs.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.errors import ModelError, PkmstiffError
from pkmstiff.links import fea
from pkmstiff.links.fea import (Bar, Cylinder, FEADependencyError, FEAError,
                                InterfaceNotFoundError, LBracket, MeshFile, MeshFileError,
                                SingularFEAError, Tube, link_compliance_fea, rigid_body_matrix)

from helpers import EPS

E, NU = 70000.0, 0.33          # aluminium, N/mm^2
G = E / (2 * (1 + NU))

# Tolerances: against beam theory, the bound is the discretisation / model error (a few % on
# these coarse meshes, stated with each, and measured); between FE runs or transforms of one run,
# round-off of the FE solve, EPS cond(K_FE): normwise ~ 1e-11 of |C| here (measured 9e-12; the
# solve's own estimate, the asymmetry ||C - C^T|| / ||C||, is 1e-12..3e-12), so any entrywise
# check of entries far below |C| needs an absolute part of that size.


# -- independent beam theory ----------------------------------------------------------------------
def rect_torsion_exact(a, b, terms=200):
    """Saint-Venant torsion constant of an a x b rectangle, series of Timoshenko & Goodier."""
    a, b = max(a, b), min(a, b)
    n = np.arange(1, 2 * terms, 2)
    series = np.sum(np.tanh(n * np.pi * a / (2 * b)) / n**5)
    return a * b**3 * (1 / 3 - 64 / np.pi**5 * (b / a) * series)


def cantilever(L, A, Iy, Iz, J, ky=None, kz=None):
    """Tip compliance of a cantilever along x (tx ty tz rx ry rz), written out from the
    Euler-Bernoulli closed forms; with shear coefficients, Timoshenko's shear deflection added."""
    C = np.zeros((6, 6))
    C[0, 0] = L / (E * A)
    C[1, 1] = L**3 / (3 * E * Iz) + (L / (ky * G * A) if ky else 0.0)
    C[2, 2] = L**3 / (3 * E * Iy) + (L / (kz * G * A) if kz else 0.0)
    C[3, 3] = L / (G * J)
    C[4, 4] = L / (E * Iy)
    C[5, 5] = L / (E * Iz)
    C[1, 5] = C[5, 1] = L**2 / (2 * E * Iz)      # +y force turns the tip about +z
    C[2, 4] = C[4, 2] = -L**2 / (2 * E * Iy)     # +z force turns it about -y
    return C


def circle_beam(L, d, shear=False):
    I = np.pi * d**4 / 64
    k = 6 * (1 + NU) / (7 + 6 * NU) if shear else None
    return cantilever(L, np.pi * d**2 / 4, I, I, 2 * I, k, k)


def rect_beam(L, w, h, shear=False):
    k = 10 * (1 + NU) / (12 + 11 * NU) if shear else None
    return cantilever(L, w * h, w * h**3 / 12, h * w**3 / 12, rect_torsion_exact(w, h), k, k)


NONZERO = [(0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (1, 5), (2, 4)]


def relative_errors(C, ref):
    return {ij: C[ij] / ref[ij] - 1 for ij in NONZERO}


def assert_zero_terms_small(C, zero=None, tol=1e-3):
    """Terms that vanish by symmetry (default: all but NONZERO of a straight beam) have a
    correlation |C_ij| / sqrt(C_ii C_jj) below tol."""
    if zero is None:
        zero = np.ones((6, 6), dtype=bool)
        for i, j in NONZERO:
            zero[i, j] = zero[j, i] = False
    d = np.sqrt(np.diag(C))
    rho = np.abs(C) / np.outer(d, d)
    assert rho[zero].max() < tol, rho


def assert_spd(C):
    assert np.array_equal(C, C.T)
    assert np.linalg.eigvalsh(C).min() > 0


# -- slender links against beam theory ------------------------------------------------------------
@pytest.mark.slow
def test_slender_cylinder_matches_beam_theory_and_converges():
    L, d = 300.0, 15.0                                   # L/d = 20
    r = link_compliance_fea(Cylinder(L, d), E, NU, mesh_size=d / 2, refine=2, refine_factor=1.5)
    ref = circle_beam(L, d)
    for level in r.convergence:
        err = relative_errors(np.array(level["compliance"]), ref)
        assert max(abs(e) for e in err.values()) < 0.02, (level["size"], err)
    err = relative_errors(r.compliance, ref)
    assert max(abs(e) for e in err.values()) < 0.01, err
    assert abs(err[(3, 3)]) < 0.002                      # torsion of a circle: J = pi d^4 / 32
    changes = [c["change"] for c in r.convergence]
    assert changes[0] is None and changes[1] > changes[2] > 0
    # mesh sizes d/2 / 1.5^k: plain arithmetic (approx's 1e-6 is only a bound)
    assert [c["size"] for c in r.convergence] == pytest.approx([7.5, 5.0, 10 / 3])
    assert r.mesh["curved"] and r.mesh["order"] == 2
    assert_spd(r.compliance)
    assert_zero_terms_small(r.compliance)
    assert r.compliance[1, 5] > 0 and r.compliance[2, 4] < 0


@pytest.mark.slow
def test_slender_bar_matches_beam_theory_and_converges():
    L, w, h = 300.0, 15.0, 10.0                          # L / max side = 20
    r = link_compliance_fea(Bar(L, w, h), E, NU, mesh_size=5.0, refine=2,
                            refine_factor=np.sqrt(2))
    ref = rect_beam(L, w, h)
    err = relative_errors(r.compliance, ref)
    assert max(abs(e) for e in err.values()) < 0.02, err
    # torsion converges slowest; every change between meshes shrinks
    torsion = [np.array(c["compliance"])[3, 3] / ref[3, 3] - 1 for c in r.convergence]
    assert abs(torsion[0]) > abs(torsion[1]) > abs(torsion[2])
    changes = [c["change"] for c in r.convergence]
    assert changes[1] > changes[2] > 0
    # width along y: bending in x-y uses Iz = h w^3 / 12 (stiffer here), in x-z Iy = w h^3 / 12
    assert r.compliance[2, 2] > 2 * r.compliance[1, 1]
    assert r.compliance[1, 5] > 0 and r.compliance[2, 4] < 0
    assert_spd(r.compliance)
    assert_zero_terms_small(r.compliance)
    # sections.rectangle_torsion_constant (Roark's formula) is within 0.1% of the exact series
    from pkmstiff.links.sections import rectangle_torsion_constant

    # Roark's approximation, documented to 0.5 % and 0.06 % here (measured): rel 1e-3
    assert rectangle_torsion_constant(w, h) == pytest.approx(rect_torsion_exact(w, h), rel=1e-3)


def test_tube_matches_beam_theory_coarse():
    L, D, di = 300.0, 20.0, 14.0
    r = link_compliance_fea(Tube(L, D, di), E, NU, mesh_size=D / 3)
    I = np.pi * (D**4 - di**4) / 64
    ref = cantilever(L, np.pi * (D**2 - di**2) / 4, I, I, 2 * I)
    err = relative_errors(r.compliance, ref)
    assert max(abs(e) for e in err.values()) < 0.02, err


def test_stubby_block_deviates_from_euler_bernoulli_towards_timoshenko():
    L, a = 40.0, 20.0                                    # L / a = 2
    r = link_compliance_fea(Bar(L, a, a), E, NU, mesh_size=5.0)
    eb, ti = rect_beam(L, a, a), rect_beam(L, a, a, shear=True)
    for i in (1, 2):                                     # lateral deflection under a tip force
        assert r.compliance[i, i] > 1.10 * eb[i, i]      # shear makes it >10% softer than E-B
        assert abs(r.compliance[i, i] / ti[i, i] - 1) < 0.06
        assert abs(r.compliance[i, i] / ti[i, i] - 1) < abs(r.compliance[i, i] / eb[i, i] - 1) / 2


def test_l_bracket_against_two_beam_link():
    """The L-bracket against a hand-derived two-beam chain (frames, signs, couplings)."""
    a, b, w, t = 200.0, 150.0, 10.0, 10.0
    r = link_compliance_fea(LBracket(a, b, w, t), E, NU, mesh_size=t / 3)
    assert r.reference == pytest.approx([a, 0, b])
    # arm 1 along x (tip compliance at (a,0,0)), arm 2 along z: local x -> z, local z -> -x
    C1 = rect_beam(a, w, t, shear=True)
    R2 = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], dtype=float)   # columns: local axes in link
    B2 = np.kron(np.eye(2), R2)
    C2 = B2 @ rect_beam(b, w, t, shear=True) @ B2.T
    # move arm 1's compliance from (a,0,0) to the end (a,0,b): twist map for a rigid offset p
    p = np.array([0.0, 0.0, b])
    X = np.eye(6)
    X[:3, 3:] = -np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    C = X @ C1 @ X.T + C2
    big = np.abs(C) > 1e-6 * np.sqrt(np.outer(np.diag(C), np.diag(C)))
    assert np.array_equal(np.sign(r.compliance[big]), np.sign(C[big]))
    np.testing.assert_allclose(r.compliance[big], C[big], rtol=0.04)   # measured: 0.3 - 2.3%
    # mirror symmetry y -> -y: in-plane (tx, tz, ry) and out-of-plane (ty, rx, rz) decouple
    inplane = np.isin(np.arange(6), [0, 2, 4])
    assert_zero_terms_small(r.compliance, zero=np.not_equal.outer(inplane, inplane))


# -- the rigid coupling, symmetry, equilibrium ----------------------------------------------------
def test_rigid_reference_body_and_equilibrium():
    L, w, h = 120.0, 12.0, 8.0
    r = link_compliance_fea(Bar(L, w, h), E, NU, mesh_size=4.0, keep_fields=True)
    f = r.fields
    P, U = f["points"].T, f["displacement"]              # (n, 3), (6, 3, n)
    # Geometry from the mesher: coordinates exact to ~ 1e-13 (approx / allclose defaults are
    # loose bounds). Fields: the interface moves rigidly by construction (constraint), up to the
    # solve's round-off ~ 1e-11 of the largest displacement (atol 1e-6 x it; measured 5e-12);
    # the reaction balances the unit wrench up to the cancellation in sum(K u) over the fixed
    # nodes, ~ EPS n cond(K_FE) ~ 1e-9 (measured 8e-10; atol 1e-8); the Poisson contraction is
    # beam theory's to the discretisation error (rtol 5 %, measured 0.9 %); asymmetry and
    # K C - I are round-off (measured 2e-12, 3e-14: bounds 1e-8, 1e-9)
    assert r.reference == pytest.approx([L, 0, 0])
    # interface nodes move as one rigid body whose twist is the compliance column
    iface = f["interface"]
    assert np.allclose(P[iface, 0], L)
    R = rigid_body_matrix(P[iface], r.reference)         # (m, 3, 6)
    for j in range(6):
        expected = R @ r.compliance[:, j]
        scale = np.abs(U[j]).max()
        np.testing.assert_allclose(U[j][:, iface].T, expected, atol=1e-6 * scale)
    # fixed nodes do not move
    assert np.allclose(P[f["fixed"], 0], 0)
    assert np.abs(U[:, :, f["fixed"]]).max() == 0
    # away from the interface the section is not rigid: Poisson contraction under Fx
    side = (np.abs(P[:, 0] - L / 2) < L / 4) & (np.abs(np.abs(P[:, 1]) - w / 2) < 1e-9)
    assert side.sum() > 10
    uy = U[0][1, side] * np.sign(P[side, 1])
    assert np.all(uy < 0)
    np.testing.assert_allclose(uy, -NU * (w / 2) / (E * w * h), rtol=0.05)
    # the fixed face carries the whole load: reaction wrench = minus the applied unit wrench
    np.testing.assert_allclose(f["reaction"], -np.eye(6), atol=1e-8)
    # symmetric positive definite, stiffness its inverse, asymmetry round-off only
    assert_spd(r.compliance)
    assert r.asymmetry < 1e-8
    np.testing.assert_allclose(r.stiffness @ r.compliance, np.eye(6), atol=1e-9)


@pytest.mark.parametrize("kind", ["P1", "P2", "P2-curved"])
def test_vectorized_assembly_equals_scikit_fem_weak_form(kind):
    """The numpy element loop against scikit-fem's own linear_elasticity form (DOFs renumbered)."""
    from skfem import Basis, ElementTetP1, ElementTetP2, ElementVector, MeshTet1, MeshTet2, asm
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    m = MeshTet1.init_tensor(np.linspace(0, 3, 4), np.linspace(0, 1, 3), np.linspace(0, 2, 3))
    elem = ElementTetP1() if kind == "P1" else ElementTetP2()
    if kind == "P2-curved":
        m2 = MeshTet2.from_mesh(m)
        p = m2.doflocs.copy()
        nv = m.p.shape[1]
        p[:, nv:] += 0.05 * np.sin(3 * p[:, nv:])      # bend the edges
        m = MeshTet2(p, m2.t)
    lam, mu = lame_parameters(E, NU)
    sb = Basis(m, elem, intorder=4)
    vb = Basis(m, ElementVector(elem), intorder=4)
    # the same quadrature (intorder 4) summed in another order: round-off ~ n EPS |K| (measured
    # 2e-17 |K|): atol 1e-9 |K| is loose
    K = fea.assembly._assemble_elasticity(sb, lam, mu).toarray()
    Kref = asm(linear_elasticity(lam, mu), vb).toarray()
    perm = np.empty(K.shape[0], dtype=int)
    for c in range(3):
        perm[3 * sb.nodal_dofs[0] + c] = vb.nodal_dofs[c]
        if elem.edge_dofs:
            perm[3 * sb.edge_dofs[0] + c] = vb.edge_dofs[c]
    np.testing.assert_allclose(K, Kref[np.ix_(perm, perm)], atol=1e-9 * np.abs(Kref).max())


def test_rigid_body_matrix_is_the_cross_product():
    rng = np.random.default_rng(1)
    pts, ref, tw = rng.normal(size=(5, 3)), rng.normal(size=3), rng.normal(size=6)
    u = rigid_body_matrix(pts, ref) @ tw
    # the same cross product written out: identical up to an ulp (default rtol 1e-7)
    np.testing.assert_allclose(u, tw[:3] + np.cross(tw[3:], pts - ref))


def test_order_1_is_stiffer_than_order_2():
    """Linear tetrahedra lock in bending: a much stiffer (wrong) answer on the same mesh."""
    g = Bar(100.0, 10.0, 10.0)
    c1 = link_compliance_fea(g, E, NU, mesh_size=5.0, order=1).compliance
    c2 = link_compliance_fea(g, E, NU, mesh_size=5.0, order=2).compliance
    assert c1[1, 1] < 0.8 * c2[1, 1]
    assert_spd(c1)


# -- mesh and CAD files ---------------------------------------------------------------------------
def gmsh_session():
    import gmsh

    gmsh.initialize(readConfigFiles=False, interruptible=False)
    gmsh.option.setNumber("General.Terminal", 0)
    return gmsh


def name_faces(gmsh, names, dim=2):
    """Physical surface groups from {name: predicate(center of mass)}."""
    for name, pred in names.items():
        tags = [t for d, t in gmsh.model.getEntities(dim)
                if pred(np.array(gmsh.model.occ.getCenterOfMass(d, t)))]
        gmsh.model.setPhysicalName(dim, gmsh.model.addPhysicalGroup(dim, tags), name)


def write_cylinder_msh(path, L=150.0, d=15.0, size=5.0, order=2, volume_group=True):
    gmsh = gmsh_session()
    try:
        gmsh.model.add("cyl")
        gmsh.model.occ.addCylinder(0, 0, 0, L, 0, 0, d / 2)
        gmsh.model.occ.synchronize()
        name_faces(gmsh, {"root": lambda c: abs(c[0]) < 1e-6,
                          "tip": lambda c: abs(c[0] - L) < 1e-6})
        if volume_group:
            gmsh.model.setPhysicalName(3, gmsh.model.addPhysicalGroup(3, [1]), "link")
        gmsh.option.setNumber("Mesh.MeshSizeMax", size)
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.setOrder(order)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return path


def test_msh_file_with_physical_groups(tmp_path):
    path = write_cylinder_msh(tmp_path / "link.msh")
    r = link_compliance_fea(MeshFile(path, "root", "tip"), E, NU)
    assert r.mesh["curved"]                              # quadratic mesh: curved faces kept
    # the interface centroid of a symmetric mesh: round-off of an area-weighted mean (~ 1e-13);
    # the two face selections give the same node sets, hence identical solves (rtol 1e-10)
    assert r.reference == pytest.approx([150, 0, 0], abs=1e-9)
    err = relative_errors(r.compliance, circle_beam(150.0, 15.0))
    assert max(abs(e) for e in err.values()) < 0.02, err
    # the same faces selected by planes: the same answer
    r2 = link_compliance_fea(MeshFile(path, "x=0", "x=max"), E, NU)
    np.testing.assert_allclose(r2.compliance, r.compliance, rtol=1e-10)
    # refinement of a .msh splits every tetrahedron into 8 (sizes halve), faces stay curved
    r3 = link_compliance_fea(MeshFile(path, "root", "tip"), E, NU, refine=1)
    assert r3.mesh["elements"] == 8 * r.mesh["elements"]
    assert r3.convergence[1]["size"] == pytest.approx(r.mesh["size"] / 2, rel=0.05)
    assert r3.change < 0.01
    assert r3.mesh["curved"]


def test_linear_msh_and_split_refinement_keep_the_volume(tmp_path):
    path = write_cylinder_msh(tmp_path / "lin.msh", order=1, size=6.0)
    with fea.mesh._Gmsh() as gmsh:
        fea.mesh._load_file(gmsh, MeshFile(path, "root", "tip"), None, 2)
        points, t, mid, _ = fea.mesh._extract(gmsh)
    assert mid is None

    def volume(p, t):
        a, b, c, d = (p[t[:, k]] for k in range(4))
        return np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))).sum() / 6

    bnd = fea.tetra._boundary_facets(t)
    p2, t2, m2, (bnd2,) = fea.tetra._split(points, t, None, [bnd])
    # a sum of ~ 1e3 positive tetrahedron volumes, each split into 8 exactly (midpoints): the two
    # sums differ by ~ n EPS relative at most (rel 1e-12; measured identical)
    assert volume(p2, t2) == pytest.approx(volume(points, t), rel=1e-12)
    assert len(t2) == 8 * len(t) and len(bnd2) == 4 * len(bnd)
    assert {tuple(f) for f in np.sort(bnd2, axis=1)} == \
        {tuple(f) for f in fea.tetra._boundary_facets(t2)}
    r = link_compliance_fea(MeshFile(path, "root", "tip"), E, NU)
    assert not r.mesh["curved"]                          # straight edges: faceted cylinder


def test_step_brep_and_stl_files(tmp_path):
    L, w, h = 100.0, 10.0, 8.0
    gmsh = gmsh_session()
    try:
        gmsh.model.add("box")
        gmsh.model.occ.addBox(0, -w / 2, -h / 2, L, w, h)
        gmsh.model.occ.synchronize()
        gmsh.write(str(tmp_path / "box.brep"))
        gmsh.write(str(tmp_path / "box.step"))
        gmsh.option.setNumber("Mesh.MeshSizeMax", 20.0)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "box.stl"))
    finally:
        gmsh.finalize()
    ref = link_compliance_fea(Bar(L, w, h), E, NU, mesh_size=4.0).compliance
    for name in ("box.brep", "box.step", "box.stl"):
        r = link_compliance_fea(MeshFile(tmp_path / name, "x=min", f"x={L}"), E, NU, mesh_size=4.0)
        # CAD formats keep the geometry to ~ 1e-12 (STL's float32 to ~ 1e-6 relative: abs 1e-6).
        # The BREP gives the very same mesh (measured 6e-12), STEP nearly (1.4e-5); the STL is
        # re-meshed from its own triangulation, so the two results differ by their discretisation
        # errors, each ~ 1 % at this size: measured 0.9 %, i.e. 0.9 of the old rtol 0.01, which a
        # mesher build with other rounding could exceed; rtol 0.02
        assert r.reference == pytest.approx([L, 0, 0], abs=1e-6)
        np.testing.assert_allclose(np.diag(r.compliance), np.diag(ref), rtol=0.02, err_msg=name)


def test_reference_point_override_moves_the_compliance(tmp_path):
    path = write_cylinder_msh(tmp_path / "link.msh", size=6.0)
    r0 = link_compliance_fea(MeshFile(path, "root", "tip"), E, NU)
    r1 = link_compliance_fea(MeshFile(path, "root", "tip", reference=(160.0, 0, 0)), E, NU)
    # a rigid 10 mm offset along x: t' = t + theta x (p' - p) -> ty' = ty + 10 rz, tz' = tz - 10 ry
    X = np.eye(6)
    X[1, 5], X[2, 4] = 10.0, -10.0
    # Two FE solves (the rigid coupling differs), each with round-off ~ 1e-11 of |C| normwise.
    # The old atol 1e-12 |C| made the ty-tz coupling (1e-4 of |C|: mesh asymmetry, not zero)
    # carry rtol 1e-8: measured 6.7e-9 (Haswell), 7.1e-9 (Sandybridge), 1.8e-9 (Prescott) of it,
    # i.e. 1.5x from failing. Bound it by the solves' own round-off estimate instead: 100 x their
    # asymmetry (2e-12 -> 2e-10 |C|; measured error 9e-12 |C|, 20x below).
    noise = 100 * max(r0.asymmetry, r1.asymmetry, EPS)
    np.testing.assert_allclose(r1.compliance, X @ r0.compliance @ X.T, rtol=1e-8,
                               atol=noise * np.abs(r1.compliance).max())


# -- bad input ------------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    with pytest.raises(MeshFileError, match="does not exist"):
        link_compliance_fea(MeshFile(tmp_path / "nope.msh", "a", "b"), E, NU)


def test_file_without_volume(tmp_path):
    # a .msh whose physical groups are surfaces only: gmsh saves no tetrahedra
    path = write_cylinder_msh(tmp_path / "skin.msh", volume_group=False, size=8.0, order=1)
    with pytest.raises(MeshFileError, match="has no volume"):
        link_compliance_fea(MeshFile(path, "root", "tip"), E, NU)
    # an open STL surface (one square) encloses nothing
    gmsh = gmsh_session()
    try:
        gmsh.model.add("sq")
        gmsh.model.occ.addRectangle(0, 0, 0, 10, 10)
        gmsh.model.occ.synchronize()
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "open.stl"))
    finally:
        gmsh.finalize()
    with pytest.raises(MeshFileError, match="has no volume"):
        link_compliance_fea(MeshFile(tmp_path / "open.stl", "x=0", "x=10"), E, NU, mesh_size=3.0)


def test_interface_not_found(tmp_path):
    path = write_cylinder_msh(tmp_path / "link.msh", size=8.0, order=1)
    with pytest.raises(InterfaceNotFoundError, match="interface region 'tipp' not found; surface "
                                                     "groups in the mesh: root, tip"):
        link_compliance_fea(MeshFile(path, "root", "tipp"), E, NU)
    with pytest.raises(InterfaceNotFoundError, match="fixed region 'y=100' not found: no boundary"):
        link_compliance_fea(MeshFile(path, "y=100", "tip"), E, NU)
    with pytest.raises(InterfaceNotFoundError, match="not a surface group"):
        link_compliance_fea(MeshFile(path, "root", "link"), E, NU)


@pytest.mark.parametrize("nu", [0.5, -1.0, 0.7, -1.5, float("nan")])
def test_poisson_ratio_out_of_range(nu):
    with pytest.raises(FEAError, match=r"nu must lie in \(-1, 0.5\)"):
        link_compliance_fea(Bar(100, 10, 10), E, nu)


@pytest.mark.parametrize("kwargs, match", [
    ({"E": 0.0}, "Young's modulus"),
    ({"order": 3}, "element order must be 1 or 2"),
    ({"refine": -1}, "refine must be a non-negative integer"),
    ({"mesh_size": -2.0}, "mesh_size must be a positive number"),
])
def test_bad_options(kwargs, match):
    args = {"E": E, "nu": NU, **kwargs}
    with pytest.raises(FEAError, match=match):
        link_compliance_fea(Bar(100, 10, 10), args.pop("E"), args.pop("nu"), **args)


def test_bad_geometries():
    with pytest.raises(FEAError, match="inner diameter 20 must be less than the outer"):
        Tube(100, 20, 20)
    with pytest.raises(FEAError, match="diameter must be a positive number"):
        Cylinder(100, -1)
    with pytest.raises(FEAError, match="unknown geometry"):
        link_compliance_fea("a bar", E, NU)
    assert issubclass(FEAError, ModelError) and issubclass(FEAError, PkmstiffError)


def test_link_not_fixed_is_singular(tmp_path):
    """Two separate blocks: the fixed face on one, the interface on the other."""
    gmsh = gmsh_session()
    path = tmp_path / "apart.msh"
    try:
        gmsh.model.add("apart")
        gmsh.model.occ.addBox(0, 0, 0, 20, 10, 10)
        gmsh.model.occ.addBox(30, 0, 0, 20, 10, 10)
        gmsh.model.occ.synchronize()
        name_faces(gmsh, {"root": lambda c: abs(c[0]) < 1e-6,
                          "tip": lambda c: abs(c[0] - 50) < 1e-6})
        gmsh.model.setPhysicalName(3, gmsh.model.addPhysicalGroup(3, [1, 2]), "link")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 5.0)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    with pytest.raises(SingularFEAError, match="singular: the link is not fixed"):
        link_compliance_fea(MeshFile(path, "root", "tip"), E, NU)
    # fixed and interface on the same face: no rigid elimination possible
    with pytest.raises(FEAError, match="share .* nodes"):
        link_compliance_fea(MeshFile(path, "root", "x=0"), E, NU)


def test_missing_dependencies_are_reported(monkeypatch):
    monkeypatch.setitem(sys.modules, "gmsh", None)      # import gmsh -> ImportError
    with pytest.raises(FEADependencyError, match=r"install pkmstiff\[fea\]"):
        link_compliance_fea(Bar(100, 10, 10), E, NU)
    assert main(["link-fea", "bar", "--length", "100", "--width", "10", "--height", "10",
                 "--E", "70000", "--nu", "0.3"]) == 2


def test_import_pkmstiff_stays_light():
    code = ("import sys, pkmstiff, pkmstiff.cli, pkmstiff.links.fea; pkmstiff.cli.build_parser(); "
            "print('skfem' in sys.modules or 'gmsh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- command line and robot files -----------------------------------------------------------------
def test_cli_json_contract(capsys):
    rc = main(["link-fea", "cylinder", "--length", "300", "--diameter", "20", "--E", "70000",
               "--nu", "0.33", "--json"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert {"compliance", "stiffness", "mesh"} <= set(doc)
    C, K = np.array(doc["compliance"]), np.array(doc["stiffness"])
    assert C.shape == K.shape == (6, 6)
    # K is the (symmetrised) inverse of C: residual EPS cond(C) ~ 1e-13 (measured 2e-13; atol
    # 1e-9); the mesh size d / 3 is plain arithmetic; the asymmetry is round-off (~ 1e-12)
    np.testing.assert_allclose(K @ C, np.eye(6), atol=1e-9)
    m = doc["mesh"]
    assert isinstance(m["nodes"], int) and isinstance(m["elements"], int)
    assert isinstance(m["size"], float) and m["size"] == pytest.approx(20 / 3)
    err = relative_errors(C, circle_beam(300.0, 20.0))
    assert max(abs(e) for e in err.values()) < 0.02
    assert doc["asymmetry"] < 1e-8 and doc["refinement"][0]["change"] is None


def test_cli_human_output_and_errors(capsys, tmp_path):
    rc = main(["link-fea", "bar", "--length", "100", "--width", "10", "--height", "8", "--E",
               "70000", "--nu", "0.33", "--size", "4", "--refine", "1", "--refine-factor", "1.5"])
    out = capsys.readouterr().out
    assert rc == 0
    for text in ("compliance C", "stiffness K = C^-1", "mesh convergence", "beam theory",
                 "Euler-B.", "Timoshenko", "asymmetry"):
        assert text in out
    rc = main(["link-fea", "mesh", str(tmp_path / "none.step"), "--fixed", "x=0",
               "--interface", "x=1", "--E", "70000", "--nu", "0.3"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "does not exist" in err
    rc = main(["link-fea", "cylinder", "--length", "300", "--diameter", "20", "--E", "70000",
               "--nu", "0.5"])
    err = capsys.readouterr().err
    assert rc == 2 and "nu must lie in (-1, 0.5)" in err and err.count("\n") == 1


def test_output_file_feeds_a_robot_file(tmp_path, capsys):
    """link-fea --output, then springs: leg: {file: leg.json} in a robot file."""
    msh = write_cylinder_msh(tmp_path / "leg.msh", size=8.0)
    out = tmp_path / "data" / "leg.json"
    out.parent.mkdir()
    rc = main(["link-fea", "mesh", str(msh), "--fixed", "root", "--interface", "tip", "--E",
               "70000", "--nu", "0.33", "--output", str(out)])
    assert rc == 0 and "written to" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    robot = {"format": "pkmstiff/1",
             "springs": {"leg": {"file": "data/leg.json"}},
             "chains": [{"name": "arm", "elements": [{"fixed": {"tx": 150.0}}, {"spring": "leg"}]}]}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(robot), encoding="utf-8")
    r = pkmstiff.load(path)
    K = next(b for b in r.chains[0].springs if b.name == "leg").stiffness
    # the file's stiffness read back (JSON round-trips exactly; the reader symmetrises an already
    # symmetric matrix): identical; its inverse is the compliance entrywise to EPS times the
    # scaling-invariant (Skeel) condition, ~ 10 for a beam-like link whose physical cond ~ 1e6
    # comes from units (measured 2.5e-15 |C|; rtol 1e-8, atol 1e-12 |C|)
    np.testing.assert_allclose(K, np.array(doc["stiffness"]), rtol=1e-12)
    np.testing.assert_allclose(np.linalg.inv(K), np.array(doc["compliance"]), rtol=1e-8,
                               atol=1e-12 * np.abs(doc["compliance"]).max())
