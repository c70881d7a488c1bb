format: pkmstiff/1
name: Orthoglide 3-PUU, discretised links
description: >
  The 3-PUU Orthoglide of orthoglide_3puu.yaml (same geometry, materials, sections and
  stiffnesses) with its foot arm and leg written as link elements with segments: auto. The
  unloaded analysis is that of the lumped file (exact composition of the segments); in the loaded
  mode each auto link is split into the number of segments that converges the wrench and the
  loaded compliance to 1e-3 (docs/loaded-mode.md, "Discretised links"), which removes the lumped
  model's error under load (P-delta of the legs, false buckling of a leg in tension); see
  docs/validation.md for the comparison with a corotational frame FEM.
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}        # fixed: only E x section is identifiable
springs:
  foot:   # the foot arm, carriage to the offset, along the actuator axis (identified, 95 % intervals):
          # length 166.79 mm [163.2, 170.5] (the link of element 2), section
          # thickness 14.029 mm [13.83, 14.23] along the first U axis (width, local y) x depth
          # 46.973 mm [45.39, 48.61] along the offset (height, local z); bounds 20-400 mm, 5-100 mm
    beam: {length: 166.789, material: aluminium, section: {rectangle: {width: 14.0294, height: 46.973}}}
  leg:    # one limb standing for the parallelogram's two bars (doubled cross-section area):
          # diameter identified 15.911 mm [15.86, 15.96] (bounds 8-40 mm); length 310.25 mm given
    beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 15.911}}}
chains:
  - name: x
    base: {tz: 80.0}                       # actuator axis 80 mm (fixed) from the leg's line at Q0
    elements: &chain
      - actuator: tx
        stiffness: 7907.66                 # N/mm, servo loop + screw transmission; identified
                                           # [7153, 8741] (bounds 1e3-1e5); Q0 k_tran = 2.78e-4 mm/N
        initial: -168.89                   # IK start: carriage at Q0 (foot - leg - platform offset)
      - fixed: {rz: 180deg}                # back along the actuator axis
      - link: {spring: foot, segments: auto}  # the foot arm, 166.789 mm (the beam's length)
      - fixed: [{rz: 180deg}, {tz: -80.0}]  # rigid offset to the U joint on the leg's line (fixed)
      - passive: [ry, rz]                  # U joint at the foot (first axis across the offset)
      - link: {spring: leg, segments: auto}  # the leg, 310.25 mm
      - passive: [rz, ry]                  # U joint at the platform (q3 = -q2, q4 = -q1 at rest)
      - fixed: {tx: 25.4316}               # platform: joint centre to tool point; identified
                                           # 25.43 mm [25.03, 25.84] (bounds 10-100 mm)
  - name: y
    base: [{rz: 90deg}, {rx: 90deg}, {tz: 80.0}]
    elements: *chain
    tool: [{rx: -90deg}, {rz: -90deg}]
  - name: z
    base: [{rx: -90deg}, {rz: -90deg}, {tz: 80.0}]
    elements: *chain
    tool: [{rz: 90deg}, {rx: 90deg}]
