format: pkmstiff/1
name: pretensioned string
description: >
  Two legs along the world x axis from bases at (-500, 0, 0) and (500, 0, 0) mm to a common tool
  point at the origin, each a U joint at its base, a prismatic actuator (1e4 N/mm) preloaded in
  tension by 100 N, and a spherical joint at the tool: a pretensioned string. Its translational
  stiffness is diag(2k, 2T/L, 2T/L) = diag(2e4, 0.4, 0.4) N/mm, the transverse part only through
  the tension (none at T = 0; unstable in compression). docs/preload.md.
units: {length: mm, force: N}
chains:
  - name: left
    base: [{tx: -500}]
    elements:
      - passive: [rz, ry]
      - actuator: tx
        stiffness: 1.0e+4
        initial: 500
        preload: 100
      - passive: [rx, ry, rz]
  - name: right
    base: [{tx: 500}, {rz: 180deg}]
    elements:
      - passive: [rz, ry]
      - actuator: tx
        stiffness: 1.0e+4
        initial: 500
        preload: 100
      - passive: [rx, ry, rz]
