# Shared settings of the simulated profiles: the PyBullet rig with the default (seeded,
# documented) error model, ATIR registration, multi-sweep scan, CHT+CIR detection, DBSCAN,
# the INGS needle planner, and evaluation both by the ground truth and by the needle seen in
# the US frames (the lab's method). The controller is chosen by the profiles that extend this one.
description: simulated rig, paper workflow
seed: 7
world:
  plugin: pybullet
  params:
    errors: default          # 'perfect' zeroes every error source (see docs/simulation.md)
    phantom:
      center_xy_m: [0.66, 0.0]   # torso centre: far enough that the elbow stays off its limit
devices:
  arm: {plugin: pybullet}
  camera: {plugin: pybullet}
  ultrasound: {plugin: pybullet}
  needle_driver: {plugin: pybullet}
stages:
  keypoints: {plugin: color-markers}
  registration: {plugin: atir}
  planner: {plugin: multi-sweep}
  detector: {plugin: cht-cir}
  clusterer: {plugin: dbscan}
  needle_planner: {plugin: ings}
  evaluator:                 # both: the lab's method (needle in the US frames) and the truth
    - {plugin: ground-truth}
    - {plugin: us-needle}
workflow:
  organ: liver
  camera_view:               # straight above the markers, ~0.36 m from the skin, the image's
    position_m: [0.66, 0.08, 0.55]   # long side along the body: every marker whole with ~45 mm
    look_at_m: [0.66, 0.08, 0.0]     # to spare (the view at y 0.10 with the long side across
    right_m: [0.0, 1.0, 0.0]         # cut the navel disc: 6.5 mm landmark bias, issue 11)
  save_frames: detections
  volume_voxel_mm: 1.0
safety:
  force_limit_n: 12.0        # the paper's threshold
  workspace:                 # probe positions outside this box are skipped (base frame, m)
    lower: [0.35, -0.30, 0.05]
    upper: [0.95, 0.35, 0.90]
