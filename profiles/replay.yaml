# Replay a run recorded with `autobiopsy run PROFILE --record` offline: the recorded
# ultrasound frames, RGB-D capture and arm states stand in for the devices, the recorded atlas
# for the world's, and keypoints, registration, scan planning, detection and clustering run
# again on them (docs/recording.md):
#   autobiopsy run profiles/replay.yaml --set devices.ultrasound.params.path=RUN
# The arm, camera and needle driver (path: null) play the ultrasound's recording (through
# the replay world, which holds its path).
# The stages and workflow are the simulated profiles' (sim-base.yaml, with the position
# controller: the replay arm takes joint set-points); a replay reproduces a run's lesions when
# it is given that run's stage settings (RUN/profile.yaml), e.g. the same --set options. For a
# lab recording, extend the lab's profile instead. The needle planner plans each lesion; the
# replay arm follows the recording, never the plan, so every lesion ends "not reached" and
# nothing is inserted; the workflow stops after the needles step.
extends: sim-position.yaml
name: replay
description: offline replay of a --record run
world: {plugin: replay}      # the recorded atlas (workflow.atlas: world); no ground truth
devices:
  arm: {plugin: replay}
  camera: {plugin: replay}
  ultrasound:
    plugin: replay
    params:
      path: null               # PLACEHOLDER: the --record run folder (RUN or RUN/recording)
  needle_driver: {plugin: replay}
stages:
  planner: {plugin: replay}  # the recorded scan path; multi-sweep re-plans from the replayed capture
workflow:
  stop_after: needles        # needle plans are made; the replay arm never reaches them: no insertion
