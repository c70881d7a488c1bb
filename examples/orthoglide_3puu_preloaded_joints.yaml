format: pkmstiff/1
name: Orthoglide 3-PUU with torque-preloaded passive joints
description: >
  The 3-PUU Orthoglide of orthoglide_3puu.yaml (the same chains and identified numbers) whose foot
  U joints carry a constant torque about their second axis: that axis is an actuator element of
  stiffness 1e6 N mm/rad preloaded by 2e4 N mm (a torque motor, or a constant-torque spring, whose
  setting follows the pose), so each chain has two actuators. The torques bend the legs (a shear
  M/L through each leg, carried by the next leg's axial force), the platform turns about (1, 1, 1)
  by 7.6 mrad at Q0, and the legs start bent like imperfect columns: a compressive load -x buckles
  leg x at 15,927 N instead of 16,183 N (docs/preload.md).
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
      - passive: ry                        # U joint at the foot: its first axis free,
      - actuator: rz                       # its second carried by a constant torque
        stiffness: 1.0e+6                  # N mm/rad
        preload: 2.0e+4                    # N mm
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
