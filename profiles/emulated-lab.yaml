# A rehearsal of the lab: the four real adapters talk to emulators that the emulated-lab
# world starts and backs with the one simulated rig:
#   arm: kst-iiwa over the KST wire protocol (the KST server on a free loopback port),
#   needle_driver: dynamixel-ings over Dynamixel Protocol 2.0 (the bus on a pseudo-terminal),
#   ultrasound: plus-igtl over OpenIGTLink (a PLUS-like server streaming the simulated probe),
#   camera: realsense playing, for each capture, the .db3 the world renders of its simulated
#     camera at the arm's current pose once the world stands still (see docs/hardware.md).
# `world` as a device parameter means "what the world's emulator publishes" (addresses, the
# set-point periods, the guide's IDs and mechanics, the camera's file). See docs/hardware.md,
# "The emulated lab".
extends: sim-impedance.yaml
name: emulated-lab
world:
  plugin: emulated-lab       # a new plugin: the pybullet world's params are restated here
  params:
    errors: default
    phantom:
      center_xy_m: [0.66, 0.0]
devices:
  arm:
    plugin: kst-iiwa
    params:
      host: world            # address and periods from the world's KST emulator
      pace: false            # the emulator runs on a virtual clock: no real-time pacing
      timeout_s: 5.0         # each reply waits for the world's physics of one period
  needle_driver:
    plugin: dynamixel-ings
    params:
      port: world            # the emulated bus's pty, servo IDs and mechanics
      angle_speed_rad_s: 1.0       # the simulated guide's speeds, for like-for-like runs
      insertion_speed_m_s: 0.01
      reply_margin_s: 2.0    # each reply steps the world, sharing the GIL with the SDK's busy
                             # reads and the OpenIGTLink threads (the adapter's largest margin)
      move_timeout_s: 600    # wall clock: every bus packet steps the world's physics, so a
                             # move takes longer than its bus time (≈ 5× on a loaded machine)
  ultrasound:
    plugin: plus-igtl
    params:
      host: world            # address and device name of the world's PLUS emulator
      frame_timeout_s: 10.0  # wall clock: a frame is rendered once the world stands still
  camera:
    plugin: realsense
    params:
      source: world          # file:<the world's render>, opened afresh per capture, no warm-up
      timeout_s: 30.0        # wall clock: a capture waits for the world's render (the world
                             # stands still 0.3 s first; ~1 s of rendering on a loaded machine)
stages:
  controller:
    plugin: impedance
    params:
      joint_speed_fraction: 0.1   # SmartServo caps joint speeds at 10 % of the limits
