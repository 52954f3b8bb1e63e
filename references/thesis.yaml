# The thesis's own figures, printed beside ours in reports/REPORT.md and in the IoU bar chart.
#   T. Ahn, "Robot Grasping from Partial Point Cloud Data: Merging Deformable Models with Deep
#   Learning", Seoul National University, 2021 (published as DSQNet, IEEE T-ASE 2022), Chapter 4:
#   Tables 4.1, 4.2 and 4.3, transcribed to four decimals as printed there.
# Class names are ours: the thesis's "sphere" is our `ellipsoid` (the family includes spheres).
# Means are not stored: the report computes them from these rows (Table 4.1 SDSFN 0.854,
# optimisation 0.495; Table 4.2 SDSFN 0.837, ICP 0.6835, elsewhere rounded to 0.684).
# A value left null is printed as "n/a".
# The thesis does not state its hardware, so its times are printed as given, with that caveat.
table_4_1:            # voxel IoU on single primitives, 10 shapes × 3 views per class
  sdsfn: {box: 0.8187, cylinder: 0.8417, ellipsoid: 0.9763, cone: 0.8899, truncated_cone: 0.7273,
          truncated_torus: 0.8695}
  optim: {box: 0.4161, cylinder: 0.5219, ellipsoid: 0.9642, cone: 0.3350, truncated_cone: 0.4344,
          truncated_torus: 0.2977}
table_4_2:            # voxel IoU on the twelve classes: DSQNet (segmentation + SDSFN) vs multi-start ICP
  dsqnet: {box: 0.8080, cylinder: 0.9400, ellipsoid: 0.9021, cone: 0.8765, truncated_cone: 0.8927,
           truncated_torus: 0.8052, bottle: 0.8506, mug: 0.8792, screwdriver: 0.7104, padlock: 0.8295,
           hammer: 0.8278, dumbbell: 0.7264}
  icp: {box: 0.7768, cylinder: 0.7941, ellipsoid: 0.8082, cone: 0.7686, truncated_cone: 0.7270,
        truncated_torus: 0.2426, bottle: 0.7962, mug: 0.7918, screwdriver: 0.4568, padlock: 0.7192,
        hammer: 0.5937, dumbbell: 0.7268}
times_s:              # time per estimate (s), hardware not stated
  table_4_1: {sdsfn: 0.023, optim: 21.43}
  table_4_2: {dsqnet: 0.036, icp: 11.51}
table_4_3:            # real-robot pick-and-place with the Franka Panda, 5 trials per YCB object
  real_robot:
    successes: 59
    trials: 70
    per_object: {snack_box: 5, cube: 5, spam: 4, pringles: 4, baseball: 5, tennis_ball: 5, apple: 3,
                 bottle: 5, screwdriver: 5, hammer: 3, dumbbell: 1, banana: 4, mug: 5, padlock: 5}
    trials_per_object: 5
