# A small design study on the 3-PUU Orthoglide: leg diameter x actuator stiffness over a coarse
# box grid of the workspace. Run it with
#     pkmstiff sweep examples/study_leg_diameter.yaml            # in-process
#     pkmstiff sweep examples/study_leg_diameter.yaml --workers 2 -o results.npz --csv results.csv
# The format is documented in docs/sweep.md.
format: pkmstiff-study/1
name: Orthoglide 3-PUU, leg diameter x actuator stiffness
description: >
  How much do thicker legs and stiffer actuators reduce the compliance over the workspace?
  The leg spring is shared by the three chains (they all name the spring 'leg'), and the three
  chains alias one element list (&chain), so each variable changes all three chains at once.
robot: orthoglide_3puu.yaml              # relative to this file
variables:
  - name: leg_d                          # mm, the leg's circular cross-section
    path: springs.leg.beam.section.circle.diameter
    values: [12.0, 15.6, 20.0]
  - name: k_act                          # N/mm, actuator (servo + transmission) stiffness
    path: chains[0].elements[0].stiffness
    values: {linspace: [2000, 6000, 3]}
combine: product                         # 3 x 3 = 9 variants, leg_d slowest
points:
  box: [-100, 100, -100, 100, -100, 100] # mm, around the isotropic point Q0 = (0, 0, 0)
  n: 5                                   # 5 x 5 x 5 = 125 points
rotation: [0, 0, 0]                      # rad, platform orientation at every point
wrench: [100, 0, 0, 0, 0, 0]             # N and N mm at the tool point, for the defl_* indices
indices: [c_tx, c_ty, c_tz, c_rx, c_ry, c_rz, c_tran_max, k_tran_min,
          k_tran_cond, defl_t, defl_r]
chunk: 32                                # points per task: 9 x 4 = 36 tasks
