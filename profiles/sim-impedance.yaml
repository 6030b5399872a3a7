# The default profile: the paper's impedance-controlled procedure on the simulated rig.
extends: sim-base.yaml
name: sim-impedance
stages:
  controller:
    plugin: impedance
    params:
      stiffness_trans_n_per_m: 600     # KUKA Sunrise range 0-5000 N/m
      damping_ratio: 0.7
      desired_force_n: 5.0
