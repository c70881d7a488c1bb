"""The ``pkmstiff link-fea`` command (FEA-based link stiffness identification, paper 4.3).

::

    pkmstiff link-fea cylinder --length 300 --diameter 20 --E 70000 --nu 0.33 --json
    pkmstiff link-fea bar --length 300 --width 15 --height 10 --E 210000 --nu 0.3 --output leg.json
    pkmstiff link-fea tube --length 300 --outer 20 --inner 14 --E 70000 --nu 0.33 --refine 1
    pkmstiff link-fea l-bracket --length 200 --height 150 --width 10 --thickness 10 --E ... --nu ...
    pkmstiff link-fea mesh link.msh --fixed root --interface tip --E 70000 --nu 0.33

The FEA itself is :func:`pkmstiff.links.fea.link_compliance_fea`; scikit-fem and gmsh are
imported only when the command runs. ``--output FILE.json`` writes
``{"compliance", "stiffness", "mesh", ...}``, which a robot file uses as
``springs: NAME: {file: FILE.json}``. The FEA is sized before it runs and refused (exit 2, with
the estimate and how to coarsen it) when it would not fit in the memory available or
``--max-memory``; progress lines go to stderr (``--no-progress``), never to stdout. Documented in
docs/fea.md.
"""

from __future__ import annotations

from ._common import dump_json, finite, matrix_lines

__all__ = ["register", "run"]

SHAPES = ("cylinder", "bar", "tube", "l-bracket", "mesh")


def register(subparsers) -> None:
    """Add the ``link-fea`` subcommand and its geometries."""
    p = subparsers.add_parser(
        "link-fea",
        help="6x6 link compliance by FEA with a rigid reference body (needs pkmstiff[fea])",
        description="Mesh a link (gmsh), clamp its origin face, couple its interface face rigidly "
                    "to a reference point at the face's centre, and compute the 6x6 compliance "
                    "there by linear elasticity (scikit-fem, P2 tetrahedra): link frame axes "
                    "(x along the link), order tx ty tz rx ry rz. Units follow the inputs "
                    "(mm and MPa give mm/N, rad/N, rad/(N mm)).")
    shapes = p.add_subparsers(dest="shape", required=True, metavar="GEOMETRY")

    def common(sp):
        sp.add_argument("--E", type=finite, required=True, help="Young's modulus (force/length^2)")
        sp.add_argument("--nu", type=finite, required=True, help="Poisson's ratio, -1 < nu < 0.5")
        sp.add_argument("--size", type=finite, default=None, metavar="H",
                        help="mesh size (default: from the section, see docs/fea.md; a .msh "
                             "file's own mesh is used as it is)")
        sp.add_argument("--order", type=int, choices=(1, 2), default=2,
                        help="tetrahedron order (default 2)")
        sp.add_argument("--refine", type=int, default=0, metavar="N",
                        help="mesh-size convergence study: N refinements (sizes H, H/f, ...)")
        sp.add_argument("--refine-factor", type=finite, default=2.0, metavar="F",
                        help="size ratio between successive meshes of --refine (default 2)")
        sp.add_argument("--output", metavar="FILE.json",
                        help="write the result as JSON (a robot file's springs: NAME: "
                             "{file: FILE.json})")
        sp.add_argument("--json", action="store_true", help="print the result as JSON")
        sp.add_argument("--max-memory", metavar="SIZE", default=None,
                        help="the most memory the FEA may use, e.g. 8G or 500M (default: the "
                             "memory available); work estimated to need more is refused, "
                             "before meshing where the estimate tells, with how to coarsen it")
        sp.add_argument("--no-progress", action="store_true",
                        help="no progress lines on stderr (shown by default when the FEA is "
                             "expected to take more than a second or two)")
        sp.set_defaults(run=run)

    c = shapes.add_parser("cylinder", help="solid cylinder along x")
    c.add_argument("--length", type=finite, required=True)
    c.add_argument("--diameter", type=finite, required=True)
    common(c)
    b = shapes.add_parser("bar", help="box bar along x (width along y, height along z)")
    b.add_argument("--length", type=finite, required=True)
    b.add_argument("--width", type=finite, required=True, help="along y")
    b.add_argument("--height", type=finite, required=True, help="along z")
    common(b)
    t = shapes.add_parser("tube", help="circular tube along x")
    t.add_argument("--length", type=finite, required=True)
    t.add_argument("--outer", type=finite, required=True, help="outer diameter")
    t.add_argument("--inner", type=finite, required=True, help="inner diameter")
    common(t)
    lb = shapes.add_parser("l-bracket", help="L-bracket: arm along x, then arm along z",
                           description="First arm along +x (centre line length --length), second "
                                       "arm along +z (centre line length --height), section "
                                       "--width (y) x --thickness; fixed face x = 0, interface "
                                       "z = height, reference point (length, 0, height).")
    lb.add_argument("--length", type=finite, required=True, help="first arm (along x)")
    lb.add_argument("--height", type=finite, required=True, help="second arm (along z)")
    lb.add_argument("--width", type=finite, required=True, help="section along y")
    lb.add_argument("--thickness", type=finite, required=True, help="section in the x-z plane")
    common(lb)
    m = shapes.add_parser("mesh", help="a mesh or CAD file gmsh reads (.msh, .step, .stl, ...)",
                          description="Regions are physical surface group names, or planes "
                                      "'x=VALUE' / 'y=min' / 'z=max' selecting the boundary faces "
                                      "on that plane.")
    m.add_argument("file", help="mesh (.msh), CAD (.step/.stp/.iges/.brep/.geo) or surface (.stl)")
    m.add_argument("--fixed", required=True, metavar="REGION", help="clamped face")
    m.add_argument("--interface", required=True, metavar="REGION",
                   help="face coupled to the reference body")
    m.add_argument("--reference", type=finite, nargs=3, metavar=("X", "Y", "Z"), default=None,
                   help="reference point (default: the interface face's area centroid)")
    common(m)


def _geometry(args):
    """The geometry (:mod:`pkmstiff.links.fea`) that the subcommand and its options describe."""
    from ..links import fea

    if args.shape == "cylinder":
        return fea.Cylinder(args.length, args.diameter)
    if args.shape == "bar":
        return fea.Bar(args.length, args.width, args.height)
    if args.shape == "tube":
        return fea.Tube(args.length, args.outer, args.inner)
    if args.shape == "l-bracket":
        return fea.LBracket(args.length, args.height, args.width, args.thickness)
    return fea.MeshFile(args.file, args.fixed, args.interface, args.reference)


def run(args, out) -> int:
    """Run ``pkmstiff link-fea``: the FEA, its result as text or JSON on ``out`` and, with
    --output, in a JSON file; exit status 0."""
    from pathlib import Path

    from ..errors import PkmstiffError
    from ..links.fea import link_compliance_fea
    from ..links.fea.options import parse_memory

    if args.output and not Path(args.output).resolve().parent.is_dir():
        raise PkmstiffError(f"cannot write {args.output!r}: its folder does not exist")
    max_memory = None
    if args.max_memory is not None:
        max_memory = parse_memory(args.max_memory, "--max-memory")
    geometry = _geometry(args)
    result = link_compliance_fea(geometry, args.E, args.nu, mesh_size=args.size,
                                 order=args.order, refine=args.refine,
                                 refine_factor=args.refine_factor, max_memory=max_memory,
                                 progress=None if args.no_progress else "auto")
    doc = result.to_dict()
    if args.output:
        try:
            with open(args.output, "w", encoding="utf-8") as fh:
                dump_json(doc, fh)
        except OSError as exc:
            raise PkmstiffError(f"cannot write {args.output!r}: {exc.strerror or exc}") from None
    if args.json:
        dump_json(doc, out)
    else:
        _print_result(geometry, result, args, out)
        if args.output:
            print(f"\nwritten to {args.output}", file=out)
    return 0


def _print_result(geometry, result, args, out):
    """The FEA result as text: mesh, compliance, stiffness, asymmetry, convergence, beam theory."""
    from ..links import fea

    m = result.mesh
    print(f"{result.geometry}, E = {result.E:g}, nu = {result.nu:g}", file=out)
    curved = " (curved)" if m["curved"] else ""
    print(f"mesh: {m['elements']} tetrahedra of order {m['order']}{curved}, {m['nodes']} nodes, "
          f"{m['dofs']} DOFs, size {m['size']:.4g}", file=out)
    r = result.reference
    print(f"reference point ({', '.join(f'{v:.6g}' for v in r)}); link frame axes, "
          "order tx ty tz rx ry rz", file=out)
    print("\ncompliance C (translation/force, rotation/moment at the reference point)", file=out)
    for line in matrix_lines(result.compliance, digits=5, width=12):
        print("  " + line, file=out)
    print("\nstiffness K = C^-1", file=out)
    for line in matrix_lines(result.stiffness, digits=5, width=12):
        print("  " + line, file=out)
    print(f"\nasymmetry before symmetrizing: {result.asymmetry:.2g}", file=out)
    if len(result.convergence) > 1:
        print("\nmesh convergence (max relative change of the significant terms)", file=out)
        print(f"  {'size':>10s} {'elements':>10s} {'nodes':>10s} {'change':>10s}", file=out)
        for c in result.convergence:
            ch = "-" if c["change"] is None else f"{100 * c['change']:.3g}%"
            print(f"  {c['size']:10.4g} {c['elements']:10d} {c['nodes']:10d} {ch:>10s}", file=out)
    if isinstance(geometry, (fea.Bar, fea.Cylinder, fea.Tube)):
        _print_beam_comparison(geometry, result, out)
    t = result.timings
    print(f"\ntime: {t['total']:.2f} s (mesh {t['mesh']:.2f}, assemble {t['assemble']:.2f}, "
          f"solve {t['solve']:.2f})", file=out)


def _print_beam_comparison(geometry, result, out):
    """The FEA's non-zero compliance terms beside Euler-Bernoulli and Timoshenko beam theory."""
    from ..links import fea
    from ..links.beams import euler_bernoulli_compliance, shear_modulus, timoshenko_compliance

    G = shear_modulus(result.E, result.nu)
    sec = geometry.section()
    eb = euler_bernoulli_compliance(geometry.length, result.E, G, sec)
    ti = timoshenko_compliance(geometry.length, result.E, G, sec)
    names = ("tx", "ty", "tz", "rx", "ry", "rz")
    print("\nbeam theory for comparison (non-zero terms)", file=out)
    print(f"  {'term':8s} {'FEA':>12s} {'Euler-B.':>12s} {'FEA/EB-1':>9s} {'Timoshenko':>12s} "
          f"{'FEA/T-1':>9s}", file=out)
    C = result.compliance
    for i in range(6):
        for j in range(i, 6):
            if eb[i, j] == 0:
                continue
            print(f"  {names[i] + ',' + names[j]:8s} {C[i, j]:12.5g} {eb[i, j]:12.5g} "
                  f"{100 * (C[i, j] / eb[i, j] - 1):+8.2f}% {ti[i, j]:12.5g} "
                  f"{100 * (C[i, j] / ti[i, j] - 1):+8.2f}%", file=out)
    if isinstance(geometry, fea.Bar):
        print("  (torsion with J of sections.rectangle_torsion_constant, within 0.2% of the exact "
              "Saint-Venant value)", file=out)
