# The simulated rig set out for calibration (docs/calibration.md): the ChArUco board on the
# table beside the mannequin and a bead in its tissue, the impedance-controlled rig of
# sim-impedance otherwise (same seed: the same injected calibration errors). Run e.g.
#   autobiopsy calibrate hand-eye profiles/sim-calibration.yaml --out calibration.yaml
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
    errors:                 # the default error model (calibration errors, speckle, noise,
      tissue_compression: 0.0   # latency...) but a rigid bead phantom (water or stiff agar):
                                # compression would move the bead between views
safety:
  workspace:                # the procedure's box, widened over the board beside the patient
    lower: [0.30, -0.55, 0.05]
    upper: [0.95, 0.35, 0.90]
stages:
  controller:               # stiffer and lighter on the skin than for the procedure, so that
    plugin: impedance       # a tilted probe does not slide sideways over the bead; short
    params:                 # settling: the probe calibration's sweeps are 0.5 mm steps
      stiffness_trans_n_per_m: 3000
      stiffness_rot_nm_per_rad: 300
      desired_force_n: 2.0
      settle_time_s: 0.05
