format: pkmstiff/1
name: Orthoglide 3-PUU
description: >
  The paper's 3-PUU Orthoglide (Pashkevich, Klimchik, Chablat, Wenger, section 5): three identical
  P-U-U chains along x, y and z, mapped onto each other by the cyclic rotation x -> y -> z -> x.
  Each chain (eq. 1): actuated prismatic joint with its virtual spring, rigid foot, 6-dof foot spring,
  U joint, leg of length 310.25 mm, 6-dof leg spring, U joint, platform offset to the tool point.
  At Q0 = (0, 0, 0) the legs are mutually orthogonal. Link springs are Euler-Bernoulli beams;
  the actuator stiffness is chosen so that the translational compliance at Q0 is 2.78e-4 mm/N
  (paper, Table 1). Parameters are plausible guesses, not identified values.
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}
springs:
  foot:   # rigid foot from the carriage to the first U joint, 80 mm along the chain's local z
    beam: {length: 80.0, material: aluminium, section: {rectangle: {width: 40.0, height: 30.0}}}
  leg:    # one limb standing for the parallelogram's two bars (doubled cross-section area)
    beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 15.6}}}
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
      - passive: [rz, ry]                # U joint at the foot
      - fixed: {tx: 310.25}              # leg
      - spring: leg
      - passive: [ry, rz]                # U joint at the platform (q3 = -q2, q4 = -q1 at rest)
      - fixed: {tx: 30.0}                # platform: joint centre to tool point
  - name: y
    base: [{rz: 90deg}, {rx: 90deg}, {tz: -80.0}]
    elements: *chain
    tool: [{rx: -90deg}, {rz: -90deg}]
  - name: z
    base: [{rx: -90deg}, {rz: -90deg}, {tz: -80.0}]
    elements: *chain
    tool: [{rz: 90deg}, {rx: 90deg}]
