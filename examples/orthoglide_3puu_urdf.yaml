format: pkmstiff/1
name: Orthoglide 3-PUU, legs from a URDF tree
description: >
  The 3-PUU Orthoglide of orthoglide_3puu.yaml (same geometry, materials, sections and
  stiffnesses) with each leg's joints and rigid transforms read from one URDF tree
  (urdf/orthoglide_3puu_legs.urdf, lengths in mm): a parallel robot drawn as one serial branch
  per leg, since URDF cannot close loops. The flexible links are the robot file's own springs,
  placed between urdf elements at the links where they sit. Its results equal the hand-written
  file's to round-off (tests/test_urdf.py).
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}        # fixed: only E x section is identifiable
springs:
  foot:   # the foot arm, carriage to the offset, along the actuator axis (identified, 95 % intervals):
          # length 166.79 mm [163.2, 170.5] (the LEG_foot joints of the URDF), section
          # thickness 14.029 mm [13.83, 14.23] along the first U axis (width, local y) x depth
          # 46.973 mm [45.39, 48.61] along the offset (height, local z); bounds 20-400 mm, 5-100 mm
    beam: {length: 166.789, material: aluminium, section: {rectangle: {width: 14.0294, height: 46.973}}}
  leg:    # one limb standing for the parallelogram's two bars (doubled cross-section area):
          # diameter identified 15.911 mm [15.86, 15.96] (bounds 8-40 mm); length 310.25 mm given
    beam: {length: 310.25, material: aluminium, section: {circle: {diameter: 15.911}}}
chains:
  - name: x
    elements:
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: world, tip: x_foot_tip,
               stiffness: {x_actuator: 7907.66}, initial: {x_actuator: -168.89}}
      - spring: foot                       # the foot arm, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: x_foot_tip, tip: x_leg_tip,
               passive: [x_u1_a, x_u1_b]}
      - spring: leg                        # the leg, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: x_leg_tip, tip: x_tool,
               passive: [x_u2_a, x_u2_b]}
  - name: y
    elements:
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: world, tip: y_foot_tip,
               stiffness: {y_actuator: 7907.66}, initial: {y_actuator: -168.89}}
      - spring: foot                       # the foot arm, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: y_foot_tip, tip: y_leg_tip,
               passive: [y_u1_a, y_u1_b]}
      - spring: leg                        # the leg, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: y_leg_tip, tip: y_tool,
               passive: [y_u2_a, y_u2_b]}
  - name: z
    elements:
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: world, tip: z_foot_tip,
               stiffness: {z_actuator: 7907.66}, initial: {z_actuator: -168.89}}
      - spring: foot                       # the foot arm, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: z_foot_tip, tip: z_leg_tip,
               passive: [z_u1_a, z_u1_b]}
      - spring: leg                        # the leg, at its tip
      - urdf: {file: urdf/orthoglide_3puu_legs.urdf, base: z_leg_tip, tip: z_tool,
               passive: [z_u2_a, z_u2_b]}
