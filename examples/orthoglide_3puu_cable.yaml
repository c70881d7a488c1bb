format: pkmstiff/1
name: Orthoglide 3-PUU with a pretensioned cable
description: >
  The 3-PUU Orthoglide of orthoglide_3puu.yaml (the same chains and identified numbers) with a
  fourth chain: a cable from an anchor on the frame 600 mm along +x to the tool point, kept in
  tension by a constant-tension winch (an actuator of stiffness 10 N/mm preloaded by 2000 N, whose
  setting follows the pose), with a U joint at the anchor and a spherical joint at the tool. At Q0
  the cable pulls along leg x's line, which carries the tension: a compressive load on the
  platform along -x buckles leg x about 2000 N later than without the cable (docs/preload.md).
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}        # fixed: only E x section is identifiable
springs:
  foot:   # the foot arm, carriage to the offset, along the actuator axis (identified, 95 % intervals):
          # length 166.79 mm [163.2, 170.5] (= the fixed transform of element 1), section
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
      - fixed: [{rz: 180deg}, {tx: 166.789}]  # foot arm back along the actuator axis (its beam
                                           # runs along this local x) - the identified foot length
      - spring: foot
      - fixed: [{rz: 180deg}, {tz: -80.0}]  # rigid offset to the U joint on the leg's line (fixed)
      - passive: [ry, rz]                  # U joint at the foot (first axis across the offset)
      - fixed: {tx: 310.25}                # leg
      - spring: leg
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
  - name: cable
    base: [{tx: 600.0}, {rz: 180deg}]      # the anchor, the cable's local x toward the tool
    elements:
      - passive: [ry, rz]                  # U joint at the anchor
      - actuator: tx                       # the cable's length, held by a constant-tension winch
        stiffness: 10.0                    # N/mm: the tensioner's spring in series with the cable
        preload: 2000.0                    # N, tension
        initial: 600.0
      - passive: [rx, ry, rz]              # spherical joint at the tool point
    tool: {rz: 180deg}
