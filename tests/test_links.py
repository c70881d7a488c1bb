"""Link models: cross-sections, beam compliance (Euler-Bernoulli, Timoshenko, rotated sections),
multi-beam links and robot-file springs (``beam``, ``multibeam``, ``file``, ``scale``).

The truth in every test is derived here, independently of the code under test: textbook section
formulas written in another form (parallel-axis sums, Bredt's 4 A_m^2 t / s, the Saint-Venant
series), the cantilever compliance as the integral of the section compliance transferred to the tip
(virtual work), and the multi-beam compliance as sum_i A_i C_i A_i^T with the rigid-body adjoints A_i
built from plain 4x4 products. No number printed by the library is pasted back.
"""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest
import yaml
from scipy.linalg import block_diag
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import RobotFileError
from pkmstiff.links import sections as sec
from pkmstiff.links.beams import (beam_compliance, euler_bernoulli_compliance, shear_modulus,
                                  timoshenko_compliance)
from pkmstiff.links.multibeam import BeamSegment, multibeam_compliance
from pkmstiff.robotfile import robot_from_dict

from helpers import eps_tol, ref_elementary, rigid

E, NU = 70000.0, 0.33
G = E / (2 * (1 + NU))
TX, TY, TZ, RX, RY, RZ = range(6)

# Tolerances in this module (see tests/helpers.py, "tolerances"):
#  * section properties and beam compliances are closed-form scalar expressions (no BLAS, no
#    iteration), written in another but equivalent form here: they differ by a few ulps, rel 1e-14
#    (45 EPS), 1e-13 where a difference of close terms loses a digit (D^4 - d^4, parallel-axis
#    sums); pytest.approx's default rel 1e-6 where the value is a plain product or copy;
#  * approximations (thin-walled limits, Roark's torsion formula, rounded textbook tables) have
#    the approximation's own error bound, stated with each;
#  * 6x6 products, inverses and sums of adjoint-transferred compliances: round-off EPS times the
#    condition of the (physical-unit) compliance, cond ~ 1e6 for these beams (axial vs bending),
#    so rtol 1e-12..1e-9 leaves 10x..1e4x depending on the number of stages (stated with each).


def rel(a, b):
    """Largest difference relative to the largest entry of b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / np.abs(b).max())


def skew(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)


def rot6(R):
    """Twist/wrench rotation blockdiag(R, R)."""
    return block_diag(R, R)


# =================================================================================================
# Sections
# =================================================================================================
def saint_venant_rectangle(a, b, terms=200):
    """Exact torsion constant of a solid a x b rectangle (a >= b) from the Saint-Venant series:
    J = a b^3 / 3 (1 - 192/pi^5 (b/a) sum_{n odd} tanh(n pi a / (2 b)) / n^5)."""
    a, b = max(a, b), min(a, b)
    n = np.arange(1, 2 * terms, 2, dtype=float)
    # the series' tail after 200 terms is < 400^-4 ~ 4e-11 relative: exact for the 5e-3 checks
    s = np.sum(np.tanh(n * np.pi * a / (2 * b)) / n**5)
    return a * b**3 / 3 * (1 - 192 / np.pi**5 * (b / a) * s)


def test_circle_properties_and_cowper_shear():
    d = 20.0
    s = sec.circle(d)
    r = d / 2
    # closed forms in another order: a few ulps, rel 1e-14 (module note)
    assert s.A == pytest.approx(np.pi * r**2, rel=1e-14)
    assert s.Iy == pytest.approx(np.pi * r**4 / 4, rel=1e-14)       # polar 2I = pi r^4 / 2
    assert s.Iz == s.Iy
    assert s.J == pytest.approx(np.pi * r**4 / 2, rel=1e-14)
    # Cowper (1966): k = 6(1+nu)/(7+6nu); 6/7 at nu = 0, 0.886 for nu = 0.3
    assert s.shear_coefficients(0.0) == pytest.approx((6 / 7, 6 / 7), rel=1e-14)
    assert s.shear_coefficients(0.3)[0] == pytest.approx(7.8 / 8.8, rel=1e-14)


def test_tube_properties_and_shear_limits():
    D, d = 30.0, 24.0
    s = sec.tube(D, d)
    # closed forms; D^4 - d^4 with d/D = 0.8 loses half a digit: rel 1e-13 for Iy
    assert s.A == pytest.approx(np.pi * (D**2 - d**2) / 4, rel=1e-14)
    assert s.Iy == pytest.approx(sec.circle(D).Iy - sec.circle(d).Iy, rel=1e-13)
    assert s.Iz == s.Iy
    assert s.J == pytest.approx(2 * s.Iy, rel=1e-14)
    # thin-walled limit: J -> 2 pi r_m^3 t (Bredt for a circle), k -> 2(1+nu)/(4+3nu) (1/2 at nu=0)
    thin = sec.tube(100.0, 99.0)
    rm, t = 99.5 / 2, 0.5
    # the thin-walled forms are first terms of expansions in t / r_m = 0.01: exact J differs
    # from Bredt's by (t / 2 r_m)^2 ~ 2.5e-5 relative (rel 1e-4), Cowper's k by O(t / r_m) (1e-3)
    assert thin.J == pytest.approx(2 * np.pi * rm**3 * t, rel=1e-4)
    for nu in (0.0, 0.3):
        assert thin.shear_coefficients(nu)[0] == pytest.approx(2 * (1 + nu) / (4 + 3 * nu), rel=1e-3)
    # inner = 0 is the solid circle, shear coefficient included
    solid = sec.tube(D, 0.0)
    assert (solid.A, solid.Iy, solid.J) == pytest.approx((sec.circle(D).A, sec.circle(D).Iy,
                                                          sec.circle(D).J), rel=1e-14)
    assert solid.shear_coefficients(0.3) == pytest.approx(sec.circle(D).shear_coefficients(0.3))
    # Cowper's hollow-circle coefficient at m = d/D = 0.8, nu = 0.3, written out
    m2, nu = 0.64, 0.3
    k = 6 * 1.3 * (1 + m2) ** 2 / ((7 + 1.8) * (1 + m2) ** 2 + (20 + 3.6) * m2)
    assert s.shear_coefficients(nu)[0] == pytest.approx(k, rel=1e-14)


def test_rectangle_properties():
    w, h = 40.0, 30.0   # width along local y, height along local z
    s = sec.rectangle(w, h)
    # exact products (approx's default rel 1e-6 is only a bound), closed forms to a few ulps
    assert s.A == pytest.approx(1200.0)
    assert s.Iy == pytest.approx(40 * 30**3 / 12)   # about y: the z extent is cubed
    assert s.Iz == pytest.approx(30 * 40**3 / 12)
    # the torsion constant written out for 40 x 30 (docs/robot-file.md): 194385.06
    J = 40 * 30**3 * (1 / 3 - 0.21 * 0.75 * (1 - 0.75**4 / 12))
    assert s.J == pytest.approx(J, rel=1e-14)
    assert s.J == pytest.approx(194385.06, abs=0.01)
    # Cowper: k = 10(1+nu)/(12+11nu), 5/6 at nu = 0
    assert s.shear_coefficients(0.0) == pytest.approx((5 / 6, 5 / 6), rel=1e-14)
    assert s.shear_coefficients(0.3)[1] == pytest.approx(13 / 15.3, rel=1e-14)


@pytest.mark.parametrize("ratio", [1.0, 1.5, 2.0, 3.0, 5.0, 10.0, 50.0])
def test_rectangle_torsion_constant_against_saint_venant_series(ratio):
    """Roark's approximation used by the library against the exact series; the textbook
    beta = J / (a b^3) for a square is 0.1406, for 2:1 0.229, for 10:1 0.312."""
    a, b = 10.0 * ratio, 10.0
    exact = saint_venant_rectangle(a, b)
    # Roark's approximation is documented to 0.5 % (worst 0.4 % near 1.15:1): rel 5e-3 is that
    # claim, not round-off; the textbook betas are rounded to 4 digits (abs 6e-4 covers it)
    assert sec.rectangle(a, b).J == pytest.approx(exact, rel=5e-3)
    assert sec.rectangle(b, a).J == sec.rectangle(a, b).J     # symmetric in the sides
    # over all aspect ratios the approximation stays within 0.5 % (worst near 1.15:1)
    worst = max(abs(sec.rectangle(10.0 * x, 10.0).J / saint_venant_rectangle(10.0 * x, 10.0) - 1)
                for x in np.geomspace(1.0, 100.0, 60))
    assert worst < 5e-3
    table = {1.0: 0.1406, 2.0: 0.229, 10.0: 0.312}
    if ratio in table:
        assert exact / (a * b**3) == pytest.approx(table[ratio], abs=6e-4)


def test_rectangular_tube_bredt():
    w, h, t = 40.0, 20.0, 2.0
    s = sec.rectangular_tube(w, h, t)
    # area and second moments as outer minus inner rectangle
    assert s.A == pytest.approx(40 * 20 - 36 * 16)
    assert s.Iy == pytest.approx((40 * 20**3 - 36 * 16**3) / 12)
    assert s.Iz == pytest.approx((20 * 40**3 - 16 * 36**3) / 12)
    # Bredt: J = 4 A_m^2 t / s with the mid-line area A_m and perimeter s
    Am, perimeter = (w - t) * (h - t), 2 * ((w - t) + (h - t))
    assert s.J == pytest.approx(4 * Am**2 * t / perimeter, rel=1e-14)
    # shear areas: the walls parallel to the force (2 w t for a force along y, 2 h t along z)
    assert s.shear_coefficients(0.3) == pytest.approx((2 * w * t / s.A, 2 * h * t / s.A))
    # a thin square box: k = 1/2 with this rule; Cowper's 20(1+nu)/(48+39nu) is 0.436 at nu = 0.3
    box = sec.rectangular_tube(100.0, 100.0, 1.0)
    # the rule's k = 2 w t / A -> 1/2 for a thin square box, here (t = 1 %) within 2 %; Cowper's
    # different formula only to 20 % (both are approximations of the shear distribution)
    assert box.shear_coefficients(0.3)[0] == pytest.approx(0.5, rel=0.02)
    assert box.shear_coefficients(0.3)[0] == pytest.approx(20 * 1.3 / (48 + 11.7), rel=0.2)
    # a thin-walled box is much stiffer in torsion than the same walls cut open (sum b t^3 / 3)
    open_J = 2 * (w - t) * t**3 / 3 + 2 * (h - t) * t**3 / 3
    assert s.J > 30 * open_J


def test_i_section_by_parallel_axis():
    b, h, tf, tw = 100.0, 200.0, 10.0, 6.0
    s = sec.i_section(b, h, tf, tw)
    hw = h - 2 * tf
    # exact sums of products (default rel 1e-6 only a bound); parallel-axis sums to ~ 10 ulps
    assert s.A == pytest.approx(2 * b * tf + hw * tw)
    # strong axis y (height along z): flanges by the parallel-axis theorem plus the web
    Iy = 2 * (b * tf**3 / 12 + b * tf * ((h - tf) / 2) ** 2) + tw * hw**3 / 12
    assert s.Iy == pytest.approx(Iy, rel=1e-13)
    assert s.Iz == pytest.approx(2 * tf * b**3 / 12 + hw * tw**3 / 12, rel=1e-13)
    assert s.Iy > 5 * s.Iz
    # open thin-walled torsion: sum of b t^3 / 3 over the flanges and the web (mid-line length h - tf)
    assert s.J == pytest.approx((2 * b * tf**3 + (h - tf) * tw**3) / 3, rel=1e-13)
    ky, kz = s.shear_coefficients(0.3)
    assert kz == pytest.approx(hw * tw / s.A)                # the web carries shear along z
    assert ky == pytest.approx(5 / 6 * 2 * b * tf / s.A)     # the flanges (as rectangles) along y


def test_custom_section_and_defaults():
    s = sec.custom(A=100.0, Iy=2000.0, Iz=3000.0, J=4000.0)
    assert (s.A, s.Iy, s.Iz, s.J) == (100.0, 2000.0, 3000.0, 4000.0)
    assert s.shear_coefficients(0.3) == (5 / 6, 5 / 6)
    assert sec.custom(1, 1, 1, 1, ky=0.5, kz=0.7).shear_coefficients(0.0) == (0.5, 0.7)


@pytest.mark.parametrize("make, match", [
    (lambda: sec.circle(0.0), "diameter must be a positive number"),
    (lambda: sec.circle(-1.0), "diameter must be a positive number"),
    (lambda: sec.tube(10.0, 10.0), "inner diameter must satisfy"),
    (lambda: sec.tube(10.0, -1.0), "inner diameter must satisfy"),
    (lambda: sec.rectangle(10.0, float("nan")), "height must be a positive number"),
    (lambda: sec.rectangular_tube(10.0, 20.0, 5.0), "less than half the smaller side"),
    (lambda: sec.i_section(100.0, 20.0, 10.0, 5.0), "2 \\* flange < height"),
    (lambda: sec.i_section(10.0, 200.0, 10.0, 12.0), "web < width"),
    (lambda: sec.custom(1.0, 1.0, 1.0, 0.0), "J must be a positive number"),
    (lambda: sec.custom(1.0, 1.0, 1.0, 1.0, ky=2.0), "shear coefficients must lie in"),
    (lambda: sec.custom(1.0, 1.0, 1.0, 1.0, kz=-0.5), "kz must be a positive number"),
])
def test_bad_sections(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# =================================================================================================
# Beams
# =================================================================================================
def cantilever_by_virtual_work(L, E, G, s, shear=True, nu=None):
    """Tip compliance as the integral over the beam of the section compliance transferred to the tip:
    C = int_0^L A(x) c A(x)^T dx, A(x) the rigid transfer of a twist of the section at x (local axes)
    to the tip point, c = diag(1/EA, 1/(ky G A), 1/(kz G A), 1/GJ, 1/EIy, 1/EIz). Gauss-Legendre
    with 4 points is exact (the integrand is quadratic in x)."""
    ky, kz = s.shear_coefficients(E / (2 * G) - 1 if nu is None else nu)
    c = np.diag([1 / (E * s.A), 1 / (ky * G * s.A) if shear else 0.0,
                 1 / (kz * G * s.A) if shear else 0.0, 1 / (G * s.J), 1 / (E * s.Iy), 1 / (E * s.Iz)])
    xg, wg = np.polynomial.legendre.leggauss(4)
    C = np.zeros((6, 6))
    for xi, wi in zip(xg, wg):
        x = 0.5 * L * (xi + 1)
        A = np.eye(6)
        A[:3, 3:] = -skew([L - x, 0.0, 0.0])   # v_tip = v + w x (tip - section)
        C += 0.5 * L * wi * A @ c @ A.T
    return C


def test_euler_bernoulli_every_term_by_hand():
    L, s = 250.0, sec.rectangle(12.0, 20.0)
    C = euler_bernoulli_compliance(L, E, G, s)
    expected = np.zeros((6, 6))
    expected[TX, TX] = L / (E * 12 * 20)
    expected[TY, TY] = L**3 / (3 * E * (20 * 12**3 / 12))   # deflection along y bends about z
    expected[TZ, TZ] = L**3 / (3 * E * (12 * 20**3 / 12))
    expected[RX, RX] = L / (G * s.J)
    expected[RY, RY] = L / (E * (12 * 20**3 / 12))
    expected[RZ, RZ] = L / (E * (20 * 12**3 / 12))
    expected[TY, RZ] = expected[RZ, TY] = +L**2 / (2 * E * (20 * 12**3 / 12))
    expected[TZ, RY] = expected[RY, TZ] = -L**2 / (2 * E * (12 * 20**3 / 12))
    # closed form against closed form: a few ulps (rtol 1e-14 = 45 EPS)
    np.testing.assert_allclose(C, expected, rtol=1e-14, atol=0)
    # the same from virtual work, which also fixes the signs: a tip force along +y turns the tip
    # about +z, a force along +z turns it about -y. A 4-point Gauss sum of 6x6 products (exact for
    # the quadratic integrand): ~ 20 roundings per entry, 1e-12 normwise (measured 1e-16)
    np.testing.assert_allclose(C, cantilever_by_virtual_work(L, E, G, s, shear=False),
                               rtol=1e-12, atol=1e-12 * np.abs(C).max())
    assert C[RZ, TY] > 0 and C[RY, TZ] < 0
    assert np.all(np.linalg.eigvalsh(C) > 0)


@pytest.mark.parametrize("section", [sec.circle(15.6), sec.rectangle(40.0, 30.0),
                                     sec.tube(30.0, 24.0), sec.rectangular_tube(40.0, 20.0, 2.0),
                                     sec.i_section(100.0, 200.0, 10.0, 6.0)],
                         ids=["circle", "rectangle", "tube", "rectangular_tube", "i_section"])
def test_timoshenko_against_virtual_work(section):
    L = 180.0
    C = timoshenko_compliance(L, E, G, section)
    # as above: Gauss sums, normwise 1e-12 (measured 1e-16)
    np.testing.assert_allclose(C, cantilever_by_virtual_work(L, E, G, section, shear=True),
                               rtol=1e-12, atol=1e-12 * np.abs(C).max())


def test_timoshenko_differs_by_exactly_the_shear_term():
    L, s = 50.0, sec.circle(20.0)                     # a stubby beam: L/d = 2.5
    eb = euler_bernoulli_compliance(L, E, G, s)
    ti = timoshenko_compliance(L, E, G, s)
    k = 6 * (1 + NU) / (7 + 6 * NU)                   # Cowper, nu recovered from E and G
    shear = L / (k * G * s.A)
    diff = ti - eb
    expected = np.zeros((6, 6))
    expected[TY, TY] = expected[TZ, TZ] = shear
    # the difference of two closed forms loses the digits of eb / shear ~ 10: rtol 1e-12 (450
    # EPS); the other entries cancel to round-off of eb's entries (~ 1e-16 x eb ~ 1e-17 shear)
    np.testing.assert_allclose(diff, expected, rtol=1e-12, atol=1e-15 * shear)
    assert shear / eb[TY, TY] > 0.05                  # 9 %: not negligible for this beam


def test_timoshenko_tends_to_euler_bernoulli_like_d_over_L_squared():
    d = 10.0
    s = sec.circle(d)
    k = s.shear_coefficients(E / (2 * G) - 1)[0]
    ratios = []
    for slenderness in (2.0, 20.0, 200.0, 2000.0):
        L = slenderness * d
        eb, ti = euler_bernoulli_compliance(L, E, G, s), timoshenko_compliance(L, E, G, s)
        r = (ti[TY, TY] - eb[TY, TY]) / eb[TY, TY]
        # shear / bending = (L / (k G A)) / (L^3 / (3 E I)) = 3 E d^2 / (16 k G L^2) for a circle.
        # r = (ti - eb) / eb: ti = eb + shear is rounded once (|err| <= EPS/2 |eb|), so r is off by
        # up to ~ EPS / r relative (1.6e-9 at slenderness 2000, where 3.3e-10 is measured):
        # rel = 10 EPS (1 + 1/r), and abs=0 (approx's default abs 1e-12 would dwarf r ~ 1e-7)
        assert r == pytest.approx(3 * E * d**2 / (16 * k * G * L**2), rel=eps_tol(1 + 1 / r, 10),
                                  abs=0)
        assert rel(ti, eb) <= r                       # no other term differs
        ratios.append(r)
    ratios = np.array(ratios)
    # consecutive ratios: the two errors add
    for r0, r1 in zip(ratios[:-1], ratios[1:]):
        assert r0 / r1 == pytest.approx(100.0, rel=eps_tol(2 + 1 / r0 + 1 / r1, 10), abs=0)
    assert ratios[-1] < 1e-6


def test_beam_compliance_models():
    L, s = 300.0, sec.rectangle(10.0, 30.0)
    np.testing.assert_array_equal(beam_compliance(L, E, G, s), euler_bernoulli_compliance(L, E, G, s))
    # the same function: identical (rtol 1e-15 is just below 5 ulps)
    np.testing.assert_allclose(beam_compliance(L, E, G, s, model="timoshenko"),
                               timoshenko_compliance(L, E, G, s), rtol=1e-15)
    with pytest.raises(ValueError, match="unknown beam model 'bernoulli'"):
        beam_compliance(L, E, G, s, model="bernoulli")
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(ValueError, match="length must be a positive number"):
            euler_bernoulli_compliance(bad, E, G, s)
    with pytest.raises(ValueError, match="E must be a positive number"):
        euler_bernoulli_compliance(L, -E, G, s)


@pytest.mark.parametrize("model", ["euler-bernoulli", "timoshenko"])
def test_rotated_section_90_degrees_swaps_width_and_height(model):
    L = 200.0
    turned = beam_compliance(L, E, G, sec.rectangle(10.0, 30.0), model=model, rotation=np.pi / 2)
    swapped = beam_compliance(L, E, G, sec.rectangle(30.0, 10.0), model=model)
    # a rotation by cos/sin of pi/2 (cos = 6e-17): products with an exactly orthogonal 6x6,
    # round-off ~ EPS |C|: rtol 1e-12 / atol 1e-13 |C| (measured ~ 1e-16)
    np.testing.assert_allclose(turned, swapped, rtol=1e-12, atol=1e-13 * np.abs(swapped).max())
    # half a turn maps y -> -y, z -> -z: every term (couplings included) is unchanged
    half = beam_compliance(L, E, G, sec.rectangle(10.0, 30.0), model=model, rotation=np.pi)
    plain = beam_compliance(L, E, G, sec.rectangle(10.0, 30.0), model=model)
    np.testing.assert_allclose(half, plain, rtol=1e-12, atol=1e-13 * np.abs(plain).max())


@pytest.mark.parametrize("angle", [0.3, -1.1, 2.5])
def test_rotated_section_general_angle(angle):
    L, s = 120.0, sec.i_section(60.0, 100.0, 8.0, 5.0)
    C0 = beam_compliance(L, E, G, s, model="timoshenko")
    C = beam_compliance(L, E, G, s, model="timoshenko", rotation=angle)
    T = rot6(Rotation.from_rotvec([angle, 0, 0]).as_matrix())
    # orthogonal similarity: round-off ~ 6 EPS |C| per entry (atol 1e-13 |C|, rtol 1e-12); the
    # trace is a sum of positive terms (rel 1e-13); eigenvalues of a symmetric 6x6 are perturbed
    # by <= EPS |C| (Weyl), i.e. relatively by EPS cond(C) ~ 1e-10 for the smallest at cond ~ 1e6:
    # rtol 1e-9 (measured 6e-14)
    np.testing.assert_allclose(C, T @ C0 @ T.T, rtol=1e-12, atol=1e-13 * np.abs(C0).max())
    assert np.trace(C) == pytest.approx(np.trace(C0), rel=1e-13)
    np.testing.assert_allclose(np.linalg.eigvalsh(C), np.linalg.eigvalsh(C0), rtol=1e-9)
    # axial and torsion terms do not depend on the section's angle; bending and shear couple y, z
    assert C[TX, TX] == pytest.approx(C0[TX, TX]) and C[RX, RX] == pytest.approx(C0[RX, RX])
    assert abs(C[TY, TZ]) > 1e-3 * C0[TY, TY]
    # a circle is the same at every angle
    circ = sec.circle(12.0)
    np.testing.assert_allclose(beam_compliance(L, E, G, circ, rotation=angle),
                               beam_compliance(L, E, G, circ), rtol=1e-12,
                               atol=1e-14 * beam_compliance(L, E, G, circ).max())


def test_shear_modulus_from_poisson_ratio():
    # one quotient: an ulp (approx's default rel 1e-6 is only a bound)
    assert shear_modulus(210000.0, 0.3) == pytest.approx(210000.0 / 2.6)
    assert shear_modulus(70000.0, 0.0) == pytest.approx(35000.0)
    for nu in (0.5, -1.0, 0.7):
        with pytest.raises(ValueError, match="Poisson's ratio"):
            shear_modulus(1.0, nu)


# =================================================================================================
# Multi-beam links
# =================================================================================================
def adjoint_to(frame_i, frame_end):
    """A_i mapping a twist of frame i (its own axes, at its origin) to the end frame (end axes, at the
    end origin): [[Re^T Ri, -Re^T [p_e - p_i]x Ri], [0, Re^T Ri]]."""
    Ri, pi = frame_i[:3, :3], frame_i[:3, 3]
    Re, pe = frame_end[:3, :3], frame_end[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = Re.T @ Ri
    A[:3, 3:] = -Re.T @ skew(pe - pi) @ Ri
    return A


def hand_multibeam(segments, after=np.eye(4)):
    """C_end = sum_i A_i C_i A_i^T, the segment tip frames from plain 4x4 products."""
    T, tips = np.eye(4), []
    for before, length, C in segments:
        T = T @ before @ ref_elementary(0, length)
        tips.append(T.copy())
    end = T @ after
    return sum(adjoint_to(Ti, end) @ C @ adjoint_to(Ti, end).T
               for Ti, (_, _, C) in zip(tips, segments)), end


@pytest.mark.parametrize("model", ["euler-bernoulli", "timoshenko"])
@pytest.mark.parametrize("n", [2, 3, 7])
def test_straight_multibeam_equals_single_beam(model, n):
    L, s = 310.25, sec.rectangle(14.0, 9.0)
    pieces = np.random.default_rng(n).uniform(0.5, 1.5, n)
    pieces *= L / pieces.sum()
    segs = [BeamSegment(li, beam_compliance(li, E, G, s, model=model)) for li in pieces]
    C, end = multibeam_compliance(segs)
    single = beam_compliance(L, E, G, s, model=model)
    # a sum of n <= 7 transferred compliances with lever arms up to L ~ 300 (A C A^T entries up
    # to L^2 |C|): round-off ~ n L^2-weighted EPS, ~ 1e-14 relative; rtol 1e-11 (measured 5e-16);
    # end frames: sums of lengths ~ 300, atol 1e-12 = 15 ulps of 300
    np.testing.assert_allclose(C, single, rtol=1e-11, atol=1e-12 * np.abs(single).max())
    np.testing.assert_allclose(end, ref_elementary(0, L), atol=1e-12)


def test_L_link_against_hand_derivation():
    """Segment 1 along x (length L1), a 90 degree turn about z, segment 2 along the new x (world y)."""
    L1, L2 = 200.0, 120.0
    s1, s2 = sec.rectangle(20.0, 16.0), sec.circle(12.0)
    C1, C2 = beam_compliance(L1, E, G, s1), beam_compliance(L2, E, G, s2)
    turn = ref_elementary(5, np.pi / 2)
    C, end = multibeam_compliance([BeamSegment(L1, C1), BeamSegment(L2, C2, before=turn)])
    # the end frame: at (L1, L2, 0), axes turned 90 degrees about z (atol 1e-12: ulps of 200)
    np.testing.assert_allclose(end, rigid(Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix(),
                                          [L1, L2, 0.0]), atol=1e-12)
    # the adjoints written out: segment 1's tip is at (L1, 0, 0) with root axes; in end axes
    # (x_e = y, y_e = -x, z_e = z) and at the end point, 1.5 m of lever arm r = (0, L2, 0)
    Re = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    A1 = np.zeros((6, 6))
    A1[:3, :3] = A1[3:, 3:] = Re.T
    A1[:3, 3:] = -Re.T @ np.array([[0, 0, L2], [0, 0, 0], [-L2, 0, 0]])   # -[r]x, r = (0, L2, 0)
    A2 = np.eye(6)                                                         # segment 2 ends there
    expected = A1 @ C1 @ A1.T + A2 @ C2 @ A2.T
    # two-term sums of exact products (entries 0, +-1, +-L2): round-off ~ EPS L2^2-weighted;
    # rtol 1e-11 normwise (measured 6e-16), rel 1e-12 for the scalar sums below (measured 7e-18)
    np.testing.assert_allclose(C, expected, rtol=1e-11, atol=1e-12 * np.abs(expected).max())
    # a scalar by hand: a force along z at the end bends both segments and twists segment 1 by
    # F L2 over L1: C_zz = L1^3/(3 E Iy1) + L1 L2^2/(G J1) + L2^3/(3 E Iy2)
    czz = L1**3 / (3 * E * s1.Iy) + L1 * L2**2 / (G * s1.J) + L2**3 / (3 * E * s2.Iy)
    assert C[TZ, TZ] == pytest.approx(czz, rel=1e-12)
    # a force along the end's x (world y) is axial for segment 2 and bends segment 1 in x-y:
    cxx = L1**3 / (3 * E * s1.Iz) + L2 / (E * s2.A)
    assert C[TX, TX] == pytest.approx(cxx, rel=1e-12)


def test_cranked_link_and_end_transform_against_adjoint_sum():
    rng = np.random.default_rng(7)
    segments = []
    for i in range(4):
        before = rigid(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(size=3) * 5)
        L = rng.uniform(40, 120)
        s = sec.rectangle(*rng.uniform(5, 15, 2))
        segments.append((before, L, beam_compliance(L, E, G, s, model="timoshenko",
                                                    rotation=rng.uniform(-1, 1))))
    after = rigid(Rotation.from_rotvec([0.2, -0.4, 0.9]).as_matrix(), [3.0, -2.0, 8.0])
    C, end = multibeam_compliance([BeamSegment(L, Ci, before) for before, L, Ci in segments],
                                  after=after)
    expected, end_ref = hand_multibeam(segments, after)
    # random cranks (rotations O(1), offsets ~ 5, lengths up to 120): 4x4 products with entries
    # up to ~ 500, round-off ~ 1e-13 (atol 1e-10); the compliance sum has lever arms ~ 500, so
    # its round-off relative to |C| is ~ 500^2 EPS / ... ~ 1e-12 at worst: rtol 1e-10 (measured
    # 5e-16)
    np.testing.assert_allclose(end, end_ref, atol=1e-10)
    np.testing.assert_allclose(C, expected, rtol=1e-10, atol=1e-11 * np.abs(expected).max())
    np.testing.assert_array_equal(C, C.T)
    assert np.all(np.linalg.eigvalsh(C) > 0)


# =================================================================================================
# Robot file: sections, beams, multibeam, file, scale
# =================================================================================================
def robot_doc(springs, materials=None):
    """A one-chain robot made of one 6-dof spring named 'link' (enough to span all six twists)."""
    return {
        "format": "pkmstiff/1",
        "materials": materials or {"alu": {"E": E, "nu": NU}},
        "springs": springs,
        "chains": [{"name": "arm", "elements": [{"fixed": {"tx": 100.0}}, {"spring": "link"}]}],
    }


def spring_of(robot, name="link"):
    return next(b for b in robot.chains[0].springs if b.name == name).stiffness


def write_robot(path, doc):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


@pytest.mark.parametrize("section, made", [
    ({"circle": {"diameter": 15.6}}, sec.circle(15.6)),
    ({"tube": {"outer": 30, "inner": 24}}, sec.tube(30.0, 24.0)),
    ({"rectangle": {"width": 40, "height": 30}}, sec.rectangle(40.0, 30.0)),
    ({"rectangular_tube": {"width": 40, "height": 20, "thickness": 2}},
     sec.rectangular_tube(40.0, 20.0, 2.0)),
    ({"i_section": {"width": 100, "height": 200, "flange": 10, "web": 6}},
     sec.i_section(100.0, 200.0, 10.0, 6.0)),
    ({"custom": {"A": 100, "Iy": 900, "Iz": 1600, "J": 1200, "ky": 0.6, "kz": 0.7}},
     sec.custom(100.0, 900.0, 1600.0, 1200.0, 0.6, 0.7)),
], ids=["circle", "tube", "rectangle", "rectangular_tube", "i_section", "custom"])
def test_file_beam_sections_models_rotation(section, made):
    beam = {"length": 150, "material": "alu", "section": section, "model": "timoshenko",
            "rotation": "30deg"}
    K = spring_of(robot_from_dict(robot_doc({"link": {"beam": beam}})))
    C = cantilever_by_virtual_work(150.0, E, G, made, shear=True, nu=NU)
    T = rot6(Rotation.from_rotvec([np.pi / 6, 0, 0]).as_matrix())
    expected = np.linalg.inv(T @ C @ T.T)
    # inverse of a compliance with cond ~ 1e6 (physical units, axial vs bending): round-off
    # ~ EPS cond ~ 2e-10 relative on the small entries at worst (measured 3e-15): rtol 1e-9
    np.testing.assert_allclose(K, expected, rtol=1e-9, atol=1e-10 * np.abs(expected).max())


def test_file_material_with_nu_gives_G():
    """{E, nu} and {E, G = E/(2(1+nu))} give the same beam; the torsion term shows G."""
    beam = {"length": 200, "material": "m", "section": {"circle": {"diameter": 10}}}
    K_nu = spring_of(robot_from_dict(robot_doc({"link": {"beam": beam}},
                                               {"m": {"E": 2.1e5, "nu": 0.3}})))
    K_G = spring_of(robot_from_dict(robot_doc({"link": {"beam": beam}},
                                              {"m": {"E": 2.1e5, "G": 2.1e5 / 2.6}})))
    # G = E / (2 (1 + nu)) computed in one order or another: an ulp or two of G, times the
    # inverse's cond for the entries that mix G with the rest (only the torsion term, decoupled)
    np.testing.assert_allclose(K_nu, K_G, rtol=1e-12)
    assert K_nu[RX, RX] == pytest.approx((2.1e5 / 2.6) * (np.pi * 10**4 / 32) / 200, rel=1e-12)


def test_file_default_model_is_euler_bernoulli_and_rotation_in_rad():
    doc = robot_doc({"link": {"beam": {"length": 150, "material": "alu",
                                       "section": {"rectangle": {"width": 10, "height": 30}},
                                       "rotation": float(np.pi / 2)}}})
    K = spring_of(robot_from_dict(doc))
    C = euler_bernoulli_compliance(150.0, E, G, sec.rectangle(30.0, 10.0))
    # rotation by pi/2 then inversion (cond ~ 1e6): as for the sections above, rtol 1e-9
    np.testing.assert_allclose(K, np.linalg.inv(C), rtol=1e-9, atol=1e-10 * np.abs(K).max())


def test_file_straight_multibeam_equals_beam():
    sect = {"rectangle": {"width": 14, "height": 9}}
    beam = {"material": "alu", "section": sect, "model": "timoshenko"}
    doc = robot_doc({
        "link": {"multibeam": [{"beam": dict(beam, length=100)}, {"beam": dict(beam, length=60.25)},
                               {"beam": dict(beam, length=150)}]},
        "single": {"beam": dict(beam, length=310.25)},
    })
    r = robot_from_dict(doc)
    # the same block looked up twice: identical (default rtol 1e-7 only a bound)
    np.testing.assert_allclose(spring_of(r), r.chains[0].springs[0].stiffness)
    single = np.linalg.inv(timoshenko_compliance(310.25, E, G, sec.rectangle(14.0, 9.0)))
    # a 3-segment sum then inversion, cond ~ 1e6: rtol 1e-9 (measured 5e-16)
    np.testing.assert_allclose(spring_of(r), single, rtol=1e-9, atol=1e-10 * np.abs(single).max())


def test_file_L_multibeam_against_hand_derivation():
    L1, L2 = 200.0, 120.0
    doc = robot_doc({"link": {"multibeam": [
        {"beam": {"length": L1, "material": "alu",
                  "section": {"rectangle": {"width": 20, "height": 16}}}},
        {"fixed": {"rz": "90deg"}},
        {"beam": {"length": L2, "material": "alu", "section": {"circle": {"diameter": 12}},
                  "rotation": "45deg"}},
        {"fixed": [{"rz": "-90deg"}, {"tx": 5.0}]},     # end frame: root axes, 5 mm past the tip
    ]}})
    K = spring_of(robot_from_dict(doc))
    C1 = euler_bernoulli_compliance(L1, E, G, sec.rectangle(20.0, 16.0))
    C2 = euler_bernoulli_compliance(L2, E, G, sec.circle(12.0))      # a circle: rotation is moot
    segments = [(np.eye(4), L1, C1), (ref_elementary(5, np.pi / 2), L2, C2)]
    after = ref_elementary(5, -np.pi / 2) @ ref_elementary(0, 5.0)
    C, _ = hand_multibeam(segments, after)
    # two segments, a rotation by 45 deg of a circle (moot up to round-off), one inversion each
    # way, cond ~ 1e6: rtol 1e-9 (measured 5e-16)
    np.testing.assert_allclose(np.linalg.inv(K), C, rtol=1e-9, atol=1e-10 * np.abs(C).max())


def test_file_spring_relative_to_robot_file_and_scale(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    M = rng.normal(size=(6, 6))
    K = M @ M.T + 6 * np.eye(6)
    data = tmp_path / "data"
    data.mkdir()
    (data / "leg.json").write_text(json.dumps({"stiffness": K.tolist(), "mesh": {"nodes": 10}}))
    (data / "leg_c.json").write_text(json.dumps({"compliance": np.linalg.inv(K).tolist()}))
    doc = robot_doc({"link": {"file": "../data/leg.json"},
                     "soft": {"file": "../data/leg_c.json", "scale": 0.5},
                     "abs": {"file": str(data / "leg.json"), "scale": 3}})
    path = write_robot(tmp_path / "robots" / "robot.yaml", doc)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)          # relative paths follow the robot file, not the cwd
    r = pkmstiff.load(path)
    # K read back from JSON (repr round-trips exactly) and symmetrised: exact, 1e-12 a bound; the
    # compliance file is inverted (K has cond <= ~20): ~ 20 EPS, rtol 1e-10
    np.testing.assert_allclose(spring_of(r), K, rtol=1e-12)
    # the other two springs, through chains that use them
    doc["chains"][0]["elements"][1] = {"spring": "soft"}
    doc["chains"].append({"name": "b", "elements": [{"fixed": {"tx": 100.0}}, {"spring": "abs"}]})
    r = pkmstiff.load(write_robot(tmp_path / "robots" / "robot2.yaml", doc))
    np.testing.assert_allclose(spring_of(r, "soft"), 0.5 * K, rtol=1e-10)
    np.testing.assert_allclose(r.chains[1].springs[0].stiffness, 3 * K, rtol=1e-12)


def test_scale_multiplies_the_stiffness_of_any_kind():
    beam = {"length": 200, "material": "alu", "section": {"circle": {"diameter": 10}}}
    K1 = spring_of(robot_from_dict(robot_doc({"link": {"beam": beam}})))
    K2 = spring_of(robot_from_dict(robot_doc({"link": {"beam": beam, "scale": 2.5}})))
    np.testing.assert_allclose(K2, 2.5 * K1, rtol=1e-14)   # one product per entry: an ulp
    C = np.diag([1e-4, 2e-4, 3e-4, 1e-7, 2e-7, 3e-7])
    K3 = spring_of(robot_from_dict(robot_doc({"link": {"compliance": C.tolist(), "scale": "1e1"}})))
    np.testing.assert_allclose(K3, 10 * np.linalg.inv(C), rtol=1e-12)   # diagonal: ~ 1 ulp


def test_file_spring_relative_to_cwd_without_a_robot_file(tmp_path, monkeypatch):
    (tmp_path / "k.json").write_text(json.dumps({"stiffness": (np.eye(6) * 7.0).tolist()}))
    monkeypatch.chdir(tmp_path)
    r = robot_from_dict(robot_doc({"link": {"file": "k.json"}}))
    # read back exactly from JSON (default rtol only a bound)
    np.testing.assert_allclose(spring_of(r), 7.0 * np.eye(6))


# -- bad input ------------------------------------------------------------------------------------
def load_bad(tmp_path, doc, match, key=None):
    path = write_robot(tmp_path / "robot.yaml", doc)
    with pytest.raises(RobotFileError, match=match) as info:
        pkmstiff.load(path)
    if key is not None:
        assert info.value.key == key, info.value
    assert str(info.value).startswith(str(path))
    return info.value


@pytest.mark.parametrize("content, match", [
    (None, "cannot read spring file .*missing.json"),
    ("{not json", "is not valid JSON"),
    ("[1, 2]", "needs a 'stiffness' or 'compliance' 6x6 matrix"),
    (json.dumps({"stiffness": np.eye(5).tolist()}), "expected a 6x6 matrix"),
    (json.dumps({"stiffness": np.diag([1, 1, 1, 1, 1, -1.0]).tolist()}), "must be positive definite"),
    (json.dumps({"stiffness": (np.eye(6) + np.diag([1.0] * 5, 1)).tolist()}), "must be symmetric"),
    # smallest/largest eigenvalue of the diagonal-scaled matrix ~ 1e-14 / 6 ~ 2e-15 (round-off
    # moves it by ~ 6 EPS ~ 1e-15, keeping it positive or not), far below the 1e-12 the reader
    # requires: rejected on any CPU
    (json.dumps({"compliance": (np.ones((6, 6)) + 1e-14 * np.eye(6)).tolist()}),
     "must be positive definite"),
], ids=["missing", "invalid-json", "no-matrix", "shape", "not-positive", "asymmetric", "singular"])
def test_bad_spring_files(tmp_path, content, match):
    name = "missing.json" if content is None else "leg.json"
    if content is not None:
        (tmp_path / name).write_text(content)
    load_bad(tmp_path, robot_doc({"link": {"file": name}}), match, key="springs.link.file")


def test_bad_file_value_and_scale(tmp_path):
    load_bad(tmp_path, robot_doc({"link": {"file": 3}}), "file must be a path", key="springs.link.file")
    K = (np.eye(6)).tolist()
    load_bad(tmp_path, robot_doc({"link": {"stiffness": K, "scale": 0}}), "must be positive",
             key="springs.link.scale")
    load_bad(tmp_path, robot_doc({"link": {"stiffness": K, "scale": "big"}}), "expected a number",
             key="springs.link.scale")
    load_bad(tmp_path, robot_doc({"link": {"scale": 2}}),
             "exactly one of stiffness, compliance, beam, multibeam, file; found none")
    load_bad(tmp_path, robot_doc({"link": {"stiffness": K, "file": "x.json"}}),
             "exactly one of .* found stiffness, file")


BEAM = {"length": 100, "material": "alu", "section": {"circle": {"diameter": 10}}}


@pytest.mark.parametrize("items, match, key", [
    ([], "multibeam is a non-empty list", "springs.link.multibeam"),
    ({"beam": BEAM}, "multibeam is a non-empty list", "springs.link.multibeam"),
    ([{"fixed": {"rz": "90deg"}}], "multibeam needs at least one beam", "springs.link.multibeam"),
    ([{"beam": BEAM}, {"bend": {"rz": 1.0}}], "each multibeam item is", "springs.link.multibeam[1]"),
    ([{"beam": BEAM, "fixed": {"tx": 1}}], "each multibeam item is", "springs.link.multibeam[0]"),
    (["beam"], "each multibeam item is", "springs.link.multibeam[0]"),
    ([{"beam": {"length": 100, "material": "alu"}}], "missing section",
     "springs.link.multibeam[0].beam"),
    ([{"beam": dict(BEAM, material="steel")}], "unknown material 'steel'",
     "springs.link.multibeam[0].beam.material"),
    ([{"beam": dict(BEAM, length=-5)}], "must be positive", "springs.link.multibeam[0].beam.length"),
    ([{"beam": dict(BEAM, model="rigid")}], "unknown beam model 'rigid'",
     "springs.link.multibeam[0].beam.model"),
    ([{"beam": BEAM}, {"fixed": {"rw": 1.0}}], "unknown transform 'rw'",
     "springs.link.multibeam[1].fixed"),
], ids=["empty", "not-a-list", "no-beam", "unknown-item", "two-keys", "not-mapping",
        "beam-missing-key", "unknown-material", "negative-length", "bad-model", "bad-transform"])
def test_bad_multibeam(tmp_path, items, match, key):
    load_bad(tmp_path, robot_doc({"link": {"multibeam": items}}), match, key=key)


def test_bad_beam_rotation_and_section_keys(tmp_path):
    load_bad(tmp_path, robot_doc({"link": {"beam": dict(BEAM, rotation="90 degrees")}}),
             "cannot read angle", key="springs.link.beam.rotation")
    load_bad(tmp_path, robot_doc({"link": {"beam": dict(BEAM, section={"custom": {"A": 1, "Iy": 1}})}}),
             "section custom needs A, Iy, Iz, J; missing Iz, J", key="springs.link.beam.section.custom")
    load_bad(tmp_path, robot_doc({"link": {"beam": dict(
        BEAM, section={"rectangular_tube": {"width": 10, "height": 10, "thickness": 6}})}}),
        "less than half the smaller side", key="springs.link.beam.section.rectangular_tube")
    load_bad(tmp_path, robot_doc({"link": {"beam": dict(
        BEAM, section={"i_section": {"width": 10, "height": 100, "flange": 5, "web": 3,
                                     "fillet": 1}})}}),
        "unknown key 'fillet'", key="springs.link.beam.section.i_section.fillet")


def test_doc_example_loads(tmp_path):
    """The multibeam / file / scale example of docs/link-models.md loads as written."""
    (tmp_path / "leg.json").write_text(json.dumps({"stiffness": (np.eye(6) * 1e5).tolist()}))
    text = textwrap.dedent("""\
        format: pkmstiff/1
        materials:
          steel: {E: 210000, nu: 0.3}
        springs:
          crank:
            multibeam:
              - beam: {length: 80, material: steel, section: {rectangle: {width: 20, height: 10}}}
              - fixed: {rz: 90deg}
              - beam: {length: 40, material: steel, section: {circle: {diameter: 16}},
                       model: timoshenko}
          leg: {file: leg.json, scale: 0.8}
        chains:
          - name: arm
            elements:
              - fixed: [{tx: 80}, {rz: 90deg}, {tx: 40}]
              - spring: crank
              - fixed: {tx: 300}
              - spring: leg
        """)
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    r = pkmstiff.load(path)
    assert [b.name for b in r.chains[0].springs] == ["crank", "leg"]
    np.testing.assert_allclose(r.chains[0].springs[1].stiffness, 0.8e5 * np.eye(6))
