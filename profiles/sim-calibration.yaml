# The simulated rig set out for calibration (docs/calibration.md): the ChArUco board on the
# table beside the mannequin, a bead in its tissue and a water tank beyond its shoulders, the
# impedance-controlled rig of sim-impedance otherwise (same seed: the same injected
# calibration errors). Run e.g.
#   autobiopsy calibrate hand-eye profiles/sim-calibration.yaml --out calibration.yaml
#   autobiopsy calibrate guide profiles/sim-calibration.yaml --out calibration.yaml
extends: sim-impedance.yaml
name: sim-calibration
world:
  plugin: pybullet
  params:
    calibration:
      board: {}             # hardware/sim/calibration_targets.py: BoardConfig defaults
      beads:                # two beads in soft tissue, away from the liver, 25 and 60 mm deep;
                            # drawn as point reflectors (render: point, the default)
        - {position_m: [0.68, -0.16, 0.163]}
        - {position_m: [0.68, -0.13, 0.129]}
      water_bath:           # hardware/sim/water_bath.py: the guide calibration's medium,
        center_xy_m: [0.50, 0.43]   # beyond the shoulders (the torso ends at y = 0.32)
        inner_size_m: [0.16, 0.12]
        surface_z_m: 0.12           # 120 mm of water on the table (z = 0)
    errors:                 # the default error model (calibration errors, speckle, noise,
      tissue_compression: 0.0   # latency...) but a rigid bead phantom (water or stiff agar):
                                # compression would move the bead between views
safety:
  workspace:                # the procedure's box, widened over the board beside the patient
    lower: [0.30, -0.55, 0.05]
    upper: [0.95, 0.52, 0.90]   # and over the water bath beyond the shoulders
stages:
  controller:               # stiffer and lighter on the skin than for the procedure, so that
    plugin: impedance       # a tilted probe does not slide sideways over the bead; short
    params:                 # settling: the probe calibration's sweeps are 0.5 mm steps
      stiffness_trans_n_per_m: 3000
      stiffness_rot_nm_per_rad: 300
      desired_force_n: 2.0
      settle_time_s: 0.05
  calibration:              # the guide swept in the water bath (docs/calibration.md): the
    - plugin: guide         # face centre 10 mm under the surface, the needle towards +x
      params:
        probe_point_m: [0.51, 0.43, 0.11]
        medium: water
