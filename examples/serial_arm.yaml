format: pkmstiff/1
name: Serial 6R arm (joint and link compliance)
description: >
  A textbook anthropomorphic serial arm, a manipulator of one chain: base joint J1 about the vertical
  z axis, a 400 mm column, shoulder J2 and elbow J3 about the horizontal y axis with a 400 mm upper
  arm and a 350 mm forearm, and a spherical wrist J4-J5-J6 (roll about the forearm, then y, then z)
  at the forearm's end, followed by a 100 mm tool flange along the last frame's x axis. Every joint
  is actuated and has its 1-dof virtual spring (servo + gear stiffness); the upper arm and the forearm
  are aluminium tubes modelled as Euler-Bernoulli cantilevers (6-dof springs at their tips); the
  column, the wrist and the tool are rigid. With no passive joints the Cartesian stiffness is
  K = (J_theta K_theta^-1 J_theta^T)^-1 (joint and link compliances in series).
  Joint angles follow the right-hand rule: J2 = -30deg lifts the upper arm by 30deg.
  Analyze e.g. at --at 700 100 350 (rotation 0: tool along world x).
units: {length: mm, force: N}
materials:
  aluminium: {E: 70000, G: 26000}
springs:
  upper_arm:
    beam: {length: 400.0, material: aluminium, section: {tube: {outer: 120.0, inner: 100.0}}}
  forearm:
    beam: {length: 350.0, material: aluminium, section: {tube: {outer: 90.0, inner: 74.0}}}
chains:
  - name: arm
    base: []
    elements:
      - actuator: rz                   # J1, base rotation
        stiffness: 3.0e+8              # N mm/rad
        name: J1
      - fixed: {tz: 400.0}             # rigid column to the shoulder
      - actuator: ry                   # J2, shoulder
        stiffness: 4.0e+8
        initial: -30deg                # upper arm raised (elbow-up branch)
        name: J2
      - fixed: {tx: 400.0}             # upper arm, root at J2, tip at J3
      - spring: upper_arm
      - actuator: ry                   # J3, elbow
        stiffness: 2.0e+8
        initial: 60deg
        name: J3
      - fixed: {tx: 350.0}             # forearm, root at J3, tip at the wrist centre
      - spring: forearm
      - actuator: rx                   # J4, wrist roll about the forearm
        stiffness: 4.0e+7
        name: J4
      - actuator: ry                   # J5, wrist pitch
        stiffness: 3.0e+7
        initial: -30deg
        name: J5
      - actuator: rz                   # J6, wrist yaw
        stiffness: 2.0e+7
        name: J6
    tool: {tx: 100.0}                  # tool flange: wrist centre to the tool point
