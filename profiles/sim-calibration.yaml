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
      bead: {}              # BeadConfig defaults (in soft tissue, away from the liver)
safety:
  workspace:                # the procedure's box, widened over the board beside the patient
    lower: [0.30, -0.55, 0.05]
    upper: [0.95, 0.35, 0.90]
