format: pkmstiff/1
name: Orthoglide 3-PRPaR
description: >
  The paper's 3-PRPaR Orthoglide (section 5, eq. 22): the 3-PUU example with each leg replaced by a
  parallelogram. Chain (eq. 1 with eq. 22): actuated prismatic joint with its virtual spring, rigid
  foot, 6-dof foot spring, revolute joint (rz), parallelogram Ry(q2) Tx(L) Ry(-q2) with the 6-dof
  spring of its two bars (q3 = -q2 implied), revolute joint (rz), platform offset to the tool point.
  Same actuators, feet and leg length as orthoglide_3puu.yaml; each bar has half the 3-PUU limb's
  cross-section area (the limb stands for two bars). Parameters are plausible guesses.
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}
springs:
  foot:   # rigid foot from the carriage to the first U joint, 80 mm along the chain's local z
    beam: {length: 80.0, material: aluminium, section: {rectangle: {width: 40.0, height: 30.0}}}
  bar:    # one parallelogram bar: half the area of the 3-PUU limb (d = 15.6 / sqrt 2)
    beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 11.03}}}
chains:
  - name: x
    base: {tz: -80.0}                    # actuator axis 80 mm below the leg's line at Q0
    elements: &chain
      - actuator: tx
        stiffness: 4391.33               # N/mm, servo + transmission (sets 2.78e-4 mm/N at Q0)
        initial: -340.25
      - fixed: [{ry: -90deg}, {tx: 80.0}]  # foot, along local z; beam frame x along the foot
      - spring: foot
      - fixed: {ry: 90deg}
      - passive: rz                      # revolute joint at the foot
      - parallelogram: {axis: ry, length: 310.25, width: 60.0, bar: bar}
      - passive: rz                      # revolute joint at the platform (q4 = -q1 at rest)
      - fixed: {tx: 30.0}                # platform: joint centre to tool point
  - name: y
    base: [{rz: 90deg}, {rx: 90deg}, {tz: -80.0}]
    elements: *chain
    tool: [{rx: -90deg}, {rz: -90deg}]
  - name: z
    base: [{rx: -90deg}, {rz: -90deg}, {tz: -80.0}]
    elements: *chain
    tool: [{rz: 90deg}, {rx: 90deg}]
