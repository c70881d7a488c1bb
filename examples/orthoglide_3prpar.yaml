format: pkmstiff/1
name: Orthoglide 3-PRPaR
description: >
  The paper's 3-PRPaR Orthoglide (section 5, eq. 22): the 3-PUU example with each leg replaced by a
  parallelogram. Chain (eq. 1 with eq. 22): actuated prismatic joint with its virtual spring, foot,
  6-dof foot spring, revolute joint (ry), parallelogram Rz(q2) Tx(L) Rz(-q2) with the 6-dof spring
  of its two bars (q3 = -q2 implied), revolute joint (ry), platform offset to the tool point.
  Same actuators, feet, leg length and platform as orthoglide_3puu.yaml; each bar has half the
  3-PUU limb's cross-section area (the limb stands for two bars). The shared parameters and the
  parallelogram width were identified jointly with orthoglide_3puu.yaml from the paper's unloaded
  compliance blocks only (Tables 1 and 2, unloaded rows); rerun it with `pkmstiff paper --identify`
  (docs/validation.md).
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}        # fixed: only E x section is identifiable
springs:
  foot:   # the foot arm of orthoglide_3puu.yaml (identified: see there)
    beam: {length: 166.789, material: aluminium, section: {rectangle: {width: 14.0294, height: 46.973}}}
  bar:    # one parallelogram bar: half the area of the 3-PUU limb (d = 15.911 / sqrt 2, identified
          # with it); length 310.25 mm given
    beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 11.2508}}}
chains:
  - name: x
    base: {tz: 80.0}                       # actuator axis 80 mm (fixed) from the leg's line at Q0
    elements: &chain
      - actuator: tx
        stiffness: 7907.66                 # N/mm, identified (see orthoglide_3puu.yaml)
        initial: -168.89
      - fixed: [{rz: 180deg}, {tx: 166.789}]  # foot arm back along the actuator axis
      - spring: foot
      - fixed: [{rz: 180deg}, {tz: -80.0}]  # rigid offset to the first revolute joint
      - passive: ry                        # revolute joint at the foot
      - parallelogram: {axis: rz, length: 310.25, width: 199.256, bar: bar}
                                           # bars 199.26 mm apart: identified [189.2, 209.8]
                                           # (bounds 20-300 mm)
      - passive: ry                        # revolute joint at the platform (q4 = -q1 at rest)
      - fixed: {tx: 25.4316}               # platform: joint centre to tool point (identified)
  - name: y
    base: [{rz: 90deg}, {rx: 90deg}, {tz: 80.0}]
    elements: *chain
    tool: [{rx: -90deg}, {rz: -90deg}]
  - name: z
    base: [{rx: -90deg}, {rz: -90deg}, {tz: 80.0}]
    elements: *chain
    tool: [{rz: 90deg}, {rx: 90deg}]
