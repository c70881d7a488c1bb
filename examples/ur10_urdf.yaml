format: pkmstiff/1
name: UR10 from its URDF (machining)
description: >
  The Universal Robots UR10 read from its URDF (examples/urdf/ur10_robot.urdf, copied from
  example-robot-data 6.0.0, upstream ros-industrial/universal_robot ur_description; BSD licence,
  see examples/urdf/LICENSE-example-robot-data), from base_link to ee_link, in millimetres
  (scale: 1000), with a 150 mm spindle along ee_link's x axis (the flange normal) as the tool.
  Every joint is actuated; its 1-dof virtual spring stands for the gearbox and the joint's
  structure. The joint stiffnesses are ORDER-OF-MAGNITUDE ESTIMATES, NOT PUBLISHED VALUES: no
  published identification of the UR10's joint stiffnesses was found when this file was written;
  they are the usual range of strain-wave (harmonic) gears of these sizes (about 1e5 N m/rad for
  the base, shoulder and elbow joints' size, 1e4 N m/rad for the wrist's), to be replaced by
  identified values (pkmstiff identify). Machining pose: the spindle pointing down (world -z) with
  its tip 50 mm above the base plane, 850 mm in front of the base:
  pkmstiff analyze examples/ur10_urdf.yaml --at 850 160 50 --rotation 0 1.5707963267948966 0
  (joint angles near 0, -60, 100, -130, -90, 0 deg, the elbow-up branch the initial values select).
  The links carry their URDF masses (28.7 kg) and the spindle is a payload of 8 kg (an example
  value): add --gravity 0 0 -9.81 for the deflection under the robot's own weight (docs/gravity.md).
units: {length: mm, force: N, mass: kg}
payload: {m: 8.0, com: [-90.0, 0.0, 0.0]}   # the spindle (an example value, kg; tool frame, mm):
                                           # with the links' URDF masses, under --gravity
chains:
  - name: arm
    elements:
      - urdf:
          file: urdf/ur10_robot.urdf          # relative to this file
          base: base_link
          tip: ee_link
          scale: 1000                         # the URDF's metres to mm
          stiffness:                          # N mm/rad; order-of-magnitude estimates (above)
            shoulder_pan_joint: 1.0e+8
            shoulder_lift_joint: 1.0e+8
            elbow_joint: 5.0e+7
            wrist_1_joint: 1.0e+7
            wrist_2_joint: 1.0e+7
            wrist_3_joint: 1.0e+7
          initial:                            # inverse-kinematics start: the machining pose
            shoulder_lift_joint: -60deg
            elbow_joint: 100deg
            wrist_1_joint: -130deg
            wrist_2_joint: -90deg
      - fixed: {tx: 150.0}                    # the spindle, to the tool tip
