# The emulated lab's simulated twin: the same rig, world parameters, seed, controller law and
# periods as profiles/emulated-lab.yaml, with no wire. Each device is the simulated one that
# behaves as the lab's adapter does on its emulator (docs/hardware.md, "The emulated lab"):
#   arm: pybullet-kst      the KST server's set-point periods and its idle step before an
#                          impedance session;
#   needle_driver: pybullet-xm   dynamixel-ings' transactions on the XM servo models (whole
#                          encoder counts, 0.229 rpm speed steps, a move ends at a poll);
#   ultrasound: pybullet-plus    the simulated probe with the PLUS emulator's per-instant noise;
#   camera: pybullet-d435i       the simulated capture with the D435i's z16 depth.
# Run with the same seed, it gives the emulated lab's targeting errors (measured: equal to the
# last bit on seed 7); a difference between the two is a difference between an adapter and its
# emulator.
extends: emulated-lab.yaml
name: emulated-lab-twin
world:
  plugin: pybullet
  params:
    errors: default
    phantom:
      center_xy_m: [0.66, 0.0]
devices:
  arm: {plugin: pybullet-kst}
  needle_driver: {plugin: pybullet-xm}
  ultrasound: {plugin: pybullet-plus}
  camera: {plugin: pybullet-d435i}
