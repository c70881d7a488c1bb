format: pkmstiff/1
name: Gough-Stewart platform 6-UPS (actuator compliance only)
description: >
  A textbook 6-6 Gough-Stewart platform (hexapod): six U-P-S legs between a base of radius 500 mm and
  a platform of radius 300 mm, neutral height 700 mm. Base points B_i lie on the base circle at
  120k -/+ 15 deg, platform points A_i on the platform circle at 60 + 120k -/+ 15 deg (platform
  frame), so that neighbouring legs cross. Only the actuators are compliant (one virtual spring per
  prismatic actuator, 150 kN/mm); the U and S joints are passive and the legs and plates rigid. Each
  U-P-S chain has six joint freedoms, so it spans all twists, and the Cartesian stiffness is
  Gosselin's (1990) K = J^T diag(k_i) J with the rows J_i = (n_i, r_i x n_i) of the unit leg vector n_i
  and the platform point r_i = A_i - p relative to the tool point p.
  The tool point is the platform centre; analyze e.g. at the neutral pose, --at 0 0 700.
  Each chain: base frame at B_i with local x along the leg's neutral direction (azimuth rz, then
  elevation ry), U joint [rz, ry] across the leg, actuator along the leg (initial: neutral length),
  S joint [rx, ry, rz], then the fixed transform that undoes the leg frame's rotation and goes from A_i
  to the platform centre, so that the tool frame is the platform frame.
units: {length: mm, force: N}
chains:
  - name: leg1
    base: [{tx: 482.9629}, {ty: -129.4095}, {rz: -163.0152deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B1 (axes across the leg)
        name: U1
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P1
      - passive: [rx, ry, rz]        # S joint at platform point A1
        name: S1
      - fixed: [{ry: 67.9744deg}, {rz: 163.0152deg}, {tx: -212.1320}, {ty: 212.1320}]
  - name: leg2
    base: [{tx: 482.9629}, {ty: 129.4095}, {rz: 163.0152deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B2 (axes across the leg)
        name: U2
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P2
      - passive: [rx, ry, rz]        # S joint at platform point A2
        name: S2
      - fixed: [{ry: 67.9744deg}, {rz: -163.0152deg}, {tx: -212.1320}, {ty: -212.1320}]
  - name: leg3
    base: [{tx: -129.4095}, {ty: 482.9629}, {rz: -43.0152deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B3 (axes across the leg)
        name: U3
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P3
      - passive: [rx, ry, rz]        # S joint at platform point A3
        name: S3
      - fixed: [{ry: 67.9744deg}, {rz: 43.0152deg}, {tx: -77.6457}, {ty: -289.7777}]
  - name: leg4
    base: [{tx: -353.5534}, {ty: 353.5534}, {rz: -76.9848deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B4 (axes across the leg)
        name: U4
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P4
      - passive: [rx, ry, rz]        # S joint at platform point A4
        name: S4
      - fixed: [{ry: 67.9744deg}, {rz: 76.9848deg}, {tx: 289.7777}, {ty: -77.6457}]
  - name: leg5
    base: [{tx: -353.5534}, {ty: -353.5534}, {rz: 76.9848deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B5 (axes across the leg)
        name: U5
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P5
      - passive: [rx, ry, rz]        # S joint at platform point A5
        name: S5
      - fixed: [{ry: 67.9744deg}, {rz: -76.9848deg}, {tx: 289.7777}, {ty: 77.6457}]
  - name: leg6
    base: [{tx: -129.4095}, {ty: -482.9629}, {rz: 43.0152deg}, {ry: -67.9744deg}]
    elements:
      - passive: [rz, ry]            # U joint at base point B6 (axes across the leg)
        name: U6
      - actuator: tx                 # prismatic actuator along the leg
        stiffness: 150000
        initial: 755.1               # leg length at the neutral pose
        name: P6
      - passive: [rx, ry, rz]        # S joint at platform point A6
        name: S6
      - fixed: [{ry: 67.9744deg}, {rz: -43.0152deg}, {tx: -77.6457}, {ty: 289.7777}]
